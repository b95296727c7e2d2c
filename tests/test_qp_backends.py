"""QP-solver backends: osqp, proxsuite, daqp, scipy and qpsolvers:<solver>.

The shared cases (tests/test_backends.py) already run every backend; these tests
cover what is specific to the QP route: prepared solves with a changing q,
warm starts, the symmetric-PSD capability, infeasible PSD LCPs, typed options,
and that detecting qpsolvers' solvers does not import qpsolvers.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nonsmooth import BackendRejected, BoxVI, ProblemError, Status
from nonsmooth.backends import available, get_backend
from nonsmooth.backends.qpsolvers_ import EXCLUDED, SOLVER_MODULES, installed_solvers, qpsolvers_backend_class

OWN = ["osqp", "proxsuite", "daqp", "scipy"]
QP_BACKENDS = OWN + [f"qpsolvers:{s}" for s in SOLVER_MODULES if s not in EXCLUDED]
#: Interior-point solvers stop at a duality gap, so z is accurate to ~1e-7 only on degenerate
#: problems; on these well-posed ones a looser comparison (measured worst: 3e-9).
Z_TOL = {"qpsolvers:clarabel": 1e-7, "qpsolvers:piqp": 1e-7, "qpsolvers:ecos": 1e-7, "qpsolvers:cvxopt": 1e-7,
         "qpsolvers:kvxopt": 1e-7, "qpsolvers:scs": 1e-6, "qpsolvers:qpalm": 1e-6}


def backend_or_skip(name: str):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    return get_backend(name)


def brute_force_box_qp(M, q, lb, ub):
    """The solution of an SPD box QP by trying every (lower, upper, free) assignment (small m only)."""
    m = len(q)
    for states in itertools.product((0, 1, 2), repeat=m):
        z = np.where(np.array(states) == 0, lb, np.where(np.array(states) == 1, ub, 0.0))
        if not np.all(np.isfinite(z[np.array(states) != 2])):
            continue
        free = np.array(states) == 2
        if free.any():
            z[free] = np.linalg.solve(M[np.ix_(free, free)], -(q[free] + M[np.ix_(free, ~free)] @ z[~free]))
        w = M @ z + q
        ok = np.all(z >= lb - 1e-12) and np.all(z <= ub + 1e-12)
        ok &= np.all(w[np.array(states) == 0] >= -1e-12) and np.all(w[np.array(states) == 1] <= 1e-12)
        if ok:
            return z
    raise AssertionError("no solution found by enumeration")


def spd_box(m, seed, infinite=False):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, m))
    M = A @ A.T / m + 0.1 * np.eye(m)
    u = rng.uniform(0.2, 1.0, m)
    lb, ub = -u, u.copy()
    if infinite:  # mixed: a free component, an upper-only and a lower-only one
        lb[0], ub[0] = -np.inf, np.inf
        lb[1] = -np.inf
        ub[2] = np.inf
    qs = [1.5 * rng.standard_normal(m) for _ in range(6)]
    return M, lb, ub, qs


@pytest.mark.parametrize("name", QP_BACKENDS)
@pytest.mark.parametrize("infinite", [False, True])
def test_prepared_solves_match_fresh_solves_and_enumeration(name, infinite):
    backend = backend_or_skip(name)
    M, lb, ub, qs = spd_box(4, seed=3, infinite=infinite)
    prepared = backend.prepare(M, lb, ub)
    tol = Z_TOL.get(name, 1e-8)
    for q in qs:
        reference = brute_force_box_qp(M, q, lb, ub)
        warm = prepared.solve(q)
        fresh = backend.solve(BoxVI.from_arrays(M, q, lb, ub))
        assert warm.success and fresh.success, (warm.message, fresh.message)
        np.testing.assert_allclose(warm.z, reference, atol=tol)
        np.testing.assert_allclose(fresh.z, reference, atol=tol)


@pytest.mark.parametrize("name", QP_BACKENDS)
def test_lcp_with_infinite_upper_bounds_and_m1_closed_form(name):
    backend = backend_or_skip(name)
    prepared = backend.prepare([[2.0]], [0.0], [np.inf])
    for q in (-3.0, 0.5, -1e-3):
        r = prepared.solve([q])
        assert r.success, r.message
        assert abs(r.z[0] - max(0.0, -q / 2.0)) <= Z_TOL.get(name, 1e-8)


def test_osqp_warm_start_from_the_solution_stops_at_the_first_check():
    backend = backend_or_skip("osqp")
    M, lb, ub, qs = spd_box(10, seed=1)
    cold = backend.prepare(M, lb, ub, warm_start=False).solve(qs[0])
    warm = backend.prepare(M, lb, ub).solve(qs[0], z0=cold.z)
    assert cold.success and warm.success
    assert warm.iterations <= 25 < cold.iterations  # OSQP checks termination every 25 iterations


def test_daqp_warm_start_needs_no_active_set_changes():
    backend = backend_or_skip("daqp")
    M, lb, ub, qs = spd_box(10, seed=1)
    prepared = backend.prepare(M, lb, ub, warm_start=False)
    cold = prepared.solve(qs[0])
    warm = prepared.solve(qs[0], z0=cold.z)
    assert cold.success and warm.success and warm.iterations < cold.iterations


def test_proxsuite_warm_start_option_uses_z0():
    backend = get_backend("proxsuite", initial_guess="warm_start") if "proxsuite" in available() else pytest.skip()
    M, lb, ub, qs = spd_box(10, seed=1)
    prepared = backend.prepare(M, lb, ub, warm_start=False)
    cold = prepared.solve(qs[0])
    warm = prepared.solve(qs[0], z0=cold.z)
    assert cold.success and warm.success and warm.iterations < cold.iterations


def test_prepared_warm_start_passes_the_previous_solution():
    backend = backend_or_skip("daqp")
    M, lb, ub, qs = spd_box(6, seed=2)
    prepared = backend.prepare(M, lb, ub)
    first = prepared.solve(qs[0])
    again = prepared.solve(qs[0])  # warm-started from `first`: the working set is already optimal
    assert first.iterations > 1 and again.iterations <= 1


@pytest.mark.parametrize("name", ["osqp", "proxsuite", "scipy", "qpsolvers:quadprog"])
def test_non_symmetric_problem_is_rejected_naming_alternatives(name):
    backend = backend_or_skip(name)
    M = np.array([[1.0, 2.0], [-2.0, 1.0]])  # monotone, not symmetric
    with pytest.raises(BackendRejected, match="symmetric positive semidefinite") as info:
        backend.solve(BoxVI.lcp(M, [-1.0, 1.0]))
    assert "Backends that can:" in str(info.value)
    assert "daqp" in str(info.value) or "lemke" in str(info.value)


def test_daqp_routes_by_symmetry_and_refuses_non_monotone():
    backend = backend_or_skip("daqp")
    mono = np.array([[1.0, 2.0], [-2.0, 1.0]])
    r = backend.solve(BoxVI.lcp(mono, [-1.0, 1.0]))
    assert r.success and r.extras["daqp_mode"] == "avi"
    r = backend.solve(BoxVI.lcp(mono.T @ mono, [-1.0, 1.0]))
    assert r.success and r.extras["daqp_mode"] == "qp"
    with pytest.raises(BackendRejected, match="monotone"):
        backend.solve(BoxVI.lcp([[1.0, 4.0], [0.0, 1.0]], [1.0, -1.0]))  # a P-matrix, indefinite symmetric part


@pytest.mark.parametrize("name", QP_BACKENDS)
def test_psd_lcp_without_solution_is_not_reported_solved(name):
    backend = backend_or_skip(name)
    M = np.array([[1.0, -1.0], [-1.0, 1.0]])
    q = np.array([-1.0, -1.0])  # w1 + w2 = -2 for every z
    a = np.array([1.0, 2.0, -1.0, 0.5, 1.0])
    M5, q5 = np.outer(a, a), np.array([-1.0, -1.0, -1.0, 2.0, 1.0])  # rank 1
    # Farkas certificate: y ≥ 0 with yᵀM = 0 and yᵀq < 0, so yᵀ(Mz + q) < 0 for every z
    y = np.array([2.0, 0.0, 2.0, 0.0, 0.0])
    assert np.allclose(y @ M5, 0.0) and y @ q5 < 0
    for MM, qq in ((M, q), (M5, q5)):
        r = backend.solve(BoxVI.lcp(MM, qq))
        assert not r.success and r.status in (Status.INFEASIBLE, Status.MAX_ITERATIONS, Status.FAILED)


@pytest.mark.parametrize("name", ["osqp", "daqp"])
def test_osqp_and_daqp_prove_infeasibility(name):
    backend = backend_or_skip(name)
    r = backend.solve(BoxVI.lcp([[1.0, -1.0], [-1.0, 1.0]], [-1.0, -1.0]))
    assert r.status is Status.INFEASIBLE


@pytest.mark.parametrize("name", ["osqp", "proxsuite", "daqp", "scipy"])
def test_psd_singular_lcp_with_solutions_is_solved(name):
    backend = backend_or_skip(name)
    r = backend.solve(BoxVI.lcp([[1.0, 1.0], [1.0, 1.0]], [-1.0, -1.0]))  # every z ≥ 0 with z1 + z2 = 1
    assert r.success and abs(r.z.sum() - 1.0) < 1e-9


def test_osqp_prints_nothing(capsys):
    backend = backend_or_skip("osqp")
    backend.solve(BoxVI.from_arrays([[2.0]], [0.1], [-1.0], [1.0]))  # interior: OSQP would print "Polishing not needed"
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("name", QP_BACKENDS)
def test_options_are_typed(name):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    with pytest.raises(ProblemError, match="has no option 'eps_abss'"):
        get_backend(name, eps_abss=1e-9)


@pytest.mark.parametrize("name, options", [
    ("osqp", {"eps_abs": -1.0}), ("osqp", {"max_iter": 0}), ("osqp", {"alpha": 2.5}),
    ("proxsuite", {"initial_guess": "warm"}), ("proxsuite", {"eps_abs": 0.0}),
    ("daqp", {"iter_limit": 1.5}), ("daqp", {"eta_prox": -1.0}),
    ("scipy", {"method": "trf"}), ("scipy", {"prox_max_iter": 0}),
    ("qpsolvers:daqp", {"solver_options": [("eps", 1)]}), ("qpsolvers:daqp", {"solver_options": {"initvals": 1}}),
])
def test_bad_option_values_are_problem_errors(name, options):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    with pytest.raises(ProblemError):
        get_backend(name, **options)


def test_scipy_nnls_route_needs_one_sided_bounds():
    backend = get_backend("scipy", method="nnls")
    with pytest.raises(BackendRejected, match="nnls"):
        backend.solve(BoxVI.from_arrays(np.eye(2), [1.0, -1.0], -1.0, 1.0))
    r = backend.solve(BoxVI.from_arrays(np.eye(2), [1.0, -3.0], [-0.5, 1.0], np.inf))  # shifted LCP
    assert r.success and np.allclose(r.z, [-0.5, 3.0])


def test_qpsolvers_solver_options_pass_through():
    if "qpsolvers:daqp" not in available():
        pytest.skip("qpsolvers:daqp is not installed here")
    M, lb, ub, qs = spd_box(5, seed=4)
    r = get_backend("qpsolvers:daqp", solver_options={"iter_limit": 1}).solve(BoxVI.from_arrays(M, qs[0], lb, ub))
    assert not r.success  # one active-set iteration cannot solve it: the option reached DAQP
    assert get_backend("qpsolvers:daqp").solve(BoxVI.from_arrays(M, qs[0], lb, ub)).success


def test_qpsolvers_does_not_mutate_the_stored_problem():
    if "qpsolvers:quadprog" not in available():
        pytest.skip("qpsolvers:quadprog is not installed here")
    M, lb, ub, qs = spd_box(1, seed=0)
    prepared = get_backend("qpsolvers:quadprog").prepare(M, lb, ub)
    before = prepared.state["P"].copy()
    results = [prepared.solve(q).z for q in qs + qs]
    assert np.array_equal(prepared.state["P"], before)
    np.testing.assert_allclose(results[: len(qs)], results[len(qs):], atol=0)


def test_unknown_and_excluded_qpsolvers_names():
    with pytest.raises(ProblemError, match="installed:"):
        qpsolvers_backend_class("nosuchsolver")
    with pytest.raises(ProblemError, match="licence"):
        qpsolvers_backend_class("gurobi")
    assert qpsolvers_backend_class("quadprog") is qpsolvers_backend_class("quadprog")
    assert qpsolvers_backend_class("quadprog").name == "qpsolvers:quadprog"
    assert "gurobi" not in installed_solvers()


def test_detecting_qpsolvers_solvers_imports_no_solver():
    code = textwrap.dedent("""
        import sys
        from nonsmooth.backends import available
        from nonsmooth.backends.qpsolvers_ import installed_solvers
        names = installed_solvers()
        avail = available()
        heavy = [m for m in ("qpsolvers", "osqp", "clarabel", "highspy", "piqp", "proxsuite", "quadprog", "daqp")
                 if m in sys.modules]
        print(len(names), sum(a.startswith("qpsolvers:") for a in avail), heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split(None, 2)
    assert out[0] == out[1], "every installed qpsolvers solver is listed by available()"
    assert out[2].strip() == "[]", f"imported while detecting: {out[2]}"


def badly_scaled_spd(seed, m=5, box=False):
    """``D (AAᵀ/m + 0.1 I) D`` with ``D`` spanning 1e±2.5 (cond up to 1e9), q from a known solution."""
    rng = np.random.default_rng(seed)
    d = 10.0 ** rng.uniform(-2.5, 2.5, m)
    A = rng.standard_normal((m, m))
    M = d[:, None] * (A @ A.T / m + 0.1 * np.eye(m)) * d[None, :]
    if box:
        z = np.clip(rng.uniform(-1.5, 1.5, m), -1, 1)
        lb, ub = -np.ones(m), np.ones(m)
        w = np.where(z == 1, -1.0, np.where(z == -1, 1.0, 0.0)) * 10.0 ** rng.uniform(-2.5, 2.5, m)
    else:
        z = np.where(rng.random(m) < 0.5, 0.0, rng.uniform(0.5, 2.0, m))
        lb, ub = np.zeros(m), np.full(m, np.inf)
        w = np.where(z == 0, 1.0, 0.0) * 10.0 ** rng.uniform(-2.5, 2.5, m)
    return BoxVI.from_arrays(M, w - M @ z, lb, ub), z


@pytest.mark.parametrize("box", [False, True])
def test_osqp_polishes_a_stalled_admm_on_badly_scaled_problems(box):
    if "osqp" not in available():
        pytest.skip("osqp is not installed here")
    problem, z = badly_scaled_spd(11, box=box)  # ADMM reaches its iteration cap at 1e-8..3e-7
    stalled = get_backend("osqp", polish_retry_eps=0.0).solve(problem)
    assert not stalled.success
    r = get_backend("osqp").solve(problem)
    assert r.success and "osqp_retry" in r.extras
    np.testing.assert_allclose(r.z, z, atol=1e-8 * (1 + np.abs(z).max()))


@pytest.mark.parametrize("name", QP_BACKENDS)
def test_all_components_free_is_the_linear_system(name):
    backend = backend_or_skip(name)
    rng = np.random.default_rng(1)
    A = rng.standard_normal((7, 7))
    M, q = A @ A.T / 7 + 0.1 * np.eye(7), rng.standard_normal(7)
    r = backend.solve(BoxVI.from_arrays(M, q, -np.inf, np.inf))
    assert r.success, r.message
    np.testing.assert_allclose(r.z, np.linalg.solve(M, -q), atol=Z_TOL.get(name, 1e-8) * 10)


# -- time limits: native solvers that cannot stop themselves run in a worker process (issue 14) ----------------

#: HiGHS' QP solver (through qpsolvers) loops for minutes on this badly scaled SPD box QP, ignoring Ctrl-C.
HIGHS_HANG = (np.array([[0.014589075512552858, 1.312413740671799e-05],
                        [1.3124137406717992e-05, 2.152558109785554e-05]]),
              np.array([-119.95709163647614, -6.2750439893617325e-06]))


def _highs_or_skip():
    pytest.importorskip("highspy")
    if "qpsolvers:highs" not in available():
        pytest.skip("qpsolvers:highs is not installed here")


def test_a_hanging_native_solver_stops_at_its_time_limit():
    import time

    import nonsmooth

    _highs_or_skip()
    M, q = HIGHS_HANG
    t = time.perf_counter()
    r = nonsmooth.solve_relay(M, q, -1.0, 1.0, backend="qpsolvers:highs", time_limit=0.5)
    assert time.perf_counter() - t < 8.0
    assert r.status is Status.TIME_LIMIT and not r.success and "time_limit = 0.5 s" in r.message
    # the worker was replaced: the next isolated solve works, and lemke solves the hanging problem at once
    ok = nonsmooth.solve_relay([[2.0, 0.0], [0.0, 1.0]], [1.0, -3.0], -1.0, 1.0, backend="qpsolvers:highs",
                               time_limit=5.0)
    assert ok.success and np.allclose(ok.z, [-0.5, 1.0])
    assert nonsmooth.solve_relay(M, q, -1.0, 1.0, backend="lemke", time_limit=0.5).success


def test_isolated_prepared_solves_match_in_process_ones():
    backend_or_skip("proxsuite")
    M = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    local = get_backend("proxsuite").prepare(M, -1.0, 1.0)
    remote = get_backend("proxsuite", time_limit=5.0).prepare(M, -1.0, 1.0)
    assert remote._remote is not None and local._remote is None
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = 3 * rng.standard_normal(3)
        a, b = local.solve(q), remote.solve(q)
        assert a.success and b.success and np.allclose(a.z, b.z, atol=1e-8)


def test_a_crashing_worker_is_a_failed_solve_not_a_crash():
    from nonsmooth.backends import _isolated

    backend_or_skip("proxsuite")
    prepared = get_backend("proxsuite", time_limit=5.0).prepare(np.eye(2), -1.0, 1.0)
    assert prepared.solve(np.array([0.5, -3.0])).success
    _isolated.worker().proc.kill()  # as a segfault in the solver would
    _isolated.worker().proc.wait()
    again = prepared.solve(np.array([0.5, -3.0]))  # a fresh worker, the problem prepared again
    assert again.success and np.allclose(again.z, [-0.5, 1.0])


@pytest.mark.parametrize("name", ["lemke", "enum", "newton", "closed_form", "auto", "osqp", "daqp", "proxsuite"])
def test_every_backend_takes_a_time_limit(name):
    import nonsmooth

    if name in OWN:
        backend_or_skip(name)
    r = nonsmooth.solve_relay([[2.0]], [-1.0], -1.0, 1.0, backend=name, time_limit=5.0)
    assert r.success and float(r.z[0]) == pytest.approx(0.5)
    for bad in ((-1.0, float("nan"), "soon") if name in ("osqp", "daqp") else (0, -1.0, float("nan"), "soon")):
        with pytest.raises(ProblemError, match="time_limit"):
            nonsmooth.solve_relay([[2.0]], [-1.0], -1.0, 1.0, backend=name, time_limit=bad)


def test_enumeration_stops_at_its_time_limit():
    import nonsmooth

    rng = np.random.default_rng(1)
    M = -np.eye(11) + 0.1 * rng.standard_normal((11, 11))  # 3^11 index sets: seconds of work
    r = nonsmooth.solve_relay(M, rng.standard_normal(11), -1.0, 1.0, backend="enum", time_limit=0.01)
    assert r.status is Status.TIME_LIMIT and "time_limit" in r.message


def test_compare_finishes_when_a_backend_hangs():
    import time

    from nonsmooth.compare import compare_backends
    from nonsmooth.laws import Sign
    from nonsmooth.registry import Problem
    from nonsmooth.systems import LinearSystem

    _highs_or_skip()
    M, q = HIGHS_HANG
    # every step's box VI is (M, q) on [-1, 1]^2: a relay (s = -1) with W = -M and y = e = -q
    system = LinearSystem(A=-np.eye(2), B=np.zeros((2, 2)), C=np.zeros((2, 2)), D=-M, e=-q, law=Sign())
    problem = Problem("highs_hang", system, np.zeros(2), (0.0, 0.3), {}, "", "")
    t = time.perf_counter()
    table = compare_backends(problem, h=0.1, backends=["qpsolvers:highs", "lemke"], reference=False,
                             compiled=False, warmup=False, solve_time_limit=0.5)
    assert time.perf_counter() - t < 15.0
    rows = {r.backend: r for r in table.runs}
    assert rows["lemke"].ok
    assert not rows["qpsolvers:highs"].ok and "time_limit" in rows["qpsolvers:highs"].message
