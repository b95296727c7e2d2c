"""The time-stepping engine: oracles, sliding, multipliers, backends agree, nonlinear drill."""

import math

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth import backends
from nonsmooth.results import MODE_INTERIOR, MODE_UPPER

WATT_A = np.array([[-1.5, 1.0, 0.0], [-1.1, 0.0, 1.0], [-1.0, 0.0, 0.0]])
WATT_X0 = [-0.5, 1.0, 1.2]


def watt(law=None):
    return ns.LinearSystem(WATT_A, [[-1.0], [0.0], [0.0]], [[1.0, 0.0, 0.0]], law or ns.Sign())


def sign_oracle():
    return ns.LinearSystem([[0.0]], [[-1.0]], [[1.0]], ns.Sign())


@pytest.mark.parametrize("compiled", [False, True])
def test_scalar_sign_oracle(compiled):
    """x' ∈ −Sign(x), x0 = 1, h = 0.1: x_k = 1 − kh, 0 from step 10 on, λ_10 = x_9/h."""
    r = ns.simulate(sign_oracle(), [1.0], (0.0, 2.0), h=0.1, compiled=compiled)
    k = np.arange(10)
    np.testing.assert_allclose(r.x[:10, 0], 1.0 - 0.1 * k, rtol=0, atol=1e-15)
    assert abs(r.x[10, 0]) <= 1e-15
    assert np.all(r.x[11:, 0] == 0.0), "once on the surface the implicit scheme stays exactly there"
    assert np.all(r.lam[1:10, 0] == 1.0)
    assert r.lam[10, 0] == pytest.approx(r.x[9, 0] / 0.1, rel=1e-14)
    assert np.all(np.abs(r.lam[11:, 0]) <= 1e-14)  # λ absorbs the rounding left by step 10
    assert np.all(r.mode[1:10, 0] == MODE_UPPER) and np.all(r.mode[10:, 0] == MODE_INTERIOR)
    assert r.success and r.n_steps == 20 and r.t[-1] == 2.0


def test_grid_is_t0_plus_kh_with_a_shortened_last_step():
    r = ns.simulate(sign_oracle(), [1.0], (0.3, 1.0), h=0.3, compiled=False)
    np.testing.assert_array_equal(r.t, [0.3, 0.3 + 0.3, 0.3 + 2 * 0.3, 1.0])
    r = ns.simulate(sign_oracle(), [1.0], (0.0, 1.0), h=1e-3, compiled=True)
    assert r.t.size == 1001 and r.t[537] == 537 * 1e-3  # not an accumulated sum


def test_save_every_and_t_eval():
    full = ns.simulate(watt(), WATT_X0, (0.0, 5.0), h=1e-3)
    every = ns.simulate(watt(), WATT_X0, (0.0, 5.0), h=1e-3, save_every=7)
    assert every.t.size == len(range(0, 5001, 7)) + 1 and every.t[-1] == 5.0
    np.testing.assert_array_equal(every.x[:-1], full.x[::7])
    times = [0.0, 0.0005, 2.5, 4.9999]
    at = ns.simulate(watt(), WATT_X0, (0.0, 5.0), h=1e-3, t_eval=times)
    np.testing.assert_array_equal(at.t, times)
    with pytest.warns(DeprecationWarning, match="save_at is deprecated: use t_eval"):
        old = ns.simulate(watt(), WATT_X0, (0.0, 5.0), h=1e-3, save_at=times)
    np.testing.assert_array_equal(old.x, at.x)
    np.testing.assert_allclose(at.x[1], 0.5 * (full.x[0] + full.x[1]), atol=1e-15)
    np.testing.assert_allclose(at.x[2], full.x[2500], atol=1e-15)


def _sliding_phases(res):
    interior = res.mode[:, 0] == MODE_INTERIOR
    interior[0] = False
    return interior


def test_watt_reaches_sliding_in_finite_time_and_stays_exactly():
    r = ns.simulate(watt(), WATT_X0, (0.0, 30.0), h=1e-3)
    sliding = _sliding_phases(r)
    assert sliding.any()
    first = int(np.argmax(sliding))
    assert 0 < r.t[first] < 30.0
    # on every sliding step y = x1 = 0 to rounding: no chattering
    assert np.max(np.abs(r.y[sliding, 0])) < 1e-14
    assert np.max(np.abs(r.x[sliding, 0])) < 1e-14
    # Andronov–Mayer (A = 1.5, B = 1.1, AB > 1): ends on the rest segment y1 = 0, y3 = 0, |y2| <= 1
    assert r.mode[-1, 0] == MODE_INTERIOR and abs(r.x[-1, 2]) < 0.2 and abs(r.x[-1, 1]) <= 1.0


def test_explicit_euler_on_sign_chatters_where_implicit_slides():
    """The contrast the paper warns about: explicit Euler with sign(0) = 0 chatters with amplitude O(h)."""
    h = 1e-3
    r = ns.simulate(watt(), WATT_X0, (0.0, 30.0), h=h)
    sliding = _sliding_phases(r)
    x = np.array(WATT_X0)
    xs = [x]
    for _ in range(r.n_steps):
        x = x + h * (WATT_A @ x - np.array([np.sign(x[0]), 0.0, 0.0]))
        xs.append(x)
    xs = np.array(xs)
    y_explicit = xs[sliding, 0]
    sign_changes = np.count_nonzero(np.diff(np.sign(y_explicit)) != 0)
    assert sign_changes > 0.3 * y_explicit.size, "explicit Euler should switch almost every step"
    amplitude = np.max(np.abs(y_explicit[y_explicit.size // 2:]))
    assert 0.1 * h < amplitude < 10 * h
    assert np.max(np.abs(r.y[sliding, 0])) < 1e-14 * amplitude / h


def test_multiplier_tends_to_the_equivalent_control():
    """On y1 = 0 the equivalent (Filippov) control holds y1' = 0: λ_eq = −A·y1 + y2 = y2.

    The implicit step enforces y1_{k+1} = 0 exactly, so λ_{k+1} = λ_eq(x_{k+1}) to rounding;
    and along the trajectory λ(t) converges (order 1) to the equivalent control of the limit.
    """
    fine = ns.simulate(watt(), WATT_X0, (0.0, 10.0), h=1e-5)
    errs = []
    for h in (1e-2, 1e-3, 1e-4):
        r = ns.simulate(watt(), WATT_X0, (0.0, 10.0), h=h)
        sliding = _sliding_phases(r)
        sliding[1:] &= sliding[:-1]  # skip the arrival step (its λ absorbs the residual velocity)
        assert np.max(np.abs(r.lam[sliding, 0] - r.x[sliding, 1])) < 1e-13
        stride = round(h / 1e-5)
        both = sliding & _sliding_phases(fine)[::stride][: sliding.size]
        errs.append(np.max(np.abs(r.lam[both, 0] - fine.lam[::stride][both, 0])))
    assert errs[1] < 0.3 * errs[0] and errs[2] < 0.3 * errs[1], errs
    assert errs[-1] < 1e-3


def test_compiled_and_numpy_loops_agree_on_watt():
    a = ns.simulate(watt(), WATT_X0, (0.0, 10.0), h=1e-3, compiled=True)
    b = ns.simulate(watt(), WATT_X0, (0.0, 10.0), h=1e-3, compiled=False)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)
    np.testing.assert_array_equal(a.mode, b.mode)


def two_relays():
    """Two masses coupled by a spring, each with Coulomb friction of its own level (m = 2)."""
    k, c = 4.0, 0.1
    A = np.array([[0, 1, 0, 0], [-2 * k, -c, k, 0], [0, 0, 0, 1], [k, 0, -k, -c]], float)
    B = np.array([[0, 0], [-1.0, 0], [0, 0], [0, -1.0]])
    C = B.T * -1.0
    return ns.LinearSystem(A, B, C, ns.Relay([-0.5, -0.8], [0.5, 0.8]))


TWO_X0 = [1.0, 0.0, -0.5, 0.0]


def _backend_or_skip(name, problem):
    cls = None
    try:
        cls = backends.backend_class(name)
    except (ImportError, ns.BackendNotAvailable) as exc:
        pytest.skip(f"{name}: {exc}")
    if not cls.is_available():
        pytest.skip(f"{name} is not installed")
    reason = cls().rejection(problem)
    if reason:
        pytest.skip(f"{name} does not accept the step problem: {reason}")


@pytest.mark.parametrize("name", backends.all_names())
def test_every_accepting_backend_gives_the_same_trajectory(name):
    system = two_relays()
    h = 1e-2
    step = ns.methods.stepping.LTIStep.build(system, h, 1.0)
    la = system.law.arrays(2)
    _backend_or_skip(name, ns.BoxVI.from_arrays(la.sign[:, None] * step.W, np.zeros(2), la.lb, la.ub))
    ref = ns.simulate(system, TWO_X0, (0.0, 8.0), h=h, backend="lemke", compiled=False)
    r = ns.simulate(system, TWO_X0, (0.0, 8.0), h=h, backend=name, compiled=False)
    assert r.success
    # solver tolerance 1e-9 on the step residual; trajectories agree to a few orders above it
    np.testing.assert_allclose(r.x, ref.x, atol=1e-6)
    assert r.backend == name


def test_two_relays_compiled_lemke_matches_numpy_loop():
    pytest.importorskip("nonsmooth.backends.lemke")
    a = ns.simulate(two_relays(), TWO_X0, (0.0, 8.0), h=1e-2)
    b = ns.simulate(two_relays(), TWO_X0, (0.0, 8.0), h=1e-2, compiled=False)
    assert a.backend == "lemke (compiled)"
    np.testing.assert_allclose(a.x, b.x, atol=1e-10)
    assert (a.mode == MODE_INTERIOR).all(axis=1)[-1], "both masses end stuck"


# -- Stiction (GLY): the non-monotone step and the mode policy ------------------------------

def spring_with_stiction(alpha=1.5, k=1.0):
    """x1' = x2, x2' = −k x1 − λ, λ ∈ Stiction(y = x2): stuck while |k x1| ≤ α."""
    return ns.LinearSystem([[0, 1], [-k, 0]], [[0.0], [-1.0]], [[0.0, 1.0]],
                           ns.Stiction(dynamic=(-1.0, 1.0), static=(-alpha, alpha)))


@pytest.mark.parametrize("compiled", [False, True])
def test_stiction_keeps_a_stuck_body_stuck_until_the_static_level(compiled):
    system = spring_with_stiction(alpha=1.5)
    stuck = ns.simulate(system, [1.3, 0.0], (0.0, 5.0), h=1e-2, compiled=compiled)  # 1 < k x1 < α
    assert np.all(stuck.x[:, 0] == 1.3) and np.all(stuck.x[:, 1] == 0.0)
    assert np.all(stuck.mode[1:, 0] == MODE_INTERIOR)
    assert stuck.ambiguous[1:].all(), "slip and stick are both solutions: the policy chose"
    np.testing.assert_allclose(stuck.lam[1:, 0], -1.3)  # the holding force balances the spring
    moving = ns.simulate(system, [1.7, 0.0], (0.0, 5.0), h=1e-2, compiled=compiled)  # beyond α: slips
    assert moving.x[-1, 0] < 1.7 - 0.1
    filippov = ns.simulate(system.with_law(system.law.filippov()), [1.3, 0.0], (0.0, 5.0), h=1e-2,
                           compiled=compiled)
    assert filippov.x[-1, 0] < 1.3 - 0.1, "Filippov cannot see the static interval: the body moves"


def test_stiction_compiled_matches_numpy():
    system = spring_with_stiction(alpha=1.2, k=2.0)
    a = ns.simulate(system, [2.0, 0.5], (0.0, 10.0), h=1e-3, compiled=True)
    b = ns.simulate(system, [2.0, 0.5], (0.0, 10.0), h=1e-3, compiled=False)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)
    np.testing.assert_array_equal(a.ambiguous, b.ambiguous)


# -- Nonlinear: the drill with asymmetric locking friction and a load jump -------------------

def drill(a=2.0, c=1.0, M=5.0, gamma0=0.3, gamma1=0.8, tau=1.0):
    gamma = lambda t: gamma0 if t < tau else gamma1  # noqa: E731
    f = lambda t, x: np.array([a * x[1], -c * x[1] - x[0] - x[2] * x[0], -c * x[2] + x[1] * x[0]])  # noqa: E731
    jac_f = lambda t, x: np.array([[0, a, 0], [-1 - x[2], -c, -x[0]], [x[1], x[0], -c]])  # noqa: E731
    system = ns.NonlinearSystem(f, np.array([[-1.0], [0.0], [0.0]]), lambda t, x: np.array([x[0] - c]),
                                ns.Relay(lambda t: -gamma(t), lambda t: gamma(t) * M),
                                jac_f=jac_f, jac_g=lambda t, x: np.array([[1.0, 0.0, 0.0]]))
    return system


def drill_equilibrium(gamma, a=2.0, c=1.0):
    s = c * (a - math.sqrt(a * a - 4 * gamma * gamma)) / (2 * gamma)
    return np.array([s, -gamma / a, -gamma * s / (a * c)])


def test_drill_tends_to_the_gamma1_equilibrium_after_the_load_jump():
    x0 = drill_equilibrium(0.3)
    r = ns.simulate(drill(), x0, (0.0, 40.0), h=1e-2)
    assert r.success
    before = r.t < 1.0
    np.testing.assert_allclose(r.x[before], np.broadcast_to(x0, r.x[before].shape), atol=1e-9)
    np.testing.assert_allclose(r.x[-1], drill_equilibrium(0.8), atol=1e-3)
    assert r.newton_iterations.max() <= 25


def test_drill_sticks_inside_delta_when_gamma1_exceeds_a_half():
    a, c, M, g1 = 2.0, 1.0, 5.0, 1.5
    r = ns.simulate(drill(gamma1=g1), drill_equilibrium(0.3), (0.0, 40.0), h=1e-2)
    s, y, x = r.x[-1]
    assert s == pytest.approx(c, abs=1e-12)  # stuck: s = c (ω = 0)
    assert -g1 / a <= y <= M * g1 / a  # inside the sliding region Δ
    assert r.mode[-1, 0] == MODE_INTERIOR
    # the sliding equilibrium of y' = −c y − c − c x, x' = −c x + c y: x = y = −1/2
    assert (y, x) == pytest.approx((-0.5, -0.5), abs=1e-3)


def test_newton_once_is_close_to_full_newton():
    x0 = drill_equilibrium(0.3)
    full = ns.simulate(drill(), x0, (0.0, 10.0), h=1e-2)
    once = ns.simulate(drill(), x0, (0.0, 10.0), h=1e-2, newton="once")
    assert np.all(once.newton_iterations[1:] == 1)
    np.testing.assert_allclose(once.x, full.x, atol=5e-2)


# -- Failures are reported, bad input named ----------------------------------------------------

def test_failing_step_raises_or_returns_partial():
    # λ ∈ Complementarity with W = 0 and q < 0: no λ ≥ 0 makes y = q ≥ 0 — infeasible steps
    system = ns.LinearSystem([[0.0]], [[0.0]], [[1.0]], ns.Complementarity(), e=[-1.0])
    with pytest.raises(ns.SolverError, match="step 0"):
        ns.simulate(system, [0.0], (0.0, 1.0), h=0.1, compiled=False)
    r = ns.simulate(system, [0.0], (0.0, 1.0), h=0.1, compiled=False, throw=False)
    assert not r.success and r.status == "step_failed" and "infeasible" in r.message


@pytest.mark.parametrize("kw, match", [
    (dict(h=0.0), "h must be a positive"),
    (dict(h=0.1, theta=1.5), r"theta must be a number in \[0, 1\]"),
    (dict(h=0.1, save_every=0), "save_every must be a positive integer"),
    (dict(h=0.1, newton="twice"), "newton must be one of"),
    (dict(h=0.1, stepsize=1), "no option 'stepsize'"),
    (dict(h=0.1, compiled=True, backend="osqp"), "compiled=True"),
])
def test_bad_options_are_named(kw, match):
    with pytest.raises(ns.ProblemError, match=match):
        ns.simulate(watt(), WATT_X0, (0.0, 1.0), **kw)


def test_bad_x0_and_t_span():
    with pytest.raises(ns.ProblemError, match="x0 must have length n = 3"):
        ns.simulate(watt(), [1.0, 2.0], (0.0, 1.0), h=0.1)
    with pytest.raises(ns.ProblemError, match="t_span must satisfy t0 < t1"):
        ns.simulate(watt(), WATT_X0, (1.0, 0.0), h=0.1)


def test_compiled_nonlinear_loop_matches_numpy_newton():
    """numba-decorated callables select the compiled Newton loop; it matches the numpy loop.

    (One system, so the loop is specialised and compiled once in this test.)
    """
    numba = pytest.importorskip("numba")
    a_, c_ = 2.0, 1.0
    plain = drill()
    system = ns.NonlinearSystem(
        numba.njit(lambda t, x: np.array([a_ * x[1], -c_ * x[1] - x[0] - x[2] * x[0], -c_ * x[2] + x[1] * x[0]])),
        np.array([[-1.0], [0.0], [0.0]]),
        numba.njit(lambda t, x: np.array([x[0] - c_])),
        plain.law,
        jac_f=numba.njit(lambda t, x: np.array([[0.0, a_, 0.0], [-1 - x[2], -c_, -x[0]], [x[1], x[0], -c_]])),
        jac_g=None,  # compiled finite differences
    )
    x0 = drill_equilibrium(0.3)
    a = ns.simulate(system, x0, (0.0, 10.0), h=1e-2)
    b = ns.simulate(plain, x0, (0.0, 10.0), h=1e-2, compiled=False)
    assert a.backend == "closed_form (compiled)" and b.backend == "closed_form"
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    np.testing.assert_array_equal(a.mode, b.mode)
    assert a.extras["compile_time"] > 0
    again = ns.simulate(system, x0, (0.0, 10.0), h=1e-2)
    assert again.extras["compile_time"] == 0.0, "compiled once per system"
    np.testing.assert_array_equal(again.x, a.x)


def test_compiled_nonlinear_loop_with_state_dependent_G():
    """x1' = −x2 λ, x2' = λ, λ ∈ Sign(x1 − x2²/2): G depends on x, so ∂(Gλ)/∂x enters Newton."""
    system = ns.NonlinearSystem(lambda t, x: np.zeros(2), lambda t, x: np.array([[-x[1]], [1.0]]),
                                lambda t, x: np.array([x[0] - 0.5 * x[1] ** 2]), ns.Sign())
    a = ns.simulate(system, [1.0, 0.5], (0.0, 2.0), h=1e-2, compiled=True)
    b = ns.simulate(system, [1.0, 0.5], (0.0, 2.0), h=1e-2, compiled=False)
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    np.testing.assert_array_equal(a.mode, b.mode)


def test_compiled_true_on_a_filippov_system_is_a_clear_error():
    system = ns.FilippovSystem(lambda t, x: np.array([-1.0]), lambda t, x: np.array([1.0]), lambda t, x: x[0])
    with pytest.raises(ns.ProblemError, match="FilippovSystem has no compiled loop"):
        ns.simulate(system, [1.0], (0.0, 1.0), h=0.1, compiled=True)
    r = ns.simulate(system, [1.0], (0.0, 2.0), h=0.1)
    assert r.success and abs(r.x[-1, 0]) < 1e-12  # x' = −1 above, +1 below: slides on x = 0


def test_kept_lti_step_data_follows_the_step_size_and_theta():
    """The step matrices kept per system object (timestepping.step_data) are those of each run's h and θ."""
    watt = ns.get_problem("watt")
    A, B, C = watt.system.A, watt.system.B, watt.system.C
    shared = ns.LinearSystem(A, B, C, law=ns.Sign())
    runs = [(1e-2, 1.0, (0.0, 2.0)), (1e-2, 0.5, (0.0, 2.0)), (5e-3, 1.0, (0.0, 2.0)), (1e-2, 1.0, (0.0, 2.004))]
    for h, theta, span in runs + runs:  # the second round reads what the first kept
        fresh = ns.LinearSystem(A, B, C, law=ns.Sign())
        got = ns.simulate(shared, watt.x0, span, h=h, theta=theta)
        want = ns.simulate(fresh, watt.x0, span, h=h, theta=theta)
        np.testing.assert_array_equal(got.x, want.x)
        np.testing.assert_array_equal(got.lam, want.lam)


def test_grid_times_of_an_array_are_the_loops_times_bit_for_bit():
    """Grid.time on an index array gives, element by element, the compiled loops' step_time (a shortened last step)."""
    from nonsmooth.methods import kernels
    from nonsmooth.methods.timestepping import Grid

    grid = Grid.build((0.3, 1.7), 0.013)  # (t1 - t0)/h is not an integer: the last step ends at t1
    k = np.concatenate([np.arange(grid.n_steps + 3), [5, 2, grid.n_steps]])
    t = grid.time(k)
    ref = [kernels.step_time(grid.t0, grid.h, grid.t1, grid.n_steps, int(i)) for i in k]
    assert t.dtype == float and t.tobytes() == np.array(ref).tobytes()
    assert t[grid.n_steps] == grid.t1 and t[grid.n_steps - 1] < grid.t1
    out = np.full(k.size, np.nan)
    assert grid.time(k, out=out) is out and out.tobytes() == t.tobytes()
    kept = np.array([0, 3, grid.n_steps - 1, grid.n_steps, grid.n_steps, grid.n_steps + 2])  # the kept steps' form
    assert grid.time(kept, ascending=True).tobytes() == np.array(ref)[kept].tobytes()


def test_a_step_too_small_for_any_grid_is_a_clear_error():
    """A subnormal h makes (t1 - t0)/h infinite: named, not an OverflowError from math.ceil (found by hypothesis)."""
    system = ns.LinearSystem(A=[[-1.0]], B=[[-1.0]], C=[[1.0]], law=ns.Sign())
    for h in (2.225073858507e-311, 5e-324, 1e-300):
        with pytest.raises(ns.ProblemError, match=r"h = .* steps over t_span = \(0\.0, 0\.5\).*choose a larger h"):
            ns.simulate(system, [1.0], (0.0, 0.5), h=h)
    with pytest.raises(ns.ProblemError, match="choose a larger h"):
        ns.simulate_batch(system, [[1.0], [2.0]], (0.0, 0.5), h=5e-324)


def test_malformed_t_eval_is_named_before_the_memory_check():
    """A ragged or non-numeric t_eval: a ProblemError, not numpy's ValueError from counting it (found by fuzzing)."""
    system = ns.LinearSystem(A=[[-1.0]], B=[[-1.0]], C=[[1.0]], law=ns.Sign())
    for bad in ([[0.1], [0.2, 0.3]], [0.1, "a"], {"a": 1}):
        with pytest.raises(ns.ProblemError, match="t_eval must be an array of times"):
            ns.simulate(system, [1.0], (0.0, 0.5), h=0.1, t_eval=bad)
    with pytest.raises(ns.ProblemError, match="non-decreasing finite times inside"):
        ns.simulate(system, [1.0], (0.0, 0.5), h=0.1, t_eval=[0.3, 0.2])
    assert ns.simulate(system, [1.0], (0.0, 0.5), h=0.1, t_eval=[[0.1], [0.25]]).t.tolist() == [0.1, 0.25]


def test_the_record_is_one_block_with_disjoint_aligned_fields():
    """A run's kept steps are views of one allocation, so a long record is backed by huge pages.

    The fields are disjoint and aligned, the block's size is what check_fits counts, and a result's arrays all
    come from one block.
    """
    from nonsmooth.methods.timestepping import Recorder

    n, m, S = 3, 2, 1001
    rec = Recorder(np.arange(S, dtype=np.int64) * 7, n, m)
    def owner(a):
        while a.base is not None:
            a = a.base
        return a

    fields = [getattr(rec, name) for name, _, _ in Recorder.FIELDS]
    block = owner(fields[0])
    slack = Recorder.ALIGN * len(fields)
    assert block.nbytes == Recorder.nbytes(S, n, m) <= sum(f.nbytes for f in fields) + slack
    spans = sorted((f.ctypes.data, f.ctypes.data + f.nbytes) for f in fields)
    start = block.ctypes.data
    assert all(f.flags.c_contiguous and f.flags.aligned and f.flags.writeable and f.shape[0] == S for f in fields)
    assert all((f.ctypes.data - start) % Recorder.ALIGN == 0 and f.ctypes.data % 8 == 0 for f in fields)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))  # no two fields overlap
    assert rec.x.shape == (S, n) and rec.lam.shape == rec.mode.shape == (S, m) and rec.idx[-1] == 7 * (S - 1)

    r = ns.simulate(ns.get_problem("watt"), t_span=(0.0, 0.5), h=1e-3)
    assert len({id(owner(a)) for a in (r.t, r.x, r.lam, r.y, r.mode, r.residual, r.ambiguous)}) == 1
    assert r.t[-1] == 0.5 and r.t.size == r.x.shape[0] == 501
    assert np.array_equal(r.t, np.arange(501) * 1e-3 + 0.0) and np.all(np.isfinite(r.x))


def test_full_newton_stops_where_the_step_equations_hold_and_stays_accurate():
    """Newton accepts an iterate at which the step's defect is within DEFECT_FRACTION · newton_tol (1 + ‖x‖).

    The drill's first 10 s then take ≈ 1.3 linearisations a step instead of ≈ 1.9, its trajectory within
    1e-9 of one computed with a 10⁴ times smaller tolerance (which confirms every step by the step test);
    a bound of newton_tol itself (DEFECT_FRACTION = 1) fails this (checked). A step that switches mode is
    still confirmed: a state arriving on the sliding surface lands exactly on it.
    """
    p = ns.get_problem("drill", t_span=(0.0, 10.0))
    a = ns.simulate(p, h=1e-3)
    tight = ns.simulate(p, h=1e-3, newton_tol=1e-14)
    b = ns.simulate(p, h=1e-3, compiled=False)
    assert a.newton_iterations[1:].mean() < 1.45 < 1.8 < tight.newton_iterations[1:].mean()  # 1.31 and 1.89
    np.testing.assert_allclose(a.x, tight.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(a.newton_iterations, b.newton_iterations)

    sliding = ns.NonlinearSystem(f=lambda t, x: np.array([0.5 * np.sin(t)]), G=[[-1.0]], g=lambda t, x: x,
                                 law=ns.Sign())  # reaches x = 0 near t = 1.44 and slides there
    r = ns.simulate(sliding, [1.0], (0.0, 3.0), h=0.01)
    arrival = int(np.argmax(r.mode[:, 0] == MODE_INTERIOR))
    assert 0 < arrival and r.newton_iterations[arrival] == 2, "the switching step is confirmed"
    assert np.all(r.x[arrival:, 0] == 0.0), "on the surface exactly from the arrival on"
    assert np.all(r.newton_iterations[arrival + 1:] == 1)


def _diode_bridge(Cap=1e-6):
    """Siconos' DiodeBridge example (L = 10 mH, C = 1 µF, R = 1 kΩ): x = (v_L, i_L), four diodes, m = 4."""
    L, R = 1e-2, 1e3
    A = [[0.0, -1.0 / Cap], [1.0 / L, 0.0]]
    B = [[0.0, 0.0, -1.0 / Cap, 1.0 / Cap], [0.0, 0.0, 0.0, 0.0]]
    C = [[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]
    D = [[1.0 / R, 1.0 / R, -1.0, 0.0], [1.0 / R, 1.0 / R, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    return ns.LinearSystem(A, B, C, law=ns.Complementarity(), D=D)


_UNITS_BUG = ("with the default scale = 1 the step tolerances are absolute below |q| = 1 — ZERO_TOL (1 + |q|) for "
              "modes, residual / (1 + |q|) for acceptance — so the same circuit in smaller units is solved less "
              "accurately (numpy loop: wrong by 85 % at V0 = 1e-8 V with every residual below tol; compiled: "
              "4.6e-7) unless scale= is given (the test below). An automatic scale would make this pass: then "
              "remove this mark.")


def _scaled_runs(compiled, v0, **options):
    system = _diode_bridge()
    big = ns.simulate(system, [10.0, 0.0], (0.0, 5e-4), h=1e-6, theta=0.5, compiled=compiled)
    small = ns.simulate(system, [v0, 0.0], (0.0, 5e-4), h=1e-6, theta=0.5, compiled=compiled, **options)
    return big, small


@pytest.mark.xfail(strict=True, reason=_UNITS_BUG)
@pytest.mark.parametrize("compiled", [True, False])
def test_a_homogeneous_circuit_gives_the_same_trajectory_in_any_units(compiled):
    """The diode bridge is homogeneous (linear dynamics, complementarity): x0 scaled by s scales the trajectory by s.

    At V0 = 10 V and at V0 = 1e-8 V the scaled states must agree to rounding; the modes must be the same.
    """
    big, small = _scaled_runs(compiled, 1e-8)
    assert np.abs(small.x / 1e-8 - big.x / 10.0).max() <= 1e-9 * np.abs(big.x).max() / 10.0
    assert np.array_equal(small.mode[1:], big.mode[1:])


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("v0, scale", [(1e-8, 1e-9), (1e-8, 2.0**-30), (1e-3, 1e-4)])
def test_scale_makes_the_step_tolerances_follow_the_units(compiled, v0, scale):
    """``scale`` = the units' factor: the run in small units is the V0 = 10 V run scaled, modes and all.

    Measured: 1.7e-15–3e-15 against 4.6e-7 (compiled) and 0.85 (numpy) without ``scale`` at V0 = 1e-8 V.
    """
    big, small = _scaled_runs(compiled, v0, scale=scale)
    assert np.abs(small.x / v0 - big.x / 10.0).max() <= 1e-12 * np.abs(big.x).max() / 10.0
    assert np.array_equal(small.mode[1:], big.mode[1:])
    # relative to scale + |q| the residuals are the volt run's (1.1e-16, 2.5e-16; at 1e-8 V without scale:
    # 4.6e-15 compiled, 9.3e-11 numpy)
    assert 0.1 * big.max_residual <= small.max_residual <= 10 * big.max_residual
    assert small.meta["options"]["scale"] == scale


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1", True])
def test_a_bad_scale_is_named(bad):
    with pytest.raises(ns.ProblemError, match="scale must be a positive"):
        ns.simulate(_diode_bridge(), [1.0, 0.0], (0.0, 1e-5), h=1e-6, scale=bad)
    with pytest.raises(ns.ProblemError, match="scale must be a positive"):
        ns.simulate_batch(_diode_bridge(), [[1.0, 0.0]], (0.0, 1e-5), h=1e-6, scale=bad)
    with pytest.raises(ns.ProblemError, match="scale must be a positive"):
        ns.Stepper(_diode_bridge(), [1.0, 0.0], h=1e-6, scale=bad)


def test_a_stepper_takes_the_scale():
    """The Stepper's steps (the numpy loop's) in small units with ``scale`` are the big-unit steps scaled."""
    big = ns.Stepper(_diode_bridge(), [10.0, 0.0], h=1e-6, theta=0.5)
    small = ns.Stepper(_diode_bridge(), [1e-8, 0.0], h=1e-6, theta=0.5, scale=1e-9)
    for _ in range(200):
        big.step()
        small.step()
    assert np.abs(small.x / 1e-8 - big.x / 10.0).max() <= 1e-12 * np.abs(big.x).max() / 10.0


def test_a_repeated_run_is_prepared_once_and_the_system_is_not_kept_alive():
    """Equal calls share a Prepared run (kept weakly per system object); other options, or a bad one, do not."""
    import gc
    import weakref

    from nonsmooth.methods import timestepping

    system = _diode_bridge()
    x0, t_span = [10.0, 0.0], (0.0, 1e-4)
    first = ns.simulate(system, x0, t_span, h=1e-6, theta=0.5)
    kept = dict(timestepping._PREPARED[system])
    again = ns.simulate(system, [5.0, 0.0], t_span, h=1e-6, theta=0.5)  # another x0, the same prepared run
    assert dict(timestepping._PREPARED[system]) == kept and len(kept) == 1
    assert again.x[0].tolist() == [5.0, 0.0] and not np.array_equal(first.x, again.x)
    ns.simulate(system, x0, t_span, h=2e-6, theta=0.5)  # another step: its own
    assert len(timestepping._PREPARED[system]) == 2
    with pytest.raises(ns.ProblemError, match="theta must be a number"):  # True == 1, but not a θ
        ns.simulate(system, x0, t_span, h=1e-6, theta=True)
    ns.simulate(system, x0, t_span, h=1e-6, theta=1)
    with pytest.raises(ns.ProblemError, match="theta must be a number"):
        ns.simulate(system, x0, t_span, h=1e-6, theta=True)
    ref = weakref.ref(system)
    del system, first, again
    gc.collect()
    assert ref() is None


def test_a_kept_run_still_checks_the_initial_states_shape():
    """The prepared run is keyed on the shape of ``x0``: a column after a vector is refused, not stepped."""
    from nonsmooth.methods import timestepping

    system = _diode_bridge()
    timestepping.simulate_timestepping(system, np.array([10.0, 0.0]), (0.0, 1e-5), h=1e-6, theta=0.5)
    with pytest.raises(ns.ProblemError, match="x0 must have length n = 2"):
        timestepping.simulate_timestepping(system, np.array([[10.0], [0.0]]), (0.0, 1e-5), h=1e-6, theta=0.5)
