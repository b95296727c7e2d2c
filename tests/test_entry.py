"""The step kernels' C entry points (nonsmooth.methods.entry): the kernels' answers, loaded safely, built aside."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.errors import SolverError
from nonsmooth.methods import entry, kernels
from nonsmooth.methods.compiling import sources_digest

ROOT = Path(__file__).resolve().parents[1]


@numba.njit
def _far(M, q, lb, ub, lcp, lcp_index, constant, z):
    return entry.lemke_box_far(M, q, lb, ub, lcp, lcp_index, constant, z)


def _box_vi(rng, m, kind):
    A = rng.standard_normal((m, m))
    M = A @ A.T + 0.1 * np.eye(m)  # positive definite: one solution, which Lemke finds
    q = rng.standard_normal(m)
    if kind == "lcp":
        lb, ub = np.zeros(m), np.full(m, np.inf)
    else:
        lb = np.where(rng.random(m) < 0.3, -np.inf, -rng.random(m))
        ub = np.where(rng.random(m) < 0.3, np.inf, rng.random(m))
    return M, q, lb, ub


@pytest.mark.parametrize("kind", ["lcp", "box"])
def test_the_compiled_call_through_the_entry_gives_the_kernels_answer_bit_for_bit(kind):
    entry.ensure()
    rng = np.random.default_rng(7)
    for trial in range(40):
        m = 2 + trial % 5
        M, q, lb, ub = _box_vi(rng, m, kind)
        for constant in (False, True):
            work = kernels.box_work(m)
            z = np.full(m, np.nan)
            code, pivots = _far(M, q, lb, ub, work.lcp, work.lcp_index, constant, z)
            ref = kernels.box_work(m)
            z_ref, code_ref, pivots_ref = kernels.lemke_box(M, q, lb, ub, ref.lcp, ref.lcp_index, constant)
            assert (code, pivots) == (code_ref, pivots_ref) and code == 0
            assert np.array_equal(z, z_ref)
            w = M @ z + q
            assert np.all(z >= lb - 1e-9) and np.all(z <= ub + 1e-9)
            assert np.all(w[z > lb + 1e-9] <= 1e-8) and np.all(w[z < ub - 1e-9] >= -1e-8)
            if constant:  # the reduction kept: a second call with another q uses it and is still right
                q2 = rng.standard_normal(m)
                code, _ = _far(M, q2, lb, ub, work.lcp, work.lcp_index, constant, z)
                z2, code2, _ = kernels.lemke_box(M, q2, lb, ub, kernels.box_work(m).lcp,
                                                 kernels.box_work(m).lcp_index, False)
                assert code == code2 == 0 and np.allclose(z, z2, rtol=0, atol=1e-12)


@numba.njit
def _mode_far(M, lb, ub, guess, Z, z0, idx, A, R):
    return entry.mode_operator_far(M, lb, ub, guess, Z, z0, idx, A, R)


def test_a_modes_operator_through_the_entry_is_the_kernels_bit_for_bit():
    entry.ensure()
    rng = np.random.default_rng(3)
    built_some = singular_some = False
    for trial in range(60):
        m = 2 + trial % 4
        M, _, lb, ub = _box_vi(rng, m, "box")
        if trial % 7 == 0:
            M[0, :] = M[:, 0] = 0.0  # M_II singular where component 0 is interior
        guess = rng.integers(-1, 2, m).astype(np.int8)
        outs = []
        for fn in (_mode_far, kernels.mode_operator):
            Z, z0 = np.full((m, m), np.nan), np.full(m, np.nan)
            ok = fn(M, lb, ub, guess, Z, z0, np.zeros(m, np.int64), np.zeros((m, m)), np.zeros((m, m + 1)))
            outs.append((bool(ok), Z, z0))
        (ok, Z, z0), (ok_ref, Z_ref, z0_ref) = outs
        assert ok == ok_ref
        if ok:
            built_some = True
            assert np.array_equal(Z, Z_ref) and np.array_equal(z0, z0_ref)
            q = rng.standard_normal(m)
            z = Z @ q + z0  # the mode's equations hold at z: interior w = 0, fixed components at their bound
            w = M @ z + q
            interior = guess == 0
            assert np.allclose(w[interior], 0.0, atol=1e-9)
            assert np.array_equal(z[guess == -1], lb[guess == -1]) and np.array_equal(z[guess == 1], ub[guess == 1])
        else:
            singular_some = True
    assert built_some and singular_some


@numba.njit
def _scalar_far(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
    return entry.scalar_branches_far(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale)


@numba.njit
def _gauss_far(LU, X):
    return entry.gauss_solve_far(LU, X)


def test_the_scalar_branches_and_the_elimination_through_their_entries_are_the_kernels():
    entry.ensure()
    rng = np.random.default_rng(11)
    counts = set()
    for trial in range(200):  # non-monotone scalar steps (M < 0, static intervals): up to three branch points
        M, q = rng.choice([-1.0, 0.0, 1.0]) * rng.random(), rng.standard_normal()
        lb, ub = -rng.random(), rng.random()
        slb, sub = (lb, ub) if trial % 3 else (lb - rng.random(), ub + rng.random())
        args = (M, q, lb, ub, slb, sub, rng.standard_normal(), np.int8(rng.integers(-1, 2)), bool(trial % 2), 1.0)
        got, ref = _scalar_far(*args), kernels.scalar_branches(*args)
        assert got[0] == ref[0] and (got[0] == 0 or got[1] == ref[1])
        counts.add(int(got[0]))
    assert {1, 2} <= counts  # the mode policy chose among several branch points
    for n in (1, 2, 4, 7):
        A = rng.standard_normal((n, n)) + n * np.eye(n)
        B = rng.standard_normal((n, 3))
        LU, X = A.copy(), B.copy()
        LU_ref, X_ref = A.copy(), B.copy()
        assert _gauss_far(LU, X) and kernels.gauss_solve_inplace(LU_ref, X_ref)
        assert np.array_equal(X, X_ref) and np.allclose(A @ X, B, atol=1e-12)
    assert not _gauss_far(np.zeros((3, 3)), np.ones((3, 1)))  # singular


@pytest.mark.parametrize("case", ["lti m=1", "lti m>1", "nonlinear m=1", "nonlinear m>1"])
def test_every_loop_runs_on_the_entries_it_declares_alone(case, monkeypatch):
    """A loop calling an entry that :func:`entry.used_by` does not name for it would fail once only those are loaded."""
    import numba_models

    from nonsmooth.registry import get_problem

    from test_timestepping import _diode_bridge

    runs = {
        "lti m=1": (get_problem("watt"), dict(t_span=(0.0, 2.0), h=1e-3), True, True),
        "lti m>1": (_diode_bridge(), dict(x0=[10.0, 0.0], t_span=(0.0, 2e-4), h=1e-6, theta=0.5), False, True),
        "nonlinear m=1": (get_problem("drill", c=0.7), dict(t_span=(0.0, 2.0), h=1e-3), True, False),
        "nonlinear m>1": (ns.NonlinearSystem(numba_models.f_coupled, [[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [0.0, -1.0]],
                                             numba_models.g_velocities, ns.Relay(-0.3, 0.3), args=[0.5, 0.05]),
                          dict(x0=[1.2, 0.0, -0.4, 0.3], t_span=(0.0, 3.0), h=1e-2), False, False),
    }
    system, options, scalar, linear = runs[case]
    before = ns.simulate(system, **options)
    assert before.extras["loop"] == "compiled"
    declared = entry.used_by(scalar, linear)
    for e in entry.ENTRIES:
        if e not in declared:
            monkeypatch.setattr(e.cell, "value", None)
    alone = ns.simulate(system, **options)
    assert np.array_equal(before.x, alone.x) and np.array_equal(before.lam, alone.lam)


def test_a_loop_whose_entry_is_not_loaded_fails_instead_of_calling_a_null_pointer(monkeypatch):
    from test_timestepping import _diode_bridge

    system, x0, t_span = _diode_bridge(), [10.0, 0.0], (0.0, 2e-4)
    good = ns.simulate(system, x0, t_span, h=1e-6, theta=0.5)  # compiles the loop and loads the entry
    assert good.extras["loop"] == "compiled" and good.extras["lemke_calls"] > 0
    assert all(e.address() != 0 for e in entry.ENTRIES)
    M, q, lb, ub = _box_vi(np.random.default_rng(1), 3, "lcp")
    work = kernels.box_work(3)
    for e in entry.ENTRIES:
        monkeypatch.setattr(e.cell, "value", None)
    assert entry.LEMKE_BOX.address() == 0
    assert _far(M, q, lb, ub, work.lcp, work.lcp_index, False, np.zeros(3))[0] == entry.ENTRY_MISSING
    with pytest.raises(SolverError, match="no solution"):
        ns.simulate(system, x0, t_span, h=1e-6, theta=0.5)


def test_the_entry_is_named_by_the_digest_of_its_sources(tmp_path, monkeypatch):
    """numba keys a cache on the cached function's own file only: the kernels' sources must rename the entry."""
    copies = []
    for i, path in enumerate(entry.SOURCES):
        copy = tmp_path / f"{i}.py"
        copy.write_bytes(Path(path).read_bytes())
        copies.append(str(copy))
    monkeypatch.setattr(entry, "SOURCES", tuple(copies))
    sources_digest.cache_clear()
    before = entry.LEMKE_BOX.new_cfunc()._pyfunc.__qualname__
    assert before == f"lemke_box_entry__{entry._digest()}"
    Path(copies[1]).write_text(Path(copies[1]).read_text() + "\n# a change in the kernels\n")
    sources_digest.cache_clear()
    assert entry.LEMKE_BOX.new_cfunc()._pyfunc.__qualname__ != before


_BUILD_SCRIPT = """
import json, sys, warnings
import numpy as np
from nonsmooth.methods import entry
if sys.argv[1] == "fail":
    entry._BUILD_CODE = "raise SystemExit(3)"
if sys.argv[1] == "idle":  # exits 0 with nothing compiled (as a process of another CPU target or configuration)
    entry._BUILD_CODE = "pass"
entry.start((entry.GAUSS,) if sys.argv[1] == "other" else entry.ENTRIES)
started = bool(entry._BUILDER)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    entry.ensure((entry.GAUSS, entry.LEMKE_BOX) if sys.argv[1] == "other" else entry.ENTRIES)
from nonsmooth.methods import kernels
M = np.array([[2.0, 1.0], [1.0, 2.0]]); q = np.array([-1.0, 1.0])
work = kernels.box_work(2)
import numba
far = numba.njit(lambda M, q, lb, ub, lcp, idx, z: entry.lemke_box_far(M, q, lb, ub, lcp, idx, False, z))
z = np.zeros(2)
code, _ = far(M, q, np.zeros(2), np.full(2, np.inf), work.lcp, work.lcp_index, z)
origin = entry.origin((entry.GAUSS, entry.LEMKE_BOX))
print(json.dumps(dict(started=started, origin=origin, code=int(code), z=z.tolist(),
                      warnings=[str(w.message) for w in caught])))
"""


def _build(tmp_path, how):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, how], env=env, capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(entry._cores() < 2, reason="the entry is compiled aside only with a second core")
def test_a_fresh_cache_builds_the_entry_in_a_second_process_then_loads_it(tmp_path):
    first = _build(tmp_path, "ok")
    assert first["started"] and first["origin"] == "second process" and not first["warnings"]
    assert first["code"] == 0 and np.allclose(first["z"], [0.5, 0.0])  # z = (1/2, 0): w = (0, 3/2)
    again = _build(tmp_path, "ok")  # the same cache: loaded, nothing started
    assert not again["started"] and again["origin"] == "cache" and again["z"] == first["z"]


@pytest.mark.skipif(entry._cores() < 2, reason="the entry is compiled aside only with a second core")
@pytest.mark.parametrize("how, why", [("fail", "exit code 3"), ("idle", "could not load from the cache")])
def test_a_second_process_without_the_entries_is_reported_and_they_are_compiled_here(tmp_path, how, why):
    """It failed (exit code 3), or it exited 0 with nothing this process can load (another CPU target)."""
    out = _build(tmp_path, how)
    assert out["started"] and out["origin"] == "this process"
    assert len(out["warnings"]) == 1 and why in out["warnings"][0]
    assert out["code"] == 0 and np.allclose(out["z"], [0.5, 0.0])


@pytest.mark.skipif(entry._cores() < 2, reason="the entry is compiled aside only with a second core")
def test_entries_the_second_process_was_not_asked_for_are_compiled_here_without_a_warning(tmp_path):
    """Another thread's start for other entries: the process did its job; what it did not build is built here."""
    out = _build(tmp_path, "other")
    assert out["started"] and out["origin"] == "second process + this process" and not out["warnings"]
    assert out["code"] == 0 and np.allclose(out["z"], [0.5, 0.0])
