"""scipy's bound-constrained least squares on the Cholesky factor of ``M``.

For symmetric positive definite ``M = L Lᵀ`` (factored once in ``_prepare``)::

    ½ zᵀMz + qᵀz = ½ ‖Lᵀz + L⁻¹q‖² − ½ ‖L⁻¹q‖²,

so the box QP ``min ½zᵀMz + qᵀz, lb ≤ z ≤ ub`` is the bounded least-squares
problem ``min ‖Lᵀz − b‖, b = −L⁻¹q``, solved by

* ``scipy.optimize.nnls`` (Lawson–Hanson active set) when every ``lb`` is finite
  and every ``ub`` infinite — the LCP and its shifts: with ``z = lb + u``,
  ``u ≥ 0`` and ``q → q + M lb``. It is the fast route (≈ 20–60 µs in the
  measurements this package started from, versus 50–550 µs for bvls);
* ``scipy.optimize.lsq_linear(method="bvls")`` otherwise (general, possibly
  infinite, bounds).

Components with ``lb = ub`` are fixed and eliminated (bvls needs ``lb < ub``).

PSD-singular ``M`` (no Cholesky factor): proximal-point iterations
``z_{k+1} = argmin ½zᵀMz + qᵀz + ½ρ‖z − z_k‖²`` over the box, i.e. the same
least-squares solve with ``M + ρI`` (factored once) and ``q − ρ z_k``. For a
monotone problem these iterates converge to a solution when one exists and
grow without bound when none does (Rockafellar 1976), so a PSD LCP without
solution ends as ``Status.MAX_ITERATIONS`` with the growing norm in the
message — never as solved. ``ρ = prox_rho · max(1, ‖M‖_max)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import ProblemError
from ..onestep import Status, natural_residual
from .base import Backend, Capabilities, RawSolution

_METHODS = ("auto", "nnls", "bvls")


@dataclass(frozen=True)
class ScipyOptions:
    """Options of the ``scipy`` backend.

    Attributes
    ----------
    method : ``"auto"`` (nnls when the bounds are ``[lb, ∞)``, else bvls), ``"nnls"`` or ``"bvls"``.
    tol : ``lsq_linear``'s optimality tolerance (bvls); its default 1e-10 left residuals up to
        1e-5 on badly scaled box QPs (cond 1e6–1e8), 1e-14 solved them to 1e-15.
    max_iter : bvls iteration cap (``None``: ``10 m + 50``; scipy's own default ``m`` stopped a
        badly scaled m = 5 box QP after 5 iterations at residual 5e-6, 8 were needed).
    singular_rtol : ``M`` counts as singular when ``λ_min ≤ singular_rtol · λ_max``.
    prox_rho : proximal weight (relative to ``max(1, ‖M‖_max)``) for singular ``M``.
    prox_tol : stop the proximal iterations when the natural residual is below this.
    prox_max_iter : proximal iteration cap (→ ``Status.MAX_ITERATIONS``).
    """

    method: str = "auto"
    tol: float = 1e-14
    max_iter: int | None = None
    singular_rtol: float = 1e-12
    prox_rho: float = 1e-6
    prox_tol: float = 1e-12
    prox_max_iter: int = 200

    def __post_init__(self) -> None:
        if self.method not in _METHODS:
            raise ProblemError(f"method must be one of {', '.join(map(repr, _METHODS))}, got {self.method!r}")
        for name in ("tol", "singular_rtol", "prox_rho", "prox_tol"):
            positive(getattr(self, name), name)
        if self.max_iter is not None and (not isinstance(self.max_iter, (int, np.integer))
                                          or isinstance(self.max_iter, bool) or self.max_iter < 1):
            raise ProblemError(f"max_iter must be a positive integer or None, got {self.max_iter!r}")
        if (not isinstance(self.prox_max_iter, (int, np.integer)) or isinstance(self.prox_max_iter, bool)
                or self.prox_max_iter < 1):
            raise ProblemError(f"prox_max_iter must be an integer >= 1, got {self.prox_max_iter!r}")


class ScipyBackend(Backend):
    """Bounded least squares (nnls / bvls) on the Cholesky factor of ``M``; proximal iterations if singular."""

    name = "scipy"
    summary = "scipy nnls / lsq_linear(bvls) on the Cholesky factor; proximal-point iterations for singular M"
    requires = ("scipy",)
    install_hint = "pip install scipy"
    capabilities = Capabilities(symmetric_psd_only=True)
    Options = ScipyOptions

    def _prepare(self, problem):
        from scipy.linalg import solve_triangular
        from scipy.optimize import lsq_linear, nnls

        o = self.options
        M = 0.5 * (problem.M + problem.M.T)
        # components with lb = ub are fixed: eliminate them (bvls needs lb < ub)
        free = problem.lb < problem.ub
        Mf = M[np.ix_(free, free)]
        lb, ub = problem.lb[free], problem.ub[free]
        one_sided = bool(np.all(np.isfinite(lb)) and np.all(ub == np.inf))
        if o.method == "nnls" and not one_sided:
            raise ProblemError("method='nnls' needs finite lb and ub = +inf (an LCP or a shifted one); "
                               "use 'bvls' or 'auto'")
        method = o.method if o.method != "auto" else ("nnls" if one_sided else "bvls")
        eig = np.linalg.eigvalsh(Mf) if Mf.size else np.ones(1)
        singular = bool(eig[0] <= o.singular_rtol * max(eig[-1], np.finfo(float).tiny))
        rho = o.prox_rho * max(1.0, float(np.max(np.abs(M)))) if singular else 0.0
        L = np.linalg.cholesky(Mf + rho * np.eye(Mf.shape[0]))
        return {
            "M": M, "L": L, "Lt": np.ascontiguousarray(L.T), "rho": rho, "method": method, "lb": lb, "ub": ub,
            "free": free, "all_free": bool(np.all(free)), "M_fix": M[np.ix_(free, ~free)], "z_fix": problem.lb[~free],
            "solve_triangular": solve_triangular, "nnls": nnls, "lsq_linear": lsq_linear,
        }

    def _least_squares(self, state, q: np.ndarray) -> np.ndarray:
        """``argmin ½zᵀ(M + ρI)z + qᵀz`` over the box (``q`` of the full problem; fixed components stay)."""
        if state["all_free"]:
            return self._least_squares_free(state, q)
        z = np.empty(q.shape[0])
        free = state["free"]
        z[~free] = state["z_fix"]
        if np.any(free):
            z[free] = self._least_squares_free(state, q[free] + state["M_fix"] @ state["z_fix"])
        return z

    def _least_squares_free(self, state, q: np.ndarray) -> np.ndarray:
        b = -state["solve_triangular"](state["L"], q, lower=True, check_finite=False)
        if state["method"] == "nnls":
            lb = state["lb"]
            if np.any(lb):  # z = lb + u, u ≥ 0: b → b − Lᵀlb
                b = b - state["Lt"] @ lb
            u, _ = state["nnls"](state["Lt"], b)
            return lb + u
        cap = self.options.max_iter if self.options.max_iter is not None else 10 * b.shape[0] + 50
        res = state["lsq_linear"](state["Lt"], b, bounds=(state["lb"], state["ub"]), method="bvls",
                                  tol=self.options.tol, max_iter=cap)
        return res.x

    def _solve(self, state, problem, z0):
        q = problem.q
        if state["rho"] == 0.0:
            return RawSolution(self._least_squares(state, q), Status.SOLVED, iterations=1,
                               extras={"scipy_method": state["method"]})
        o, rho, M = self.options, state["rho"], state["M"]
        z = np.clip(np.zeros(problem.size) if z0 is None else np.asarray(z0, dtype=float), problem.lb, problem.ub)
        residual = np.inf
        for k in range(1, o.prox_max_iter + 1):
            z = self._least_squares(state, q - rho * z)
            residual = natural_residual(M, q, problem.lb, problem.ub, z)
            if residual <= o.prox_tol:
                return RawSolution(z, Status.SOLVED, iterations=k,
                                   extras={"scipy_method": state["method"], "prox_rho": rho})
        return RawSolution(
            z, Status.MAX_ITERATIONS, iterations=o.prox_max_iter,
            message=(f"scipy: {o.prox_max_iter} proximal iterations on singular M left residual {residual:.1e}, "
                     f"|z| = {np.max(np.abs(z)):.1e} (growing iterates mean the problem has no solution)"),
            extras={"scipy_method": state["method"], "prox_rho": rho},
        )
