"""The inliner's block copies with one scope copy per IR copy (nonsmooth.methods.inlining)."""

import copy

import numba
import numpy as np
import pytest
from numba.core import compiler, inline_closurecall

from nonsmooth.methods import inlining

pytestmark = pytest.mark.skipif(not inlining.applies(), reason="this numba's inliner does not copy through `copy`")


def _branchy(x, n):
    acc = 0.0
    for i in range(n):
        if x[i] > 0:
            acc += x[i]
        elif x[i] < -1:
            acc -= 2 * x[i]
        else:
            acc *= 0.5
    return acc


def _copy_blocks(the_ir):
    """What numba's inliner does with an IR it inlines: each block deep-copied on its own."""
    return {label: inline_closurecall.copy.deepcopy(block) for label, block in the_ir.blocks.items()}


def test_the_copy_module_is_replaced_inside_the_context_only_and_nested_contexts_keep_it():
    assert inline_closurecall.copy is copy
    with inlining.shared_scope_copies():
        assert inline_closurecall.copy is inlining._COPY
        with inlining.shared_scope_copies():
            assert inline_closurecall.copy is inlining._COPY
        assert inline_closurecall.copy is inlining._COPY  # the inner context left, the outer still open
    assert inline_closurecall.copy is copy
    assert inlining._STATE.scope is None and not inlining._STATE.blocks


def test_the_blocks_of_one_copy_share_one_new_scope_and_the_next_copy_gets_its_own():
    the_ir = compiler.run_frontend(_branchy)
    assert len(the_ir.blocks) > 3
    original = the_ir.blocks[min(the_ir.blocks)].scope
    names = set(original.localvars._con)
    with inlining.shared_scope_copies():
        first = _copy_blocks(the_ir)
        second = _copy_blocks(the_ir)  # the same IR again: a copy of its own, not the first's scope
        of_copy = _copy_blocks(_as_ir(the_ir, first))  # the copy copied (numba keeps one as the original)
    scopes = {id(b.scope) for b in first.values()}
    assert len(scopes) == 1, "the blocks of one copy must share one scope"
    scope = next(iter(first.values())).scope
    assert scope is not original and set(scope.localvars._con) == names
    assert next(iter(second.values())).scope is not scope
    assert {id(b.scope) for b in second.values()} == {id(next(iter(second.values())).scope)}
    assert next(iter(of_copy.values())).scope is not scope  # a copy of the copy: another scope again
    # Each statement copied, variables bound to the copy's scope, and the original left as it was.
    for label, block in first.items():
        assert block is not the_ir.blocks[label] and len(block.body) == len(the_ir.blocks[label].body)
        for stmt in block.body:
            for var in stmt.list_vars():
                assert var.scope is scope
    scope.redefine("inlined_name", loc=scope.loc)
    assert "inlined_name" not in original.localvars._con and set(original.localvars._con) == names


def _as_ir(the_ir, blocks):
    ir_copy = the_ir.copy()
    ir_copy.blocks = blocks
    return ir_copy


def test_a_function_with_an_inlined_callee_compiles_to_the_same_results_in_the_context():
    callee = numba.njit(inline="always")(_branchy)

    def caller(x):
        return callee(x, x.shape[0]) + callee(x[::-1], x.shape[0] - 1)

    fast = numba.njit(caller)
    with inlining.shared_scope_copies():
        fast.compile((numba.float64[::1],))
    x = np.array([0.5, -3.0, 0.2, -0.5, 2.0, -1.5])
    expected = _branchy(x, 6) + _branchy(x[::-1], 5)
    assert fast(x) == pytest.approx(expected, rel=0, abs=1e-15)
    assert fast.overloads, "compiled inside the context"
