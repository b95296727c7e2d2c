"""How the loops are compiled (nonsmooth.methods.compiling): one scope copy per inlined IR copy, the LLVM level."""

import copy

import numba
import numpy as np
import pytest
from numba.core import compiler, config, inline_closurecall

from nonsmooth.methods import compiling

copies_blocks = pytest.mark.skipif(not compiling.applies(), reason="this numba's inliner does not copy through `copy`")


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


@copies_blocks
def test_the_copy_module_and_the_level_are_set_inside_the_context_only_and_nested_contexts_keep_them():
    assert inline_closurecall.copy is copy
    level = config.OPT
    with compiling.loop_compile(opt=1):
        assert inline_closurecall.copy is compiling._COPY and config.OPT == 1
        with compiling.loop_compile():
            assert inline_closurecall.copy is compiling._COPY and config.OPT == 1  # None: the level as it is
        assert inline_closurecall.copy is compiling._COPY  # the inner context left, the outer still open
        with compiling.loop_compile(opt=2):
            assert config.OPT == 2
        assert config.OPT == 1
    assert inline_closurecall.copy is copy and config.OPT == level and type(config.OPT) is type(level)
    assert compiling._STATE.scope is None and not compiling._STATE.blocks


def test_the_collector_is_off_inside_the_context_and_as_it_was_after():
    import gc

    assert gc.isenabled()
    with compiling.loop_compile():
        assert not gc.isenabled()
        with compiling.loop_compile():
            assert not gc.isenabled()
        assert not gc.isenabled()  # the inner context left, the outer still open
    assert gc.isenabled()
    gc.disable()
    try:
        with compiling.loop_compile():
            pass
        assert not gc.isenabled()  # off before: left off
    finally:
        gc.enable()
    with pytest.raises(RuntimeError), compiling.loop_compile():
        raise RuntimeError("a failed compile")
    assert gc.isenabled()


@copies_blocks
def test_the_blocks_of_one_copy_share_one_new_scope_and_the_next_copy_gets_its_own():
    the_ir = compiler.run_frontend(_branchy)
    assert len(the_ir.blocks) > 3
    original = the_ir.blocks[min(the_ir.blocks)].scope
    names = set(original.localvars._con)
    with compiling.loop_compile():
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
    with compiling.loop_compile():
        fast.compile((numba.float64[::1],))
    x = np.array([0.5, -3.0, 0.2, -0.5, 2.0, -1.5])
    expected = _branchy(x, 6) + _branchy(x[::-1], 5)
    assert fast(x) == pytest.approx(expected, rel=0, abs=1e-15)
    assert fast.overloads, "compiled inside the context"


def test_the_replacement_module_is_copy_but_for_deepcopy():
    assert compiling._COPY.copy is copy.copy and compiling._COPY.Error is copy.Error
    assert compiling._COPY.deepcopy == compiling._STATE.deepcopy and compiling._COPY.deepcopy is not copy.deepcopy
    assert compiling._COPY.deepcopy([1, [2]]) == [1, [2]]  # not a block: copy.deepcopy's answer


def test_a_level_out_of_range_is_refused_naming_the_parameter():
    with pytest.raises(ValueError, match="opt must be 0, 1, 2, 3 or None, got 4"):
        with compiling.loop_compile(opt=4):
            pass
    assert inline_closurecall.copy is copy


def test_the_compile_inside_runs_llvm_passes_at_the_level_given(monkeypatch):
    from numba.core import codegen

    seen = []
    build = codegen.CPUCodegen._pass_builder

    def spy(self, **kwargs):
        seen.append(kwargs.get("opt", config.OPT))
        return build(self, **kwargs)

    monkeypatch.setattr(codegen.CPUCodegen, "_pass_builder", spy)

    def twice(x):
        return 2.0 * x

    fn = numba.njit(twice)
    with compiling.loop_compile(opt=1):
        fn.compile((numba.float64,))
    assert fn(1.5) == 3.0
    assert 1 in seen and 3 not in seen, seen  # numba's "cheap" module pass is at 0 whatever the level


def test_the_lti_loop_is_specialised_at_level_one_and_the_others_at_the_process_level():
    from nonsmooth.methods import compiled

    lti = compiled.specialise("lti", {})
    scalar = compiled.specialise("lti_scalar", {}, dims=(2, 1))
    assert lti.loop.py_func.__globals__["LLVM_OPT"] == 1 and lti.batch.py_func.__globals__["LLVM_OPT"] == 1
    assert scalar.loop.py_func.__globals__["LLVM_OPT"] is None
