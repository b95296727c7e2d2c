"""Property-based tests: every backend that accepts a random problem with a known solution solves it.

Problems are built from their solution: pick complementary ``z*, w*`` for the
box (``z*_i = lb_i`` with ``w*_i ≥ 0``, ``z*_i = ub_i`` with ``w*_i ≤ 0``, or
``w*_i = 0`` inside) and set ``q = w* − M z*``. Every ``M`` drawn is a
P-matrix (symmetric positive definite, non-symmetric positive definite, or a
permuted unit-triangular matrix with an indefinite symmetric part), so ``z*``
is the only solution. Families: random LCPs, random box VIs with finite and
infinite bounds, degenerate problems (``q = 0``; every ratio test tied;
``z*_i = w*_i = 0``), and badly scaled ``M`` (entries from ~1e-5 to ~1e5).

Which backends take part is decided per problem by their own ``rejection``;
known failures are data (``PROPERTY_KNOWN_FAILURES``), measured.
"""

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nonsmooth import BackendNotAvailable, BoxVI
from nonsmooth.backends import all_names, get_backend

#: (backend, family) -> measured reason; the backend still runs there and need not succeed, and each
#: failure is reported as a warning naming the entry. (A second measurement, 300 random draws per
#: family outside hypothesis: clarabel degenerate 50/184, piqp degenerate 50/184, clarabel
#: badly_scaled 5/100, osqp badly_scaled 6/100, clarabel lcp 1/126.)
PROPERTY_KNOWN_FAILURES: dict[tuple[str, str], str] = {
    ("qpsolvers:clarabel", "degenerate"): "interior point: z_i = w_i = 0 leaves residual 1e-7–4e-7 (~15% of draws)",
    ("qpsolvers:piqp", "degenerate"): "interior point: z_i = w_i = 0 leaves residual 1e-7–4e-7 (~15% of draws)",
    ("qpsolvers:clarabel", "badly_scaled"): "entries 1e-5..1e5: residual above 1e-9 in ~1–2% of draws",
    ("qpsolvers:clarabel", "lcp"): "1 of 126 random SPD/monotone LCPs (m = 8): 'no solution' reported, residual 1e-2",
    ("qpsolvers:osqp", "badly_scaled"): "ADMM stalls at 1e-8..5e-7 in ~3% of draws; the osqp backend's re-run from "
                                        "the last iterate cannot be applied through qpsolvers",
    ("qpsolvers:proxqp", "badly_scaled"): "qpsolvers' proxqp path reports 'no solution' on a 2×2 SPD LCP with "
                                          "entries ~1e2 (M = [[375, 74], [74, 25]]); our proxsuite backend solves it",
}

#: (backend, family) -> measured reason; not run at all: the solver crashes the process (native code).
PROPERTY_CRASHES: dict[tuple[str, str], str] = {
    ("qpsolvers:highs", "badly_scaled"): "HiGHS 1.16 (via qpsolvers 4.13) dies with SIGFPE (Fatal Python error: "
                                         "Floating point exception) on a shrunk badly scaled box QP, and runs "
                                         "> 60 s without returning on another (3x3 SPD, diagonal 0.0025..348)",
}

# derandomize: CI sees the same draws on every run (a failure is reproducible, never flaky)
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _instances():
    out = {}
    for name in all_names():
        try:
            out[name] = get_backend(name)
        except (BackendNotAvailable, ImportError):
            continue  # reported as SKIPPED in test_backends.py
    return out


BACKENDS = _instances()


def _matrix(kind: str, m: int, rng) -> np.ndarray:
    if kind == "spd":
        A = rng.standard_normal((m, m))
        return A @ A.T / m + 0.1 * np.eye(m)
    if kind == "monotone":  # I + skew + small: non-symmetric, positive definite
        S = rng.standard_normal((m, m))
        M = np.eye(m) + (S - S.T) + 0.1 * rng.standard_normal((m, m)) / np.sqrt(m)
        assert np.linalg.eigvalsh(0.5 * (M + M.T))[0] > 0
        return M
    # "p_indefinite": P (I + U) Pᵀ, U strictly upper triangular: a P-matrix, symmetric part indefinite
    U = np.triu(rng.normal(0.0, 2.0, (m, m)), 1)
    perm = rng.permutation(m)
    return (np.eye(m) + U)[np.ix_(perm, perm)]


def _box_solution(rng, lb, ub, degenerate: float = 0.0):
    """A point of the box and a ``w*`` complementary to it.

    ``degenerate``: the chance of ``z*_i`` at a bound with ``w*_i = 0``.
    """
    m = lb.size
    z, w = np.empty(m), np.empty(m)
    for i in range(m):
        options = ["inside"] + (["lb"] if np.isfinite(lb[i]) else []) + (["ub"] if np.isfinite(ub[i]) else [])
        where = options[rng.integers(len(options))]
        zero_w = rng.random() < degenerate
        if where == "lb":
            z[i], w[i] = lb[i], 0.0 if zero_w else rng.uniform(0.1, 2.0)
        elif where == "ub":
            z[i], w[i] = ub[i], 0.0 if zero_w else -rng.uniform(0.1, 2.0)
        else:
            lo = lb[i] if np.isfinite(lb[i]) else (ub[i] - 3.0 if np.isfinite(ub[i]) else -3.0)
            hi = ub[i] if np.isfinite(ub[i]) else lo + 3.0
            z[i], w[i] = rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)), 0.0
    return z, w


def _assert_solved_by_all(family: str, problem: BoxVI, z_star: np.ndarray, compare: bool) -> None:
    failures, solvers = [], 0
    for name, backend in BACKENDS.items():
        if (name, family) in PROPERTY_CRASHES or backend.rejection(problem) is not None:
            continue
        result = backend.solve(problem)
        known = PROPERTY_KNOWN_FAILURES.get((name, family))
        if known is not None:
            if not result.success:
                warnings.warn(f"known failure of {name} on {family}: {known}", stacklevel=2)
            continue
        solvers += 1
        if not result.success:
            failures.append(f"{name}: {result.status.value}, residual {result.residual:.3g}, {result.message}")
        elif compare and not np.allclose(result.z, z_star, rtol=1e-6, atol=1e-6 * (1 + np.abs(z_star).max())):
            failures.append(f"{name}: z = {result.z}, expected {z_star}")
    assert solvers > 0, "no backend accepted the problem"
    assert not failures, f"{family}, m = {problem.size}, M = {problem.M.tolist()}, q = {problem.q.tolist()}, " \
                         f"lb = {problem.lb.tolist()}, ub = {problem.ub.tolist()}:\n" + "\n".join(failures)


kinds = st.sampled_from(["spd", "monotone", "p_indefinite"])
sizes = st.integers(1, 8)
seeds = st.integers(0, 2**32 - 1)


@SETTINGS
@given(kind=kinds, m=sizes, seed=seeds)
def test_random_lcp(kind, m, seed):
    rng = np.random.default_rng(seed)
    M = _matrix(kind, m, rng)
    z, w = _box_solution(rng, np.zeros(m), np.full(m, np.inf))
    _assert_solved_by_all("lcp", BoxVI.lcp(M, w - M @ z), z, compare=kind != "p_indefinite")


@SETTINGS
@given(kind=kinds, m=sizes, seed=seeds, infinite=st.floats(0.0, 0.5))
def test_random_box_vi(kind, m, seed, infinite):
    rng = np.random.default_rng(seed)
    M = _matrix(kind, m, rng)
    lb = np.where(rng.random(m) < infinite, -np.inf, -rng.uniform(0.1, 2.0, m))
    ub = np.where(rng.random(m) < infinite, np.inf, rng.uniform(0.1, 2.0, m))
    z, w = _box_solution(rng, lb, ub)
    _assert_solved_by_all("box", BoxVI.from_arrays(M, w - M @ z, lb, ub), z, compare=kind != "p_indefinite")


@SETTINGS
@given(kind=kinds, m=sizes, seed=seeds, which=st.sampled_from(["q_zero", "ties", "degenerate_pairs"]),
       box=st.booleans())
def test_degenerate(kind, m, seed, which, box):
    rng = np.random.default_rng(seed)
    lb, ub = (-np.ones(m), np.ones(m)) if box else (np.zeros(m), np.full(m, np.inf))
    if which == "q_zero":
        M = _matrix(kind, m, rng)
        z = np.zeros(m)
        q = np.zeros(m)
    elif which == "ties":  # M = aI + b11ᵀ and q = -c1: every minimum ratio is tied
        a, b, c = rng.uniform(0.5, 2.0), rng.uniform(0.0, 1.0), rng.uniform(0.5, 4.0)
        M = a * np.eye(m) + b * np.ones((m, m))
        q = np.full(m, -c)
        z = np.full(m, c / (a + m * b) if not box else min(c / (a + m * b), 1.0))  # at ub = 1 when c >= a + mb
    else:
        M = _matrix(kind, m, rng)
        z, w = _box_solution(rng, lb, ub, degenerate=0.7)
        q = w - M @ z
    problem = BoxVI.from_arrays(M, q, lb, ub)
    _assert_solved_by_all("degenerate", problem, z, compare=which == "ties" or kind != "p_indefinite")


@SETTINGS
@given(kind=kinds, m=st.integers(2, 8), seed=seeds, box=st.booleans())
def test_badly_scaled(kind, m, seed, box):
    rng = np.random.default_rng(seed)
    d = 10.0 ** rng.uniform(-2.5, 2.5, m)
    M0 = _matrix(kind, m, rng)
    if kind == "spd":
        M = d[:, None] * M0 * d[None, :]
    else:
        M = d[:, None] * M0 * (10.0 ** rng.uniform(-2.5, 2.5, m))[None, :]
    lb, ub = (-np.ones(m), np.ones(m)) if box else (np.zeros(m), np.full(m, np.inf))
    z, w = _box_solution(rng, lb, ub)
    w = w * 10.0 ** rng.uniform(-2.5, 2.5, m)
    _assert_solved_by_all("badly_scaled", BoxVI.from_arrays(M, w - M @ z, lb, ub), z, compare=False)


def test_property_known_failures_name_real_backends():
    assert all(name in all_names() for name, _ in [*PROPERTY_KNOWN_FAILURES, *PROPERTY_CRASHES])
