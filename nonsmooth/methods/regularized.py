"""Aizerman–Pyatnitskiy solutions: the law replaced by a single-valued regularization.

The set-valued law ``λ ∈ Φ(y)`` is replaced by the Lipschitz function
``λ = φ_ε(y)`` of :meth:`nonsmooth.Law.regularized` (``sat_ε`` for ``Sign``),
giving the ordinary differential equation

    x' = f(t, x) + G(t, x) φ_ε(g(t, x), t)

integrated with a stiff scipy solver (the regularized system has Lipschitz
constant ``O(1/ε)``). Aizerman–Pyatnitskiy solutions are the limits as ``ε → 0``.
Like Filippov's, they see the law only off ``y = 0``: a Stiction law is
regularized as its dynamic relay.
"""

from __future__ import annotations

import time

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER, SimulationResult

STIFF_METHODS = ("Radau", "BDF", "LSODA")


def simulate_regularized(system, x0, t_span, *, eps: float, rtol: float, atol: float, solver: str = "Radau",
                         t_eval=None, max_step: float = np.inf) -> SimulationResult:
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
        Output times (default: the integrator's own steps).
    max_step : float
        Passed to ``solve_ivp``.
    """
    from scipy.integrate import solve_ivp

    eps, rtol, atol = positive(eps, "eps"), positive(rtol, "rtol"), positive(atol, "atol")
    if solver not in STIFF_METHODS:
        raise ProblemError(f"solver must be one of {STIFF_METHODS} (the regularized system is stiff), got {solver!r}")
    if not hasattr(system, "dimensions"):
        raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
    n, m = system.dimensions(x0)
    if np.any(system.D_matrix(m) != 0):
        raise ProblemError("the regularized method needs D = 0 (y must not depend on λ)")
    phi = system.law.regularized(eps)

    def rhs(t, x):
        y = np.atleast_1d(system.g_at(t, x))
        return system.f_at(t, x) + system.G_at(t, x) @ phi(y, t, getattr(system, "args", None))

    wall = time.perf_counter()
    sol = solve_ivp(rhs, t_span, x0, method=solver, rtol=rtol, atol=atol, t_eval=t_eval, max_step=max_step)
    wall = time.perf_counter() - wall
    x = sol.y.T
    y = np.array([np.atleast_1d(system.g_at(t, xi)) for t, xi in zip(sol.t, x)]).reshape(len(sol.t), m)
    lam = np.array([phi(yi, t) for t, yi in zip(sol.t, y)]).reshape(len(sol.t), m)
    mode = np.where(y > eps, MODE_UPPER, np.where(y < -eps, MODE_LOWER, MODE_INTERIOR)).astype(np.int8)
    N = sol.t.size
    return SimulationResult(
        t=sol.t, x=x, lam=lam, y=y, mode=mode, residual=np.zeros(N), iterations=np.zeros(N, np.int64),
        newton_iterations=np.zeros(N, np.int64), ambiguous=np.zeros(N, bool), success=bool(sol.success),
        status="success" if sol.success else "integrator_failed", message="" if sol.success else sol.message,
        method="regularized", backend=f"scipy:{solver}", n_steps=max(N - 1, 0), wall_time=wall,
        extras={"eps": eps, "nfev": sol.nfev, "njev": sol.njev, "nlu": sol.nlu},
    )
