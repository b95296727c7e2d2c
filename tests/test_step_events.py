"""User events, output times, bounded runs and the hand stepper of the time-stepping (issues 13 and 14).

Event functions are module-level so that the compiled loops specialised for them are cached on disk.
"""

import numba
import numpy as np
import pytest

import nonsmooth as ns


def y2(t, x):
    """The Watt governor's y2 = 0."""
    return x[1]


@numba.njit(cache=True)
def y2_numba(t, x):
    return x[1]


def y3_level(t, x):
    """y3 = 0.3 (a second event of the same run)."""
    return x[2] - 0.3


class Once:
    """An event function with attributes set per test (solve_ivp's protocol), delegating to ``fn``."""

    def __init__(self, fn, terminal=False, direction=0.0):
        self.fn, self.terminal, self.direction = fn, terminal, direction
        self.__name__ = fn.__name__

    def __call__(self, t, x):
        return self.fn(t, x)


@pytest.fixture(scope="module")
def watt():
    return ns.get_problem("watt")


@pytest.fixture(scope="module")
def watt_crossings(watt):
    """y2's zero crossings from the event-driven reference (tight tolerances, dense output)."""
    t = np.linspace(0.0, 14.0, 280001)
    r = ns.simulate(watt, t_span=(0.0, 14.0), method="event", rtol=1e-11, atol=1e-13, t_eval=t)
    y = r.x[:, 1]
    i = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    return r.t[i] - y[i] * (r.t[i + 1] - r.t[i]) / (y[i + 1] - y[i])


def test_event_times_are_first_order_in_h(watt, watt_crossings):
    errors = []
    for h in (1e-3, 5e-4):
        r = ns.simulate(watt, t_span=(0.0, 14.0), h=h, events=[y2])
        assert r.extras["loop"] == "compiled"
        assert r.t_events[0].shape == watt_crossings.shape == (2,)
        err = np.abs(r.t_events[0] - watt_crossings)
        assert np.all(err < 20 * h)
        errors.append(err)
        # the event states are on the trajectory, with the event function zero there
        np.testing.assert_allclose(r.x_events[0][:, 1], 0.0, atol=1e-12)
        np.testing.assert_allclose(r.sol(r.t_events[0])[:, 1], 0.0, atol=1e-12)  # on the interpolant
    ratio = errors[0] / errors[1]
    assert np.all((1.6 < ratio) & (ratio < 2.5)), ratio  # O(h): halving h halves the error


def test_compiled_and_numpy_loops_find_the_same_events(watt):
    r = ns.simulate(watt, t_span=(0.0, 14.0), h=1e-3, events=[y2, y3_level])
    s = ns.simulate(watt, t_span=(0.0, 14.0), h=1e-3, events=[y2, y3_level], compiled=False)
    assert r.extras["loop"] == "compiled" and s.extras["loop"] == "numpy"
    for a, b in zip(r.t_events, s.t_events):
        assert a.size == b.size > 0
        np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(r.x_events[1][:, 2], 0.3, atol=1e-12)
    n = ns.simulate(watt, t_span=(0.0, 14.0), h=1e-3, events=y2_numba)
    np.testing.assert_allclose(n.t_events[0], r.t_events[0], atol=1e-12)


@pytest.mark.parametrize("compiled", [None, False])
def test_terminal_event_ends_the_run_at_its_time(watt, compiled):
    ev = Once(y2, terminal=2)
    r = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[ev], compiled=compiled, save_every=10)
    assert r.success and r.status == "terminated" and r.status == ns.RunStatus.TERMINATED
    assert "occurrence 2 of terminal event events[0] (y2)" in r.message
    assert r.t_events[0].size == 2
    assert r.t[-1] == r.t_events[0][-1] and np.all(np.diff(r.t) > 0)
    np.testing.assert_array_equal(r.x[-1], r.x_events[0][-1])
    assert abs(r.x[-1, 1]) < 1e-12
    assert r.n_steps == int(np.ceil(r.t[-1] / 1e-3))  # the step in which it occurred is the last one taken
    full = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[y2], compiled=compiled)
    assert full.t_events[0].size > 2 and full.t_events[0][1] == pytest.approx(r.t[-1], abs=1e-12)


def test_direction_filters_crossings(watt):
    both = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[y2]).t_events[0]
    up = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[Once(y2, direction=1.0)],
                     compiled=False).t_events[0]
    down = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[Once(y2, direction=-1.0)],
                       compiled=False).t_events[0]
    assert up.size + down.size == both.size and up.size > 0 and down.size > 0
    np.testing.assert_allclose(np.sort(np.concatenate([up, down])), both, atol=1e-9)


def test_terminal_event_with_t_eval_reports_only_times_before_it(watt):
    times = np.linspace(0.0, 30.0, 31)
    r = ns.simulate(watt, t_span=(0.0, 30.0), h=1e-3, events=[Once(y2, terminal=True)], t_eval=times)
    assert r.status == "terminated"
    np.testing.assert_array_equal(r.t, times[times <= r.t_events[0][0]])


def test_a_python_event_numba_cannot_compile_runs_in_the_numpy_loop(watt):
    table = {"level": 0.3}

    def uses_a_dict(t, x):
        return x[2] - table["level"]

    r = ns.simulate(watt, t_span=(0.0, 5.0), h=1e-3, events=[uses_a_dict])
    assert r.extras["loop"] == "numpy" and "events[0] (uses_a_dict) cannot be compiled" in r.extras["loop_reason"]
    assert r.t_events[0].size >= 1
    with pytest.raises(ns.ProblemError, match="compiled=True is not possible here: events\\[0\\]"):
        ns.simulate(watt, t_span=(0.0, 5.0), h=1e-3, events=[uses_a_dict], compiled=True)


def test_bad_events_are_clear_errors(watt):
    with pytest.raises(ns.ProblemError, match=r"events\[0\] must be callable"):
        ns.simulate(watt, h=1e-3, events=[1.0])
    with pytest.raises(ns.ProblemError, match=r"events\[0\] \(y2\)\.terminal must be a bool or an int >= 1"):
        ns.simulate(watt, h=1e-3, events=[Once(y2, terminal=0.5)])
    with pytest.raises(ns.ProblemError, match=r"direction must be a number"):
        ns.simulate(watt, h=1e-3, events=[Once(y2, direction="up")])

    def raises(t, x):
        if t > 1.0:
            raise RuntimeError("sensor offline")
        return x[1]

    with pytest.raises(ns.ProblemError, match=r"events\[0\] \(raises\) raised at t = 1\.001 \(step 1000\).*sensor"):
        ns.simulate(watt, t_span=(0.0, 2.0), h=1e-3, events=[raises], compiled=False)
    r = ns.simulate(watt, t_span=(0.0, 2.0), h=1e-3, events=[raises], compiled=False, throw=False)
    assert not r.success and r.status == "model_error" and r.t[-1] == pytest.approx(1.0)

    def goes_nan(t, x):
        return np.nan if t > 1.0 else x[1]

    for compiled in (None, False):
        r = ns.simulate(watt, t_span=(0.0, 2.0), h=1e-3, events=[goes_nan], compiled=compiled, throw=False)
        assert not r.success and r.status == "nonfinite" and "event function returned NaN" in r.message


def test_events_with_args_get_the_parameters():
    system = ns.LinearSystem(A=[[0.0, 1.0], [-1.0, 0.0]], B=[[0.0], [-0.3]], C=[[0.0, 1.0]], law=ns.Sign(),
                             a=lambda t, p: np.array([0.0, 0.1 * p[0]]), args=[0.2])

    def level(t, x, p):
        return x[0] - p[0]

    for compiled in (None, False):
        r = ns.simulate(system, [1.0, 0.0], (0.0, 6.0), h=1e-3, events=[level], compiled=compiled)
        assert r.t_events[0].size == 1
        np.testing.assert_allclose(r.x_events[0][:, 0], 0.2, atol=1e-12)
        other = ns.simulate(system.with_args([0.5]), [1.0, 0.0], (0.0, 6.0), h=1e-3, events=[level],
                            compiled=compiled)
        np.testing.assert_allclose(other.x_events[0][:, 0], 0.5, atol=1e-12)


def test_max_steps_and_time_limit_return_the_partial_run(watt):
    for compiled in (None, False):
        r = ns.simulate(watt, h=1e-3, max_steps=1234, compiled=compiled)
        assert not r.success and r.status == "max_steps" and r.n_steps == 1234
        assert r.t[-1] == pytest.approx(1.234) and "(1234 steps)" in r.message
    r = ns.simulate(watt, t_span=(0.0, 1e5), h=1e-4, time_limit=0.2, save_every=10**6, compiled=False)
    assert r.status == "time_limit" and 0 < r.n_steps < 10**9 and r.wall_time < 5.0
    assert r.t[-1] == pytest.approx(r.n_steps * 1e-4)
    r = ns.simulate(watt, t_span=(0.0, 1e6), h=1e-5, time_limit=0.2, save_every=10**7)
    assert r.status == "time_limit" and r.wall_time < 10.0
    with pytest.raises(ns.ProblemError, match="max_steps must be a positive integer"):
        ns.simulate(watt, h=1e-3, max_steps=2.5)
    with pytest.raises(ns.ProblemError, match="time_limit must be a positive"):
        ns.simulate(watt, h=1e-3, time_limit=-1)


def test_a_run_that_would_not_fit_in_memory_is_refused_before_it_starts(watt):
    with pytest.raises(ns.ProblemError, match="more than half the memory available.*save_every"):
        ns.simulate(watt, h=1e-10)


def test_a_failed_run_with_t_eval_reports_the_requested_times_it_reached():
    system = ns.LinearSystem(A=[[1.0, -5.0], [5.0, 1.0]], B=[[-1.0], [0.0]], C=[[1.0, 0.0]], law=ns.Sign())
    times = np.linspace(0.0, 2000.0, 2001)
    r = ns.simulate(system, [1.0, 0.0], (0.0, 2000.0), h=0.5, theta=0.0, t_eval=times, throw=False)
    assert not r.success and r.status == "nonfinite"
    assert r.t.size > 0 and np.all(np.isin(r.t, times)) and np.all(np.isfinite(r.x))


def test_a_model_exception_keeps_the_partial_result_without_throw():
    def f(t, x):
        if t > 0.5:
            raise ValueError("table lookup out of range")
        return -x

    system = ns.NonlinearSystem(f=f, g=lambda t, x: x[:1], G=[[1.0]], law=ns.Sign())
    with pytest.raises(ns.ProblemError, match=r"f\(t, x\) raised ValueError at t = 0\.51"):
        ns.simulate(system, [1.0], (0.0, 1.0), h=0.01)
    r = ns.simulate(system, [1.0], (0.0, 1.0), h=0.01, throw=False)
    assert r.status == "model_error" and "step 50 (t = 0.51)" in r.message and "table lookup" in r.message
    assert r.t[-1] == pytest.approx(0.5) and r.n_steps == 50


def test_stepper_equals_the_numpy_loop_and_exposes_the_step_problem(watt):
    stepper = ns.Stepper(watt.system, watt.x0, h=1e-3)
    ref = ns.simulate(watt, t_span=(0.0, 2.0), h=1e-3, compiled=False)
    for k in range(1, 2001):
        stepper.step()
        if k % 500 == 0:
            np.testing.assert_allclose(stepper.x, ref.x[k], atol=1e-12)
            np.testing.assert_array_equal(stepper.mode, ref.mode[k])
    assert stepper.n_steps == 2000 and stepper.t == pytest.approx(2.0)
    pr = stepper.problem
    y = pr.q + pr.W @ stepper.lam  # λ ∈ Sign(y) at the step's own y
    np.testing.assert_allclose(y, stepper.y, atol=1e-12)
    np.testing.assert_allclose(pr.x_free + pr.H @ stepper.lam, stepper.x, atol=1e-14)
    assert np.all((pr.lb <= stepper.lam) & (stepper.lam <= pr.ub))
    assert stepper.mode[0] != 0 or abs(y[0]) < 1e-9


def test_stepper_on_the_drill_with_new_parameters_between_steps():
    drill = ns.get_problem("drill")
    stepper = ns.Stepper(drill.system, drill.x0, h=1e-2)
    stepper.advance_to(1.0)
    ref = ns.simulate(drill, t_span=(0.0, 1.0), h=1e-2, compiled=False)
    np.testing.assert_allclose(stepper.x, ref.x[-1], atol=1e-12)
    other = drill.system.args.copy()
    other[1] *= 1.5  # p = (a, c, M, γ0, γ1, τ): another c
    stepper.args = other
    stepper.advance_to(2.0)
    cont = ns.simulate(drill.system.with_args(other), ref.x[-1], (1.0, 2.0), h=1e-2, compiled=False)
    np.testing.assert_allclose(stepper.x, cont.x[-1], atol=1e-10)
    with pytest.raises(ns.ProblemError, match="t must be at least the current time"):
        stepper.advance_to(0.5)
    with pytest.raises(ns.ProblemError, match="h must be a positive"):
        ns.Stepper(drill.system, drill.x0, h=0.0)
    with pytest.raises(ns.ProblemError, match=r"args must keep the length .* \(6\), got 5"):
        stepper.args = other[:5]  # the drill's functions read p[5] (τ): compiled, past the end
    assert stepper.args.size == 6


@pytest.mark.parametrize("newton", ["full", "once"])
def test_a_stepper_takes_the_newton_variants_of_simulate(newton):
    """The Stepper's provider answers every question the step asks (``newton="once"`` asked one it lacked)."""
    drill = ns.get_problem("drill")
    stepper = ns.Stepper(drill.system, drill.x0, h=1e-2, newton=newton)
    stepper.advance_to(1.5)
    ref = ns.simulate(drill, t_span=(0.0, 1.5), h=1e-2, compiled=False, newton=newton)
    assert ref.success
    np.testing.assert_allclose(stepper.x, ref.x[-1], rtol=0, atol=1e-12)
    assert stepper.newton_iterations == ref.newton_iterations[-1]


def test_a_stepper_refuses_what_would_never_end_or_never_advance():
    """advance_to(inf) returned at once, and a step below t's resolution looped forever (found by fuzzing)."""
    system = ns.LinearSystem(A=[[-1.0]], B=[[-1.0]], C=[[1.0]], law=ns.Sign())
    stepper = ns.Stepper(system, [1.0], h=0.1)
    for t in (np.inf, 1e300):
        with pytest.raises(ns.ProblemError, match="takes more than .* steps of h = 0.1"):
            stepper.advance_to(t)
    late = ns.Stepper(system, [1.0], 1e10, h=0.1)
    with pytest.raises(ns.ProblemError, match="does not advance t = 10000000000.0"):
        late.step(1e-300)
    assert late.t == 1e10 and late.n_steps == 0 and stepper.advance_to(0.25).n_steps == 3


def test_a_compiled_model_that_changes_shape_mid_run_is_stopped_not_read_past():
    from numba_models import f_shrinks, g

    system = ns.NonlinearSystem(f=f_shrinks, g=g, G=[[0.0], [-1.0]], law=ns.Sign(), args=[1.0, 0.1, 0.2, 0.5])
    r = ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01, throw=False)
    assert r.extras["loop"] == "compiled"
    assert r.status == "model_error" and "another shape than at the start" in r.message
    assert r.t[-1] == pytest.approx(0.5) and np.all(np.isfinite(r.x))
    # the numpy loop: the Newton stop's test of the step equations does not read the short f either
    b = ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01, throw=False, compiled=False)
    assert b.status == "model_error" and "f returned shape (1,)" in b.message, b.message
    assert b.t[-1] == pytest.approx(0.5) and np.all(np.isfinite(b.x))


def test_compiled_m2_refuses_step_matrices_with_isolated_multiple_solutions():
    # W = D = [[2, 0], [0, 2]] - h C S B with C S B ≈ [[-1, 3], [3, -1]]: not P (a negative 2x2 minor), not monotone
    system = ns.LinearSystem(A=[[-1.0, 0.0], [0.0, -1.0]], B=[[-1.0, 3.0], [3.0, -1.0]], C=[[1.0, 0.0], [0.0, 1.0]],
                             law=ns.Sign(), D=[[0.1, 0.0], [0.0, 0.1]])
    r = ns.simulate(system, [1.0, -1.0], (0.0, 1.0), h=0.1)
    assert r.extras["loop"] == "numpy" and "neither a P-matrix nor monotone" in r.extras["loop_reason"]
    with pytest.raises(ns.ProblemError, match="compiled=True is not possible here: the step matrix"):
        ns.simulate(system, [1.0, -1.0], (0.0, 1.0), h=0.1, compiled=True)
    p = ns.simulate(ns.LinearSystem(A=[[-1.0, 0.0], [0.0, -1.0]], B=[[-1.0, 0.0], [0.0, -1.0]],
                                    C=[[1.0, 0.0], [0.0, 1.0]], law=ns.Sign()), [1.0, -1.0], (0.0, 1.0), h=0.1)
    assert p.extras["loop"] == "compiled" and p.extras["p_matrix"] is True


@pytest.mark.parametrize("bad", ["1e-3", True, float("nan"), -1e-3, 0.0])
def test_the_step_size_is_a_positive_number_not_a_string_or_a_bool(watt, bad):
    with pytest.raises(ns.ProblemError, match="h must be a positive"):
        ns.simulate(watt, h=bad)


@pytest.mark.parametrize("compiled", [None, False])
def test_newton_once_through_a_blow_up_is_refused_not_garbage(compiled):
    from numba_models import f_cube, g_first

    system = ns.NonlinearSystem(f=f_cube, G=[[0.0]], g=g_first, law=ns.Sign())  # x' = x³ from 2: t* = 1/8
    r = ns.simulate(system, [2.0], (0.0, 1.0), h=0.01, newton="once", compiled=compiled, throw=False)
    assert r.extras["loop"] == ("numpy" if compiled is False else "compiled")
    assert r.status == "newton_failed" and "single linearisation" in r.message
    assert r.t[-1] < 0.125 and np.all(r.x > 0)  # stopped before the blow-up, every kept state on the branch
    drill = ns.get_problem("drill")
    ok = ns.simulate(drill, h=1e-3, newton="once", compiled=compiled, t_span=(0.0, 5.0))
    full = ns.simulate(drill, h=1e-3, compiled=compiled, t_span=(0.0, 5.0))
    assert ok.success and np.abs(ok.x[-1] - full.x[-1]).max() < 1e-3  # a good linearisation is kept


@pytest.mark.parametrize("bad", ["0.5", True, 1.5, float("nan")])
def test_theta_is_checked_by_one_rule_everywhere(watt, bad):
    for call in (lambda: ns.simulate(watt, h=1e-3, theta=bad),
                 lambda: ns.simulate_batch("watt", np.tile(watt.x0, (2, 1)), h=1e-3, theta=bad, t_span=(0.0, 1.0)),
                 lambda: ns.Stepper(watt.system, watt.x0, h=1e-3, theta=bad)):
        with pytest.raises(ns.ProblemError, match=r"theta must be a number in \[0, 1\]"):
            call()
