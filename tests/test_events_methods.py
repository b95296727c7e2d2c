"""User events (solve_ivp's contract) in the event-driven and regularized methods; one t_eval for every method."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

import nonsmooth as ns
from nonsmooth.results import RunStatus

TOLERANCES = dict(rtol=1e-10, atol=1e-12)
#: y1 = 0.2 is crossed four times on the Watt governor's own t_span (0, 30): up, down, up, down
LEVEL = 0.2


@pytest.fixture(scope="module")
def watt():
    return ns.get_problem("watt")


def first_phase(problem):
    """The Watt governor before its first switching (y1 < 0, λ = −1): x(t) = exp(𝔄t) x0 + ∫ exp(𝔄s) b ds, exactly."""
    system = problem.system
    M = np.zeros((4, 4))
    M[:3, :3] = system.A
    M[:3, 3] = system.B @ [-1.0]
    return lambda t: (expm(M * t) @ np.r_[problem.x0, 1.0])[:3]


def level(value, direction=0.0, terminal=False, component=0):
    def fn(t, x):
        return x[component] - value

    fn.__name__ = f"x{component + 1}_at_{value}"
    fn.direction, fn.terminal = direction, terminal
    return fn


def test_event_method_locates_an_event_to_its_tolerance(watt):
    exact = first_phase(watt)
    t_ref = brentq(lambda t: exact(t)[0] + 0.25, 0.0, 0.19, xtol=1e-16)  # y1 = -0.25 on the way up
    errors = []
    for rtol in (1e-6, 1e-10):
        res = ns.simulate(watt, t_span=(0.0, 5.0), method="event", rtol=rtol, atol=rtol * 1e-2,
                          events=level(-0.25, direction=1))
        (t_up, *_), (x_up, *_) = res.t_events[0], res.x_events[0]
        errors.append(abs(t_up - t_ref))
        assert errors[-1] < 100 * rtol
        assert abs(x_up[0] + 0.25) < 1e-14  # located on the event's surface of the dense output
        np.testing.assert_allclose(x_up, exact(t_up), rtol=0, atol=100 * rtol)
    assert errors[1] < 1e-10


def test_event_method_locates_an_event_during_sliding_exactly_on_the_surface(watt):
    # exact reference: λ = −1 until y1 = 0, λ = +1 until y1 = 0 again, then sliding on y1 = 0 with
    # y2' = y3, y3' = 0 (|y2| <= 1): y2 falls linearly and passes 0
    system = watt.system

    def flow(lam, x0):
        M = np.zeros((4, 4))
        M[:3, :3], M[:3, 3] = system.A, system.B @ [lam]
        return lambda t: (expm(M * t) @ np.r_[x0, 1.0])[:3]

    first = flow(-1.0, watt.x0)
    t1 = brentq(lambda t: first(t)[0], 0.0, 1.0, xtol=1e-16)
    second = flow(1.0, first(t1))
    t2 = t1 + brentq(lambda s: second(s)[0], 1e-3, 4.2, xtol=1e-16)
    y2_on, y3_on = second(t2 - t1)[1:]
    assert abs(y2_on) < 1 and y3_on < 0  # sliding towards y2 = 0
    t_ref = t2 - y2_on / y3_on

    def y2_zero(t, x):
        return x[1]

    res = ns.simulate(watt, t_span=(0.0, 6.0), method="event", events=y2_zero, **TOLERANCES)
    onset = [e.t for e in res.events if e.kind == "sliding_onset"]
    assert onset and abs(onset[0] - t2) < 1e-9
    hit = np.flatnonzero(np.abs(res.t_events[0] - t_ref) < 1e-8)
    assert hit.size == 1
    assert res.x_events[0][hit[0], 0] == 0.0  # on the sliding surface exactly, not to the tolerance


def test_regularized_method_locates_an_event_to_its_tolerance(watt):
    # for y1 < −eps the regularized field is exactly the λ = −1 field: the same exact reference
    exact = first_phase(watt)
    t_ref = brentq(lambda t: exact(t)[0] + 0.25, 0.0, 0.19, xtol=1e-16)
    res = ns.simulate(watt, t_span=(0.0, 5.0), method="regularized", eps=1e-4, rtol=1e-10, atol=1e-12,
                      events=[level(-0.25, direction=1)])
    assert res.t_events[0].size >= 1 and abs(res.t_events[0][0] - t_ref) < 1e-8
    assert res.x_events[0].shape == (res.t_events[0].size, 3)


@pytest.mark.parametrize("method, options", [("event", TOLERANCES),
                                             ("regularized", dict(eps=1e-4, rtol=1e-9, atol=1e-11))])
def test_directions_select_the_crossings(watt, method, options):
    both = ns.simulate(watt, method=method, events=[level(LEVEL, 0), level(LEVEL, 1), level(LEVEL, -1)], **options)
    t_both, t_up, t_down = both.t_events
    assert t_up.size == 2 and t_down.size == 2 and t_up[0] < t_down[0] < t_up[1] < t_down[1]
    np.testing.assert_allclose(np.sort(np.r_[t_up, t_down]), t_both, rtol=0, atol=1e-9)
    # upward: y1 increases through the level there (the state just after is above), downward the reverse
    assert np.all(both.sol(t_up + 1e-4)[:, 0] > LEVEL) and np.all(both.sol(t_down + 1e-4)[:, 0] < LEVEL)


@pytest.mark.parametrize("method, options", [("event", TOLERANCES),
                                             ("regularized", dict(eps=1e-4, rtol=1e-9, atol=1e-11))])
@pytest.mark.parametrize("count", [1, 3])
def test_terminal_events_stop_at_the_requested_occurrence(watt, method, options, count):
    free = ns.simulate(watt, method=method, events=[level(LEVEL)], **options)
    assert free.status == RunStatus.SUCCESS and free.t_events[0].size > count
    stop = level(LEVEL, terminal=True if count == 1 else count)
    other = level(-0.25, direction=1)
    res = ns.simulate(watt, method=method, events=[other, stop], **options)
    t_stop = free.t_events[0][count - 1]
    assert res.success and res.status == RunStatus.TERMINATED
    assert res.t[-1] == pytest.approx(t_stop, abs=1e-9) and res.t_events[1].size == count
    assert res.t_events[1][-1] == res.t[-1] and np.array_equal(res.x_events[1][-1], res.x[-1])
    assert abs(res.x[-1, 0] - LEVEL) < 1e-9
    assert "x1_at_0.2" in res.message and f"t = {res.t[-1]:.9g}" in res.message
    assert ("occurrence 3" in res.message) == (count == 3)
    assert np.all(res.t_events[0] <= res.t[-1])


def test_event_method_finds_events_between_its_output_points(watt):
    dense = ns.simulate(watt, method="event", events=level(LEVEL), **TOLERANCES)
    sparse = ns.simulate(watt, method="event", events=level(LEVEL), t_eval=[0.0, 30.0], **TOLERANCES)
    assert sparse.t.size == 2 and dense.t_events[0].size == 4
    np.testing.assert_array_equal(sparse.t_events[0], dense.t_events[0])


def test_event_method_locates_inside_its_long_steps():
    # a slow smooth arc: a few long steps, the crossing x = 1/2 at t = 10 ln 2 inside one of them
    decay = ns.LinearSystem(A=[[-0.1]], B=[[0.0]], C=[[1.0]], law=ns.Sign())
    res = ns.simulate(decay, [1.0], (0.0, 10.0), method="event", rtol=1e-10, atol=1e-12, t_eval=[0.0, 10.0],
                      events=level(0.5))
    assert res.n_steps < 40
    np.testing.assert_allclose(res.t_events[0], [10 * np.log(2)], rtol=1e-9)
    np.testing.assert_allclose(res.x_events[0], [[0.5]], rtol=1e-12)


def test_event_function_with_parameters_gets_args():
    p = np.array([-0.1, 0.5])

    def f(t, x, p):
        return np.array([p[0] * x[0]])

    def g(t, x, p):
        return np.array([x[0] - 5.0])  # never reached: no switching

    def at_level(t, x, p):
        return x[0] - p[1]

    sys_ = ns.NonlinearSystem(f=f, G=lambda t, x, p: np.zeros((1, 1)), g=g, law=ns.Sign(), args=p)
    res = ns.simulate(sys_, [1.0], (0.0, 10.0), method="event", events=at_level, **TOLERANCES)
    np.testing.assert_allclose(res.t_events[0], [np.log(2) / 0.1], rtol=1e-8)


@pytest.mark.parametrize("method, options", [("event", TOLERANCES),
                                             ("regularized", dict(eps=1e-3, rtol=1e-6, atol=1e-8))])
@pytest.mark.parametrize("attrs, match", [
    (dict(terminal=0.5), r"events\[0\] \(bad\)\.terminal must be a bool or an int >= 1"),
    (dict(terminal=-2), r"events\[0\] \(bad\)\.terminal"),
    (dict(direction="up"), r"events\[0\] \(bad\)\.direction must be a number"),
    (dict(direction=np.nan), r"events\[0\] \(bad\)\.direction must be finite"),
])
def test_bad_event_attributes_are_problem_errors_naming_the_event(watt, method, options, attrs, match):
    def bad(t, x):
        return x[0]

    for k, v in attrs.items():
        setattr(bad, k, v)
    with pytest.raises(ns.ProblemError, match=match):
        ns.simulate(watt, t_span=(0.0, 1.0), method=method, events=[bad], **options)


@pytest.mark.parametrize("method, options", [("event", TOLERANCES),
                                             ("regularized", dict(eps=1e-3, rtol=1e-6, atol=1e-8))])
@pytest.mark.parametrize("fn, match", [
    (lambda t, x: "high", r"events\[0\] \(<lambda>\) must return a float"),
    (lambda t, x: np.nan, r"events\[0\] \(<lambda>\) returned nan"),
    (lambda t, x: 1 / 0, r"events\[0\] \(<lambda>\) raised at t = 0: ZeroDivisionError"),
    (3.0, r"events\[0\] must be callable"),
])
def test_bad_event_functions_are_problem_errors_naming_the_event(watt, method, options, fn, match):
    with pytest.raises(ns.ProblemError, match=match):
        ns.simulate(watt, t_span=(0.0, 1.0), method=method, events=[fn], **options)


@pytest.mark.parametrize("method, options", [
    ("timestepping", dict(h=1e-3)),
    ("event", TOLERANCES),
    ("regularized", dict(eps=1e-4, rtol=1e-9, atol=1e-11)),
])
def test_every_method_reports_at_t_eval(watt, method, options):
    times = np.linspace(0.0, 6.0, 61)
    res = ns.simulate(watt, t_span=(0.0, 6.0), method=method, t_eval=times, **options)
    assert np.array_equal(res.t, times) and res.x.shape == (61, 3) and res.lam.shape == (61, 1)
    ref = ns.simulate(watt, t_span=(0.0, 6.0), method="event", rtol=1e-12, atol=1e-14, t_eval=times)
    tol = {"timestepping": 5e-3, "event": 1e-8, "regularized": 1e-3}[method]
    assert np.max(np.abs(res.x - ref.x)) < tol
    with pytest.raises(ns.ProblemError, match="t_eval"):
        ns.simulate(watt, t_span=(0.0, 6.0), method=method, t_eval=[0.0, 7.0], **options)
