"""Every registered backend on every shared case, and the backend contract check.

Parametrized over :func:`nonsmooth.backends.all_names`: a backend whose module
does not import or whose package is missing shows as SKIPPED with the reason,
never as fewer tests. Known failures are data (``onestep_cases.KNOWN_FAILURES``)
and run as strict xfails, so a fixed backend makes its entry fail loudly.
"""

import importlib

import numpy as np
import pytest

from nonsmooth import BackendNotAvailable, BackendRejected, ProblemError, Status
from nonsmooth.backends import QPSOLVERS_PREFIX, all_names, get_backend
from nonsmooth.backends.checks import check_backend
from nonsmooth.onestep import uniqueness_check

from onestep_cases import CASES, KNOWN_FAILURES


def backend_names() -> list[str]:
    names = all_names()
    if not any(n.startswith(QPSOLVERS_PREFIX) for n in names):
        names.append(QPSOLVERS_PREFIX + "*")  # stands for the qpsolvers backends; skipped below with the reason
    return names


def make_backend(name: str):
    """The backend instance, or a pytest skip saying why it cannot be built here."""
    if name == QPSOLVERS_PREFIX + "*":
        try:
            importlib.import_module("nonsmooth.backends.qpsolvers_")
        except ImportError as exc:
            pytest.skip(f"qpsolvers backends: nonsmooth.backends.qpsolvers_ does not import ({exc})")
        pytest.skip("qpsolvers reports no installed solver")
    try:
        return get_backend(name)
    except BackendNotAvailable as exc:
        pytest.skip(str(exc))
    except ImportError as exc:
        pytest.skip(f"backend module for {name!r} does not import: {exc}")


def _params():
    for name in backend_names():
        for case in CASES:
            reason = KNOWN_FAILURES.get((name, case.name))
            if reason and uniqueness_check(case.problem()) == "enumerate":
                reason = None  # not a P-matrix, small: the one-step layer enumerates it, whatever the backend
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(name, case, id=f"{name}-{case.name}", marks=marks)


@pytest.mark.parametrize("name, case", list(_params()))
def test_backend_on_case(name, case):
    backend = make_backend(name)
    problem = case.problem()
    reason = backend.rejection(problem)
    if reason is not None and uniqueness_check(problem) != "enumerate":
        with pytest.raises(BackendRejected, match="Backends that can"):
            backend.solve(problem)
        return
    result = backend.solve(problem)
    if reason is not None:  # possibly several solutions, small: decided by the enumeration, whatever the backend
        assert result.backend == "enum", result
    if not case.feasible:
        assert not result.success and result.status is not Status.SOLVED
        assert result.status in (Status.INFEASIBLE, Status.MAX_ITERATIONS, Status.FAILED, Status.INACCURATE)
        return
    assert result.success, f"{result.status.value}: residual {result.residual:.3g}, {result.message}"
    z = result.z
    if case.unique and case.solutions:
        assert case.matches(z, case.solutions[0]), f"z = {z}, known solution {case.solutions[0]}"
    if case.check is not None:
        msg = case.check(z)
        assert msg is None, msg
    if backend.capabilities.all_solutions:
        for s in case.solutions:
            assert any(case.matches(found, s) for found in result.solutions), (
                f"solution {s} not among {result.solutions}")
    elif len(case.solutions) > 1 and not case.unique and case.check is None:
        assert any(case.matches(z, s) for s in case.solutions) or result.residual <= 1e-9


@pytest.mark.parametrize("name", backend_names())
def test_backend_contract(name):
    check_backend(make_backend(name))


def test_enum_returns_every_solution_of_a_nonmonotone_problem():
    from onestep_cases import BY_NAME

    case = BY_NAME["syn_box_nonmonotone_9"]
    result = get_backend("enum").solve(case.problem())
    assert result.success and len(result.solutions) == 9


def test_enum_refuses_large_problems_suggesting_lemke():
    from nonsmooth import BoxVI

    problem = BoxVI.lcp(np.eye(13), -np.ones(13))
    with pytest.raises(BackendRejected, match="exceeds max_size = 12.*lemke"):
        get_backend("enum").solve(problem)
    assert get_backend("enum", max_size=13).solve(problem).success


def test_lemke_secondary_ray_is_not_a_solution():
    from nonsmooth.backends.lemke import SECONDARY_RAY, lemke_kernel

    from onestep_cases import BY_NAME

    problem = BY_NAME["lcp_CPS_3"].problem()
    z, code, _ = lemke_kernel(problem.M, problem.q, 100)
    assert code == SECONDARY_RAY
    # the bimatrix game is not a P-matrix problem: the one-step layer enumerates its 3 solutions and says
    # what lemke answered
    result = get_backend("lemke").solve(problem)
    assert result.success and len(result.solutions) == 3 and result.unique is False
    assert result.message == "lemke: infeasible secondary ray (no solution found)"


def test_lemke_pivot_cap_is_reported():
    from onestep_cases import BY_NAME

    result = get_backend("lemke", max_pivots=10).solve(BY_NAME["lcp_exp_murty2"].problem())  # needs 64 pivots
    assert result.status is Status.MAX_ITERATIONS and result.iterations == 10


@pytest.mark.parametrize("name, options", [
    ("lemke", dict(max_pivots=0)), ("lemke", dict(compiled="yes")), ("pgs", dict(relaxation=2.5)),
    ("pgs", dict(max_sweeps=1.5)), ("newton", dict(merit="fb")), ("enum", dict(max_size=-1)),
])
def test_bad_option_values_are_problem_errors(name, options):
    with pytest.raises(ProblemError, match=next(iter(options))):
        get_backend(name, **options)


@pytest.mark.parametrize("name", ["lemke", "pgs"])
def test_pure_numpy_path_gives_the_compiled_answers(name):
    for case in CASES:
        compiled, plain = get_backend(name), get_backend(name, compiled=False)
        problem = case.problem()
        if compiled.rejection(problem) is not None or case.m > 15 or (name, case.name) in KNOWN_FAILURES:
            continue  # (the plain-Python path is slow on long runs)
        a, b = compiled.solve(problem), plain.solve(problem)
        assert a.status is b.status and a.iterations == b.iterations, case.name
        if a.success:
            np.testing.assert_allclose(a.z, b.z, rtol=1e-10, atol=1e-12 * (1 + np.abs(a.z).max()), err_msg=case.name)


def test_pgs_rejects_a_nonpositive_diagonal():
    from nonsmooth import BoxVI

    M = np.eye(13)
    M[1, 1] = 0.0  # m = 13: not a P-matrix and too large to enumerate, so the rejection stands
    with pytest.raises(BackendRejected, match=r"diagonal.*M\[1, 1\] = 0.0"):
        get_backend("pgs").solve(BoxVI.lcp(M, np.ones(13)))


@pytest.mark.parametrize("merit", ["fischer_burmeister", "min"])
def test_newton_merits_solve_p_matrix_cases(merit):
    backend = get_backend("newton", merit=merit)
    for case in CASES:
        if case.unique and case.m <= 15 and case.solutions:
            result = backend.solve(case.problem())
            assert result.success and case.matches(result.z, case.solutions[0]), (case.name, result.message)


def test_lemke_box_reduction_with_finite_bounds_is_relay_to_lcp():
    from nonsmooth import BoxVI
    from nonsmooth.backends.lemke import box_lcp_q, box_lcp_z, box_reduction
    from nonsmooth.onestep import relay_to_lcp

    rng = np.random.default_rng(0)
    M, q = rng.standard_normal((3, 3)), rng.standard_normal(3)
    lb, ub = -rng.uniform(0, 1, 3), rng.uniform(0, 1, 3)
    M_lcp, comp, sign, offset, z_base = box_reduction(M, lb, ub)
    M_ref, q_ref = relay_to_lcp(BoxVI.from_arrays(M, q, lb, ub))
    np.testing.assert_allclose(M_lcp, M_ref, atol=1e-15)
    q_lcp = np.empty(6)
    box_lcp_q(q, comp, sign, offset, q_lcp)
    np.testing.assert_allclose(q_lcp, q_ref, atol=1e-15)
    z = np.empty(3)
    box_lcp_z(np.arange(6.0), comp, sign, z_base, z)
    np.testing.assert_array_equal(z, lb + np.arange(3.0))  # z = lb + u


@pytest.mark.parametrize("compiled", [True, False])
def test_lemke_box_reduction_covers_every_kind_of_bound(compiled):
    """Every row of lemke's table (a free component too): the reduced size and the box VI's solution.

    The size is ``m + #(both finite) + #(both infinite)``; the solution is checked by the natural residual.
    """
    from nonsmooth.backends.lemke import box_reduction, compiled_lemke_box, lemke_box_kernel
    from nonsmooth.onestep import natural_residual

    rng = np.random.default_rng(3)
    inf = np.inf
    lb = np.array([0.0, -inf, -1.0, -inf, 2.0])
    ub = np.array([inf, 1.0, 1.0, inf, inf])
    assert box_reduction(np.eye(5), lb, ub)[0].shape == (7, 7)
    kernel = compiled_lemke_box() if compiled else lemke_box_kernel
    for _ in range(20):
        L = rng.standard_normal((5, 5))
        M, q = L @ L.T + 0.1 * np.eye(5), 5 * rng.standard_normal(5)
        z, code, _ = kernel(M, q, lb, ub, 1000)
        assert int(code) == 0
        assert natural_residual(M, q, lb, ub, z) < 1e-12


def test_lemke_kernel_api():
    """The signatures the time-stepping engine calls from its own numba loop (nonsmooth.methods.kernels)."""
    from nonsmooth.backends.lemke import compiled_lemke, compiled_lemke_box, lemke_box_kernel, lemke_kernel

    M, q = np.array([[2.0, 1.0], [1.0, 2.0]]), np.array([-3.0, -3.0])
    lb, ub = np.full(2, -0.5), np.full(2, 0.5)
    for kernel in (lemke_kernel, compiled_lemke()):
        z, code, pivots = kernel(M, q, 100)
        assert z.dtype == np.float64 and int(code) == 0 and int(pivots) == 3  # z0, z_2, z_1 enter; z0 leaves
        np.testing.assert_allclose(z, [1.0, 1.0])
    for kernel in (lemke_box_kernel, compiled_lemke_box()):
        z, code, pivots = kernel(M, q, lb, ub, 100)
        assert int(code) == 0
        np.testing.assert_allclose(z, [0.5, 0.5])
    assert compiled_lemke() is compiled_lemke()  # built once


@pytest.mark.parametrize("scale_M, scale_q", [(1.0, 1.0), (1e-5, 1.0), (1e5, 1.0), (1.0, 1e-6), (1.0, 1e6)])
def test_lemke_tie_tolerances_scale_with_the_problem(scale_M, scale_q):
    """lcp_tobenna (integer data, many degenerate ties) takes the same 127-pivot path at any scale."""
    from nonsmooth import BoxVI

    from onestep_cases import BY_NAME

    case = BY_NAME["lcp_tobenna"]
    result = get_backend("lemke").solve(BoxVI.lcp(case.M * scale_M, case.q * scale_q))
    assert result.success and result.iterations == 127


def test_enumerate_solutions_with_a_static_interval():
    """Stiction: w = z + q, dynamic [-1, 1], static [-2, 2]; q_1 = -1.5 gives z_1 = 1 (w < 0) or 1.5 (w = 0)."""
    from nonsmooth.backends.enumeration import enumerate_solutions

    sols = enumerate_solutions(np.eye(2), [-1.5, 0.5], [-1, -1], [1, 1], static_lb=[-2, -2], static_ub=[2, 2])
    assert sorted(s.tolist() for s in sols) == [[1.0, -0.5], [1.5, -0.5]]
    assert [s.tolist() for s in enumerate_solutions(np.eye(2), [-1.5, 0.5], [-1, -1], [1, 1])] == [[1.0, -0.5]]
    assert enumerate_solutions(np.zeros((1, 1)), [-1.0], [0.0], [np.inf]) == []  # infeasible LCP


# -- uniqueness is decided from the step problem, not by the backend (issue 14) --------------------------------

NONUNIQUE_BACKENDS = ["closed_form", "lemke", "enum", "newton", "osqp", "daqp", "pgs"]


def _nonunique_system(m: int = 1):
    from nonsmooth.laws import Sign
    from nonsmooth.systems import LinearSystem

    # y = x + 2λ, λ ∈ Sign(y): the step's M = −(h/(1+h) + 2)... is negative, up to three solutions per step
    return LinearSystem(A=-np.eye(m), B=-np.eye(m), C=np.eye(m), law=Sign(), D=2.0 * np.eye(m))


@pytest.mark.parametrize("m", [1, 2])
def test_nonunique_steps_give_the_same_trajectory_whatever_the_backend(m):
    import nonsmooth

    system = _nonunique_system(m)
    x0 = np.linspace(1.0, 0.5, m)
    runs = {}
    for name in NONUNIQUE_BACKENDS if m == 1 else [n for n in NONUNIQUE_BACKENDS if n != "closed_form"]:
        try:
            get_backend(name)
        except BackendNotAvailable:
            continue
        runs[name] = nonsmooth.simulate(system, x0, (0.0, 1.0), h=0.1, backend=name, compiled=False)
    runs["auto"] = nonsmooth.simulate(system, x0, (0.0, 1.0), h=0.1, compiled=False)
    if m == 1:  # the compiled loop's scalar step enumerates its branches itself (m > 1: Lemke only, see issue 14)
        runs["compiled"] = nonsmooth.simulate(system, x0, (0.0, 1.0), h=0.1)
    assert {"lemke", "enum", "osqp"} <= set(runs)
    ref = runs["enum"]
    assert ref.success and ref.ambiguous.any()
    for name, res in runs.items():
        assert res.success, (name, res.message)
        np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(res.lam, ref.lam, rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_array_equal(res.ambiguous, ref.ambiguous, err_msg=name)


@pytest.mark.parametrize("name", NONUNIQUE_BACKENDS)
def test_a_nonunique_problem_is_enumerated_and_flagged_by_every_backend(name):
    import nonsmooth

    try:
        get_backend(name)
    except BackendNotAvailable as exc:
        pytest.skip(str(exc))
    r = nonsmooth.solve_relay([[-1.0]], [0.3], -1.0, 1.0, backend=name)  # z = -1, 0.3, 1 all solve it
    assert r.success and r.unique is False and r.ambiguous
    assert [float(s[0]) for s in r.solutions] == [-1.0, 0.3, 1.0]
    assert float(r.z[0]) == 0.3  # the mode policy on a first solve: the most interior solution
    assert r.extras["uniqueness"] == "enumerate"


def test_a_p_matrix_problem_is_unique_without_enumeration():
    import nonsmooth

    r = nonsmooth.solve_lcp([[2.0, 1.0], [-1.0, 2.0]], [-1.0, 1.0], backend="lemke")
    assert r.success and r.unique is True and not r.ambiguous and "uniqueness" not in r.extras
    assert len(r.solutions) == 1


def test_p_matrix_test():
    from nonsmooth.onestep import is_p_matrix

    assert is_p_matrix(np.array([[1.0, 4.0], [0.0, 1.0]]))  # indefinite symmetric part, still P
    assert not is_p_matrix(np.array([[1.0, 0.0], [0.0, 0.0]]))
    assert not is_p_matrix(np.array([[0.0, 1.0], [-1.0, 0.0]]))  # skew: monotone but not P
    assert not is_p_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))  # positive minors of order 1, det < 0
    assert is_p_matrix(np.eye(20))  # PD symmetric part decides any size
    A = -np.eye(13)
    A[0, 0] = 1.0
    assert is_p_matrix(A) is None  # too large for the minors


def test_enumeration_refuses_more_than_its_cap_before_any_work():
    import time

    from nonsmooth.backends.enumeration import MAX_BRANCHES, enumerate_solutions

    m = 14  # 3^14 index sets: 14 s per call before the cap
    t = time.perf_counter()
    with pytest.raises(ProblemError, match=r"m = 14 .* 4782969 index sets.*cap of 531441"):
        enumerate_solutions(-np.eye(m), np.ones(m), -np.ones(m), np.ones(m), -2 * np.ones(m), 2 * np.ones(m))
    assert time.perf_counter() - t < 1.0
    assert MAX_BRANCHES == 3 ** 12


def test_stiction_on_many_components_is_refused_with_a_clear_error():
    import time

    import nonsmooth
    from nonsmooth.laws import Stiction
    from nonsmooth.systems import LinearSystem

    m = 13
    system = LinearSystem(A=-np.eye(m), B=-np.eye(m), C=np.eye(m), law=Stiction((-1.0, 1.0), (-2.0, 2.0)))
    t = time.perf_counter()
    with pytest.raises(ProblemError, match="Stiction.*filippov"):
        nonsmooth.simulate(system, np.ones(m), (0.0, 1.0), h=0.1)
    assert time.perf_counter() - t < 5.0
