r"""numba's IR inliner without its quadratic copy: one copy of a callee's scope per copy of the callee.

numba inlines an ``inline="always"`` function by copying the callee's IR twice per call site
(``InlineWorker.inline_ir``), block by block, each block with a ``copy.deepcopy`` of its own. A
block's variables refer to the function's ``Scope``, which holds every variable
of the function, and each block's deep copy starts from an empty memo: every block copies the whole
scope again. For a callee of ``B`` blocks and ``V`` variables that is ``B·V`` variable copies, twice
per call site (numba issue 8989; numba-cuda issue 688). The compiled loops inline their providers
and the one-step solve (:mod:`nonsmooth.methods.compiled`): the drill's loop copied 1 088 blocks and
714 576 variables, ≈ 2.5 s of a 13 s first compile (numba 0.68, docs/performance.md).

:func:`shared_scope_copies` is a context in which the ``copy`` module that
``numba.core.inline_closurecall`` uses (only for those block copies) is replaced by :data:`_COPY`,
whose ``deepcopy`` of a block reuses one copy of the block's scope for every block of that scope
in one copy of an IR — the invariant of the IR it copies (all blocks of a function share one
scope), where numba's gives each block an equal scope of its own, all of them replaced by the
caller's scope once the copy is merged. Everything else in the block is deep-copied as before, and
every other object goes to ``copy.deepcopy`` unchanged. A copy of an IR begins where a block is
copied a second time (the next copy of the same IR), or where the blocks' scope changes.

numba compiles under one global lock, and the contexts are counted: the first one entered replaces
the module, the last one left restores it, so nested or concurrent compiles see a consistent module.
When numba no longer refers to the ``copy`` module there (another version's inliner), the context
does nothing.
"""

from __future__ import annotations

import contextlib
import copy
import threading
import types

from numba.core import inline_closurecall, ir


class _ScopeSharingCopy:
    """The state of one copy of an IR: the source scope, its copy, and the blocks copied so far."""

    def __init__(self):
        self.scope = None
        self.scope_copy = None
        self.blocks: dict[int, ir.Block] = {}  # id → block (held, so no other block takes its id)

    def deepcopy(self, obj, memo=None):
        """``copy.deepcopy(obj, memo)``; a block's scope is copied once per copy of its IR (see the module)."""
        if not isinstance(obj, ir.Block) or memo is not None:
            return copy.deepcopy(obj, memo)
        if obj.scope is not self.scope or id(obj) in self.blocks:  # another IR, or the next copy of this one
            self.scope = obj.scope
            self.scope_copy = copy.deepcopy(obj.scope)
            self.blocks = {}
        self.blocks[id(obj)] = obj
        return copy.deepcopy(obj, {id(obj.scope): self.scope_copy})

    def release(self):
        """Drop the references to the last IR copied."""
        self.scope = self.scope_copy = None
        self.blocks = {}


_STATE = _ScopeSharingCopy()
#: What ``numba.core.inline_closurecall`` sees as its ``copy`` module inside :func:`shared_scope_copies`.
_COPY = types.SimpleNamespace(deepcopy=_STATE.deepcopy, copy=copy.copy)
_LOCK = threading.Lock()
_DEPTH = [0]


def applies() -> bool:
    """Whether this numba's inliner copies blocks through the ``copy`` module (the case this module mends)."""
    return getattr(inline_closurecall, "copy", None) in (copy, _COPY) and hasattr(inline_closurecall, "InlineWorker")


@contextlib.contextmanager
def shared_scope_copies():
    """numba compiles in this context copy an inlined callee's scope once per copy (see the module docstring)."""
    if not applies():
        yield
        return
    with _LOCK:
        if _DEPTH[0] == 0:
            inline_closurecall.copy = _COPY
        _DEPTH[0] += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH[0] -= 1
            if _DEPTH[0] == 0:
                inline_closurecall.copy = copy
                _STATE.release()
