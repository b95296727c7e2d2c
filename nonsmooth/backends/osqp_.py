"""OSQP (ADMM) on the box QP of a symmetric PSD problem, set up once, updated per q.

For symmetric positive semidefinite ``M`` the box VI ``−(Mz + q) ∈ N_[lb,ub](z)``
is the optimality condition of ::

    min ½ zᵀMz + qᵀz   s.t.   lb ≤ I z ≤ ub,

which OSQP takes as ``P = triu(M)`` (CSC), ``A = I``, ``l = lb``, ``u = ub``
(``±inf`` is passed through; OSQP maps it to its own ``OSQP_INFTY``). The
sparse conversion and the KKT factorization (≈300 µs) happen once in
``_prepare``; each solve is ``update(q=…)`` plus ADMM iterations, warm-started.

The KKT conditions with ``A = I`` give the dual ``y = −(Mz + q) = −w``, so a
warm start ``z0`` also yields the dual guess ``y0 = −(M z0 + q)``.

Defaults are tight on purpose: at OSQP's own ``eps_abs = eps_rel = 1e-3`` it
reports "solved" with natural residuals around 1e-3, far above the engine's
1e-9 acceptance. Polishing (one solve on the guessed active set) brings most
answers to machine precision; it is skipped when no bound is active, and then
the ADMM tolerance decides: at ``eps = 1e-9`` the worst of 480 random box QPs
and LCPs was 1.0e-9 (at the threshold), at ``eps = 1e-10`` 9e-11, for about the
same iteration count, hence 1e-10 (see ``.notes/bench_onestep.md``). On badly
scaled ``M`` (cond 1e6–1e9) ADMM can stall at 1e-8–5e-7 until its iteration
cap; then (and when polishing fails) OSQP is re-run from its last iterate at a
loose tolerance, which makes it stop at once and polish: 1e-10–1e-14 measured. OSQP
prints "Polishing not needed" through ``sys.stdout`` whatever ``verbose`` says;
that one message is discarded.

A PSD-singular LCP without solution makes the QP unbounded below; OSQP detects
that as *dual infeasible*, reported here as ``Status.INFEASIBLE``.
"""

from __future__ import annotations

import io
import sys
from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..onestep import Status, natural_residual
from .base import Backend, Capabilities, RawSolution


@dataclass(frozen=True)
class OSQPOptions:
    """Options of the ``osqp`` backend (names as in OSQP's settings).

    Attributes
    ----------
    eps_abs, eps_rel : absolute / relative termination tolerances (OSQP default 1e-3).
    eps_prim_inf, eps_dual_inf : infeasibility-certificate tolerances.
    polish : refine the ADMM point by one solve on the guessed active set.
    polish_refine_iter : iterative-refinement steps inside polishing (OSQP's 3 left a polished
        point at 1e-8 on a cond-1e3 problem with tiny q; 20 gave 5e-26).
    max_iter : ADMM iteration cap (→ ``Status.MAX_ITERATIONS``).
    rho, sigma, alpha : ADMM step size, regularization and relaxation.
    adaptive_rho : let OSQP adapt ``rho``.
    scaling : Ruiz equilibration iterations (0 disables).
    time_limit : seconds per solve (0: none).
    warm_dual : with a warm start ``z0``, also warm-start the dual with ``−(M z0 + q)``.
    polish_retry_eps : when ADMM stops unsolved (iteration cap, inaccurate) or polishing fails,
        re-run from the last iterate with this loose tolerance so that OSQP polishes it
        (0 disables). On badly scaled SPD problems (cond 1e6–1e9) the cap left residuals
        1e-8–5e-7; the retry (25 iterations) brought them to 1e-10–1e-14.
    """

    eps_abs: float = 1e-10
    eps_rel: float = 1e-10
    eps_prim_inf: float = 1e-6
    eps_dual_inf: float = 1e-6
    polish: bool = True
    polish_refine_iter: int = 20
    max_iter: int = 20000
    rho: float = 0.1
    sigma: float = 1e-6
    alpha: float = 1.6
    adaptive_rho: bool = True
    scaling: int = 10
    time_limit: float = 0.0
    warm_dual: bool = True
    polish_retry_eps: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("eps_prim_inf", "eps_dual_inf", "rho", "sigma"):
            positive(getattr(self, name), name)
        if self.time_limit is None:  # as for every backend: no limit
            object.__setattr__(self, "time_limit", 0.0)
        elif self.time_limit != 0:  # 0: no limit
            positive(self.time_limit, "time_limit")
        for name in ("eps_abs", "eps_rel", "polish_retry_eps"):
            if not float(getattr(self, name)) >= 0.0:
                raise ProblemError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 < float(self.alpha) < 2.0:
            raise ProblemError(f"alpha must be in (0, 2), got {self.alpha!r}")
        for name in ("max_iter", "polish_refine_iter", "scaling"):
            value = getattr(self, name)
            minimum = 1 if name == "max_iter" else 0
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
                raise ProblemError(f"{name} must be an integer >= {1 if name == 'max_iter' else 0}, got {value!r}")
        if self.eps_abs == 0.0 and self.eps_rel == 0.0:
            raise ProblemError("eps_abs and eps_rel cannot both be 0")


class _Discard(io.TextIOBase):
    """A write-only sink for OSQP's unconditional polishing message."""

    def write(self, text: str) -> int:
        return len(text)


_NULL = _Discard()

#: OSQP status name -> (our status, whether the returned x is meaningful).
_STATUS = {
    "OSQP_SOLVED": (Status.SOLVED, True),
    "OSQP_SOLVED_INACCURATE": (Status.INACCURATE, True),
    "OSQP_MAX_ITER_REACHED": (Status.MAX_ITERATIONS, True),
    "OSQP_TIME_LIMIT_REACHED": (Status.MAX_ITERATIONS, True),
    "OSQP_PRIMAL_INFEASIBLE": (Status.INFEASIBLE, False),
    "OSQP_PRIMAL_INFEASIBLE_INACCURATE": (Status.INFEASIBLE, False),
    "OSQP_DUAL_INFEASIBLE": (Status.INFEASIBLE, False),
    "OSQP_DUAL_INFEASIBLE_INACCURATE": (Status.INFEASIBLE, False),
    "OSQP_NON_CVX": (Status.FAILED, False),
}


class OSQPBackend(Backend):
    """OSQP on ``min ½zᵀMz + qᵀz, lb ≤ z ≤ ub``; set up once, ``update(q)`` per solve."""

    name = "osqp"
    summary = "OSQP (ADMM) on the box QP, set up once and updated per q; tight tolerances + polishing"
    requires = ("osqp", "scipy")
    install_hint = "pip install osqp"
    capabilities = Capabilities(symmetric_psd_only=True)
    Options = OSQPOptions

    def _prepare(self, problem):
        import osqp
        import scipy.sparse as sp

        o = self.options
        m = problem.size
        solver = osqp.OSQP()
        solver.setup(
            P=sp.csc_matrix(np.triu(problem.M)), q=np.zeros(m), A=sp.identity(m, format="csc"),
            l=problem.lb.copy(), u=problem.ub.copy(), verbose=False,
            eps_abs=float(o.eps_abs), eps_rel=float(o.eps_rel), eps_prim_inf=float(o.eps_prim_inf),
            eps_dual_inf=float(o.eps_dual_inf), polishing=bool(o.polish), polish_refine_iter=int(o.polish_refine_iter),
            max_iter=int(o.max_iter), rho=float(o.rho), sigma=float(o.sigma), alpha=float(o.alpha),
            adaptive_rho=bool(o.adaptive_rho), scaling=int(o.scaling),
            time_limit=float(o.time_limit) if o.time_limit > 0 else 1e10,
        )
        codes = {int(getattr(osqp.SolverStatus, n)): n for n in dir(osqp.SolverStatus) if n.startswith("OSQP_")}
        return {"solver": solver, "codes": codes, "zeros": np.zeros(m)}

    def _run(self, solver):
        if self.options.polish:  # OSQP prints "Polishing not needed ..." through sys.stdout
            saved, sys.stdout = sys.stdout, _NULL
            try:
                return solver.solve(raise_error=False)
            finally:
                sys.stdout = saved
        return solver.solve(raise_error=False)

    def _solve(self, state, problem, z0):
        solver = state["solver"]
        o = self.options
        solver.update(q=problem.q)
        if z0 is not None:
            z0 = np.asarray(z0, dtype=float)
            y0 = -(problem.M @ z0 + problem.q) if o.warm_dual else state["zeros"]
            solver.warm_start(x=z0, y=y0)
        else:  # a cold start, independent of the previous solve
            solver.warm_start(x=state["zeros"], y=state["zeros"])
        res = self._run(solver)
        info = res.info
        code = state["codes"].get(int(info.status_val), "OSQP_UNSOLVED")
        status, has_point = _STATUS.get(code, (Status.FAILED, False))
        z = np.array(res.x, dtype=float) if has_point and res.x is not None else None
        iterations, extras = int(info.iter), {"osqp_status": info.status, "osqp_polish": int(info.status_polish)}
        if (o.polish and o.polish_retry_eps > 0 and z is not None
                and (status is not Status.SOLVED or info.status_polish < 0)):
            # ADMM stalled (ill-conditioned M) or polishing failed: re-run from the last iterate at a loose
            # tolerance, so that OSQP stops at once and polishes; keep whichever point has the lower residual.
            solver.update_settings(eps_abs=o.polish_retry_eps, eps_rel=o.polish_retry_eps)
            solver.warm_start(x=res.x, y=res.y)
            retry = self._run(solver)
            solver.update_settings(eps_abs=float(o.eps_abs), eps_rel=float(o.eps_rel))
            iterations += int(retry.info.iter)
            extras["osqp_retry"] = f"{retry.info.status}, polish {int(retry.info.status_polish)}"
            if retry.x is not None and np.all(np.isfinite(retry.x)):
                M, q, lb, ub = problem.M, problem.q, problem.lb, problem.ub
                z_retry = np.array(retry.x, dtype=float)
                if natural_residual(M, q, lb, ub, z_retry) < natural_residual(M, q, lb, ub, z):
                    z = z_retry
        return RawSolution(z, status, iterations=iterations, message=f"osqp: {info.status}", extras=extras)
