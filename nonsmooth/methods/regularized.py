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
from ..errors import ProblemError, SolverError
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


#: Sub-intervals of every accepted step on which the user events are checked (as in the event-driven method).
SUBSTEPS = 4


def _guarded_rhs(system, phi, args, n: int):
    """``x' = f + G φ_ε(g, t)``; an exception inside it, or a field of another size, is a ProblemError naming it."""
    def rhs(t, x):
        try:
            y = np.atleast_1d(system.g_at(t, x))
            out = np.asarray(system.f_at(t, x) + system.G_at(t, x) @ phi(y, t, args), dtype=float)
        except ProblemError:  # a model function, already named (f, G or g, and the time)
            raise
        except Exception as exc:  # an input a(t), e(t) or a bound of the law
            raise ProblemError(f"the regularized field f + G φ_ε(g) (its inputs or the law's bounds) raised "
                               f"{type(exc).__name__} at t = {float(t):.6g}: {exc}") from exc
        if out.size != n:
            raise ProblemError(f"the regularized field f + G φ_ε(g) has shape {out.shape} at t = {float(t):.6g}, "
                               f"expected ({n},) (a model function changed its shape)")
        return out.reshape(n)

    return rhs


def simulate_regularized(system, x0, t_span, *, eps: float, rtol: float, atol: float, solver: str = "Radau",
                         t_eval=None, max_step: float = np.inf, events=None, throw: bool = True) -> SimulationResult:
    """Integrate the ``ε``-regularized system.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem (``D = 0``)
    eps : float
        Regularization width (required).
    rtol, atol : float
        Tolerances of the scipy integrator (required: no silent defaults).
    solver : {"Radau", "BDF", "LSODA"}
        A stiff scipy integrator (``scipy.integrate.Radau``, ... : what ``solve_ivp(method=...)`` names),
        stepped here so that a failure keeps the steps before it.
    t_eval : array_like, optional
        Output times (sorted, inside ``t_span``; default: the integrator's own steps).
    max_step : float
        Largest integrator step.
    events : callable or sequence of callables, optional
        User events (:mod:`nonsmooth.events`, solve_ivp's contract): their signs are checked on every
        accepted step (on ``SUBSTEPS`` parts of it) and each is located by Brent's method on the
        integrator's dense output. A terminal one ends the run at its time with status ``"terminated"``
        (a success) and a message naming it.
    throw : bool
        Raise :class:`~nonsmooth.SolverError` when the integrator fails (status ``"integration_failed"``),
        and the model's own :class:`~nonsmooth.ProblemError` when one of its functions raises or changes
        shape mid-run (default); ``False`` returns the partial result up to the last accepted step,
        ``success=False``, with status ``"integration_failed"`` or ``"model_error"`` and a message naming
        the function and the time.

    Returns
    -------
    SimulationResult
        ``mode`` and ``residual`` judged by the set-valued law (module docstring);
        ``t_events``/``x_events`` the user events; ``extras["dense"]`` scipy's dense
        output (an ``OdeSolution``), time-first (what ``res.sol(t)`` evaluates); ``extras`` also has
        ``eps``, ``nfev``, ``njev``, ``nlu``.
    """
    import scipy.integrate as si

    from . import check_t_eval

    eps, rtol, atol = positive(eps, "eps"), positive(rtol, "rtol"), positive(atol, "atol")
    if solver not in STIFF_METHODS:
        raise ProblemError(f"solver must be one of {STIFF_METHODS} (the regularized system is stiff), got {solver!r}")
    if throw not in (True, False):
        raise ProblemError(f"throw must be True or False, got {throw!r}")
    if not hasattr(system, "dimensions"):
        raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
    x0 = np.asarray(x0, dtype=float)
    n, m = system.dimensions(x0)
    if np.any(system.D_matrix(m) != 0):
        raise ProblemError("the regularized method needs D = 0 (y must not depend on λ)")
    t_eval = check_t_eval(t_eval, t_span)
    max_step = positive(max_step, "max_step") if np.isfinite(max_step) else np.inf
    specs = normalise_events(events)
    args = getattr(system, "args", None)
    phi = system.law.regularized(eps)
    rhs = _guarded_rhs(system, phi, args, n)
    log = EventLog(specs, n)
    t0, t1 = float(t_span[0]), float(t_span[1])

    wall = time.perf_counter()
    ts, xs, interpolants = [t0], [x0.copy()], []
    status, message, integ = RunStatus.SUCCESS, "", None
    try:
        g = [evaluate(spec, t0, x0, args) for spec in specs]
        integ = getattr(si, solver)(rhs, t0, x0, t1, rtol=rtol, atol=atol, max_step=max_step)
        while integ.status == "running":
            msg = integ.step()
            if integ.status == "failed":
                status = RunStatus.INTEGRATION_FAILED
                message = f"scipy {solver} failed after step {len(ts) - 1} (t = {ts[-1]:.12g}): {msg}"
                break
            t_new, dense = float(integ.t), integ.dense_output()
            t_stop = None
            if log:
                t_stop, g = log.check(ts[-1], t_new, g, dense, args, SUBSTEPS)
            if t_stop is not None:  # a terminal user event: the run ends at its time
                status, message = RunStatus.TERMINATED, log.stop_message()
                if t_stop > ts[-1]:
                    interpolants.append(dense)
                    ts.append(float(t_stop))
                    xs.append(np.asarray(dense(t_stop), dtype=float))
                break
            interpolants.append(dense)
            ts.append(t_new)
            xs.append(integ.y.copy())
    except ProblemError as exc:  # a model, law-bound or event function raised (or changed shape) mid-run
        if throw:
            raise
        status = RunStatus.MODEL_ERROR
        message = f"after integrator step {len(ts) - 1} (t = {ts[-1]:.12g}, where the result ends): {exc}"
    wall = time.perf_counter() - wall
    if status not in (RunStatus.SUCCESS, RunStatus.TERMINATED) and throw:
        raise SolverError(f"regularized simulation stopped ({status}): {message} "
                          "(pass throw=False for the partial result)")

    ode_solution = si.OdeSolution(np.array(ts), interpolants) if interpolants else None
    if t_eval is None:
        t, x = np.array(ts), np.array(xs).reshape(len(ts), n)
    else:
        t = t_eval[t_eval <= ts[-1]]
        x = (np.asarray(ode_solution(t)).T.reshape(t.size, n) if ode_solution is not None and t.size
             else np.repeat(x0[None, :], t.size, axis=0))
    N = t.size
    y = np.array([np.atleast_1d(system.g_at(ti, xi)) for ti, xi in zip(t, x)]).reshape(N, m)
    lam = np.array([phi(yi, ti, args) for ti, yi in zip(t, y)]).reshape(N, m)
    mode, residual = law_mode_and_residual(system, m, t, y, lam)
    counts = {k: int(getattr(integ, k, 0)) if integ is not None else 0 for k in ("nfev", "njev", "nlu")}
    return SimulationResult(
        t=t, x=x, lam=lam, y=y, mode=mode, residual=residual, iterations=np.zeros(N, np.int64),
        newton_iterations=np.zeros(N, np.int64), ambiguous=np.zeros(N, bool),
        success=status in (RunStatus.SUCCESS, RunStatus.TERMINATED),
        status=status, message=message, method="regularized", backend=f"scipy:{solver}",
        n_steps=len(ts) - 1, wall_time=wall, t_events=log.t_events(), x_events=log.x_events(),
        extras={"eps": eps, **counts, "dense": TimeFirst(ode_solution) if ode_solution is not None else None},
    )
