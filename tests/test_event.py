"""The event-driven reference against exact piecewise solutions.

For an LTI relay (or stiction) system every arc is an affine flow, solved exactly
by a matrix exponential (augmented-matrix trick); on the surface ``Cx + e = 0`` the
equivalent control ``λ_eq = −C(Ax + a)/(CB)`` is affine in ``x``, so sliding is the
LTI flow ``x' = P(Ax + a)``, ``P = I − B C/(CB)``. The exact solution below finds
its event times by scanning the exact flow and root-finding on it (brentq at
machine precision), independently of the integrator under test.
"""

import numpy as np
import pytest
from scipy.optimize import brentq

import nonsmooth as ns
from nonsmooth.filippov import FilippovSystem
from nonsmooth.methods.event import simulate_event
from nonsmooth.results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER

# -- exact piecewise solution of LTI systems ---------------------------------------------

def expm(M):
    """Matrix exponential by scaling and squaring of a 24-term Taylor series (numpy only).

    For these 2×2–4×4 matrices it agrees with :func:`scipy.linalg.expm` to rounding
    (checked below) and avoids LAPACK calls, which are slow on a busy machine.
    """
    nrm = float(np.max(np.sum(np.abs(M), axis=1)))
    sq = max(0, int(np.ceil(np.log2(nrm))) + 1) if nrm > 0 else 0
    X = M / 2.0 ** sq
    E = term = np.eye(M.shape[0])
    for k in range(1, 25):
        term = term @ X / k
        E = E + term
    for _ in range(sq):
        E = E @ E
    return E


def test_expm_agrees_with_scipy():
    from scipy.linalg import expm as scipy_expm

    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 30.0):
        M = rng.standard_normal((4, 4)) * scale / 4 - np.eye(4) * scale / 8
        assert np.max(np.abs(expm(M) - scipy_expm(M))) <= 1e-12 * max(1.0, np.max(np.abs(scipy_expm(M))))


def affine_flow(M, c):
    """``φ(s, x)``: the exact flow of ``x' = Mx + c`` (expm of the augmented matrix)."""
    n = M.shape[0]
    Z = np.zeros((n + 1, n + 1))
    Z[:n, :n], Z[:n, n] = M, c

    def phi(s, x):
        E = expm(Z * s)
        return E[:n, :n] @ x + E[:n, n]

    return phi


def exact_piecewise(A, a, B, C, e, bounds, x0, t1, ds=2e-3):
    """Arcs ``(t_start, t_end, mode, x_start)``, events ``(t, kind)`` and ``sol(t)``.

    ``x' = Ax + a + Bλ``, ``y = Cx + e``, ``λ`` = ub (y > 0), lb (y < 0), in the static
    interval at y = 0 (``bounds = (lb, ub, lb_s, ub_s)``); requires ``CB < 0``.
    Event times: first sign change of the event function on a grid of step ``ds``
    of the exact flow, then brentq to machine precision.
    """
    lb, ub, lbs, ubs = bounds
    B, C = np.asarray(B, float).reshape(-1), np.asarray(C, float).reshape(-1)
    b = float(C @ B)
    assert b < 0
    n = A.shape[0]
    P = np.eye(n) - np.outer(B, C) / b
    flows = {1: (A, a + B * ub), -1: (A, a + B * lb), 0: (P @ A, P @ a)}
    slope = lambda x: float(C @ (A @ x + a))  # noqa: E731
    events_of = {1: [(lambda x: C @ x + e, -1)], -1: [(lambda x: C @ x + e, +1)],
                 0: [(lambda x: slope(x) + b * ubs, +1), (lambda x: slope(x) + b * lbs, -1)]}

    def classify(x):
        lam = -slope(x) / b
        return 1 if lam > ubs else (-1 if lam < lbs else 0)

    y0 = C @ x0 + e
    mode = classify(x0) if y0 == 0 else (1 if y0 > 0 else -1)
    t, x = 0.0, np.array(x0, float)
    arcs, events = [], []
    while t < t1:
        phi = affine_flow(*flows[mode])
        step_c, step_M = phi(ds, np.zeros(n)), expm(flows[mode][0] * ds)
        evs = events_of[mode]
        s, xs, k = 0.0, x.copy(), 0
        old = [float(f(xs)) for f, _ in evs]
        hit = None
        while t + s < t1:
            k += 1
            s_new = min(k * ds, t1 - t)
            xn = step_M @ xs + step_c if s_new == k * ds else phi(s_new, x)
            new = [float(f(xn)) for f, _ in evs]
            cands = [(brentq(lambda u: float(f(phi(u, x))), s, s_new, xtol=1e-15, rtol=1e-15), j)
                     for j, (f, d) in enumerate(evs)
                     if (d > 0 and old[j] < 0 <= new[j]) or (d < 0 and old[j] > 0 >= new[j])]
            if cands:
                hit = min(cands)
                break
            s, xs, old = s_new, xn, new
        if hit is None:
            arcs.append((t, t1, mode, x.copy()))
            break
        r, j = hit
        arcs.append((t, t + r, mode, x.copy()))
        x, t = phi(r, x), t + r
        if mode == 0:
            new_mode, kind = (1 if j == 0 else -1), "sliding_exit"
        else:
            new_mode = classify(x)
            kind = "sliding_onset" if new_mode == 0 else ("crossing" if new_mode == -mode else "grazing")
        events.append((t, kind))
        mode = new_mode

    return arcs, events, ExactSolution(arcs, flows)


class ExactSolution:
    """``sol(t)`` of the exact piecewise solution; ``sol.on_grid(k, t1)`` at ``linspace(0, t1, k)``."""

    def __init__(self, arcs, flows):
        self.arcs, self.flows = arcs, flows

    def __call__(self, tt):
        for ta, tb, md, xa in self.arcs:
            if ta <= tt <= tb:
                return affine_flow(*self.flows[md])(tt - ta, xa)
        raise ValueError(tt)

    def on_grid(self, k, t1):
        """Stepping each arc's exact flow by one ``expm`` of the grid spacing (few expm calls)."""
        grid = np.linspace(0.0, t1, k)
        d = grid[1] - grid[0]
        out = np.empty((k, self.arcs[0][3].size))
        for ta, tb, md, xa in self.arcs:
            idx = np.flatnonzero((grid >= ta) & (grid <= tb))
            if idx.size == 0:
                continue
            phi = affine_flow(*self.flows[md])
            x = phi(grid[idx[0]] - ta, xa)
            step_c, step_M = phi(d, np.zeros(xa.size)), expm(self.flows[md][0] * d)
            for i in idx:
                out[i] = x
                x = step_M @ x + step_c
        return grid, out


def max_error(res, sol, t1, k=801):
    """Max over a uniform grid of the dense output's error, and the error at t1."""
    grid, exact = sol.on_grid(k, t1)
    return float(np.max(np.abs(res.extras["dense"](grid) - exact))), float(np.max(np.abs(res.x[-1] - exact[-1])))


def check_against_exact(A, a, B, C, e, law, bounds, x0, t1, *, rtol=1e-12, tol=1e-10):
    arcs, events, sol = exact_piecewise(A, a, B, C, e, bounds, x0, t1)
    sys = ns.LinearSystem(A, np.reshape(B, (-1, 1)), np.reshape(C, (1, -1)), law, a=a, e=[e])
    res = ns.simulate(sys, x0, (0.0, t1), method="event", rtol=rtol, atol=rtol * 1e-2)
    assert res.success and res.method == "event"
    assert [ev.kind for ev in res.events] == [kd for _, kd in events]
    t_err = np.max(np.abs([ev.t - te for ev, (te, _) in zip(res.events, events)])) if events else 0.0
    x_err, end_err = max_error(res, sol, t1)
    assert t_err < tol and x_err < tol and end_err < tol, (t_err, x_err, end_err)
    return res, events, sol


# -- the relay feedback system of Piiroinen & Kuznetsov (eq. 32) ----------------------------

def relay_feedback_matrices(omega=25.0, xi=0.05, sigma=1.0):
    A = np.array([[-(2 * xi * omega + 1), 1, 0], [-(2 * xi * omega + omega ** 2), 0, 1], [-omega ** 2, 0, 0]])
    b = np.array([1.0, -2 * sigma, 1.0])
    return A, -b, np.array([1.0, 0.0, 0.0])  # x' = Ax − b sgn(x1): B = −b, λ ∈ Sign(x1)


def test_relay_feedback_starts_sliding_and_matches_exact_solution():
    A, B, C = relay_feedback_matrices()
    x0 = np.array([0.0, -0.001, -0.02])  # on the surface, λ_eq = x2 ∈ (−1, 1): sliding from t0
    res, events, sol = check_against_exact(A, np.zeros(3), B, C, 0.0, ns.Sign(), (-1, 1, -1, 1), x0, 10.0)
    assert len(events) == 34 and res.mode[0, 0] == MODE_INTERIOR
    # the multiplier on sliding arcs is the equivalent control λ_eq = −CAx/(CB)
    grid, exact = sol.on_grid(801, 10.0)
    dense = res.extras["dense"]
    on = dense.mode(grid) == MODE_INTERIOR
    assert 200 < on.sum() < 700
    assert np.max(np.abs(dense.lam(grid[on]) - (-(exact[on] @ (C @ A)) / (C @ B)))) < 1e-9
    sliding = res.mode[:, 0] == MODE_INTERIOR
    # the surface is held: y stays at rounding level during sliding
    assert np.max(np.abs(res.y[sliding, 0])) < 1e-12


def test_crossing_then_sliding_onset_and_exit():
    A = np.array([[-0.1, 1.0], [-1.0, -0.1]])
    res, events, _ = check_against_exact(A, np.array([0.0, 0.3]), np.array([-0.2, 0.0]), np.array([1.0, 0.0]), 0.0,
                                         ns.Sign(), (-1, 1, -1, 1), np.array([1.0, 1.0]), 30.0)
    assert [k for _, k in events] == ["crossing", "sliding_onset", "sliding_exit"]
    # event times appear twice in the saved points (end of one arc, start of the next)
    onset = res.events[1].t
    at = np.flatnonzero(res.t == onset)
    assert at.size == 2 and res.mode[at[0], 0] == MODE_LOWER and res.mode[at[1], 0] == MODE_INTERIOR


def test_two_crossings_then_sliding_without_affine_term():
    A = np.array([[-0.1, 1.0], [-1.0, -0.1]])
    _, events, _ = check_against_exact(A, np.zeros(2), np.array([-0.2, 0.0]), np.array([1.0, 0.0]), 0.0,
                                       ns.Sign(), (-1, 1, -1, 1), np.array([1.0, 1.0]), 30.0)
    assert [k for _, k in events] == ["crossing", "crossing", "sliding_onset"]


# -- GLY stiction: stick while the holding force is in the static interval ---------------------

STICK_SLIP = dict(  # p' = v, v' = k(u − p) − c v − λ, u' = w (a spring dragged at speed w); y = v
    A=np.array([[0.0, 1.0, 0.0], [-1.0, -0.05, 1.0], [0.0, 0.0, 0.0]]), a=np.array([0.0, 0.0, 0.3]),
    B=np.array([0.0, -1.0, 0.0]), C=np.array([0.0, 1.0, 0.0]),
)


@pytest.mark.parametrize("x0, first", [([0.0, 0.0, 0.0], "sliding_exit"), ([0.3, 0.5, 0.0], "sliding_onset")],
                         ids=["start-stuck", "start-moving"])
def test_stick_slip_matches_exact_solution(x0, first):
    law = ns.Stiction(dynamic=(-0.5, 0.5), static=(-1.0, 1.0))
    res, events, _ = check_against_exact(STICK_SLIP["A"], STICK_SLIP["a"], STICK_SLIP["B"], STICK_SLIP["C"], 0.0,
                                         law, (-0.5, 0.5, -1.0, 1.0), np.array(x0), 30.0)
    assert len(events) == 8 and events[0][1] == first
    # slip happens when the holding force reaches the static bound (not the dynamic one)
    for ev in res.events:
        if ev.kind == "sliding_exit":
            p, v, u = ev.x
            assert abs(v) < 1e-12 and abs((u - p) - 1.0) < 1e-9
    # while slipping, λ is the dynamic value
    slipping = res.mode[:, 0] == MODE_UPPER
    assert np.all(res.lam[slipping, 0] == 0.5)


def test_stiction_differs_from_its_filippov_reduction():
    law = ns.Stiction(dynamic=(-0.5, 0.5), static=(-1.0, 1.0))
    sys = ns.LinearSystem(STICK_SLIP["A"], STICK_SLIP["B"].reshape(3, 1), STICK_SLIP["C"].reshape(1, 3), law,
                          a=STICK_SLIP["a"])
    gly = simulate_event(sys, np.zeros(3), (0, 10), rtol=1e-10, atol=1e-12)
    fil = simulate_event(sys.with_law(law.filippov()), np.zeros(3), (0, 10), rtol=1e-10, atol=1e-12)
    # Filippov (Relay(-0.5, 0.5)) slips when the spring force reaches 0.5; GLY when it reaches 1
    assert fil.events[0].t < gly.events[0].t - 1.0


# -- time dependence -------------------------------------------------------------------------

def test_law_jump_at_unknown_time_is_found_and_the_stuck_body_slips():
    tau = 2.345
    A, B, C = np.array([[0.0, 1.0], [-1.0, -0.05]]), np.array([0.0, -1.0]), np.array([0.0, 1.0])
    law = ns.Relay(lambda t: -1.0 if t < tau else -0.2, lambda t: 1.0 if t < tau else 0.2)
    x0 = np.array([-0.5, 0.0])  # stuck: holding force 0.5 in [-1, 1]; after τ only 0.2 is available
    res = simulate_event(ns.LinearSystem(A, B.reshape(2, 1), C.reshape(1, 2), law), x0, (0.0, 10.0),
                         rtol=1e-12, atol=1e-14)
    (found,) = res.extras["breakpoints"]
    assert abs(found - tau) < 1e-14
    assert res.events[0].kind == "sliding_exit" and abs(res.events[0].t - tau) < 1e-14
    # exact: stuck until τ, then the relay with bounds ±0.2 from the same state
    _, events, sol = exact_piecewise(A, np.zeros(2), B, C, 0.0, (-0.2, 0.2, -0.2, 0.2), x0, 10.0 - tau)
    grid, exact = sol.on_grid(400, 10.0 - tau)
    x_err = np.max(np.abs(res.extras["dense"](tau + grid) - exact))
    assert np.max(np.abs(res.extras["dense"](np.linspace(0, 2.3, 20)) - x0)) < 1e-13
    assert x_err < 1e-10
    assert [ev.kind for ev in res.events[1:]] == [k for _, k in events]


def test_time_dependent_f_matches_the_augmented_lti_system():
    # x' = A x + B λ + d sin(ω t) as a NonlinearSystem; exact: the LTI system augmented by
    # (s, c)' = (ω c, −ω s), s(0) = 0, c(0) = 1, which generates sin and cos.
    w, d = 1.3, np.array([0.0, 0.8])
    A, B, C = np.array([[0.0, 1.0], [-1.0, -0.1]]), np.array([0.0, -1.0]), np.array([0.0, 1.0])
    law = ns.Stiction(dynamic=(-0.3, 0.3), static=(-0.5, 0.5))
    nl = ns.NonlinearSystem(f=lambda t, x: A @ x + d * np.sin(w * t), G=B.reshape(2, 1), g=lambda t, x: C @ x, law=law)
    Aa = np.zeros((4, 4))
    Aa[:2, :2], Aa[:2, 2], Aa[2, 3], Aa[3, 2] = A, d, w, -w
    Ba, Ca = np.r_[B, 0.0, 0.0], np.r_[C, 0.0, 0.0]
    T = 15.0
    _, events, sol = exact_piecewise(Aa, np.zeros(4), Ba, Ca, 0.0, (-0.3, 0.3, -0.5, 0.5),
                                     np.array([0.2, 0.0, 0.0, 1.0]), T)
    res = simulate_event(nl, [0.2, 0.0], (0.0, T), rtol=1e-12, atol=1e-14)
    assert [ev.kind for ev in res.events] == [k for _, k in events] and len(events) >= 4
    assert np.max(np.abs([ev.t - te for ev, (te, _) in zip(res.events, events)])) < 1e-8
    grid, exact = sol.on_grid(300, T)
    assert np.max(np.abs(res.extras["dense"](grid) - exact[:, :2])) < 1e-8


def test_breakpoints_restart_the_arcs_at_jumps_of_f():
    tau = 1.7  # f has a step input at τ; with breakpoints the arcs restart exactly there
    A, B, C = np.array([[0.0, 1.0], [-1.0, -0.1]]), np.array([0.0, -1.0]), np.array([0.0, 1.0])
    u = lambda t: np.array([0.0, 0.0 if t < tau else 2.0])  # noqa: E731
    nl = ns.NonlinearSystem(f=lambda t, x: A @ x + u(t), G=B.reshape(2, 1), g=lambda t, x: C @ x, law=ns.Sign())
    res = simulate_event(nl, [1.0, 0.0], (0.0, 8.0), rtol=1e-12, atol=1e-14, breakpoints=[tau])
    _, _, sol1 = exact_piecewise(A, np.zeros(2), B, C, 0.0, (-1, 1, -1, 1), np.array([1.0, 0.0]), tau)
    x_tau = sol1(tau)
    _, _, sol2 = exact_piecewise(A, np.array([0.0, 2.0]), B, C, 0.0, (-1, 1, -1, 1), x_tau, 8.0 - tau)
    assert np.max(np.abs(res.extras["dense"](tau) - x_tau)) < 1e-10
    assert np.max(np.abs(res.x[-1] - sol2(8.0 - tau))) < 1e-10


# -- the plain Filippov form -------------------------------------------------------------------

@pytest.mark.parametrize("with_gradient", [True, False], ids=["dH", "finite-differences"])
def test_filippov_form_matches_the_lure_form(with_gradient):
    A = np.array([[-0.1, 1.0], [-1.0, -0.1]])
    a, B, C = np.array([0.0, 0.3]), np.array([-0.2, 0.0]), np.array([1.0, 0.0])
    sysf = FilippovSystem(F1=lambda t, x: A @ x + a + B, F2=lambda t, x: A @ x + a - B, H=lambda t, x: C @ x,
                          dH=(lambda t, x: C) if with_gradient else None)
    _, events, sol = exact_piecewise(A, a, B, C, 0.0, (-1, 1, -1, 1), np.array([1.0, 1.0]), 30.0)
    res = ns.simulate(sysf, [1.0, 1.0], (0.0, 30.0), method="event", rtol=1e-12, atol=1e-14)
    assert [ev.kind for ev in res.events] == [k for _, k in events]
    tol = 1e-10 if with_gradient else 1e-8
    assert np.max(np.abs([ev.t - te for ev, (te, _) in zip(res.events, events)])) < tol
    assert max_error(res, sol, 30.0, k=300)[0] < tol
    # λ in [0, 1] is Filippov's weight of F1; on the sliding arc it equals (1 + λ_Sign)/2
    on = res.mode[:, 0] == MODE_INTERIOR
    lam_sign = np.array([-(C @ (A @ x + a)) / (C @ B) for x in res.x[on]])
    assert np.max(np.abs(res.lam[on, 0] - (1 + lam_sign) / 2)) < tol


# -- tangency, repelling surfaces, Zeno ----------------------------------------------------------

def test_grazing_arc_stays_on_its_side():
    # x1' = x2 − 0.5 λ, x2' = 1, λ ∈ Sign(x1): from (0.5, −0.5), x1 = (1 − t)²/2 touches 0 at t = 1
    sys = ns.LinearSystem(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[-0.5], [0.0]]), np.array([[1.0, 0.0]]),
                          ns.Sign(), a=np.array([0.0, 1.0]))
    res = simulate_event(sys, [0.5, -0.5], (0.0, 2.0), rtol=1e-12, atol=1e-14)
    exact = lambda t: np.array([(1 - t) ** 2 / 2, -0.5 + t])  # noqa: E731
    assert "crossing" not in [ev.kind for ev in res.events]
    assert max(np.max(np.abs(res.extras["dense"](s) - exact(s))) for s in np.linspace(0, 2, 101)) < 1e-9


def test_start_on_the_surface_where_both_fields_push_up():
    # y' = x2 − λ with x2 = 3 > 1: both sides point up, the solution leaves into y > 0 at once
    sys = ns.LinearSystem(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[-1.0], [0.0]]), np.array([[1.0, 0.0]]),
                          ns.Sign())
    res = simulate_event(sys, [0.0, 3.0], (0.0, 1.0), rtol=1e-12, atol=1e-14)
    assert res.mode[0, 0] == MODE_UPPER and res.events == ()
    assert np.allclose(res.x[-1], [2.0, 3.0], atol=1e-12)


def test_repelling_surface_stops_with_a_clear_status():
    sys = ns.LinearSystem(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), ns.Sign())  # x' = sign(x)
    with pytest.raises(ns.SolverError, match="repelling"):
        simulate_event(sys, [0.0], (0.0, 1.0), rtol=1e-10, atol=1e-12)
    res = simulate_event(sys, [0.0], (0.0, 1.0), rtol=1e-10, atol=1e-12, throw=False)
    assert not res.success and res.status == "repelling" and "not unique" in res.message
    # off the surface the solution is unique and leaves it
    res = simulate_event(sys, [-0.1], (0.0, 1.0), rtol=1e-10, atol=1e-12)
    assert res.success and abs(res.x[-1, 0] + 1.1) < 1e-10


def test_zeno_accumulation_is_detected():
    # x'' = −sign(x) − κ x'/√(x'² + 2|x|): homogeneous, so the return map is v → r v and the
    # crossing times accumulate at a finite time
    kappa = 0.5
    damp = lambda x: kappa * x[1] / np.sqrt(x[1] ** 2 + 2 * abs(x[0]))  # noqa: E731
    sysf = FilippovSystem(lambda t, x: np.array([x[1], -1.0 - damp(x)]), lambda t, x: np.array([x[1], 1.0 - damp(x)]),
                          lambda t, x: x[0], lambda t, x: np.array([1.0, 0.0]))
    res = simulate_event(sysf, [0.5, 0.0], (0.0, 20.0), rtol=1e-10, atol=1e-12, throw=False)
    assert res.status == "zeno" and not res.success and "accumulate" in res.message
    assert all(ev.kind == "crossing" for ev in res.events)
    gaps = np.diff([ev.t for ev in res.events])
    assert np.all(gaps[1:] < gaps[:-1])  # geometrically shrinking
    assert res.t[-1] < 7.0 and len(res.events) < 200
    with pytest.raises(ns.SolverError, match="zeno"):
        simulate_event(sysf, [0.5, 0.0], (0.0, 20.0), rtol=1e-10, atol=1e-12, max_events=10)


# -- output and options ------------------------------------------------------------------------

def test_t_eval_samples_the_dense_output():
    A, B, C = relay_feedback_matrices()
    sys = ns.LinearSystem(A, B.reshape(3, 1), C.reshape(1, 3), ns.Sign())
    x0 = [0.0, -0.001, -0.02]
    full = simulate_event(sys, x0, (0.0, 4.0), rtol=1e-10, atol=1e-12)
    t_eval = np.linspace(0.0, 4.0, 41)
    res = simulate_event(sys, x0, (0.0, 4.0), rtol=1e-10, atol=1e-12, t_eval=t_eval)
    dense = full.extras["dense"]
    assert np.array_equal(res.t, t_eval) and res.x.shape == (41, 3)
    assert np.max(np.abs(res.x - dense(t_eval))) < 1e-12
    assert np.array_equal(res.mode[:, 0], dense.mode(t_eval))
    assert np.max(np.abs(res.lam[:, 0] - dense.lam(t_eval))) < 1e-12
    assert res.lam.shape == (41, 1) and res.y.shape == (41, 1) and res.residual.shape == (41,)


def test_radau_arcs_agree_at_their_tolerance():
    A, B, C = relay_feedback_matrices()
    sys = ns.LinearSystem(A, B.reshape(3, 1), C.reshape(1, 3), ns.Sign())
    x0 = [0.0, -0.001, -0.02]
    ref = simulate_event(sys, x0, (0.0, 4.0), rtol=1e-12, atol=1e-14)
    rad = simulate_event(sys, x0, (0.0, 4.0), rtol=1e-9, atol=1e-11, integrator="Radau")
    assert [e.kind for e in rad.events] == [e.kind for e in ref.events]
    assert np.max(np.abs(rad.x[-1] - ref.x[-1])) < 1e-6


@pytest.mark.parametrize("options, match", [
    (dict(atol=1e-12), "needs rtol and atol"),
    (dict(rtol=1e-10), "needs rtol and atol"),
    (dict(rtol=-1.0, atol=1e-12), "rtol must be a positive"),
    (dict(rtol=1e-16, atol=1e-12), "at least 100"),
    (dict(rtol=1e-10, atol=[1e-12]), "atol must have length 2"),
    (dict(rtol=1e-10, atol=1e-12, integrator="euler"), "integrator must be one of"),
    (dict(rtol=1e-10, atol=1e-12, drift_rate=-1), "drift_rate"),
    (dict(rtol=1e-10, atol=1e-12, t_eval=[0.5, 0.2]), "t_eval must be sorted"),
    (dict(rtol=1e-10, atol=""), "atol must be a positive number or an"),  # these two found by fuzzing
    (dict(rtol=1e-10, atol=1e-12, max_step="x"), "max_step must be a positive number"),
])
def test_bad_options_are_problem_errors(options, match):
    sys = ns.LinearSystem(np.zeros((2, 2)), np.array([[-1.0], [0.0]]), np.array([[1.0, 0.0]]), ns.Sign())
    with pytest.raises(ns.ProblemError, match=match):
        ns.simulate(sys, [1.0, 0.0], (0.0, 1.0), method="event", **options)


@pytest.mark.parametrize("make, match", [
    (lambda: ns.LinearSystem(np.zeros((2, 2)), np.eye(2), np.eye(2), ns.Sign()), "m = 2"),
    (lambda: ns.LinearSystem(np.zeros((1, 1)), -np.ones((1, 1)), np.ones((1, 1)), ns.Sign(), D=[[1.0]]), "D = 0"),
    (lambda: ns.LinearSystem(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), ns.Complementarity()),
     "complementarity"),
])
def test_unsupported_systems_are_rejected_clearly(make, match):
    sys = make()
    with pytest.raises(ns.ProblemError, match=match):
        simulate_event(sys, np.ones(sys.n), (0.0, 1.0), rtol=1e-8, atol=1e-10)
