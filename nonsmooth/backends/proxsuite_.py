"""ProxQP (proxsuite, dense) on the box QP of a symmetric PSD problem.

For symmetric positive semidefinite ``M`` the box VI is the optimality
condition of ``min ½ zᵀMz + qᵀz, lb ≤ z ≤ ub``. The dense ProxQP model is built
with native box constraints (``QP(m, 0, 0, box_constraints=True)``) and
initialized once in ``_prepare`` (``H = M``, preconditioner computed once); each
solve is ``update(g=q)`` then ``solve()``.

With box constraints ProxQP's stationarity reads ``Hx + g + z_box = 0``, so the
dual is ``z_box = −(Mz + q) = −w``.

Defaults, and why (measured on the shared test problems and random SPD and
rank-deficient PSD box QPs and LCPs, m = 1…30, 160–320 instances per class and
size; see ``.notes/bench_onestep.md``):

* ProxQP's own ``eps_abs = 1e-5`` reports "solved" with natural residuals up to
  1e-1. ``eps_abs = 1e-10`` alone still left 26 of 160 LCPs (m = 3) at 1e-8–1e-6:
  ProxQP stops on primal and dual residuals, and a component sitting at its
  bound with ``w > 0`` can keep ``z ≈ 1e-6`` (complementarity is not checked).
  Adding the duality-gap stop (``check_duality_gap``) fixed them; its
  threshold ``eps_duality_gap_abs = 1e-14`` because 1e-12 still left degenerate
  pairs (``z_i = w_i = 0``) at 1.0–1.6e-9 in 4 of 1500 random draws (1e-14: 0 of
  1500, worst 6e-12 on the tuning sets).
* ``initial_guess = "none"`` (ProxQP's ``NO_INITIAL_GUESS``, every solve from
  zero) is the reliable start. ``"previous_result"`` (its
  ``WARM_START_WITH_PREVIOUS_RESULT``) is 1.5–2.5× faster on slowly varying q
  but left 1 of 480 instances unsolved; warm updates at default tolerances
  failed on a third of the instances in the measurements this package started
  from. ``"warm_start"`` passes the caller's ``z0`` (ProxQP 0.8 takes no box
  duals in a warm start).
* ``max_iter = 200`` outer iterations: solvable instances needed at most 40,
  while a PSD LCP without solution (an unbounded QP, which ProxQP does not
  detect) otherwise ran ``10000 × 1500`` inner iterations, seconds to a minute
  per call; now it ends as ``Status.MAX_ITERATIONS`` in about 1 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..onestep import Status
from .base import Backend, Capabilities, RawSolution

#: our name -> proxsuite InitialGuess member.
_GUESS = {
    "none": "NO_INITIAL_GUESS",
    "equality_constrained": "EQUALITY_CONSTRAINED_INITIAL_GUESS",
    "warm_start": "WARM_START",
    "previous_result": "WARM_START_WITH_PREVIOUS_RESULT",
}


@dataclass(frozen=True)
class ProxsuiteOptions:
    """Options of the ``proxsuite`` backend.

    Attributes
    ----------
    eps_abs, eps_rel : ProxQP's absolute / relative stopping tolerances (its defaults 1e-5, 0).
    max_iter : outer iteration cap (→ ``Status.MAX_ITERATIONS``).
    initial_guess : ``"none"`` (start from 0), ``"warm_start"`` (use the caller's
        ``z0`` and ``−(M z0 + q)``), ``"equality_constrained"``, ``"previous_result"``.
    check_duality_gap, eps_duality_gap_abs : also stop on the duality gap.
    eps_primal_inf, eps_dual_inf : infeasibility-detection tolerances.
    """

    eps_abs: float = 1e-10
    eps_rel: float = 0.0
    max_iter: int = 200
    initial_guess: str = "none"
    check_duality_gap: bool = True
    eps_duality_gap_abs: float = 1e-14
    eps_duality_gap_rel: float = 0.0
    eps_primal_inf: float = 1e-4
    eps_dual_inf: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_duality_gap_abs", "eps_primal_inf", "eps_dual_inf"):
            positive(getattr(self, name), name)
        for name in ("eps_rel", "eps_duality_gap_rel"):
            if not float(getattr(self, name)) >= 0.0:
                raise ProblemError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.max_iter, (int, np.integer)) or isinstance(self.max_iter, bool) or self.max_iter < 1:
            raise ProblemError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if self.initial_guess not in _GUESS:
            raise ProblemError(f"initial_guess must be one of {', '.join(map(repr, _GUESS))}, "
                               f"got {self.initial_guess!r}")


class ProxsuiteBackend(Backend):
    """Dense ProxQP on ``min ½zᵀMz + qᵀz, lb ≤ z ≤ ub``; init once, ``update(g=q)`` per solve."""

    name = "proxsuite"
    summary = "ProxQP (proxsuite dense, box constraints), init once and updated per q; eps_abs 1e-10"
    requires = ("proxsuite",)
    install_hint = "pip install proxsuite"
    isolate = True  # native code without a usable time limit: a worker process when time_limit is set
    capabilities = Capabilities(symmetric_psd_only=True)
    Options = ProxsuiteOptions

    def _prepare(self, problem):
        from proxsuite import proxqp

        o = self.options
        m = problem.size
        qp = proxqp.dense.QP(m, 0, 0, True)
        s = qp.settings
        s.eps_abs = float(o.eps_abs)
        s.eps_rel = float(o.eps_rel)
        s.max_iter = int(o.max_iter)
        s.check_duality_gap = bool(o.check_duality_gap)
        s.eps_duality_gap_abs = float(o.eps_duality_gap_abs)
        s.eps_duality_gap_rel = float(o.eps_duality_gap_rel)
        s.eps_primal_inf = float(o.eps_primal_inf)
        s.eps_dual_inf = float(o.eps_dual_inf)
        s.verbose = False
        # "previous_result" must not be set before the first solve (proxsuite 0.8 segfaults); see _solve.
        guess = "none" if o.initial_guess in ("previous_result", "warm_start") else o.initial_guess
        s.initial_guess = getattr(proxqp.InitialGuess, _GUESS[guess])
        qp.init(np.array(problem.M, order="C"), np.zeros(m), None, None, None, None, None,
                problem.lb.copy(), problem.ub.copy())
        codes = {getattr(proxqp.QPSolverOutput, n): n for n in proxqp.QPSolverOutput.__members__}
        return {"qp": qp, "proxqp": proxqp, "codes": codes, "solved_once": False, "cold": s.initial_guess}

    def _solve(self, state, problem, z0):
        qp, proxqp = state["qp"], state["proxqp"]
        guess = self.options.initial_guess
        qp.update(g=problem.q)
        if guess == "warm_start" and z0 is not None:
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            qp.solve(np.asarray(z0, dtype=float), None, None)
        else:
            if guess == "previous_result" and state["solved_once"]:
                qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            else:
                qp.settings.initial_guess = state["cold"]
            qp.solve()
        state["solved_once"] = True
        res = qp.results
        code = state["codes"].get(res.info.status, "PROXQP_NOT_RUN")
        if code == "PROXQP_SOLVED":
            status = Status.SOLVED
        elif code == "PROXQP_MAX_ITER_REACHED":
            status = Status.MAX_ITERATIONS
        elif code == "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE":
            status = Status.INACCURATE
        elif code in ("PROXQP_PRIMAL_INFEASIBLE", "PROXQP_DUAL_INFEASIBLE"):
            status = Status.INFEASIBLE
        else:
            status = Status.FAILED
        has_point = status in (Status.SOLVED, Status.MAX_ITERATIONS, Status.INACCURATE)
        z = np.array(res.x, dtype=float) if has_point else None
        return RawSolution(z, status, iterations=int(res.info.iter), message=f"proxsuite: {code}",
                           extras={"proxsuite_status": code})
