r"""How the loops are compiled: numba's inliner without its quadratic copy, LLVM's level, no cyclic GC; their key.

:func:`loop_compile` is the context :func:`nonsmooth.methods.compiled.warm_up` compiles a loop in. It holds
numba's compiler lock (numba takes it again inside, so no other thread compiles meanwhile and sees the
settings) and sets three things for the compiles inside, restoring them when it is left:

**One copy of a callee's scope per copy of the callee.** numba inlines an ``inline="always"`` function
by copying the callee's IR twice per call site (``InlineWorker.inline_ir``), block by block, each
block with a ``copy.deepcopy`` of its own. A block's variables refer to the function's ``Scope``,
which holds every variable of the function, and each block's deep copy starts from an empty memo:
every block copies the whole scope again — ``B·V`` variable copies for a callee of ``B`` blocks and
``V`` variables, twice per call site (numba issue 8989; numba-cuda issue 688). The loops inline their
providers and the one-step solve (:mod:`nonsmooth.methods.compiled`): the drill's loop copied 1 088
blocks and 714 576 variables, 2.42 s of a ≈ 11 s first compile (numba 0.68; 0.34 s with this).
Inside the context the ``copy`` module that ``numba.core.inline_closurecall`` uses (only for those
block copies) is :data:`_COPY`, whose ``deepcopy`` of a block reuses one copy of the block's scope for
every block of that scope in one copy of an IR — the invariant of the IR it copies (all blocks of a
function share one scope), where numba's gives each block an equal scope of its own, all of them
replaced by the caller's scope once the copy is merged. Everything else in the block is deep-copied
as before, and every other object goes to ``copy.deepcopy`` unchanged. A copy of an IR begins where a
block is copied a second time (the next copy of the same IR), or where the blocks' scope changes.
Where numba does not refer to the ``copy`` module there (another version's inliner), nothing is
replaced (:func:`applies`).

**The optimisation level** (``NUMBA_OPT``, 3 by default) of LLVM's function and module passes, when
``opt`` is given: numba reads ``numba.core.config.OPT`` each time it builds them (its machine-code
generation keeps the level of the process). The ``m > 1`` LTI loop is compiled at level 1
(:func:`nonsmooth.methods.compiled.specialise`): its first compile 2 s shorter, its step as fast or
faster (docs/performance.md); the other loops are faster at 3.

**No cyclic garbage collection.** numba's passes allocate millions of short-lived objects, and
Python's collector, triggered by the allocation count, traverses the growing heap again and again:
``gc_collect_main`` and its visits were ≈ 8 % of the samples of a first compile of the two-mass
system's loop (``perf``). With the collector off inside the context that compile took 11.2 / 10.8 s
against 11.8 / 11.7 s (alternated), for 40 MB more peak memory (267 → 307 MB). The collector is
switched on again, if it was on, when the outermost context is left; reference counting frees
everything acyclic meanwhile as always.

:func:`sources_digest` is the key of compiled code on the sources numba's cache does not track (the loops'
names, :mod:`nonsmooth.methods.compiled`; the entry points', :mod:`nonsmooth.methods.entry`).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import gc
import hashlib
import types

from numba.core import config, inline_closurecall, ir
from numba.core.compiler_lock import global_compiler_lock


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


class _CopyModule(types.ModuleType):
    """The ``copy`` module with :meth:`_ScopeSharingCopy.deepcopy` as its ``deepcopy``; every other name is copy's."""

    def __init__(self, state: _ScopeSharingCopy):
        super().__init__("copy")
        self.deepcopy = state.deepcopy

    def __getattr__(self, name):
        return getattr(copy, name)


_STATE = _ScopeSharingCopy()
#: What ``numba.core.inline_closurecall`` sees as its ``copy`` module inside :func:`loop_compile`.
_COPY = _CopyModule(_STATE)


def applies() -> bool:
    """Whether this numba's inliner copies blocks through the ``copy`` module (the case this module mends)."""
    return getattr(inline_closurecall, "copy", None) in (copy, _COPY) and hasattr(inline_closurecall, "InlineWorker")


@contextlib.contextmanager
def loop_compile(opt: int | None = None):
    """numba compiles in this context: one scope copy per inlined copy, LLVM's passes at level ``opt``, no GC.

    ``opt``: 0–3, or ``None`` for the process's level (``NUMBA_OPT``). See the module docstring.
    """
    if opt is not None and opt not in (0, 1, 2, 3):
        raise ValueError(f"opt must be 0, 1, 2, 3 or None, got {opt!r}")
    with global_compiler_lock:
        saved_copy, saved_opt, collecting = inline_closurecall.copy, config.OPT, gc.isenabled()
        gc.disable()
        if applies():
            inline_closurecall.copy = _COPY
        if opt is not None:
            config.OPT = type(saved_opt)(opt)
        try:
            yield
        finally:
            inline_closurecall.copy, config.OPT = saved_copy, saved_opt
            if collecting:  # the outermost context (an inner one found it off)
                gc.enable()
            if saved_copy is not _COPY:  # the outermost context: nothing copied is needed any more
                _STATE.release()


@functools.cache
def sources_digest(paths: tuple) -> bytes:
    """SHA-256 of the files at ``paths``, their contents in order; read once per process for a tuple of paths.

    The key of compiled code whose cache numba cannot see changing: numba keys a cached function on its own
    file only, not on the files of the functions it calls. The loops of :mod:`~nonsmooth.methods.compiled` are
    named by it, and the entries of :mod:`~nonsmooth.methods.entry` (their :data:`~nonsmooth.methods.entry.SOURCES`).
    """
    h = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.digest()
