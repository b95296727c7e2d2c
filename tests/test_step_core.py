"""The one step core.

Compiled and numpy loops agree, parameters are data, the compiled loop is cached, time-dependent inputs,
bounded caches, and errors that name the cause.
"""

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.methods import compiled as core
from nonsmooth.methods import stepping
from nonsmooth.results import MODE_INTERIOR

HERE = Path(__file__).resolve().parent
numba_models = pytest.importorskip("numba_models")


def friction_oscillator(p=(1.0, 0.1, 0.3)):
    """A pendulum with dry friction, parameters as data (tests/numba_models.py)."""
    return ns.NonlinearSystem(f=numba_models.f, G=[[0.0], [-1.0]], g=numba_models.g,
                              law=ns.Relay(numba_models.lb, numba_models.ub), args=p)


def complementarity_m2():
    """A passive LTI complementarity system with m = 2 (compiled m > 1: previous mode, then Lemke)."""
    A = np.array([[0.0, 1.0], [-1.0, -0.1]])
    B = np.array([[0.0, 0.0], [1.0, -1.0]])
    return ns.LinearSystem(A, B, B.T.copy(), ns.Complementarity(), D=0.1 * np.eye(2))


def relay_m2():
    """An LTI system with two asymmetric relays (m = 2, both bounds finite: the box VI's LCP has four unknowns)."""
    A = np.array([[0.0, 1.0], [-2.0, -0.05]])
    B = np.array([[0.0, 0.3], [-1.0, -0.4]])
    return ns.LinearSystem(A, B, -B.T, [ns.Relay(-1.0, 2.0), ns.Relay(-0.2, 0.5)], D=-0.05 * np.eye(2),
                           a=[0.0, 0.4])  # λ = -y's relays: W = -(h Bᵀ S B + 0.05 I) monotone for them


CASES = {
    "watt": lambda: ns.get_problem("watt", t_span=(0.0, 10.0)),
    "chua": lambda: ns.get_problem("chua", t_span=(0.0, 2.0)),
    "drill": lambda: ns.get_problem("drill", t_span=(0.0, 5.0)),
    "optimal_control": lambda: ns.get_problem("optimal_control", t_span=(0.0, 2.0)),
    "stiction": lambda: ns.get_problem("stiction", t_span=(0.0, 10.0)),
    "args": lambda: (friction_oscillator(), [1.0, 0.0], (0.0, 10.0)),
    "complementarity_m2": lambda: (complementarity_m2(), [1.0, 0.0], (0.0, 10.0)),
    "relay_m2": lambda: (relay_m2(), [3.0, 0.0], (0.0, 20.0)),
}


def _case(name):
    made = CASES[name]()
    if isinstance(made, ns.Problem):
        return made.system, made.x0, made.t_span
    return made


@pytest.mark.parametrize("theta", [1.0, 0.5])
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_and_numpy_loops_give_the_same_trajectory(name, theta):
    system, x0, t_span = _case(name)
    h = 1e-2 if name in ("stiction", "args", "complementarity_m2", "relay_m2") else 1e-3
    a = ns.simulate(system, x0, t_span, h=h, theta=theta)
    b = ns.simulate(system, x0, t_span, h=h, theta=theta, compiled=False)
    assert a.extras["loop"] == "compiled" and b.extras["loop"] == "numpy"
    assert a.success and b.success
    linear = getattr(system, "is_linear", False)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12 if linear else 1e-10)
    np.testing.assert_allclose(a.lam[1:], b.lam[1:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.mode[1:], b.mode[1:])
    if name == "relay_m2":  # Lemke after failed guesses, on the box VI's reduction kept from the first call
        assert a.extras["lemke_calls"] >= 5 and (a.mode[1:] == MODE_INTERIOR).any()
        assert (a.mode[1:] != MODE_INTERIOR).any()


def test_m_gt_1_steps_start_from_the_previous_mode():
    r = ns.simulate(complementarity_m2(), [1.0, 0.0], (0.0, 10.0), h=1e-2)
    held, lemke = r.extras["previous_mode_held"], r.extras["lemke_calls"]
    assert held + lemke == r.n_steps and lemke >= 1
    assert held > 0.9 * r.n_steps  # the mode changes at a few steps only


def test_parameters_are_data_a_new_value_compiles_nothing():
    base = friction_oscillator((1.0, 0.1, 0.3))
    a = ns.simulate(base, [1.0, 0.0], (0.0, 5.0), h=1e-2)
    known = len(core._SPECIALISED)
    b = ns.simulate(base.with_args((2.0, 0.1, 0.05)), [1.0, 0.0], (0.0, 5.0), h=1e-2)
    assert len(core._SPECIALISED) == known and b.extras["compile_time"] == 0.0
    assert np.max(np.abs(a.x - b.x)) > 1e-2  # the parameters did change the trajectory
    c = ns.simulate(base.with_args((2.0, 0.1, 0.05)), [1.0, 0.0], (0.0, 5.0), h=1e-2, compiled=False)
    np.testing.assert_allclose(b.x, c.x, rtol=0, atol=1e-10)


def test_a_registered_problem_with_new_parameters_reuses_the_compiled_loop():
    ns.simulate(ns.get_problem("drill", t_span=(0.0, 2.0)), h=1e-3)
    known = len(core._SPECIALISED)
    r = ns.simulate(ns.get_problem("drill", c=0.7, gamma1=0.5, t_span=(0.0, 2.0)), h=1e-3)
    assert r.success and len(core._SPECIALISED) == known and r.extras["compile_time"] == 0.0


def test_a_second_process_loads_the_compiled_loop_from_the_cache():
    script = textwrap.dedent("""
        import nonsmooth as ns
        from nonsmooth.methods import compiled as core
        r = ns.simulate(ns.get_problem("drill", c=0.7, t_span=(0.0, 1.0)), h=1e-3)
        loops = [spec.loop for spec in core._SPECIALISED.values()]
        print(r.extras["loop"], sum(sum(l.stats.cache_hits.values()) for l in loops),
              sum(sum(l.stats.cache_misses.values()) for l in loops))
    """)
    outs = [subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
            for _ in range(2)]
    loop, hits, misses = outs[1].stdout.split()
    assert loop == "compiled" and int(hits) >= 1 and int(misses) == 0, outs[1].stdout


def test_time_dependent_inputs_keep_the_lti_path():
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    B, C = np.array([[0.0], [-1.0]]), np.array([[0.0, 1.0]])
    const = ns.LinearSystem(A, B, C, ns.Sign(), a=[0.0, 0.5], e=[0.1])
    timed_const = ns.LinearSystem(A, B, C, ns.Sign(), a=lambda t: np.array([0.0, 0.5]), e=lambda t: np.array([0.1]))
    x0, span = [1.0, 0.0], (0.0, 50.0)  # 5000 steps: more than one chunk of tables
    r0 = ns.simulate(const, x0, span, h=1e-2)
    r1 = ns.simulate(timed_const, x0, span, h=1e-2)
    assert r1.extras["loop"] == "compiled"
    np.testing.assert_allclose(r1.x, r0.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r1.y, r0.y, rtol=0, atol=1e-12)
    source = ns.LinearSystem(A, B, C, ns.Sign(), a=lambda t: np.array([0.0, 2.0 * np.sin(3.0 * t)]))
    for theta in (1.0, 0.5):
        a = ns.simulate(source, x0, span, h=1e-2, theta=theta)
        b = ns.simulate(source, x0, span, h=1e-2, theta=theta, compiled=False)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        assert np.ptp(a.x[-1000:, 1]) > 0.1  # the source keeps it moving


def test_the_m_gt_1_lti_loops_output_is_c_x_plus_e_plus_d_lambda():
    """The compiled loop reads ``y`` off the step's ``w`` (``C x_{k+1} + e + D λ = q + W λ``): the product itself."""
    A, B = np.array([[-1.0, 2.0], [-3.0, -0.5]]), np.array([[1.0, 0.0], [0.5, -1.0]])
    C, D = np.array([[1.0, 0.0], [0.3, 1.0]]), np.array([[0.2, 0.0], [0.1, 0.4]])
    source = ns.LinearSystem(A, B, C, ns.Complementarity(), D=D, e=lambda t: np.array([np.sin(7.0 * t), -0.2]))
    for compiled in (True, False):
        r = ns.simulate(source, [1.0, -1.0], (0.0, 3.0), h=1e-2, theta=0.5, compiled=compiled)
        assert r.extras["loop"] == ("compiled" if compiled else "numpy") and (r.mode[1:] == MODE_INTERIOR).any()
        e = np.array([source.input_e(t) for t in r.t[1:]])
        np.testing.assert_allclose(r.y[1:], r.x[1:] @ C.T + e + r.lam[1:] @ D.T, rtol=0, atol=1e-14)
        assert np.abs(r.lam).max() > 0.1  # the multipliers take part


@pytest.mark.parametrize("compiled", [None, False])
def test_a_faulty_time_dependent_input_is_named_with_its_time(compiled):
    """Inputs are tabulated chunk by chunk: a column or a scalar is a row, a wrong shape or NaN names its t."""
    A, B, C = [[-1.0]], [[-1.0]], [[1.0]]
    column = ns.LinearSystem(A, B, C, ns.Sign(), a=lambda t: np.array([[1.5]]), e=lambda t: 0.0)
    r = ns.simulate(column, [0.0], (0.0, 40.0), h=1e-2, compiled=compiled)
    assert r.x[-1, 0] == pytest.approx(0.5, abs=1e-9)  # x' = -x + 1.5 - 1 at rest
    mixed = ns.LinearSystem(A, B, C, ns.Sign(), a=lambda t: np.array([1.5]) if t < 0.3 else np.array([[1.5]]))
    r = ns.simulate(mixed, [0.0], (0.0, 40.0), h=1e-2, compiled=compiled)  # (1,) then (1, 1): rows as a(t) reads
    assert r.success and r.x[-1, 0] == pytest.approx(0.5, abs=1e-9)
    grows = ns.LinearSystem(A, B, C, ns.Sign(), e=lambda t: np.zeros(1 if t < 0.5 else 2))
    with pytest.raises(ns.ProblemError, match=r"e\(t\) must return shape \(1,\), got \(2,\) at t = 0\.5"):
        ns.simulate(grows, [0.0], (0.0, 1.0), h=1e-2, compiled=compiled)
    nan = ns.LinearSystem(A, B, C, ns.Sign(), a=lambda t: np.array([np.nan if t > 0.25 else 0.0]))
    with pytest.raises(ns.ProblemError, match=r"the input a\(t\) is NaN or inf at t = 0\.26"):
        ns.simulate(nan, [0.0], (0.0, 1.0), h=1e-2, compiled=compiled)


def test_numba_inputs_are_tabulated_in_compiled_code(monkeypatch):
    """A numba ``a(t)``/``e(t)`` fills its tables in compiled code, as the Python function's values, read alike."""
    from nonsmooth.methods import compiled

    made = []
    original = compiled.input_tabulator
    monkeypatch.setattr(compiled, "input_tabulator", lambda fn, has_args: made.append(fn) or original(fn, has_args))
    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    B, C = np.array([[0.0], [-1.0]]), np.array([[0.0, 1.0]])

    # arithmetic only (no libm call, whose numba and numpy implementations may differ in the last bit elsewhere)
    def a(t, p):
        return np.array([0.0, p[0] * (1.0 - (t % 2.0))])  # a sawtooth load

    def e(t, p):
        return p[1] * t / (1.0 + t)  # a number: e has one component

    python = ns.LinearSystem(A, B, C, ns.Sign(), a=a, e=e, args=[2.0, 0.1])
    jitted = ns.LinearSystem(A, B, C, ns.Sign(), a=numba.njit(a), e=numba.njit(e), args=[2.0, 0.1])
    for compiled_loop in (True, False):
        made.clear()
        r0 = ns.simulate(python, [1.0, 0.0], (0.0, 30.0), h=1e-2, compiled=compiled_loop)
        assert made == []
        r1 = ns.simulate(jitted, [1.0, 0.0], (0.0, 30.0), h=1e-2, compiled=compiled_loop)
        assert {fn.py_func for fn in made} == {a, e}
        np.testing.assert_array_equal(r1.x, r0.x)
        np.testing.assert_array_equal(r1.y, r0.y)
        assert (r1.mode[1:] == MODE_INTERIOR).any() and np.ptp(r1.x[-500:, 1]) > 0.1
    for value in (numba.njit(lambda t: np.array([[1.5]])), numba.njit(lambda t: (1.5,)), numba.njit(lambda t: 1.5)):
        column = ns.LinearSystem([[-1.0]], [[-1.0]], [[1.0]], ns.Sign(), a=value)  # as the numpy loop reads it
        assert ns.simulate(column, [0.0], (0.0, 40.0), h=1e-2).x[-1, 0] == pytest.approx(0.5, abs=1e-9)


def test_a_faulty_numba_input_is_named():
    A, B, C = [[-1.0]], [[-1.0]], [[1.0]]
    grows = ns.LinearSystem(A, B, C, ns.Sign(), e=numba.njit(lambda t: np.zeros(1 if t < 0.5 else 2)))
    with pytest.raises(ns.ProblemError, match=r"e\(t\) must return shape \(1,\), got \(2,\) at t = 0\.5"):
        ns.simulate(grows, [0.0], (0.0, 1.0), h=1e-2)
    nan = ns.LinearSystem(A, B, C, ns.Sign(), a=numba.njit(lambda t: np.array([np.nan if t > 0.25 else 0.0])))
    with pytest.raises(ns.ProblemError, match=r"the input a\(t\) is NaN or inf at t = 0\.26"):
        ns.simulate(nan, [0.0], (0.0, 1.0), h=1e-2)
    one_argument = ns.LinearSystem(A, B, C, ns.Sign(), a=numba.njit(lambda t: np.ones(1)), args=[1.0])
    with pytest.raises(ns.ProblemError, match=r"the numba function a\(t, p\) must take \(t, p\)"):
        ns.simulate(one_argument, [0.0], (0.0, 1.0), h=1e-2)
    for e in (numba.njit(lambda t: "volts"), lambda t: "volts"):
        text = ns.LinearSystem(A, B, C, ns.Sign(), e=e)
        with pytest.raises(ns.ProblemError, match=r"e\(t\) must return numbers, got 'volts' at t = 0"):
            ns.simulate(text, [0.0], (0.0, 1.0), h=1e-2)


def test_a_time_dependent_input_with_args():
    A = np.array([[-1.0]])
    system = ns.LinearSystem(A, [[-1.0]], [[1.0]], ns.Sign(), a=lambda t, p: np.array([p[0]]), args=[3.0])
    r = ns.simulate(system, [0.0], (0.0, 40.0), h=1e-2)
    assert r.x[-1, 0] == pytest.approx(2.0, abs=1e-9)  # x' = −x + 3 − 1 at rest: x = 2


def test_the_prepared_problem_cache_is_bounded():
    solver = stepping.StepSolver(ns.backends.get_backend("lemke"), 1e-9, True, -np.ones(1))
    lam, mode = np.zeros(1), np.zeros(1, dtype=np.int8)
    for k in range(50):
        b = np.array([[1.0 + k]])
        solver.solve(np.array([[-1.0]]), np.array([0.3]), (-b, b, -b, b), 0, lam, mode, k == 0, "main")
    assert len(solver._prepared) == stepping.PREPARED_CACHE_SIZE


def test_compiled_true_refuses_what_it_cannot_honour():
    system = complementarity_m2()
    with pytest.raises(ns.ProblemError, match="closed_form"):
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=1e-2, backend="closed_form", compiled=True)
    with pytest.raises(ns.ProblemError, match="backend_options"):
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=1e-2, backend="lemke", backend_options={"max_pivots": 5},
                    compiled=True)
    r = ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=1e-2, backend="lemke", backend_options={"max_pivots": 50})
    assert r.extras["loop"] == "numpy" and "backend='lemke'" in r.extras["loop_reason"] and r.backend == "lemke"
    scalar = ns.LinearSystem([[0.0, 1.0], [-1.0, -0.1]], [[0.0], [-1.0]], [[0.0, 1.0]], ns.Sign())
    with pytest.raises(ns.ProblemError, match="backend='lemke' with m = 1 needs compiled=False"):  # it ran closed form
        ns.simulate(scalar, [1.0, 0.0], (0.0, 1.0), h=1e-2, backend="lemke", compiled=True)
    assert ns.simulate(scalar, [1.0, 0.0], (0.0, 1.0), h=1e-2, backend="closed_form", compiled=True).backend == (
        "closed_form (compiled)")


def test_bad_model_functions_are_named_before_the_run():
    with pytest.raises(ns.ProblemError, match=r"f\(t, x, p\) must return shape \(2,\)"):
        ns.simulate(ns.NonlinearSystem(numba_models.f_wrong_shape, [[0.0], [-1.0]], numba_models.g, ns.Sign(),
                                       args=[1.0, 0.1, 0.3]), [1.0, 0.0], (0.0, 1.0), h=1e-2)
    with pytest.raises(ns.ProblemError, match=r"^f\(t, x\)"):  # takes p, but the system has no args
        ns.simulate(ns.NonlinearSystem(numba_models.f, [[0.0], [-1.0]], numba_models.g, ns.Sign()),
                    [1.0, 0.0], (0.0, 1.0), h=1e-2)
    with pytest.raises(ns.ProblemError, match=r"^f\(t, x, p\)"):
        ns.simulate(ns.NonlinearSystem(numba_models.f_no_args, [[0.0], [-1.0]], numba_models.g_no_args, ns.Sign(),
                                       args=[1.0]), [1.0, 0.0], (0.0, 1.0), h=1e-2)


@pytest.mark.parametrize("compiled", [True, False])
def test_args_too_short_for_a_numba_function_are_named_before_the_run(compiled):
    # compiled code does not check indices: without the check these runs read past p and report success
    with pytest.raises(ns.ProblemError, match=r"^f\(t, x, p\) reads outside .*p of length 1.*index 1"):
        ns.simulate(friction_oscillator(p=[1.0]), [1.0, 0.0], (0.0, 0.1), h=1e-2, compiled=compiled)
    with pytest.raises(ns.ProblemError, match=r"^lb\(t, p\) reads outside .*p of length 2"):
        ns.simulate(friction_oscillator(p=[1.0, 0.1]), [1.0, 0.0], (0.0, 0.1), h=1e-2, compiled=compiled)
    lti = ns.LinearSystem([[0.0, 1.0], [-1.0, -0.1]], [[0.0], [-1.0]], [[0.0, 1.0]], ns.Sign(),
                          e=numba_models.e_offset, args=[0.5])
    with pytest.raises(ns.ProblemError, match=r"^e\(t, p\) reads outside .*p of length 1"):
        ns.simulate(lti, [1.0, 0.0], (0.0, 0.1), h=1e-2, compiled=compiled)
    ok = friction_oscillator()
    event = r"^the event function .*event_level.*\(t, x, p\).* reads outside .*p of length 3"
    with pytest.raises(ns.ProblemError, match=event):
        ns.simulate(ok, [1.0, 0.0], (0.0, 0.1), h=1e-2, events=[numba_models.event_level], compiled=compiled)
    assert ns.simulate(lti.with_args([0.5, 0.2]), [1.0, 0.0], (0.0, 0.1), h=1e-2, compiled=compiled).success


def test_a_batch_with_parameter_rows_too_short_is_refused():
    with pytest.raises(ns.ProblemError, match=r"^f\(t, x, p\) reads outside"):
        ns.simulate_batch(friction_oscillator(p=[1.0]), [1.0, 0.0], (0.0, 0.1), h=1e-2, params=[[1.0], [2.0]])


def test_a_model_is_checked_once_per_system_and_a_failed_check_every_time(monkeypatch):
    from nonsmooth.methods import timestepping

    calls = []
    checker = timestepping.check_model
    monkeypatch.setattr(timestepping, "check_model", lambda *a: (calls.append(a[0]), checker(*a))[1])
    good = friction_oscillator()  # the loop the tests above compiled
    for x0 in ([1.0, 0.0], [0.5, 0.2]):
        ns.simulate(good, x0, (0.0, 0.05), h=1e-2)
    assert calls == [good]
    bad = ns.NonlinearSystem(numba_models.f, [[0.0], [-1.0]], numba_models.g, ns.Sign(), jac_f=numba_models.f,
                             args=[1.0, 0.1, 0.3])  # a Jacobian of shape (2,): only check_model calls it
    for _ in range(2):
        with pytest.raises(ns.ProblemError, match=r"^jac_f must return .* shape \(2, 2\)"):
            ns.simulate(bad, [1.0, 0.0], (0.0, 0.05), h=1e-2)
    assert calls == [good, bad, bad]


@pytest.mark.parametrize("compiled", [True, False])
def test_a_model_function_returning_nan_stops_the_run_naming_step_and_time(compiled):
    system = ns.NonlinearSystem(numba_models.f_nan_after_one, [[0.0], [-1.0]], numba_models.g, ns.Sign(),
                                args=[0.0])
    r = ns.simulate(system, [1.0, 0.0], (0.0, 2.0), h=0.01, compiled=compiled, throw=False)
    assert not r.success and r.status == ns.RunStatus.NONFINITE
    assert "step 100 " in r.message and "t = 1.01" in r.message
    assert r.t[-1] == pytest.approx(1.0) and np.all(np.isfinite(r.x))
    with pytest.raises(ns.SolverError, match="NaN or inf"):
        ns.simulate(system, [1.0, 0.0], (0.0, 2.0), h=0.01, compiled=compiled)


#: Fault kind of numba_models.f_faulty / jac_f_faulty → (status, how the message names it).
FAULTS = {0: ("model_error", r"f\(t, x, p\) raised ValueError at t = 0\.51: a fault after t = 0\.5"),
          1: ("model_error", r"f\(t, x, p\) raised ZeroDivisionError at t = 0\.51"),
          2: ("nonfinite", r"f\(t, x, p\) returned NaN or inf at t = 0\.51"),
          3: ("nonfinite", r"jac_f\(t, x, p\) returned NaN or inf at t = 0\.51")}


@pytest.mark.parametrize("kind", sorted(FAULTS))
@pytest.mark.parametrize("compiled", [None, False])
def test_a_model_function_failing_mid_run_is_named_with_its_step_and_time(kind, compiled):
    # the compiled loop said "a model function" (a NaN Jacobian: "singular"), and an exception raised inside it
    # came out bare, whatever throw; both loops now name the function, the step and the time alike
    system = ns.NonlinearSystem(numba_models.f_faulty, [[0.0], [-1.0]], numba_models.g, ns.Sign(),
                                jac_f=numba_models.jac_f_faulty, args=[1.0, 0.1, 0.3, float(kind)])
    r = ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01, compiled=compiled, throw=False)
    status, named = FAULTS[kind]
    assert r.extras["loop"] == ("compiled" if compiled is None else "numpy")
    assert r.status == status and re.search(named, r.message) and "step 50 " in r.message, r.message
    assert r.n_steps == 50 and r.t[-1] == pytest.approx(0.5) and np.all(np.isfinite(r.x))
    with pytest.raises(ns.ProblemError if status == "model_error" else ns.SolverError, match=named):
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01, compiled=compiled)


def test_every_step_outcome_has_a_status_and_the_compiled_codes_are_its_values():
    from nonsmooth.methods.timestepping import OUTCOMES

    for outcome in core.StepOutcome:
        assert getattr(core, outcome.name) == outcome.value and type(getattr(core, outcome.name)) is int
    assert set(OUTCOMES) == set(core.StepOutcome) - {core.StepOutcome.OK, core.StepOutcome.EVENTS_PENDING}


@pytest.mark.parametrize("compiled", [None, False])
def test_both_loops_end_in_a_typed_outcome(compiled, monkeypatch):
    from nonsmooth.methods import timestepping

    seen, finish = [], timestepping._finish
    monkeypatch.setattr(timestepping, "_finish", lambda system, run, rec, code, *rest: (
        seen.append(code), finish(system, run, rec, code, *rest))[1])
    for kind in (2, 4):  # NaN after t = 0.5; no fault
        system = ns.NonlinearSystem(numba_models.f_faulty, [[0.0], [-1.0]], numba_models.g, ns.Sign(),
                                    jac_f=numba_models.jac_f_faulty, args=[1.0, 0.1, 0.3, float(kind)])
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01, compiled=compiled, throw=False)
    assert seen == [core.StepOutcome.NONFINITE_MODEL, core.StepOutcome.OK]
    assert all(type(code) is core.StepOutcome for code in seen)


@pytest.mark.parametrize("compiled", [None, False])
def test_an_event_function_raising_mid_run_is_named_with_its_step(compiled):
    r = ns.simulate(friction_oscillator(p=(1.0, 0.1, 0.3, 0.5)), [1.0, 0.0], (0.0, 1.0), h=0.01,
                    events=[numba_models.event_faulty], compiled=compiled, throw=False)
    assert r.extras["loop"] == ("compiled" if compiled is None else "numpy")
    assert r.status == "model_error" and r.n_steps == 50, r.message
    assert re.search(r"events\[0\] \(event_faulty\) raised at t = 0\.51 \(step 50\): RuntimeError: an event "
                     r"fault", r.message), r.message


@pytest.mark.parametrize("compiled", [True, False])
def test_a_diverging_run_is_never_a_success(compiled):
    """Explicit Euler far beyond its stability limit: the states overflow to inf, then NaN."""
    system = ns.LinearSystem(A=[[1, -5], [5, 1]], B=[[-1], [0]], C=[[1, 0]], law=ns.Sign())
    r = ns.simulate(system, [1.0, 0.0], (0.0, 2000.0), h=0.5, theta=0.0, compiled=compiled, throw=False)
    assert not r.success and r.status == "nonfinite" and r.n_steps < 4000
    assert np.all(np.isfinite(r.x))


def test_a_diverging_m2_run_is_never_a_success():
    A = np.array([[1.0, -5.0], [5.0, 1.0]])
    system = ns.LinearSystem(A, np.eye(2), np.eye(2), ns.Sign())
    for compiled in (None, False):
        r = ns.simulate(system, [1.0, 0.0], (0.0, 2000.0), h=0.5, theta=0.0, compiled=compiled, throw=False)
        assert r.status == "nonfinite" and not r.success, (compiled, r.status)
    # a destabilising relay (λ ∈ Sign(q + hλ) has several solutions): not the compiled loop's to decide
    assert r.extras["loop"] == "numpy"
    with pytest.raises(ns.ProblemError, match="neither a P-matrix nor monotone"):
        ns.simulate(system, [1.0, 0.0], (0.0, 2000.0), h=0.5, theta=0.0, compiled=True)


def test_a_function_changing_shape_mid_run_is_named_with_step_and_time():
    def f(t, x):
        return np.zeros(2) if t < 0.05 else np.zeros(3)

    system = ns.NonlinearSystem(f, [[0.0], [-1.0]], lambda t, x: np.array([x[1]]), ns.Sign())
    with pytest.raises(ns.ProblemError, match=r"^f returned shape \(3,\) at t = 0.05 \(step 4\), expected \(2,\)"):
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01)


# -- model functions returning tuples; the mode-operator cache --------------------------------------


def test_tuple_returning_model_functions_give_the_array_models_trajectory():
    """Tuples (no allocation in the loop), flat one-row Jacobians and arrays are read alike, in both loops."""
    p = [1.0, 0.1, 0.3]
    arrays = ns.NonlinearSystem(numba_models.f, [[0.0], [-1.0]], numba_models.g, ns.Sign(), args=p,
                                jac_f=numba_models.jac_f_array)
    tuples = ns.NonlinearSystem(numba_models.f_tuple, [[0.0], [-1.0]], numba_models.g_tuple, ns.Sign(), args=p,
                                jac_f=numba_models.jac_f_tuple, jac_g=numba_models.jac_g_flat)
    a = ns.simulate(arrays, [1.0, 0.0], (0.0, 6.0), h=1e-2)
    b = ns.simulate(tuples, [1.0, 0.0], (0.0, 6.0), h=1e-2)
    c = ns.simulate(tuples, [1.0, 0.0], (0.0, 6.0), h=1e-2, compiled=False)
    assert a.extras["loop"] == b.extras["loop"] == "compiled" and c.extras["loop"] == "numpy"
    assert (a.mode == MODE_INTERIOR).any(), "the run reaches the stuck phase"
    np.testing.assert_allclose(b.x, a.x, atol=1e-12)
    np.testing.assert_allclose(c.x, b.x, atol=1e-10)
    np.testing.assert_allclose(b.lam, a.lam, atol=1e-10)


def test_a_tuple_of_the_wrong_length_is_named_before_the_run():
    system = ns.NonlinearSystem(numba_models.f_tuple_long, [[0.0], [-1.0]], numba_models.g_tuple, ns.Sign(),
                                args=[1.0, 0.1, 0.3])
    with pytest.raises(ns.ProblemError, match=r"^f\b.*shape \(2,\)"):
        ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=1e-2, compiled=True)


def test_fill_reads_arrays_and_tuples_and_refuses_other_sizes():
    from nonsmooth.methods import lowlevel

    @numba.njit
    def into(value, out):
        return lowlevel.fill(value, out)

    out = np.empty((2, 2))
    assert into(((1.0, 2.0), (3.0, 4.0)), out) and out.tolist() == [[1, 2], [3, 4]]
    assert into(np.arange(4.0).reshape(2, 2), out) and out.tolist() == [[0, 1], [2, 3]]
    assert not into(((1.0, 2.0, 0.0), (3.0, 4.0, 0.0)), out)
    assert not into(np.zeros(4), out), "a flat array fills a single row or column only"
    row = np.empty((1, 3))
    assert into((1.0, 2.0, 3.0), row) and row.tolist() == [[1, 2, 3]]
    assert into(np.array([4.0, 5.0, 6.0]), row) and row.tolist() == [[4, 5, 6]]
    col = np.empty(3)
    assert not into((1.0, 2.0), col) and not into(np.zeros(4), col)
    assert into((1, 2.5, 3), col) and col.tolist() == [1, 2.5, 3]
    for value, target in ((((1.0, 2.0), (3.0, 4.0)), np.empty((2, 2))), ((1.0, 2.0, 3.0), np.empty((1, 3))),
                          (np.zeros(4), np.empty((2, 2))), ((1.0,), np.empty(2))):  # the Python twin agrees
        assert lowlevel.fill(value, target.copy()) == into(value, target.copy())


def test_the_cached_mode_operator_gives_the_modes_solution():
    """solve_box with the per-mode affine map, cached (constant M, bounds) or built per call, against numpy.

    The cache starts as garbage (NaN operators, keys that match no mode) so that a read of an unbuilt
    slot cannot pass unnoticed; many random q visit many modes of an m = 4 box VI. The reference is the
    mode's own equations solved by numpy: bound components at their bound, the interior ones from
    ``M_II z_I = −(q_I + M_IB z_B)``.
    """
    from nonsmooth.methods import kernels

    rng = np.random.default_rng(3)
    m = 4
    R = rng.standard_normal((m, m))
    M = R @ R.T + 0.5 * np.eye(m)  # monotone: a unique solution per q
    lb, ub = np.array([-1.0, 0.0, -np.inf, -2.0]), np.array([1.0, np.inf, 0.5, 2.0])

    def work():
        w = kernels.box_work(m)
        w.Z[:] = np.nan
        w.z0[:] = np.nan
        return w

    cached, per_call = work(), work()
    lam_c, lam_p = np.zeros(m), np.zeros(m)
    mode_c, mode_p = np.zeros(m, dtype=np.int8), np.zeros(m, dtype=np.int8)
    cnt_c, cnt_p = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    q = rng.standard_normal(m)
    for k in range(400):
        q = 0.9 * q + 0.6 * rng.standard_normal(m)  # correlated: the previous mode often holds
        before = mode_c.copy()
        held = cnt_c[2]
        sc = kernels.solve_box(M, q, lb, ub, lam_c, mode_c, k == 0, cnt_c, cached, True, kernels.problem_size(q, 1.0))
        sp = kernels.solve_box(M, q, lb, ub, lam_p, mode_p, k == 0, cnt_p, per_call, False,
                               kernels.problem_size(q, 1.0))
        assert sc[0] and sp[0]
        np.testing.assert_allclose(lam_c, lam_p, atol=1e-12)
        assert (mode_c == mode_p).all()
        if cnt_c[2] > held:  # the previous mode held: λ is that mode's solution
            inner = before == MODE_INTERIOR
            z = np.where(before == 1, ub, lb).astype(float)
            z[inner] = 0.0
            z[inner] = np.linalg.solve(M[np.ix_(inner, inner)], -(q[inner] + M[inner] @ z))
            np.testing.assert_allclose(lam_c, np.clip(z, lb, ub), atol=1e-12)
        w = M @ lam_c + q
        for i in range(m):  # and it is a solution: w ≥ 0 at lb, ≤ 0 at ub, = 0 inside
            if lb[i] + 1e-9 < lam_c[i] < ub[i] - 1e-9:
                assert abs(w[i]) < 1e-9
    assert cnt_c[2] == cnt_p[2] > 100, "the guess held as often, and often"
    assert (cached.key >= 0).sum() > 3, "several modes were cached"


def test_a_mode_whose_interior_block_is_singular_is_marked_and_never_taken_from_the_cache():
    """``M_II`` singular for the guessed mode: Lemke solves the step, and the slot remembers the mode as singular.

    ``M = [[1, 1], [1, 1]]`` (monotone) with both components interior: no mode operator exists. The cache
    starts as zeros, an operator that would "hold" with ``λ = 0`` (an interior mode checks only the box), so
    taking the unbuilt slot would give the wrong ``λ``; the second call finds the mark and goes to Lemke too.
    """
    from nonsmooth.methods import kernels

    M = np.array([[1.0, 1.0], [1.0, 1.0]])
    q = np.array([-0.5, -0.5])
    lb, ub = np.full(2, -1.0), np.full(2, 1.0)
    work = kernels.box_work(2)
    work.Z[:] = 0.0
    work.z0[:] = 0.0
    counters = np.zeros(4, dtype=np.int64)
    for call in (1, 2):
        lam = np.zeros(2)
        mode = np.full(2, MODE_INTERIOR, dtype=np.int8)
        solved, _, _ = kernels.solve_box(M, q, lb, ub, lam, mode, False, counters, work, True,
                                         kernels.problem_size(q, 1.0))
        assert solved and counters[2] == 0 and counters[3] == call, "the guess never held: Lemke both times"
        np.testing.assert_allclose(M @ lam + q, 0.0, atol=1e-12)  # interior: w = 0 (λ1 + λ2 = 0.5)
        code = kernels.mode_code(np.full(2, MODE_INTERIOR, dtype=np.int8))
        assert work.key[code % kernels.MODE_SLOTS] == -2 - code, "the slot marks the mode as singular"


def test_the_small_dense_solve_matches_lapack_by_cofactors_and_by_elimination():
    """kernels.solve_dense: the n = 2, 3 cofactor route, its fallback to elimination, and n = 4, against LAPACK.

    The matrices are built so that both sides of the cofactor route's guard occur (the guard's ratio
    computed here): well-conditioned ones, and rows made nearly dependent, which must go to
    elimination and still agree with LAPACK to their condition number. Singular and non-finite
    matrices are refused.
    """
    from nonsmooth.methods import kernels

    rng = np.random.default_rng(11)

    def ratio(A):
        return abs(np.linalg.det(A)) / np.prod(np.abs(A).max(axis=1))

    seen = {"cofactors": 0, "elimination": 0}
    for n in (2, 3, 4):
        for trial in range(200):
            A = rng.standard_normal((n, n))
            if trial % 2:  # a row nearly the sum of the others: det ≈ 0 relative to the rows
                A[-1] = A[:-1].sum(axis=0) + 10.0 ** rng.uniform(-9, -4) * rng.standard_normal(n)
            B = rng.standard_normal((n, 3))
            X = B.copy()
            assert kernels.solve_dense(A.copy(), X, n, 3)
            ref = np.linalg.solve(A, B)
            tol = 1e-13 * np.linalg.cond(A) * max(1.0, np.abs(ref).max())
            np.testing.assert_allclose(X, ref, rtol=0, atol=tol)
            if n < 4:
                seen["cofactors" if ratio(A) >= kernels.COFACTOR_MIN_RATIO else "elimination"] += 1
    assert min(seen.values()) > 50, seen
    for n in (2, 3, 4):
        singular = np.arange(1.0, n * n + 1).reshape(n, n)
        singular[-1] = singular[:-1].sum(axis=0)
        assert not kernels.solve_dense(singular, np.ones((n, 1)), n, 1)
        for value in (np.nan, np.inf):  # also where the determinant does not see it (times a zero cofactor)
            bad = np.eye(n)
            bad[0, 1] = value
            assert not kernels.solve_dense(bad, np.ones((n, 1)), n, 1)
        for scale in (1e200, 1e-110):  # det overflows / underflows: elimination, which solves it
            X = np.ones((n, 1))
            assert kernels.solve_dense(np.eye(n) * scale, X, n, 1)
            np.testing.assert_allclose(X, 1 / scale, rtol=1e-15)
    # a finite det, but a cofactor of the inverse overflows (1e160 · 1e160): not an inf in X, but
    # elimination's verdict (which refuses it: its pivots span more than 1e14)
    A = np.diag([1e160, 1e-20, 1e160])
    X, Y = np.ones((3, 1)), np.ones((3, 1))
    assert kernels.solve_dense(A.copy(), X, 3, 1) == kernels.gauss_solve_inplace(A.copy(), Y) is False


def test_borrowed_views_are_the_callers_arrays_without_an_owner():
    """lowlevel.borrowed: same data, shape and type, writes reach the caller, tuples are borrowed item by item."""
    from nonsmooth.methods import lowlevel

    @numba.njit
    def write_through(pair, scale):
        a, b = lowlevel.borrowed(pair)
        c = lowlevel.borrowed(scale)
        for i in range(a.shape[0]):
            a[i] = i * c[0]
        for i in range(b.shape[0]):
            for j in range(b.shape[1]):
                b[i, j] = a[i] + j
        return a.shape[0] + b.shape[0] * b.shape[1]

    a, b = np.zeros(4), np.zeros((4, 2))
    assert write_through((a, b), np.array([2.0])) == 12
    assert a.tolist() == [0, 2, 4, 6] and b[:, 1].tolist() == [1, 3, 5, 7]
    with pytest.raises(numba.TypingError):
        numba.njit(lambda v: lowlevel.borrowed(v))(1.0)  # arrays and tuples only


def test_the_same_model_objects_find_their_loop_without_hashing_sources_again(monkeypatch):
    """A second simulate of a model reuses its specialisation by object identity (no source files read)."""
    from nonsmooth.methods import compiled, timestepping

    system = ns.get_problem("drill").system
    first = timestepping.specialised_for(system, 1, (), n=3, max_newton=50)

    def no_reading(fn):
        raise AssertionError("the model's source was read again")

    monkeypatch.setattr(compiled, "_source_key", no_reading)
    assert timestepping.specialised_for(system, 1, (), n=3, max_newton=50) is first
    f_again = numba.njit(numba_models.f.py_func)  # a new function object: its source is read (and hashed)
    other = ns.NonlinearSystem(f_again, [[0.0], [-1.0]], numba_models.g,
                               ns.Relay(numba_models.lb, numba_models.ub), args=[1.0, 0.1, 0.3])
    with pytest.raises(AssertionError, match="source was read"):
        timestepping.specialised_for(other, 1, (), n=2, max_newton=50)


def test_a_newton_matrix_with_nearly_dependent_rows_takes_elimination_in_the_loop_as_in_numpy():
    """The compiled loop's 3×3 Newton solve when the cofactor route's guard refuses it (stack work arrays).

    The loop keeps its step's arrays in its stack frame and solves an ill-proportioned ``J`` by elimination
    on copies (kernels.gauss_by_copy); a copy not written back, or a wrong one, changes the trajectory. The
    guard's ratio is computed here from the model's Jacobian, so the test knows the route is taken.
    """
    from nonsmooth.methods import kernels

    K, friction, h = 1e5, 0.2, 0.1
    system = ns.NonlinearSystem(numba_models.f_skewed, [[0.0], [-1.0], [0.0]], numba_models.g_tuple,
                                ns.Relay(numba_models.lb, numba_models.ub),
                                jac_f=numba_models.jac_f_skewed, args=[K, 0.0, friction])
    x0 = np.array([0.0, 0.3, 1.0])
    J = np.eye(3) - h * np.array(numba_models.jac_f_skewed(0.0, x0, np.array([K, 0.0, friction])))
    assert abs(np.linalg.det(J)) / np.prod(np.abs(J).max(axis=1)) < kernels.COFACTOR_MIN_RATIO
    a = ns.simulate(system, x0, (0.0, 3.0), h=h)
    b = ns.simulate(system, x0, (0.0, 3.0), h=h, compiled=False)
    assert a.extras["loop"] == "compiled" and b.extras["loop"] == "numpy" and a.success and b.success
    assert np.abs(a.x[:, 0]).max() > 1e3, "x0 moves by K ∫ x1: the large entry of J is exercised"
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(a.lam[1:], b.lam[1:], rtol=0, atol=1e-9)
    assert a.mode[1, 0] != MODE_INTERIOR and a.mode[-1, 0] == MODE_INTERIOR, "slipping first, then stuck at x1 = 0"


def test_a_nonlinear_model_with_two_law_components_in_the_compiled_loop_as_in_numpy():
    """n = 4, m = 2, a nonlinear model: the m > 1 solve (previous mode, then Lemke) on the stack work arrays.

    Each pendulum sticks and slips on its own, so the modes change component by component and the
    previous mode's guess both holds and fails (then Lemke); the two loops agree step by step.
    """
    system = ns.NonlinearSystem(numba_models.f_coupled, [[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0], [0.0, -1.0]],
                                numba_models.g_velocities, ns.Relay(-0.3, 0.3), args=[0.5, 0.05])
    x0 = [1.2, 0.0, -0.4, 0.3]
    a = ns.simulate(system, x0, (0.0, 12.0), h=1e-2)
    b = ns.simulate(system, x0, (0.0, 12.0), h=1e-2, compiled=False)
    assert a.extras["loop"] == "compiled" and b.extras["loop"] == "numpy" and a.success and b.success
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.lam[1:], b.lam[1:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.mode[1:], b.mode[1:])
    stuck = a.mode[1:] == MODE_INTERIOR
    assert stuck.any(axis=0).all() and (~stuck).any(axis=0).all(), "each pendulum both sticks and slips"
    assert (stuck[:, 0] != stuck[:, 1]).any(), "one sticks while the other slips"
    assert a.extras["lemke_calls"] > 1 and a.extras["previous_mode_held"] > 100


def test_a_law_is_complementarity_by_its_kind():
    assert ns.Complementarity().is_complementarity
    assert ns.Stack((ns.Complementarity(), ns.Complementarity())).is_complementarity
    assert not ns.Stack((ns.Complementarity(), ns.Relay(0.0, 1.0))).is_complementarity
    assert not ns.Relay(0.0, np.inf).is_complementarity  # the same set, but not known as such by its kind
    assert not ns.Sign().is_complementarity


def test_an_lti_loop_for_its_dimensions_gives_the_dynamic_loops_trajectory_bit_for_bit(monkeypatch):
    """``m > 1`` LTI loops are compiled for their ``(n, m)`` up to ``STACK_WORK_MAX``, for any above.

    The dimensions as compile-time constants change no operation's order, so the trajectory (through Lemke
    and the cached modes) must be the dynamic loop's exactly; above the bound the dynamic loop is the one taken.
    """
    from nonsmooth.methods import compiled, timestepping

    from test_timestepping import _diode_bridge

    system, x0, t_span = _diode_bridge(), [10.0, 0.0], (0.0, 2e-3)
    fixed = timestepping.specialised_for(system, 4, n=2)
    g = fixed.loop.py_func.__globals__
    assert (g["N_FIXED"], g["M_FIXED"]) == (2, 4)
    a = ns.simulate(system, x0, t_span, h=1e-6, theta=0.5)
    assert a.extras["lemke_calls"] > 5 and a.extras["previous_mode_held"] > 1000
    monkeypatch.setattr(compiled, "STACK_WORK_MAX", 3)  # the bridge's m = 4 now above the bound
    dynamic = timestepping.specialised_for(system, 4, n=2)
    assert dynamic.loop is not fixed.loop
    assert (dynamic.loop.py_func.__globals__["N_FIXED"], dynamic.loop.py_func.__globals__["M_FIXED"]) == (0, 0)
    b = ns.simulate(_diode_bridge(), x0, t_span, h=1e-6, theta=0.5)  # a new object: its run prepared anew
    assert np.array_equal(a.x, b.x) and np.array_equal(a.lam, b.lam) and np.array_equal(a.mode, b.mode)


def test_a_reset_work_is_as_make_work_leaves_it():
    """``reset_work`` restores exactly what ``make_work`` (and ``box_work``) initialise: no drift between the two."""
    fresh = core.make_work(2, 4)
    used = core.make_work(2, 4)
    used.explicit[:] = 5.0
    used.box.key[:] = 3
    used.box.lcp_index[0] = 7
    core.reset_work(used)
    assert np.array_equal(used.explicit, fresh.explicit)
    assert np.array_equal(used.box.key, fresh.box.key)
    assert used.box.lcp_index[0] == fresh.box.lcp_index[0]


def test_pooled_work_arrays_carry_nothing_from_one_system_to_the_next(monkeypatch):
    """Two circuits of the same ``(n, m)`` alternated in one process give each its own trajectory bit for bit.

    The work arrays of a finished run go back to a pool (``timestepping._WORK_POOL``) and the next run of that
    loop and size takes them: their mode-operator cache is built from the first circuit's matrix, so a run that
    did not reset it would try the first one's operators on the second (each checked, a failed one followed by
    Lemke: other counts of Lemke calls, or another λ) — checked here too.
    """
    from nonsmooth.methods import timestepping

    from test_timestepping import _diode_bridge

    x0, t_span = [10.0, 0.0], (0.0, 1e-3)
    first, second = _diode_bridge(), _diode_bridge(Cap=2e-6)

    def run(system):
        return ns.simulate(system, x0, t_span, h=1e-6, theta=0.5, throw=False)

    timestepping._WORK_POOL.clear()
    alone = run(second)  # fresh work arrays
    run(first)
    after = run(second)  # the first circuit's work arrays, reset
    assert alone.success and after.success
    assert np.array_equal(alone.x, after.x) and np.array_equal(alone.lam, after.lam)
    assert after.extras["lemke_calls"] == alone.extras["lemke_calls"]
    monkeypatch.setattr(core, "reset_work", lambda work: None)
    timestepping._WORK_POOL.clear()
    run(first)  # fresh arrays: the first circuit's operators in them
    stale = run(second)  # the other circuit's operators: guesses that fail their check, Lemke instead
    assert stale.extras["lemke_calls"] != alone.extras["lemke_calls"] or not np.array_equal(alone.x, stale.x)


def test_the_scalar_lti_loop_needs_its_number_of_states():
    """The scalar LTI loop keeps its state in its stack frame, sized at compile time: no loop for any ``n``."""
    with pytest.raises(ValueError, match="scalar LTI loop is compiled for its number of states"):
        core.specialise("lti_scalar", {}, dims=(0, 0))
