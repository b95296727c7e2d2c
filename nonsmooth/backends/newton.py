"""Semismooth Newton method for box VIs (Fischer–Burmeister or min-map), with line search.

The box VI ``w = Mz + q, −w ∈ N_[lb,ub](z)`` is written as a nonsmooth equation
``Φ(z) = 0`` with one of two reformulations (``merit`` option):

``"fischer_burmeister"`` (default)
    With ``φ(a, b) = a + b − √(a² + b²)`` (``φ = 0`` ⇔ ``a ≥ 0, b ≥ 0, ab = 0``),
    the box generalisation of Billups (1995) / Kanzow::

        ψ_i = −φ(ub_i − z_i, −w_i)   (ψ_i = w_i if ub_i = ∞)
        Φ_i = φ(z_i − lb_i, ψ_i)     (Φ_i = ψ_i if lb_i = −∞)

    which is the plain FB function ``φ(z_i, w_i)`` of the LCP when ``lb = 0, ub = ∞``.
    Its merit ``θ = ½‖Φ‖²`` is continuously differentiable, so the method is
    globalised as in De Luca–Facchinei–Kanzow (1996): Newton direction
    ``J d = −Φ`` (``J ∈ ∂Φ``, chosen as ``(1 − 1/√2, 1 − 1/√2)`` at the kink of
    ``φ``), replaced by ``−∇θ`` when it is not a descent direction, and an
    Armijo backtracking ``θ(z + t d) ≤ θ(z) + σ t ∇θᵀd``. (The descent test is
    the scale-free angle condition ``∇θᵀd ≤ −ρ ‖∇θ‖ ‖d‖`` rather than DFK's
    ``−ρ ‖d‖^p``, which rejects good Newton steps on scaled variables.) For P-matrix
    (and monotone) problems every stationary point of ``θ`` solves the problem.

``"min"``
    The natural map ``Φ(z) = z − mid(lb, ub, z − w)`` (``mid`` = projection onto
    the box). Its generalized Jacobian has row ``M_i`` where ``z_i − w_i`` is
    strictly inside the bounds and ``e_i`` elsewhere, so each Newton step solves
    the linear system of one active-set guess; the Armijo test is
    ``θ(z + t d) ≤ (1 − 2σt) θ(z)``. Local quadratic convergence, no global
    guarantee (it can stall on non-P problems).

The iteration runs on the Ruiz-equilibrated problem (:func:`equilibrate`),
which leaves the solutions unchanged up to an exact power-of-two scaling of
``z``; badly scaled ``M`` (entries from 1e-5 to 1e5) would otherwise stall the
FB merit. In both, once the natural residual is below ``1e-3`` a min-map step is tried
and kept if it lowers the residual: with the active set identified this ends
the iteration at machine precision. Stopping test: scaled natural residual
``‖z − Π(z − w)‖∞ / (1 + ‖q‖∞) ≤ tol``; the returned ``z`` is projected onto the
box (the FB iterates may lie a rounding error outside it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import number_in, positive_int
from ..onestep import Status, natural_residual
from .base import Backend, Capabilities, RawSolution

_SIGMA = 1e-4  # Armijo constant
_BETA = 0.5  # backtracking factor
_RHO = 1e-8  # angle test of the Newton direction: ∇θᵀd ≤ −ρ ‖∇θ‖ ‖d‖ (scale-free)
_KINK = 1.0 - 1.0 / np.sqrt(2.0)


def _fb(a, b):
    """φ(a, b) and its partial derivatives (the kink ``a = b = 0`` gets ``1 − 1/√2``)."""
    r = np.hypot(a, b)
    safe = np.where(r > 0.0, r, 1.0)
    da = np.where(r > 0.0, 1.0 - a / safe, _KINK)
    db = np.where(r > 0.0, 1.0 - b / safe, _KINK)
    return a + b - r, da, db


def equilibrate(M, passes: int = 8):
    """Ruiz equilibration: powers of two ``d, e`` with ``max |d_i M_ij e_j|`` ≈ 1 in every row and column.

    ``(diag(d) M diag(e), d q, [lb/e, ub/e])`` has the solutions ``y = z / e``:
    positive row factors keep the signs of ``w``, positive column factors map the
    box onto a box. Powers of two make the scaling exact in floating point.
    """
    m = M.shape[0]
    d, e = np.ones(m), np.ones(m)
    A = np.abs(M)
    for _ in range(passes):
        S = d[:, None] * A * e[None, :]
        r, c = S.max(axis=1), S.max(axis=0)
        d /= np.sqrt(np.where(r > 0, r, 1.0))
        e /= np.sqrt(np.where(c > 0, c, 1.0))
    return 2.0 ** np.round(np.log2(d)), 2.0 ** np.round(np.log2(e))


class _Problem:
    """Fixed data of one box VI, equilibrated (:func:`equilibrate`): the iteration runs on ``y = z / e``."""

    def __init__(self, M, lb, ub):
        self.d, self.e = equilibrate(M)
        self.M = self.d[:, None] * M * self.e[None, :]
        self.lb, self.ub = lb / self.e, ub / self.e
        self.has_lb, self.has_ub = np.isfinite(lb), np.isfinite(ub)
        self.lb0 = np.where(self.has_lb, self.lb, 0.0)
        self.ub0 = np.where(self.has_ub, self.ub, 0.0)
        self.eye = np.eye(lb.shape[0])

    def project(self, z):
        return np.clip(z, self.lb, self.ub)

    def natural(self, z, w):
        return z - np.clip(z - w, self.lb, self.ub)

    def fb(self, z, w):
        """``Φ(z)`` and the diagonal factors ``(Da, Db)`` of ``J = diag(Da) + diag(Db) M``."""
        inner, dc, dd = _fb(self.ub0 - z, -w)
        psi = np.where(self.has_ub, -inner, w)
        dpsi_z = np.where(self.has_ub, dc, 0.0)
        dpsi_w = np.where(self.has_ub, dd, 1.0)
        outer, da, db = _fb(z - self.lb0, psi)
        phi = np.where(self.has_lb, outer, psi)
        Da = np.where(self.has_lb, da + db * dpsi_z, dpsi_z)
        Db = np.where(self.has_lb, db * dpsi_w, dpsi_w)
        return phi, Da, Db

    def min_step(self, z, w, phi):
        """Newton step of the min-map: rows ``M_i`` where ``z_i − w_i`` is inside the box, else ``e_i``."""
        inside = ((z - w) > self.lb) & ((z - w) < self.ub)
        J = np.where(inside[:, None], self.M, self.eye)
        try:
            return np.linalg.solve(J, -phi)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(J, -phi, rcond=None)[0]


@dataclass(frozen=True)
class NewtonOptions:
    """Options of :class:`NewtonBackend`.

    Attributes
    ----------
    merit : {"fischer_burmeister", "min"}
    tol : float
        Target scaled natural residual.
    max_iterations : int
    line_search : bool
        Armijo backtracking on the merit function (off: full Newton steps).
    """

    merit: str = "fischer_burmeister"
    tol: float = 1e-12
    max_iterations: int = 100
    line_search: bool = True

    def __post_init__(self):
        if self.merit not in ("fischer_burmeister", "min"):
            raise ValueError(f"merit must be 'fischer_burmeister' or 'min', got {self.merit!r}")
        number_in(self.tol, "tol", 0, 1)
        positive_int(self.max_iterations, "max_iterations")
        if not isinstance(self.line_search, (bool, np.bool_)):
            raise ValueError(f"line_search must be True or False, got {self.line_search!r}")


class NewtonBackend(Backend):
    """Semismooth Newton on the box VI (see the module docstring for both merits)."""

    name = "newton"
    summary = "semismooth Newton (Fischer-Burmeister or min-map) with Armijo line search"
    capabilities = Capabilities()
    Options = NewtonOptions

    def _prepare(self, problem):
        return _Problem(problem.M, problem.lb, problem.ub)

    def _solve(self, state, problem, z0):
        p, o = state, self.options
        q = p.d * problem.q
        y = p.project(np.zeros(problem.size) if z0 is None else np.asarray(z0, dtype=float) / p.e)
        use_fb = o.merit == "fischer_burmeister"

        def residual(y):  # what the engine will check: the original problem's residual at z = e Π(y)
            return natural_residual(problem.M, problem.q, problem.lb, problem.ub, p.e * p.project(y))

        def done(y, it, status=Status.SOLVED, message=""):
            return RawSolution(p.e * p.project(y), status, iterations=it, message=message)

        for it in range(o.max_iterations + 1):
            w = p.M @ y + q
            res = residual(y)
            if res <= o.tol:
                return done(y, it)
            if it == o.max_iterations:
                break
            if self.time_is_up():
                return done(y, it, Status.TIME_LIMIT, f"stopped at time_limit = {self.time_limit:g} s after {it} "
                                                      f"iterations (residual {res:.3g})")
            nat = p.natural(y, w)
            if res < 1e-3:  # try to finish with the active set of the natural map
                y_try = y + p.min_step(y, w, nat)
                if residual(y_try) <= o.tol:
                    return done(y_try, it + 1)
            if use_fb:
                phi, Da, Db = p.fb(y, w)
                J = Db[:, None] * p.M
                J[np.diag_indices_from(J)] += Da
                grad = J.T @ phi
                try:
                    d = np.linalg.solve(J, -phi)
                    if not np.all(np.isfinite(d)) or grad @ d > -_RHO * np.linalg.norm(grad) * np.linalg.norm(d):
                        d = -grad
                except np.linalg.LinAlgError:
                    d = -grad
                theta, slope = 0.5 * float(phi @ phi), float(grad @ d)
                merit = lambda yt: 0.5 * float(np.sum(p.fb(yt, p.M @ yt + q)[0] ** 2))  # noqa: E731
            else:
                phi = nat
                d = p.min_step(y, w, phi)
                theta = 0.5 * float(phi @ phi)
                slope = -2.0 * theta
                merit = lambda yt: 0.5 * float(np.sum(p.natural(yt, p.M @ yt + q) ** 2))  # noqa: E731
            t = 1.0
            if o.line_search:
                while merit(y + t * d) > theta + _SIGMA * t * slope:
                    t *= _BETA
                    if t < 1e-12:
                        return done(y, it, Status.FAILED, f"line search failed at residual {res:.3g} (the rounding "
                                                          f"floor, or a stationary point of the {o.merit} merit)")
            y = y + t * d
        return done(y, o.max_iterations, Status.MAX_ITERATIONS,
                    f"no convergence in {o.max_iterations} iterations (residual {res:.3g})")
