"""Enumeration of complementary index sets: every solution of a small one-step problem.

Each component ``i`` of ``w = Mz + q`` is in one of three branches:

* ``L``: ``z_i = lb_i`` and ``w_i ≥ 0`` (only if ``lb_i`` is finite),
* ``U``: ``z_i = ub_i`` and ``w_i ≤ 0`` (only if ``ub_i`` is finite),
* ``F``: ``w_i = 0`` and ``z_i ∈ [static_lb_i, static_ub_i]``.

With the static interval equal to ``[lb_i, ub_i]`` (the default) this is the box
VI ``−w ∈ N_[lb,ub](z)``, the LCP for ``lb = 0, ub = ∞``. A static interval
*larger* than ``[lb, ub]`` is the non-monotone stiction law (``z = ub`` if
``w < 0``, ``z = lb`` if ``w > 0``, ``z`` anywhere in the static interval if
``w = 0``), whose one-step problem may have several solutions.

Every combination of branches (``3^m`` for a finite box, ``2^m`` for an LCP) is
one small linear system ``M_FF z_F = −(q_F + M_FC z_C)`` for its free set ``F``;
the combinations with the same number of free components go to numpy as one
batched solve (m = 12, measured on a busy 2-core machine: 0.06 s for an LCP,
3.3 s for a box). Every candidate is then verified against all branch
conditions. When some ``M_FF`` of a batch is singular, the batch is solved in
the least-squares sense (pseudo-inverse) and the verification keeps only the
consistent ones; when the solutions of a branch form a continuum (e.g.
``z₁ + z₂ = 1``) only that minimum-norm representative is returned, and the
continuum's vertices usually appear through neighbouring branches. Solutions
are deduplicated.

The work is capped: more than ``max_branches`` index sets (default
:data:`MAX_BRANCHES` = 3^12, what the ``enum`` backend's ``max_size = 12`` allows
for a box) is refused with a :class:`~nonsmooth.errors.ProblemError` before any
is visited — a non-monotone Stiction law on ``m = 14`` components would be 3^14
index sets per step (14 s per step measured) — and ``should_stop`` (a callable,
checked between batches) ends a long enumeration at a time limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import number_in, positive_int
from ..errors import ProblemError
from ..onestep import Status, branch_count
from .base import Backend, Capabilities, RawSolution

#: Branch codes of one component.
AT_LB, AT_UB, FREE = 0, 1, 2
#: Most index sets :func:`enumerate_solutions` visits (3^12: a doubly bounded problem of size 12).
MAX_BRANCHES = 3 ** 12


class EnumerationStopped(Exception):
    """``should_stop()`` said so between two batches (a time limit)."""


def enumerate_solutions(M, q, lb, ub, static_lb=None, static_ub=None, tol: float = 1e-10, *,
                        max_branches: int = MAX_BRANCHES, should_stop=None) -> list[np.ndarray]:
    """Every solution of ``w = Mz + q`` with the per-component branches of the module docstring.

    Parameters
    ----------
    M : (m, m) array
    q, lb, ub : (m,) arrays (bounds may be infinite)
    static_lb, static_ub : (m,) arrays, optional
        The interval allowed when ``w_i = 0``; default ``[lb, ub]`` (the box VI).
        Must contain ``[lb, ub]``.
    tol : float
        Tolerance of the branch conditions: the largest violation (``−w_i`` at a
        lower bound, ``w_i`` at an upper bound, ``|w_i|`` for a free component)
        must be ``≤ tol (1 + ‖q‖∞)``, the scaling of
        :func:`~nonsmooth.onestep.natural_residual`; also the relative tolerance
        of the range check and of deduplication.
    max_branches : int
        Refuse (ProblemError) a problem with more index sets than this.
    should_stop : callable, optional
        Called between batches; ``True`` raises :class:`EnumerationStopped`.

    Returns
    -------
    list of (m,) arrays
        The distinct solutions, in enumeration order (fewest free components
        first); empty if there is none.
    """
    M = np.asarray(M, dtype=float)
    q = np.asarray(q, dtype=float)
    lb = np.asarray(lb, dtype=float)
    ub = np.asarray(ub, dtype=float)
    m = q.shape[0]
    slb = lb if static_lb is None else np.asarray(static_lb, dtype=float)
    sub = ub if static_ub is None else np.asarray(static_ub, dtype=float)
    count = branch_count(lb, ub)  # the product of the allowed branches below
    if count > max_branches:
        raise ProblemError(
            f"enumerating every solution of this m = {m} one-step problem means {count} index sets (each "
            f"component at its lower bound, its upper bound, or free), more than the cap of {max_branches}; "
            f"a non-monotone law (Stiction) on more than 12 components cannot be enumerated per step: "
            f"use its Filippov reduction law.filippov() (a monotone Relay) or fewer components")
    qscale = float(np.abs(q).max(initial=0.0))
    # branch codes per component: 0 = z at lb (w >= 0), 1 = z at ub (w <= 0), 2 = w = 0 (z free);
    # lb = ub is the one bound branch, without a sign condition
    allowed = [[k for k, ok in ((AT_LB, np.isfinite(lb[i])), (AT_UB, np.isfinite(ub[i]) and ub[i] != lb[i]),
                                (FREE, True)) if ok]
               for i in range(m)]
    codes = np.stack(np.meshgrid(*allowed, indexing="ij"), axis=-1).reshape(-1, m).astype(np.int8)
    fixed = lb == ub
    n_free = (codes == FREE).sum(axis=1)
    found: list[np.ndarray] = []
    for size in range(m + 1):  # rows with the same number of free components: one batched solve
        if should_stop is not None and should_stop():
            raise EnumerationStopped
        rows = codes[n_free == size]
        if rows.shape[0] == 0:
            continue
        Z = np.where(rows == AT_LB, lb, np.where(rows == AT_UB, ub, 0.0))
        ok = np.ones(rows.shape[0], dtype=bool)
        if size:
            F = np.nonzero(rows == FREE)[1].reshape(-1, size)
            rhs = -np.take_along_axis(Z @ M.T + q, F, axis=1)  # −(q_F + M_FC z_C)
            MFF = M[F[:, :, None], F[:, None, :]]
            try:
                zF = np.linalg.solve(MFF, rhs[:, :, None])
                zF += np.linalg.solve(MFF, rhs[:, :, None] - MFF @ zF)  # one step of iterative refinement
                zF = zF[:, :, 0]
            except np.linalg.LinAlgError:  # some M_FF singular: least squares, verified below
                zF = (np.linalg.pinv(MFF) @ rhs[:, :, None])[:, :, 0]
            ok &= np.isfinite(zF).all(axis=1)
            zF = np.where(np.isfinite(zF), zF, 0.0)
            lo, hi = slb[F], sub[F]
            zscale = tol * (1.0 + np.abs(zF))
            ok &= ((zF >= lo - zscale) & (zF <= hi + zscale)).all(axis=1)
            np.put_along_axis(Z, F, np.clip(zF, lo, hi), axis=1)
        W = Z @ M.T + q
        violation = np.where(rows == AT_LB, -W, np.where(rows == AT_UB, W, np.abs(W)))
        violation[:, fixed] = np.where(rows[:, fixed] == FREE, violation[:, fixed], 0.0)
        ok &= violation.max(axis=1, initial=0.0) <= tol * (1.0 + qscale)
        for z in Z[ok]:
            if not any(np.abs(z - s).max() <= 10 * tol * (1.0 + np.abs(s).max()) for s in found):
                found.append(z + 0.0)  # a copy, without negative zeros
    return found


@dataclass(frozen=True)
class EnumerationOptions:
    """Options of :class:`EnumerationBackend`.

    Attributes
    ----------
    max_size : int
        Largest ``m`` accepted (the work grows like ``3^m`` for a box, ``2^m`` for an LCP).
    tol : float
        Relative tolerance of the branch checks (see :func:`enumerate_solutions`).
    """

    max_size: int = 12
    tol: float = 1e-10

    def __post_init__(self):
        positive_int(self.max_size, "max_size")
        number_in(self.tol, "tol", 0, 1)


class EnumerationBackend(Backend):
    """All solutions by enumerating complementary index sets (small ``m`` only).

    ``OneStepResult.solutions`` holds every solution; ``z`` is the one nearest
    the warm start ``z0`` if given, else the first found.
    """

    name = "enum"
    summary = "enumerates complementary index sets; returns all solutions (m <= max_size)"
    capabilities = Capabilities(all_solutions=True)
    Options = EnumerationOptions

    def rejection(self, problem):
        reason = super().rejection(problem)
        if reason is None and problem.size > self.options.max_size:
            reason = (
                f"m = {problem.size} exceeds max_size = {self.options.max_size} (enumeration visits up to "
                f"3^m index sets); use 'lemke' for one solution, or raise the enum option max_size"
            )
        return reason

    def _solve(self, state, problem, z0):
        try:
            sols = enumerate_solutions(problem.M, problem.q, problem.lb, problem.ub, tol=self.options.tol,
                                       max_branches=max(MAX_BRANCHES, problem.branches),
                                       should_stop=self.time_is_up)
        except EnumerationStopped:
            return RawSolution(None, Status.TIME_LIMIT, message=f"enumeration stopped at time_limit = "
                                                                f"{self.time_limit:g} s")
        if not sols:
            return RawSolution(None, Status.INFEASIBLE, message="no complementary index set gives a solution")
        if z0 is not None and len(sols) > 1:
            sols.sort(key=lambda s: float(np.max(np.abs(s - z0))))
        return RawSolution(sols[0], solutions=tuple(sols), iterations=len(sols))
