"""DAQP (dual active-set) called directly: box QPs, and monotone box VIs in AVI mode.

Two routes, chosen by the symmetry of ``M``:

* symmetric PSD ``M``: the box QP ``min ½ zᵀMz + qᵀz, lb ≤ z ≤ ub`` (DAQP's
  simple bounds, no constraint matrix);
* non-symmetric ``M`` with ``M + Mᵀ ⪰ 0`` (monotone): DAQP's ``is_avi=True``
  mode, which solves the affine variational inequality
  ``−(Mz + q) ∈ N_[lb,ub](z)`` directly — exactly our box VI, no QP
  reformulation.

So the capabilities are *monotone* (not symmetric-only). Non-monotone problems
are refused: in AVI mode DAQP fails on non-monotone P-matrix LCPs from m = 10
(measured: 8/16 at m = 10, 16/16 at m = 30), where only pivoting is reliable.

Every solve is one ``daqp.solve`` call on arrays prepared once (contiguous
``M``, bounds, an empty constraint matrix); a warm start ``z0`` is passed as
``primal_start`` (DAQP's initial working set: the bounds ``z0`` touches). The
reusable ``daqp.Model`` workspace (``setup`` once, ``update(f=q)``) was 10–40 %
faster but measured wrong twice: after some solves on a PSD-singular ``M`` it
hit its iteration limit where a fresh solve succeeds (stale proximal state),
and in AVI mode it reported ``lcp_CPS_4`` infeasible where ``daqp.solve``
solves it.

Defaults: ``primal_tol = 1e-10`` (DAQP's 1e-6 accepted a bound violated by 7e-7
on a badly scaled monotone AVI). For a PSD-*singular* ``M`` DAQP adds proximal
regularization and iterates; at its default proximal stopping tolerance the
answer kept residuals up to 4e-7, so ``eta_prox = 1e-13`` here (residuals
≤ 2e-11 cold and ≤ 5e-10 warm-started on 640 random rank-deficient LCPs,
m = 1…30; 1e-15 was worse). An LCP with PSD ``M`` and no solution is an
unbounded QP: DAQP reports it (exit flag −3), returned as
``Status.INFEASIBLE`` (all 169 such instances, no false claim). Known limit: a
monotone ``M`` with zero symmetric part (skew, ``lcp_inf_sol_perturbed``) makes
the AVI mode return NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..onestep import Status
from .base import Backend, Capabilities, RawSolution

#: DAQP exit flag -> our status (flags > 0 are optimal / soft-optimal).
_EXIT = {
    -1: (Status.INFEASIBLE, "infeasible"),
    -2: (Status.FAILED, "cycling detected"),
    -3: (Status.INFEASIBLE, "unbounded (a PSD LCP without solution)"),
    -4: (Status.MAX_ITERATIONS, "iteration limit reached"),
    -5: (Status.FAILED, "non-convex problem"),
    -6: (Status.FAILED, "overdetermined initial working set"),
    -7: (Status.MAX_ITERATIONS, "time limit reached"),
}

@dataclass(frozen=True)
class DAQPOptions:
    """Options of the ``daqp`` backend (names as in DAQP's settings).

    Attributes
    ----------
    primal_tol, dual_tol : feasibility tolerances of the active-set iteration.
    zero_tol, pivot_tol : numerical thresholds.
    iter_limit : active-set iteration cap (→ ``Status.MAX_ITERATIONS``).
    eps_prox : proximal regularization; negative = automatic (only for singular ``M``).
    eta_prox : stopping tolerance of the proximal-point outer iterations.
    time_limit : seconds per solve (0: none).
    """

    primal_tol: float = 1e-10
    dual_tol: float = 1e-12
    zero_tol: float = 1e-11
    pivot_tol: float = 1e-8
    iter_limit: int = 10000
    eps_prox: float = -1e-6
    eta_prox: float = 1e-13
    time_limit: float = 0.0

    def __post_init__(self) -> None:
        for name in ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "eta_prox"):
            positive(getattr(self, name), name)
        if not np.isfinite(float(self.eps_prox)):
            raise ProblemError(f"eps_prox must be finite, got {self.eps_prox!r}")
        if self.time_limit is None:  # as for every backend: no limit
            object.__setattr__(self, "time_limit", 0.0)
        elif self.time_limit != 0:  # 0: no limit
            positive(self.time_limit, "time_limit")
        if (not isinstance(self.iter_limit, (int, np.integer)) or isinstance(self.iter_limit, bool)
                or self.iter_limit < 1):
            raise ProblemError(f"iter_limit must be an integer >= 1, got {self.iter_limit!r}")

    def settings(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class DAQPBackend(Backend):
    """DAQP on the box QP (symmetric PSD ``M``) or as an AVI solver (non-symmetric monotone ``M``)."""

    name = "daqp"
    summary = "DAQP dual active-set, called directly: box QP for symmetric PSD M, AVI mode for monotone M"
    requires = ("daqp",)
    install_hint = "pip install daqp  (or: pip install nonsmooth[solvers])"
    capabilities = Capabilities(monotone_only=True)
    Options = DAQPOptions

    def _prepare(self, problem):
        import daqp

        m = problem.size
        defaults = _daqp_defaults()
        settings = {k: v for k, v in self.options.settings().items() if defaults.get(k) != v}
        if not problem.is_symmetric:
            settings["is_avi"] = True
        return {
            "solve": daqp.solve, "M": np.ascontiguousarray(problem.M, dtype=float), "A": np.zeros((0, m)),
            "lb": problem.lb.copy(), "ub": problem.ub.copy(), "settings": settings,
            "sense": np.zeros(m, dtype=np.intc),  # all inequalities; daqp.solve does not write to it
        }

    def _solve(self, state, problem, z0):
        start = None if z0 is None else np.ascontiguousarray(z0, dtype=float)
        x, _, exitflag, info = state["solve"](
            state["M"], np.ascontiguousarray(problem.q, dtype=float), state["A"], state["ub"], state["lb"],
            state["sense"], primal_start=start, **state["settings"],
        )
        iterations = int(info.get("iterations", 0))
        extras = {"daqp_exitflag": int(exitflag), "daqp_mode": "avi" if "is_avi" in state["settings"] else "qp"}
        if exitflag > 0:
            return RawSolution(x, Status.SOLVED, iterations=iterations, extras=extras)  # a fresh array per call
        status, text = _EXIT.get(int(exitflag), (Status.FAILED, f"exit flag {exitflag}"))
        z = np.array(x, dtype=float) if status is Status.MAX_ITERATIONS else None
        return RawSolution(z, status, iterations=iterations, message=f"daqp: {text}", extras=extras)


def _daqp_defaults() -> dict:
    """DAQP's own default settings (read once from a fresh ``daqp.Model``)."""
    global _DEFAULTS
    if _DEFAULTS is None:
        import daqp

        _DEFAULTS = dict(daqp.Model().settings)
    return _DEFAULTS


_DEFAULTS: dict | None = None
