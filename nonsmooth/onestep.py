"""One-step problems: the small complementarity problem solved at every time step.

Every problem here is a box-constrained affine variational inequality (Siconos'
*relay* convention)::

    w = M z + q,      -w ∈ N_[lb, ub](z),

i.e. for each component ``i``::

    lb_i < z_i < ub_i  ⇒  w_i = 0,     z_i = lb_i  ⇒  w_i ≥ 0,     z_i = ub_i  ⇒  w_i ≤ 0.

Bounds may be infinite. ``lb = 0, ub = +∞`` is the linear complementarity
problem LCP(M, q): ``z ≥ 0, w = Mz + q ≥ 0, zᵀw = 0``. Both are equivalent to the
fixed point ``z = Π_[lb,ub](z − w)``, whose defect is the one residual used for
every backend (:func:`natural_residual`), recomputed here and never taken from
the backend.

When ``M`` is symmetric positive semidefinite the problem is the optimality
condition of the box QP ``min ½ zᵀMz + qᵀz  s.t.  lb ≤ z ≤ ub``, the route by which
QP solvers become one-step backends. :func:`relay_to_lcp` is the reduction of a
bounded box VI to an LCP of twice the size with unknowns ``(z − lb, μ)``::

    M_lcp = [[M, I], [−I, 0]],     q_lcp = [q + M lb ; ub − lb].

**Uniqueness is a property of the problem, not of the backend.** When ``M`` is a
P-matrix (every principal minor positive) the box VI has exactly one solution
for every ``q`` and every box (:func:`is_p_matrix`; a positive definite symmetric
part suffices, else the minors are checked up to :data:`P_TEST_MAX_SIZE`).
Otherwise the problem may have several solutions (e.g. ``w = −z + q`` on
``[−1, 1]``, up to three); the one-step layer
(:class:`~nonsmooth.backends.base.Prepared`) then enumerates every solution when the
enumeration is small (:func:`uniqueness_check`, at most
:data:`ENUMERATION_MAX_BRANCHES` index sets), returns them all in
``OneStepResult.solutions`` in one canonical order, flags ``ambiguous`` and picks
``z`` by the documented mode policy (:mod:`nonsmooth.modes`) — the same answer
whichever backend was asked for.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ._validate import as_matrix, as_vector
from .errors import ProblemError

#: Default acceptance threshold on the scaled natural-map residual.
DEFAULT_TOL = 1e-9
#: Largest ``m`` whose principal minors :func:`is_p_matrix` checks (``2^m − 1`` determinants, ≈2 ms at 12).
P_TEST_MAX_SIZE = 12
#: Largest number of complementary index sets (``∏ branches per component``: 2 for an LCP component,
#: 3 for a doubly bounded one) enumerated to decide uniqueness of a non-P problem: 3^8 ≈ 50 ms per solve
#: (numpy, measured), 2^12 (an LCP of size 12) ≈ 11 ms.
ENUMERATION_MAX_BRANCHES = 3 ** 8


class Status(str, enum.Enum):
    """Outcome of one solve, as judged by nonsmooth (not by the backend)."""

    SOLVED = "solved"  #: residual within tolerance
    INACCURATE = "inaccurate"  #: the backend returned a point whose residual exceeds the tolerance
    INFEASIBLE = "infeasible"  #: the backend proved (or pivoting indicates) there is no solution
    MAX_ITERATIONS = "max_iterations"  #: iteration or pivot cap reached
    FAILED = "failed"  #: the backend raised, returned nothing, or returned non-finite values
    TIME_LIMIT = "time_limit"  #: the solve was stopped at its ``time_limit`` (no answer in time)

    def __str__(self) -> str:  # pragma: no cover - cosmetic
        return self.value


@dataclass(frozen=True, eq=False)
class BoxVI:
    """Box-constrained affine variational inequality ``-(Mz + q) ∈ N_[lb,ub](z)``.

    Parameters
    ----------
    M : (m, m) array
    q : (m,) array
    lb, ub : (m,) arrays, entries may be ``-inf`` / ``+inf``; ``lb ≤ ub``.
    """

    M: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray

    @classmethod
    def from_arrays(cls, M, q, lb, ub) -> "BoxVI":
        """Validate and build (scalars broadcast for ``lb``/``ub``)."""
        M = as_matrix(M, "M")
        m = M.shape[0]
        if M.shape != (m, m):
            raise ProblemError(f"M must be square, got shape {M.shape}")
        q = as_vector(q, "q", size=m)
        lb = as_vector(lb, "lb", size=m, allow_inf=True)
        ub = as_vector(ub, "ub", size=m, allow_inf=True)
        if np.any(lb > ub):
            i = int(np.argmax(lb > ub))
            raise ProblemError(f"lb must not exceed ub, but lb[{i}] = {lb[i]} > ub[{i}] = {ub[i]}")
        if np.any(lb == np.inf) or np.any(ub == -np.inf):
            raise ProblemError("lb must be < +inf and ub > -inf in every component")
        return cls(M, q, lb, ub)

    @classmethod
    def lcp(cls, M, q) -> "BoxVI":
        """The LCP ``0 ≤ z ⊥ Mz + q ≥ 0`` as a box VI with ``lb = 0, ub = ∞``."""
        M = as_matrix(M, "M")
        m = M.shape[0]
        return cls.from_arrays(M, q, np.zeros(m), np.full(m, np.inf))

    @property
    def size(self) -> int:
        return self.q.shape[0]

    def with_q(self, q: np.ndarray) -> "BoxVI":
        """The same ``M, lb, ub`` (and their cached structure) with another ``q``, unvalidated.

        The per-solve constructor of :class:`~nonsmooth.backends.base.Prepared`: it fills
        the frozen instance's ``__dict__`` directly (a frozen dataclass ``__init__`` costs
        ~1.5 µs, this ~0.3 µs) and carries over ``is_lcp``/``is_symmetric``/``is_psd``,
        which do not depend on ``q``.
        """
        new = object.__new__(BoxVI)
        new.__dict__.update(self.__dict__)
        new.__dict__["q"] = q
        return new

    @cached_property
    def is_lcp(self) -> bool:
        return bool(np.all(self.lb == 0.0) and np.all(self.ub == np.inf))

    @cached_property
    def is_symmetric(self) -> bool:
        return is_symmetric(self.M)

    @cached_property
    def is_psd(self) -> bool:
        """Symmetric part positive semidefinite (monotone problem)."""
        return is_psd(self.M)

    @cached_property
    def is_p(self) -> bool | None:
        """:func:`is_p_matrix` of ``M``: ``True`` means one solution for every ``q`` (``None``: not decided)."""
        return is_p_matrix(self.M)

    @cached_property
    def branches(self) -> int:
        """Number of complementary index sets an enumeration visits (see :func:`branch_count`)."""
        return branch_count(self.lb, self.ub)


def is_symmetric(M: np.ndarray, rtol: float = 1e-10) -> bool:
    """``‖M − Mᵀ‖_max ≤ rtol · max(1, ‖M‖_max)``."""
    scale = max(1.0, float(np.max(np.abs(M)))) if M.size else 1.0
    return bool(np.max(np.abs(M - M.T), initial=0.0) <= rtol * scale)


def is_psd(M: np.ndarray, rtol: float = 1e-10) -> bool:
    """Smallest eigenvalue of ``(M + Mᵀ)/2`` ≥ ``−rtol · max(1, ‖M‖)``."""
    if M.size == 0:
        return True
    sym = 0.5 * (M + M.T)
    lam_min = float(np.linalg.eigvalsh(sym)[0])
    return lam_min >= -rtol * max(1.0, float(np.max(np.abs(M))))


def is_p_matrix(M: np.ndarray, rtol: float = 1e-12) -> bool | None:
    """Whether every principal minor of ``M`` is positive (a P-matrix).

    Then ``w = Mz + q, −w ∈ N_[lb,ub](z)`` has exactly one solution for every ``q`` and every box.
    A positive definite symmetric part proves it at once (one Cholesky factorization); otherwise the
    ``2^m − 1`` principal minors are computed for ``m ≤`` :data:`P_TEST_MAX_SIZE`, each required to
    exceed ``rtol · max(1, ‖M‖_max)^k`` (``k`` its order). Returns ``None`` for a larger ``M`` whose
    symmetric part is not positive definite (undecided: the test costs ``2^m`` determinants).
    """
    m = M.shape[0]
    if m == 0:
        return True
    if m <= 2:  # scalar arithmetic: the common small cases at a fraction of a numpy call
        v = M.tolist()
        scale = max(1.0, *(abs(x) for row in v for x in row))
        if m == 1:
            return bool(v[0][0] > rtol * scale)
        (a, b), (c, d) = v
        return bool(a > rtol * scale and d > rtol * scale and a * d - b * c > rtol * scale * scale)
    try:
        np.linalg.cholesky(M + M.T)  # a positive definite symmetric part: P
        return True
    except np.linalg.LinAlgError:
        pass
    scale = max(1.0, float(np.max(np.abs(M))))
    if m > P_TEST_MAX_SIZE:
        return None
    from itertools import combinations

    scaled = M / scale  # minors of M / s are those of M over s^k: no overflow of s^k for a huge M
    for k in range(1, m + 1):
        idx = np.array(list(combinations(range(m), k)), dtype=np.intp)
        minors = np.linalg.det(scaled[idx[:, :, None], idx[:, None, :]])
        if not np.all(minors > rtol):
            return False
    return True


def branch_count(lb: np.ndarray, ub: np.ndarray) -> int:
    """``∏_i (1 + [lb_i finite] + [ub_i finite and ub_i ≠ lb_i])``: the index sets an enumeration visits."""
    lb_f = np.isfinite(lb)
    ub_f = np.isfinite(ub) & (ub != lb)
    return int(np.prod(1 + lb_f.astype(np.int64) + ub_f.astype(np.int64), dtype=object))


def uniqueness_check(problem: "BoxVI", max_branches: int = ENUMERATION_MAX_BRANCHES) -> str:
    """How the one-step layer decides whether ``problem`` has one solution, from its ``M`` and bounds alone.

    ``"p_matrix"``: ``M`` is a P-matrix, the solution is unique for every ``q``;
    ``"enumerate"``: it is not (or not provably), and at most ``max_branches`` index sets
    are enumerated per solve to find every solution;
    ``"undecided"``: neither (too large to enumerate); the backend's one solution is used.
    """
    if problem.is_p:
        return "p_matrix"
    if problem.branches <= max_branches:
        return "enumerate"
    return "undecided"


def canonical_order(solutions) -> list[np.ndarray]:
    """Solutions sorted lexicographically (componentwise ascending): one order, whatever produced them."""
    return sorted((np.asarray(s, dtype=float) for s in solutions), key=lambda s: tuple(s.tolist()))


def natural_residual(M: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray, z: np.ndarray) -> float:
    """Scaled natural-map residual ``‖z − Π_[lb,ub](z − w)‖∞ / (1 + ‖q‖∞)``, ``w = Mz + q``.

    Zero exactly at solutions; the scaling makes it comparable across problems
    of very different magnitudes. Returns ``inf`` for a non-finite ``z``.
    """
    if z is None or not np.all(np.isfinite(z)):
        return float("inf")
    w = M @ z + q
    r = z - np.clip(z - w, lb, ub)
    return float(np.max(np.abs(r), initial=0.0)) / (1.0 + float(np.max(np.abs(q), initial=0.0)))


def relay_to_lcp(problem: BoxVI) -> tuple[np.ndarray, np.ndarray]:
    """LCP of size ``2m`` equivalent to a box VI with finite bounds (unknowns ``(z − lb, μ)``).

    ``μ = ub − z ≥ 0`` pairs with ``ν``, the negative part of ``w``; a solution
    ``(u, μ)`` gives ``z = lb + u``. Raises ProblemError when a bound is infinite
    (use :meth:`BoxVI.lcp` for the one-sided case).
    """
    if not (np.all(np.isfinite(problem.lb)) and np.all(np.isfinite(problem.ub))):
        raise ProblemError("relay_to_lcp needs finite lb and ub; an LCP (lb=0, ub=inf) needs no reduction")
    m = problem.size
    eye = np.eye(m)
    M_lcp = np.block([[problem.M, eye], [-eye, np.zeros((m, m))]])
    q_lcp = np.concatenate([problem.q + problem.M @ problem.lb, problem.ub - problem.lb])
    return M_lcp, q_lcp


@dataclass(frozen=True)
class OneStepResult:
    """Solution of one one-step problem.

    Attributes
    ----------
    z, w : (m,) arrays
        The solution and ``w = Mz + q`` (recomputed here).
    status : Status
    success : bool
        ``status == Status.SOLVED``.
    residual : float
        :func:`natural_residual`, recomputed by nonsmooth.
    iterations : int
        Pivots, sweeps or solver iterations, as reported by the backend (``0`` if none).
    backend : str
        Name of the backend that produced ``z`` (for ``auto``, the one it picked).
    solve_time : float
        Seconds spent in the backend call.
    message : str
    solutions : tuple of arrays
        Every solution, in canonical order, when the problem is not a P-matrix problem and
        small enough to enumerate (whatever the backend); else ``(z,)``.
    extras : dict
        Raw backend output; ``extras["uniqueness"]`` says how uniqueness was decided
        (:func:`uniqueness_check`).
    unique : bool or None
        ``True``: this is the only solution (P-matrix, or the enumeration found one);
        ``False``: several solutions (``z`` is the mode policy's pick); ``None``: not decided
        (not a P-matrix and too large to enumerate) or not solved.
    """

    z: np.ndarray
    w: np.ndarray
    status: Status
    residual: float
    iterations: int
    backend: str
    solve_time: float
    message: str = ""
    solutions: tuple = ()
    extras: dict[str, Any] = field(default_factory=dict)
    unique: bool | None = None

    @property
    def success(self) -> bool:
        return self.status is Status.SOLVED

    @property
    def ambiguous(self) -> bool:
        """Several solutions: ``z`` was chosen by the mode policy (:mod:`nonsmooth.modes`)."""
        return self.unique is False

    @classmethod
    def _build(cls, **fields) -> "OneStepResult":
        """Construct without the frozen ``__init__`` (≈3 µs of ``object.__setattr__`` calls per solve).

        Every field must be given; the instance is as immutable as one built normally.
        """
        new = object.__new__(cls)
        new.__dict__.update(fields)
        return new
