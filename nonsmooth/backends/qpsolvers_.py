"""Every QP solver that qpsolvers finds installed, as backend ``"qpsolvers:<solver>"``.

For symmetric PSD ``M`` the box VI is the optimality condition of
``min ½ zᵀMz + qᵀz, lb ≤ z ≤ ub``; each solve builds a ``qpsolvers.Problem``
and calls ``qpsolvers.solve_problem`` — qpsolvers rebuilds (and for most
solvers re-converts and re-factors) the problem on every call, an overhead of
≈10 µs for the fastest solvers and up to milliseconds for the sparse and
interior-point ones. It is kept, visibly: this backend is the uniform route to
any solver, not the fast one (use ``osqp``, ``proxsuite``, ``daqp`` for set-up-once
adapters).

Detection does not import qpsolvers: ``import qpsolvers`` eagerly imports every
installed solver (≈280 ms), so :func:`installed_solvers` only asks
``importlib.util.find_spec`` for the modules each of qpsolvers' solver
interfaces imports (:data:`SOLVER_MODULES`, read from qpsolvers 4.13's
``qpsolvers/solvers/*_.py``). qpsolvers itself is imported on the first solve.

Per-solver defaults (:data:`TUNED_OPTIONS`) tighten the tolerances so that the
answers pass the engine's 1e-9 residual check where the solver can (measured on
the shared test problems and random SPD / PSD box QPs and LCPs, m = 1…30; see
``.notes/bench_onestep.md``). The backend returns the solver's point even when
the solver does not claim success, and the engine's own residual decides.
Solver-specific options pass through as ``solver_options`` (merged over the
tuned ones; ``tuned=False`` starts from the solver's own defaults).

Excluded: gurobi (its pip wheel runs on a restricted, non-production licence),
mosek and copt (need licences).
"""

from __future__ import annotations

import importlib.util
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ProblemError
from ..onestep import Status
from .base import Backend, Capabilities, RawSolution

#: qpsolvers solver name -> modules its interface module imports (qpsolvers 4.13).
SOLVER_MODULES: dict[str, tuple[str, ...]] = {
    "clarabel": ("clarabel",),
    "cvxopt": ("cvxopt",),
    "daqp": ("daqp",),
    "ecos": ("ecos",),
    "highs": ("highspy",),
    "hpipm": ("hpipm_python",),
    "jaxopt_osqp": ("jax", "jaxopt"),
    "kvxopt": ("kvxopt",),
    "nppro": ("nppro",),
    "osqp": ("osqp",),
    "pdhcg": ("pdhcg",),
    "piqp": ("piqp",),
    "proxqp": ("proxsuite",),
    "qpalm": ("qpalm",),
    "qpax": ("qpax", "jax"),
    "qpoases": ("qpoases",),
    "qpswift": ("qpSWIFT",),
    "qtqp": ("qtqp",),
    "quadprog": ("quadprog",),
    "pyqpmad": ("pyqpmad",),
    "scs": ("scs",),
    "sip": ("sip_qp_python",),
}

#: Solvers qpsolvers knows that are never offered, and why.
EXCLUDED: dict[str, str] = {
    "gurobi": "gurobipy's wheel runs on a restricted, non-production licence",
    "mosek": "MOSEK needs a licence",
    "copt": "COPT needs a licence",
}

#: pip package to install for a solver, where it differs from ``qpsolvers[<solver>]``.
_PIP = {"highs": "highspy", "proxqp": "proxsuite", "sip": "sip-qp-python", "hpipm": "hpipm_python",
        "jaxopt_osqp": "jaxopt", "qpswift": "qpSWIFT", "qpoases": "qpoases", "nppro": "nppro", "pdhcg": "pdhcg"}

#: Interfaces that accept a primal warm start (qpsolvers' "supports warm starting").
WARM_STARTABLE = frozenset({"cvxopt", "daqp", "highs", "hpipm", "kvxopt", "osqp", "proxqp", "pyqpmad",
                            "qpalm", "qpoases", "qpswift", "scs", "sip"})

#: Tightened defaults per solver (keyword names as in qpsolvers' solver docs). Why each:
#: measured residuals are in .notes/bench_onestep.md; solvers marked "not measured" were
#: not installed on the development machine and get the documented tolerance names only.
TUNED_OPTIONS: dict[str, dict[str, Any]] = {
    # interior point: default tol_* 1e-8 leave 1e-6 natural residuals
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
    # not measured: defaults left 1e-3..6e-4 residuals in the notes
    "cvxopt": {"abstol": 1e-12, "reltol": 1e-12, "feastol": 1e-12},
    "kvxopt": {"abstol": 1e-12, "reltol": 1e-12, "feastol": 1e-12},
    # active set; exact when M is PD. A tighter proximal stop for PSD-singular M (4e-7 -> 2e-11)
    "daqp": {"eta_prox": 1e-13, "primal_tol": 1e-10},
    # not measured: defaults 5e-5 residuals in the notes
    "ecos": {"abstol": 1e-12, "reltol": 1e-12, "feastol": 1e-12},
    # HiGHS' QP solver regularizes the Hessian by 1e-7 by default: residuals 1e-8; 0 makes it exact (PD M)
    "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10,
              "qp_regularization_value": 0.0},
    # ADMM: defaults 1e-3 residuals; as the osqp backend (eps 1e-10 + polishing)
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "polish_refine_iter": 20, "max_iter": 20000},
    # interior point: default eps 1e-8 give 1e-7 residuals
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12, "check_duality_gap": True, "eps_duality_gap_abs": 1e-12,
             "eps_duality_gap_rel": 1e-12},
    # as the proxsuite backend: eps_abs 1e-10, duality-gap stop, bounded outer iterations
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": 1e-14,
               "max_iter": 200},
    # not measured: defaults 1e-4 residuals in the notes
    "qpalm": {"eps_abs": 1e-12, "eps_rel": 1e-12, "max_iter": 20000},
    "scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 100000},
}


def installed_solvers() -> list[str]:
    """qpsolvers' solvers whose modules are importable (nothing is imported, not even qpsolvers)."""
    if importlib.util.find_spec("qpsolvers") is None:
        return []
    return [name for name, modules in SOLVER_MODULES.items() if all(_has_module(m) for m in modules)]


def _has_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a parent package that fails to import, or a broken spec
        return False


@dataclass(frozen=True)
class QpsolversOptions:
    """Options of the ``qpsolvers:<solver>`` backends.

    Attributes
    ----------
    solver_options : keyword arguments passed to ``qpsolvers.solve_problem`` for this
        solver (its own setting names), merged over the tuned defaults.
    tuned : start from :data:`TUNED_OPTIONS` (``False``: the solver's own defaults).
    warm_start : pass the warm start ``z0`` as ``initvals`` (solvers that accept one).
    """

    solver_options: dict = field(default_factory=dict)
    tuned: bool = True
    warm_start: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.solver_options, dict) or not all(isinstance(k, str) for k in self.solver_options):
            raise ProblemError(f"solver_options must be a dict with str keys, got {self.solver_options!r}")
        for reserved in ("solver", "initvals", "problem"):
            if reserved in self.solver_options:
                raise ProblemError(f"solver_options must not contain {reserved!r} (the backend sets it)")
        object.__setattr__(self, "solver_options", types.MappingProxyType(dict(self.solver_options)))


class QpsolversBackend(Backend):
    """Base of the generated ``qpsolvers:<solver>`` classes (see :func:`qpsolvers_backend_class`)."""

    solver: str = ""
    isolate = True  # native code without a usable time limit: a worker process when time_limit is set
    capabilities = Capabilities(symmetric_psd_only=True)
    Options = QpsolversOptions

    def _prepare(self, problem):
        import qpsolvers

        solver = self.solver
        if solver not in qpsolvers.available_solvers:
            raise ProblemError(f"qpsolvers cannot load solver {solver!r} "
                               f"(found: {', '.join(qpsolvers.available_solvers)})")
        o = self.options
        kwargs = {**(TUNED_OPTIONS.get(solver, {}) if o.tuned else {}), **o.solver_options}
        M = 0.5 * (problem.M + problem.M.T)
        if solver in qpsolvers.sparse_solvers and solver not in qpsolvers.dense_solvers:
            import scipy.sparse as sp

            M = sp.csc_matrix(M)  # what a sparse solver takes natively; qpsolvers would convert (and warn) per call
        lb = None if np.all(problem.lb == -np.inf) else problem.lb
        ub = None if np.all(problem.ub == np.inf) else problem.ub
        if lb is None and ub is None:  # keep a (vacuous) bound: qpsolvers' unconstrained path (lsqr +
            lb = problem.lb            # a cost check) rejected well-posed PD problems for clarabel
        quiet = solver == "osqp" and kwargs.get("polishing", False)  # OSQP prints "Polishing not needed" to stdout
        return {"qpsolvers": qpsolvers, "P": M, "lb": lb, "ub": ub, "kwargs": kwargs, "quiet": quiet,
                "warm": o.warm_start and solver in WARM_STARTABLE}

    def _solve(self, state, problem, z0):
        import warnings

        qps = state["qpsolvers"]
        P, lb, ub = state["P"], state["lb"], state["ub"]
        # copies: some interfaces overwrite their input (qpsolvers 4.13 + pyqpmad factors P in place)
        qp = qps.Problem(P.copy(), problem.q.copy(), lb=None if lb is None else lb.copy(),
                         ub=None if ub is None else ub.copy())
        initvals = np.array(z0, dtype=float) if (z0 is not None and state["warm"]) else None
        saved = sys.stdout
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if state["quiet"]:
                from .osqp_ import _NULL

                sys.stdout = _NULL
            try:
                sol = qps.solve_problem(qp, solver=self.solver, initvals=initvals, **state["kwargs"])
            finally:
                sys.stdout = saved
        x = None if sol.x is None else np.asarray(sol.x, dtype=float).reshape(-1)
        if x is not None and (x.shape != problem.q.shape or not np.all(np.isfinite(x))):
            x = None
        status = Status.SOLVED if sol.found else Status.FAILED  # the point, if any, is still verified
        message = "" if sol.found else f"qpsolvers:{self.solver}: solver reported no solution"
        return RawSolution(x, status, message=message, extras={"qpsolvers_found": bool(sol.found)})


_CLASSES: dict[str, type[Backend]] = {}


def qpsolvers_backend_class(solver: str) -> type[Backend]:
    """The backend class for qpsolvers' ``solver`` (named ``"qpsolvers:<solver>"``), cached.

    Raises
    ------
    ProblemError
        ``solver`` is not one of qpsolvers' solvers, or is excluded (licence).
    """
    if solver in _CLASSES:
        return _CLASSES[solver]
    if solver in EXCLUDED:
        raise ProblemError(f"qpsolvers solver {solver!r} is not offered: {EXCLUDED[solver]}")
    if solver not in SOLVER_MODULES:
        installed = installed_solvers()
        raise ProblemError(
            f"unknown qpsolvers solver {solver!r}; installed: {', '.join(installed) if installed else 'none'} "
            f"(known to qpsolvers: {', '.join(SOLVER_MODULES)})"
        )
    pip_name = _PIP.get(solver)
    cls = type(
        f"Qpsolvers_{solver}_Backend",
        (QpsolversBackend,),
        {
            "__doc__": f"qpsolvers' {solver!r} solver on the box QP (problem rebuilt by qpsolvers every call).",
            "__module__": __name__,
            "name": f"qpsolvers:{solver}",
            "solver": solver,
            "summary": f"qpsolvers.solve_problem(solver={solver!r}) on the box QP; rebuilt every call",
            "requires": ("qpsolvers", *SOLVER_MODULES[solver]),
            "install_hint": f"pip install {pip_name}" if pip_name else f"pip install qpsolvers[{solver}]",
        },
    )
    _CLASSES[solver] = cls
    return cls


__all__ = ["EXCLUDED", "SOLVER_MODULES", "TUNED_OPTIONS", "installed_solvers", "qpsolvers_backend_class"]
