"""Core contracts: validation, one-step results, laws, systems."""

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.backends.closed_form import scalar_solutions


def test_closed_form_projection_monotone():
    r = ns.solve_relay([[2.0]], [-4.0], -1.0, 1.0, backend="closed_form")
    assert r.success and r.z[0] == 1.0 and r.w[0] == -2.0


def test_closed_form_returns_all_solutions_of_nonmonotone_scalar():
    # w = -z + 0.5 on [-1, 1]: z = -1 (w = 1.5 >= 0), z = 0.5 (w = 0), z = 1 (w = -0.5 <= 0)
    assert scalar_solutions(-1.0, 0.5, -1.0, 1.0) == [-1.0, 0.5, 1.0]
    r = ns.solve_relay([[-1.0]], [0.5], -1.0, 1.0, backend="closed_form")
    assert len(r.solutions) == 3


def test_closed_form_infeasible_is_reported():
    r = ns.solve_lcp([[0.0]], [-1.0], backend="closed_form")  # w = -1 < 0 for every z >= 0
    assert not r.success and r.status is ns.Status.INFEASIBLE


def test_auto_records_its_choice():
    r = ns.solve_lcp([[1.0]], [-1.0])
    assert r.backend == "closed_form" and "m = 1" in r.extras["auto"]


@pytest.mark.parametrize("bad, match", [
    (dict(M=[[1.0, 2.0]], q=[1.0]), "square"),
    (dict(M=[[1.0]], q=[np.nan]), "q must not contain NaN"),
    (dict(M=[[1.0]], q=[1.0, 2.0]), "q must have length 1"),
])
def test_bad_input_names_the_parameter(bad, match):
    with pytest.raises(ns.ProblemError, match=match):
        ns.solve_relay(bad["M"], bad["q"], -1, 1)


def test_unknown_backend_and_option_are_errors():
    with pytest.raises(ns.ProblemError, match="unknown backend 'nope'"):
        ns.solve_lcp([[1.0]], [1.0], backend="nope")
    with pytest.raises(ns.ProblemError, match="has no option 'tolerance'"):
        ns.solve_lcp([[1.0]], [1.0], backend="closed_form", tolerance=1.0)


def test_relay_lb_gt_ub_rejected():
    with pytest.raises(ns.ProblemError, match="lb <= ub"):
        ns.Relay(1.0, -1.0)
    with pytest.raises(ns.ProblemError, match="lb_s <= lb_d"):
        ns.Stiction(dynamic=(-1, 1), static=(-0.5, 0.5))


def test_law_normal_forms():
    a = ns.Stack([ns.Sign(), ns.Complementarity(), ns.Stiction((-1, 1), (-2, 2))]).arrays(3)
    assert a.sign.tolist() == [-1, 1, -1]
    assert a.ub.tolist() == [1, np.inf, 1] and a.static_ub.tolist() == [1, np.inf, 2]
    assert not a.monotone and ns.Sign().arrays(2).monotone
    assert ns.Stiction((-1, 1), (-2, 2)).filippov() == ns.Relay(-1, 1)


def test_sat_regularization_of_sign():
    phi = ns.Sign().regularized(0.1)
    np.testing.assert_allclose(phi(np.array([-1.0, -0.05, 0.0, 0.05, 1.0])), [-1, -0.5, 0, 0.5, 1])
    drill = ns.Relay(-1.0, 5.0).regularized(1e-3)
    assert drill(np.array([1.0]))[0] == 5.0 and drill(np.array([-1.0]))[0] == -1.0


def test_time_dependent_relay_bounds():
    law = ns.Relay(lambda t: -1.0 if t < 1 else -2.0, lambda t: 3.0)
    assert law.is_time_dependent
    assert law.arrays(1, 0.5).lb[0] == -1.0 and law.arrays(1, 1.5).lb[0] == -2.0


def test_a_constant_laws_normal_form_is_built_once_and_copied(monkeypatch):
    """Constant bounds: validated and built once per (law, m), each call a writeable copy.

    (numba types a read-only array apart: a loop it reached would compile twice.) Time-dependent
    bounds are evaluated at each t.
    """
    built = []
    build = ns.Relay._arrays
    monkeypatch.setattr(ns.Relay, "_arrays", lambda self, *a: (built.append(a), build(self, *a))[1])
    law = ns.Relay(-1.0, (2.0, 3.5))
    a = law.arrays(2)
    a.lb[0] = 5.0  # the caller's copy
    b = ns.Relay(-1.0, (2.0, 3.5)).arrays(2, 7.0)  # an equal law: the same form
    assert len(built) == 1 and b.lb.tolist() == [-1.0, -1.0] and b.ub.tolist() == [2.0, 3.5] and b.monotone
    assert b.lb.flags.writeable and b.lb is not law.arrays(2).lb and b.sign.tolist() == [-1.0, -1.0]
    with pytest.raises(ns.ProblemError):  # a failing size check is not cached as a success
        law.arrays(3)
    timed = ns.Relay(lambda t: -1.0 - t, 1.0)
    assert timed.arrays(1, 2.0).lb[0] == -3.0 and timed.arrays(1, 0.0).lb[0] == -1.0 and len(built) == 4


def test_linear_system_shapes_checked():
    with pytest.raises(ns.ProblemError, match="C must have shape"):
        ns.LinearSystem(np.eye(3), np.ones((3, 1)), np.ones((2, 3)), ns.Sign())
    s = ns.LinearSystem(np.eye(3), [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], ns.Sign())
    assert (s.n, s.m) == (3, 1)


def test_compiled_residual_pass_equals_natural_residual():
    """Prepared's one-pass check computes exactly nonsmooth.natural_residual (and w)."""
    from nonsmooth.backends.base import _residual

    rng = np.random.default_rng(3)
    for m in (1, 3, 7):
        M = rng.normal(size=(m, m))
        q = rng.normal(size=m) * 10.0
        lb = np.where(rng.random(m) < 0.3, -np.inf, -rng.random(m))
        ub = np.where(rng.random(m) < 0.3, np.inf, rng.random(m))
        z = rng.normal(size=m)
        w = np.empty(m)
        assert _residual(M, q, lb, ub, z, w) == pytest.approx(ns.natural_residual(M, q, lb, ub, z), rel=1e-14)
        np.testing.assert_allclose(w, M @ z + q, rtol=1e-14)
        z[0] = np.nan
        assert _residual(M, q, lb, ub, z, w) == np.inf == ns.natural_residual(M, q, lb, ub, z)


def test_import_nonsmooth_stays_light():
    """``import nonsmooth`` loads neither numba nor scipy nor a solver package (they come with their first use)."""
    import subprocess
    import sys

    code = ("import sys, nonsmooth; heavy = [m for m in ('numba', 'scipy', 'osqp', 'qpsolvers') if m in sys.modules]; "
            "print(heavy); nonsmooth.simulate_batch; assert 'numba' in sys.modules")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
