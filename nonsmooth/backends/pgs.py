"""Projected Gauss–Seidel (PGS) for box VIs, with a convergence check.

One sweep updates each component in turn with the latest values of the others::

    z_i ← Π_[lb_i, ub_i]( z_i − ω (M_i z + q_i) / M_ii ),      i = 1, …, m,

with relaxation ``0 < ω < 2``. For symmetric positive semidefinite ``M`` with a
positive diagonal this is the projected SOR method for the box QP
``min ½ zᵀMz + qᵀz`` and converges (Cryer 1971; Cottle–Pang–Stone §5.2); for a
strictly diagonally dominant ``M`` with positive diagonal (an H-matrix) it is a
contraction. Other monotone non-symmetric problems may not converge, so the
backend accepts only monotone problems of those two classes (and says why
it rejects the others).

Convergence check: when the largest change in a sweep falls below
``tol · (1 + ‖z‖∞)``, the scaled natural residual
``‖z − Π(z − w)‖∞ / (1 + ‖q‖∞)`` is computed and the iteration stops once it is
``≤ tol``. The kernel :func:`pgs_kernel` is plain Python/numpy that numba
compiles unchanged (:func:`compiled_pgs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import number_in, positive_int
from ..onestep import Status
from .base import Backend, Capabilities, RawSolution

CONVERGED, SWEEP_CAP = 0, 2


def pgs_kernel(M, q, lb, ub, z0, tol, max_sweeps, omega):
    """Projected Gauss–Seidel; returns ``(z, code, sweeps)`` (code 0 converged, 2 sweep cap).

    Parameters
    ----------
    M : (m, m) float64 array with positive diagonal
    q, lb, ub, z0 : (m,) float64 arrays (``z0`` is the start, projected onto the box)
    tol : float
        Target scaled natural residual.
    max_sweeps : int
    omega : float
        Relaxation factor in ``(0, 2)``.
    """
    m = q.shape[0]
    z = np.minimum(np.maximum(z0, lb), ub)
    qnorm = 1.0 + np.max(np.abs(q))
    sweeps = 0
    while sweeps < max_sweeps:
        sweeps += 1
        change = 0.0
        for i in range(m):
            zi = z[i]
            new = min(max(zi - omega * (np.dot(M[i], z) + q[i]) / M[i, i], lb[i]), ub[i])
            z[i] = new
            change = max(change, abs(new - zi))
        if change <= tol * (1.0 + np.max(np.abs(z))):
            w = M @ z + q
            res = np.max(np.abs(z - np.minimum(np.maximum(z - w, lb), ub))) / qnorm
            if res <= tol:
                return z, CONVERGED, sweeps
    return z, SWEEP_CAP, sweeps


_JIT: dict = {}


def compiled_pgs():
    """``numba.njit(cache=True)(pgs_kernel)``, built once."""
    if "pgs" not in _JIT:
        import numba

        _JIT["pgs"] = numba.njit(cache=True)(pgs_kernel)
    return _JIT["pgs"]


@dataclass(frozen=True)
class PGSOptions:
    """Options of :class:`PGSBackend`.

    Attributes
    ----------
    tol : float
        Target scaled natural residual (below the engine's default acceptance 1e-9).
    max_sweeps : int
    relaxation : float
        ``ω ∈ (0, 2)``; 1 is plain Gauss–Seidel.
    compiled : bool
        numba-compiled kernel (default) or the same kernel in plain Python/numpy.
    """

    tol: float = 1e-11
    max_sweeps: int = 10_000
    relaxation: float = 1.0
    compiled: bool = True

    def __post_init__(self):
        number_in(self.tol, "tol", 0, 1)
        positive_int(self.max_sweeps, "max_sweeps")
        number_in(self.relaxation, "relaxation", 0, 2)
        if not isinstance(self.compiled, (bool, np.bool_)):
            raise ValueError(f"compiled must be True or False, got {self.compiled!r}")


class PGSBackend(Backend):
    """Projected Gauss–Seidel on the box VI, warm-started from ``z0``.

    Accepts monotone problems (``M + Mᵀ ⪰ 0``) whose ``M`` has a positive diagonal
    and is symmetric or strictly row diagonally dominant.
    """

    name = "pgs"
    summary = "projected Gauss-Seidel (numba); symmetric PSD or diagonally dominant M with positive diagonal"
    capabilities = Capabilities(monotone_only=True)
    Options = PGSOptions

    def rejection(self, problem):
        reason = super().rejection(problem)
        if reason is not None:
            return reason
        M = problem.M
        diag = np.diag(M)
        if np.any(diag <= 0.0):
            i = int(np.argmax(diag <= 0.0))
            return ("projected Gauss-Seidel divides by the diagonal, which must be positive, "
                    f"but M[{i}, {i}] = {diag[i]}; use lemke or newton")
        if not problem.is_symmetric and not np.all(diag > np.abs(M).sum(axis=1) - diag):
            return ("projected Gauss-Seidel may diverge on a non-symmetric M that is not strictly diagonally dominant; "
                    "use lemke or newton")
        return None

    def _prepare(self, problem):
        o = self.options
        kernel = compiled_pgs() if o.compiled else pgs_kernel
        start = np.ascontiguousarray(np.clip(0.0, problem.lb, problem.ub))
        return kernel, np.ascontiguousarray(problem.M), start

    def _solve(self, state, problem, z0):
        kernel, M, start = state
        o = self.options
        z_start = start if z0 is None else np.ascontiguousarray(z0, dtype=float)
        z, code, sweeps = kernel(M, np.ascontiguousarray(problem.q), problem.lb, problem.ub, z_start,
                                 float(o.tol), int(o.max_sweeps), float(o.relaxation))
        if code == CONVERGED:
            return RawSolution(z, iterations=sweeps)
        return RawSolution(z, Status.MAX_ITERATIONS, iterations=sweeps,
                           message=f"no convergence in {sweeps} sweeps (tol {o.tol:g})")
