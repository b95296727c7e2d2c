"""Failures of the event-driven and regularized methods (issue 14).

An error naming the cause, and with ``throw=False`` the partial result up to the last completed
integrator step, never dropped.
"""

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.results import RunStatus

#: the two methods' required options (max_step keeps the steps short, so the partial run ends near 0.5)
METHODS = [("event", dict(rtol=1e-8, atol=1e-10)), ("regularized", dict(eps=1e-3, rtol=1e-6, atol=1e-8))]
IDS = [m for m, _ in METHODS]


def failing_f(t, x):
    if t > 0.5:
        raise ValueError("no model beyond t = 0.5")
    return -x


def failing_system():
    """x' = −x + λ, λ ∈ Sign(x), from x0 = 1 (x stays 1), with an f that raises for t > 0.5."""
    return ns.NonlinearSystem(f=failing_f, G=[[1.0]], g=lambda t, x: x[:1], law=ns.Sign())


@pytest.mark.parametrize(("method", "opts"), METHODS, ids=IDS)
def test_a_model_exception_raises_naming_f_or_keeps_the_partial_result(method, opts):
    s = failing_system()
    with pytest.raises(ns.ProblemError, match=r"f\(t, x\) raised ValueError at t = 0\.\d+: no model beyond"):
        ns.simulate(s, [1.0], (0.0, 1.0), method=method, throw=True, **opts)
    res = ns.simulate(s, [1.0], (0.0, 1.0), method=method, throw=False, **opts)
    assert res.status == "model_error" and res.status is RunStatus.MODEL_ERROR and not res.success
    assert "f(t, x) raised ValueError" in res.message and "integrator step" in res.message
    assert 0.0 < res.t[-1] <= 0.5 and res.t[0] == 0.0
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.lam)) and np.allclose(res.x, 1.0)
    assert res.n_steps >= 1 and res.sol(res.t[-1]).shape == (1,)
    res.summary()  # a partial result is a whole result


@pytest.mark.parametrize(("method", "opts"), METHODS, ids=IDS)
def test_the_partial_result_ends_at_the_last_completed_step(method, opts):
    res = ns.simulate(failing_system(), [1.0], (0.0, 1.0), method=method, throw=False, max_step=0.01, **opts)
    assert res.status == "model_error" and 0.48 < res.t[-1] <= 0.5
    assert f"t = {res.t[-1]:.12g}" in res.message  # the message names where the result ends
    # with t_eval: the requested times up to there, not the integrator's grid
    t_eval = np.linspace(0.0, 1.0, 21)
    res = ns.simulate(failing_system(), [1.0], (0.0, 1.0), method=method, throw=False, max_step=0.01,
                      t_eval=t_eval, **opts)
    assert res.status == "model_error"
    assert np.array_equal(res.t, t_eval[t_eval <= 0.48]) and np.allclose(res.x, 1.0)


def blow_up():
    """x' = x² + 1 (λ = 1 while x > 0) from 1: x = tan(t + π/4) is infinite at t = π/4."""
    return ns.NonlinearSystem(f=lambda t, x: x ** 2, G=[[1.0]], g=lambda t, x: x[:1], law=ns.Sign())


@pytest.mark.parametrize(("method", "opts"), METHODS, ids=IDS)
def test_an_integrator_failure_raises_or_keeps_the_partial_result(method, opts):
    with pytest.raises(ns.SolverError, match="integration_failed.*throw=False"):
        ns.simulate(blow_up(), [1.0], (0.0, 2.0), method=method, **opts)
    t_eval = np.linspace(0.0, 2.0, 21)
    res = ns.simulate(blow_up(), [1.0], (0.0, 2.0), method=method, throw=False, t_eval=t_eval, **opts)
    assert res.status == "integration_failed" and not res.success
    assert np.array_equal(res.t, t_eval[:8])  # 0, 0.1, …, 0.7 < π/4
    assert np.allclose(res.x[:, 0], np.tan(res.t + np.pi / 4), rtol=1e-4)


@pytest.mark.parametrize(("method", "opts"), METHODS, ids=IDS)
def test_a_user_event_that_raises_keeps_the_partial_result(method, opts):
    def probe(t, x):
        if t > 0.3:
            raise KeyError("probe")
        return x[0] - 5.0

    res = ns.simulate(failing_system(), [1.0], (0.0, 1.0), method=method, throw=False, events=probe, max_step=0.05,
                      **opts)
    assert res.status == "model_error" and "probe" in res.message and 0.2 < res.t[-1] <= 0.3
    with pytest.raises(ns.ProblemError, match="probe"):
        ns.simulate(failing_system(), [1.0], (0.0, 1.0), method=method, events=probe, max_step=0.05, **opts)


def test_event_method_names_a_law_bound_that_raises_and_keeps_the_partial_result():
    def ub(t):
        if t > 0.5:
            raise ZeroDivisionError("load table ends")
        return 1.0

    s = ns.NonlinearSystem(f=lambda t, x: -x, G=[[1.0]], g=lambda t, x: x[:1], law=ns.Relay(-1.0, ub))
    with pytest.raises(ns.ProblemError, match=r"the law's bounds raised ZeroDivisionError at t = 0\.5"):
        ns.simulate(s, [1.0], (0.0, 1.0), method="event", rtol=1e-8, atol=1e-10, max_step=0.01)
    res = ns.simulate(s, [1.0], (0.0, 1.0), method="event", rtol=1e-8, atol=1e-10, max_step=0.01, throw=False)
    assert res.status == "model_error" and 0.48 < res.t[-1] <= 0.5 and np.allclose(res.x, 1.0)


def test_event_method_names_f_changing_shape_mid_run():
    def f(t, x):
        return -x if t < 0.5 else np.zeros(2)

    s = ns.NonlinearSystem(f=f, G=[[1.0]], g=lambda t, x: x[:1], law=ns.Sign())
    res = ns.simulate(s, [1.0], (0.0, 1.0), method="event", rtol=1e-8, atol=1e-10, max_step=0.01, throw=False)
    assert res.status == "model_error" and "f(t, x) returned shape (2,)" in res.message and res.t[-1] <= 0.5


def test_event_method_stopping_in_its_first_arc_keeps_the_start():
    # a sliding start (x' = 1 − λ with ∇g·G < 0) whose field fails at once: the result is the initial point
    def f(t, x):
        if t > 0.0:
            raise ValueError("only at t0")
        return np.array([1.0])

    s = ns.NonlinearSystem(f=f, G=[[-1.0]], g=lambda t, x: x[:1], law=ns.Relay(-2.0, 2.0))
    for t_eval in (None, [0.0, 0.5]):
        res = ns.simulate(s, [0.0], (0.0, 1.0), method="event", rtol=1e-8, atol=1e-10, throw=False, t_eval=t_eval)
        assert res.status == "model_error" and np.array_equal(res.t, [0.0]) and np.allclose(res.x, [[0.0]])


def test_regularized_throw_must_be_a_bool():
    with pytest.raises(ns.ProblemError, match="throw must be True or False"):
        ns.simulate(failing_system(), [1.0], (0.0, 1.0), method="regularized", eps=1e-3, rtol=1e-6, atol=1e-8,
                    throw="no")
