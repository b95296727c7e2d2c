"""Aizerman–Pyatnitskiy solutions: the law replaced by a single-valued regularization.

The set-valued law ``λ ∈ Φ(y)`` is replaced by the Lipschitz function
``λ = φ_ε(y)`` of :meth:`nonsmooth.Law.regularized` (``sat_ε`` for ``Sign``),
giving the ordinary differential equation

    x' = f(t, x) + G(t, x) φ_ε(g(t, x), t)

integrated with a stiff scipy solver (the regularized system has Lipschitz
constant ``O(1/ε)``). Aizerman–Pyatnitskiy solutions are the limits as ``ε → 0``.
Like Filippov's, they see the law only off ``y = 0``: a Stiction law is
regularized as its dynamic relay.

What the result reports is what the regularized solution satisfies, judged by the
set-valued law (not by ``φ_ε``, which it satisfies exactly by construction):

* ``mode`` from where ``λ`` lies in the law's set: at its lower bound
  (:data:`~nonsmooth.results.MODE_LOWER`; for a complementarity law ``λ = 0``), at
  its upper bound (``MODE_UPPER``; a relay with ``y ≥ ε``), inside
  (``MODE_INTERIOR``: the boundary layer ``|y| < ε`` of a relay, contact with
  penetration ``y < 0`` for complementarity);
* ``residual``: the natural residual of the law at the computed ``(y, λ)``,
  ``max_j |λ_j − Π_[lb_j, ub_j](λ_j − s_j y_j)|`` in the law's normal form (sign
  ``s``; :mod:`nonsmooth.laws`), zero exactly when ``λ ∈ Φ(y)``. It is ``|y| < ε``
  in a relay's boundary layer and the penetration ``|y| = ε λ`` of a contact: the
  ``O(ε)`` by which the regularized solution misses the inclusion.
"""

from __future__ import annotations

import time

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..events import EventLog, evaluate, normalise_events
from ..results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER, RunStatus, SimulationResult

STIFF_METHODS = ("Radau", "BDF", "LSODA")


class TimeFirst:
    """scipy's ``OdeSolution`` returning time-first ``(k, n)`` arrays (the ``extras["dense"]`` contract)."""

    def __init__(self, ode_solution):
        self.ode_solution = ode_solution
        self.t_min, self.t_max = float(ode_solution.t_min), float(ode_solution.t_max)

    def __call__(self, t):
        return np.asarray(self.ode_solution(np.asarray(t, dtype=float))).T


def _ivp_event(spec, args):
    """An :class:`~nonsmooth.events.EventSpec` as solve_ivp's event function (checked values, same attributes)."""
    def fn(t, x):
        return evaluate(spec, t, x, args)

    fn.terminal = spec.terminal if spec.terminal > 0 else False
    fn.direction = spec.direction
    return fn


def law_mode_and_residual(system, m: int, t: np.ndarray, y: np.ndarray, lam: np.ndarray):
    """``mode`` (N, m) and natural residual (N,) of the set-valued law at the computed ``(y, λ)``.

    See the module docstring. The bounds are the law's dynamic ones (what the
    regularization approximates), evaluated at each ``t`` when they depend on time.
    """
    law = system.law
    if getattr(law, "is_time_dependent", False):
        rows = [system.law_arrays(m, float(ti)) for ti in t]
        lb = np.array([r.lb for r in rows]).reshape(len(t), m)
        ub = np.array([r.ub for r in rows]).reshape(len(t), m)
        sign = rows[0].sign if rows else np.ones(m)
    else:
        arr = system.law_arrays(m, float(t[0]) if len(t) else 0.0)
        lb, ub, sign = arr.lb[None, :], arr.ub[None, :], arr.sign
    scale = lambda b: 4.0 * np.finfo(float).eps * np.maximum(1.0, np.abs(np.where(np.isfinite(b), b, 0.0)))  # noqa: E731
    mode = np.where(lam <= lb + scale(lb), MODE_LOWER, np.where(lam >= ub - scale(ub), MODE_UPPER, MODE_INTERIOR))
    residual = np.abs(lam - np.clip(lam - sign * y, lb, ub))
    return mode.astype(np.int8), residual.max(axis=1, initial=0.0)


def simulate_regularized(system, x0, t_span, *, eps: float, rtol: float, atol: float, solver: str = "Radau",
                         t_eval=None, max_step: float = np.inf, events=None) -> SimulationResult:
    """Integrate the ``ε``-regularized system.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem (``D = 0``)
    eps : float
        Regularization width (required).
    rtol, atol : float
        Tolerances of the scipy integrator (required: no silent defaults).
    solver : {"Radau", "BDF", "LSODA"}
        A stiff ``scipy.integrate.solve_ivp`` method.
    t_eval : array_like, optional
        Output times (sorted, inside ``t_span``; default: the integrator's own steps).
    max_step : float
        Passed to ``solve_ivp``.
    events : callable or sequence of callables, optional
        User events (:mod:`nonsmooth.events`), handed to ``solve_ivp(events=...)``:
        located on the integrator's dense output. A terminal one ends the run at
        its time with status ``"terminated"`` (a success) and a message naming it.

    Returns
    -------
    SimulationResult
        ``mode`` and ``residual`` judged by the set-valued law (module docstring);
        ``t_events``/``x_events`` the user events; ``extras["dense"]`` scipy's dense
        output, time-first (what ``res.sol(t)`` evaluates); ``extras`` also has
        ``eps``, ``nfev``, ``njev``, ``nlu``.
    """
    from scipy.integrate import solve_ivp

    from . import check_t_eval

    eps, rtol, atol = positive(eps, "eps"), positive(rtol, "rtol"), positive(atol, "atol")
    if solver not in STIFF_METHODS:
        raise ProblemError(f"solver must be one of {STIFF_METHODS} (the regularized system is stiff), got {solver!r}")
    if not hasattr(system, "dimensions"):
        raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
    n, m = system.dimensions(x0)
    if np.any(system.D_matrix(m) != 0):
        raise ProblemError("the regularized method needs D = 0 (y must not depend on λ)")
    t_eval = check_t_eval(t_eval, t_span)
    max_step = positive(max_step, "max_step") if np.isfinite(max_step) else np.inf
    specs = normalise_events(events)
    args = getattr(system, "args", None)
    phi = system.law.regularized(eps)

    def rhs(t, x):
        y = np.atleast_1d(system.g_at(t, x))
        return system.f_at(t, x) + system.G_at(t, x) @ phi(y, t, args)

    wall = time.perf_counter()
    sol = solve_ivp(rhs, t_span, x0, method=solver, rtol=rtol, atol=atol, t_eval=t_eval, max_step=max_step,
                    dense_output=True, events=[_ivp_event(s, args) for s in specs] or None)
    wall = time.perf_counter() - wall
    x = sol.y.T
    N = sol.t.size
    y = np.array([np.atleast_1d(system.g_at(t, xi)) for t, xi in zip(sol.t, x)]).reshape(N, m)
    lam = np.array([phi(yi, t, args) for t, yi in zip(sol.t, y)]).reshape(N, m)
    mode, residual = law_mode_and_residual(system, m, sol.t, y, lam)
    log = EventLog(specs, n)
    for i in range(len(specs)):
        for te, xe in zip(sol.t_events[i], sol.y_events[i]):
            log.record(i, te, xe)
    if sol.status == 1:
        status, message = RunStatus.TERMINATED, log.stop_message()
    elif sol.status == 0:
        status, message = RunStatus.SUCCESS, ""
    else:
        status, message = RunStatus.INTEGRATION_FAILED, f"scipy {solver}: {sol.message}"
    return SimulationResult(
        t=sol.t, x=x, lam=lam, y=y, mode=mode, residual=residual, iterations=np.zeros(N, np.int64),
        newton_iterations=np.zeros(N, np.int64), ambiguous=np.zeros(N, bool), success=sol.status >= 0,
        status=status, message=message, method="regularized", backend=f"scipy:{solver}",
        n_steps=len(sol.sol.ts) - 1 if sol.sol is not None else max(N - 1, 0),
        wall_time=wall, t_events=log.t_events(), x_events=log.x_events(),
        extras={"eps": eps, "nfev": sol.nfev, "njev": sol.njev, "nlu": sol.nlu,
                "dense": TimeFirst(sol.sol) if sol.sol is not None else None},
    )
