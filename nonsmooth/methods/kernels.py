r"""The one-step solve of a time step, compiled once per machine (``numba.njit(cache=True)``).

These are the pieces every step loop shares — the compiled loop of
:mod:`nonsmooth.methods.compiled` calls them from machine code, the numpy
reference loop of :mod:`nonsmooth.methods.stepping` calls the very same
functions from Python — so the mode policy, the residual and the pivot cap
are written once.

A step's problem is the box VI of :mod:`nonsmooth.modes`::

    w = M z + q,     M = diag(s) W,   q = diag(s) q_step,

with per component the branches ``z = lb, w ≥ 0`` (mode ``LOWER``),
``z = ub, w ≤ 0`` (``UPPER``) and ``w = 0, z ∈ [lb_s, ub_s]`` (``INTERIOR``).

* :func:`solve_scalar` — ``m = 1``, scalars in and out: closed form (the
  projection ``Π_[lb,ub](−q/M)`` when monotone; otherwise the up-to-three branch
  points, and :func:`select` applies the mode policy).
* :func:`solve_box` — ``m > 1`` (monotone laws): the previous step's mode is
  tried first (:func:`mode_operator`: the interior components' linear solve as
  an affine map of ``q``, cached per mode when ``M`` is constant; then
  :func:`holds_by_operator` verifies the branch conditions), and Lemke's method
  on the box VI when the guess fails.
* The system-independent kernels a step may call — :func:`lemke_box`, :func:`mode_operator`,
  :func:`scalar_branches`, :func:`gauss_solve_inplace` — the compiled loops call through C entry points
  compiled once per machine apart from them (:mod:`nonsmooth.methods.entry`: a loop's first compile
  neither types nor code-generates them); from Python the same functions are called directly.
* :func:`residual_from` — the one residual of every loop: per component the
  distance to its nearest branch (:func:`branch_distance`), divided by ``scale + ‖q‖∞``
  (:func:`problem_size`; for a monotone law it vanishes exactly where
  :func:`nonsmooth.onestep.natural_residual` does), from ``w = Mz + q`` computed
  once per solve (:func:`affine`; the compiled loop's ``m > 1`` step reads the ``w`` that
  :func:`solve_box` left in its work arrays), as the modes are (:func:`modes_from`).
* :func:`solve_dense` — the Newton step's linear solve: cofactors for ``n = 2, 3`` far from singular, else
  :func:`gauss_solve` (elimination with partial pivoting).
* :func:`select` — the mode policy of :mod:`nonsmooth.modes` on a candidate list.
* :func:`crossed` — the user events' crossing rule (:func:`nonsmooth.events.crossed`, compiled).
* :func:`step_time` — ``t_k`` of the step grid.
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from .. import events as _events
from ..backends.lemke import (
    box_lcp_fill,
    box_lcp_map,
    default_max_pivots,
    lemke_affine_kernel,
    lemke_kernel,
    register_jitables,
)
from ..modes import ZERO_TOL
from ..results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER

_njit = numba.njit(cache=True)
#: The functions on every step's path are inlined into the loop (numba IR inlining: no call, no reference counting).
_inline = numba.njit(cache=True, inline="always")
register_jitables()
#: Lemke's kernels as numba jitables, each compiled once, with the first function that calls it — except
#: ``lemke_affine_kernel`` and the pivot cap, inlined: numba re-optimises and code-generates the code of every
#: library a library links, so each level of calls between the caller and ``lemke_kernel`` compiles it once
#: more. (The caller is :mod:`~nonsmooth.methods.entry`'s Lemke entry, compiled once per machine; before it,
#: every ``m > 1`` loop.)
_box_lcp_map, _box_lcp_fill, _lemke = box_lcp_map, box_lcp_fill, lemke_kernel
_lemke_affine = _inline(lemke_affine_kernel)
_max_pivots = _inline(default_max_pivots)
#: The crossing rule of user events, the same function the Python loops and the other methods call.
crossed = _inline(_events.crossed)


@_inline
def step_time(t0, h, t1, n_steps, k):
    """``t_k`` of the step grid: ``t0 + k h`` for ``k < n_steps``, ``t1`` from ``k = n_steps`` on.

    The shortened last step ends exactly at ``t1``. Every loop's times, and ``Grid.time``'s, come from here.
    """
    return t1 if k >= n_steps else t0 + k * h


@_inline
def problem_size(q, scale):
    """``scale + ‖q‖∞``: the size of a step problem every tolerance of the step is relative to.

    ``scale`` is the run's magnitude of ``y`` and ``λ`` in the model's units (``simulate(scale=)``, default 1),
    so a model written in other units, its ``scale`` changed with them, takes the same decisions.
    """
    qn = 0.0
    for i in range(q.shape[0]):
        qn = max(qn, abs(q[i]))
    return scale + qn


@_inline
def zero_tolerance(q, scale):
    """``ZERO_TOL (scale + ‖q‖∞)`` (:func:`problem_size`): below it ``|w_i|`` counts as zero."""
    return ZERO_TOL * problem_size(q, scale)


@_inline
def classify(w, tol):
    """Mode code of one component from its ``w``."""
    if w > tol:
        return MODE_LOWER
    if w < -tol:
        return MODE_UPPER
    return MODE_INTERIOR


@_inline
def branch_distance(w, z, lb, ub, slb, sub):
    """One component's distance to its nearest branch: ``min(lower, upper, static)``.

    ``lower = |z − lb| + max(0, −w)``, ``upper = |z − ub| + max(0, w)``,
    ``static = |w| + dist(z, [lb_s, ub_s])``; an infinite bound's branch is absent; NaN for NaN input.
    """
    if not (np.isfinite(w) and np.isfinite(z)):
        return np.nan
    lower = (abs(z - lb) if np.isfinite(lb) else np.inf) + max(0.0, -w)
    upper = (abs(z - ub) if np.isfinite(ub) else np.inf) + max(0.0, w)
    static = abs(w) + max(0.0, slb - z) + max(0.0, z - sub)
    return min(min(lower, upper), static)


@_inline
def affine(M, q, z, w):
    """``w = M z + q`` into ``w``, each row summed as ``q_i``, then ``+ M_ij z_j`` for ``j = 0 … m−1``."""
    m = q.shape[0]
    for i in range(m):
        acc = q[i]
        for j in range(m):
            acc += M[i, j] * z[j]
        w[i] = acc


@_inline
def residual_from(w, z, lb, ub, slb, sub, r, size):
    r"""``max_i branch_distance_i / size`` for ``w = Mz + q`` given, bounds of row ``r`` of the tables.

    ``size``: :func:`problem_size` (``scale + ‖q‖∞``), computed once per step by the caller. Zero exactly at
    solutions (for a monotone law where :func:`nonsmooth.onestep.natural_residual` vanishes); NaN anywhere
    gives NaN (never a pass). The bounds are ``(R, m)`` tables.
    """
    res = 0.0
    for i in range(w.shape[0]):
        d = branch_distance(w[i], z[i], lb[r, i], ub[r, i], slb[r, i], sub[r, i])
        if not d == d:
            return np.nan
        res = max(res, d)
    return res / size


@_inline
def modes_from(w, mode, tol):
    """Fill ``mode`` with the mode codes of ``w = Mz + q``, ``|w_i| ≤ tol`` zero (:func:`zero_tolerance`)."""
    for i in range(w.shape[0]):
        mode[i] = classify(w[i], tol)


@_inline
def modes_of(M, q, z, mode, scale):
    """:func:`modes_from` with ``w = Mz + q`` computed here (:func:`affine`)."""
    w = np.empty(q.shape[0])
    affine(M, q, z, w)
    modes_from(w, mode, zero_tolerance(q, scale))


@_njit
def select(Z, count, M, q, prev_mode, prev_z, first, scale):
    """Index of the candidate row of ``Z[:count]`` the mode policy keeps.

    Fewest components changing mode from ``prev_mode`` (on the first step:
    none counted), then the most interior (stuck) components, then the smallest
    ``max|z − prev_z|`` (on the first step: not counted); the first in order on ties.
    """
    m = q.shape[0]
    mode = np.empty(m, dtype=np.int8)
    best, b0, b1, b2 = 0, m + 1, m + 1, np.inf
    for c in range(count):
        modes_of(M, q, Z[c], mode, scale)
        changes, exterior, dz = 0, 0, 0.0
        for i in range(m):
            if not first and mode[i] != prev_mode[i]:
                changes += 1
            if mode[i] != MODE_INTERIOR:
                exterior += 1
            if not first:
                dz = max(dz, abs(Z[c, i] - prev_z[i]))
        if changes < b0 or (changes == b0 and (exterior < b1 or (exterior == b1 and dz < b2))):
            best, b0, b1, b2 = c, changes, exterior, dz
    return best


@_njit
def scalar_candidates(Ms, qs, lb, ub, slb, sub, prev_z, Z, scale):
    """The branch points of the scalar problem into ``Z[:, 0]``; returns their number (0–3).

    ``z = lb`` if ``M lb + q ≥ −tol``; ``z = −q/M`` if it lies in ``[lb_s, ub_s]``
    (any point of ``[lb_s, ub_s]`` when ``M = q = 0``: the one nearest ``prev_z``);
    ``z = ub`` if ``M ub + q ≤ tol``; duplicates within ``tol`` dropped.
    """
    tol = ZERO_TOL * (scale + abs(qs))
    count = 0
    if np.isfinite(lb) and Ms * lb + qs >= -tol:
        Z[count, 0] = lb
        count += 1
    if Ms != 0.0:
        u = -qs / Ms
        if slb <= u <= sub and (count == 0 or abs(Z[0, 0] - u) > tol):
            Z[count, 0] = u
            count += 1
    elif abs(qs) <= tol:
        Z[count, 0] = min(max(prev_z, slb), sub)
        count += 1
    if np.isfinite(ub) and Ms * ub + qs <= tol:
        dup = False
        for j in range(count):
            if abs(Z[j, 0] - ub) <= tol:
                dup = True
        if not dup:
            Z[count, 0] = ub
            count += 1
    return count


#: Work arrays of :func:`solve_box` for ``m`` components (:func:`box_work`): the interior index, the interior
#: system, the previous mode's solution, and the cache of mode operators (:func:`mode_operator`): per slot the
#: mode's code ``key`` (−1: empty), ``Z`` and ``z0``, and the system's right-hand sides ``R``; ``w = Mz + q``
#: of the solution found (:func:`affine`), which the loop's residual reads (:func:`residual_from`); Lemke's
#: reduction of the box VI to an LCP, flat (:func:`lcp_views`), and its size and components ``[n, comp…]``
#: (``n = 0``: not built; :func:`lemke_box`).
BoxWork = namedtuple("BoxWork", "idx A held key Z z0 R w lcp lcp_index")

#: Slots of the mode-operator cache (direct-mapped on the mode's base-3 code).
MODE_SLOTS = 64


@_njit
def box_work(m):
    """Preallocated work arrays of :func:`solve_box` (no allocation per step).

    The mode cache empty and no reduction kept: the state :func:`nonsmooth.methods.compiled.reset_work`
    restores for the next run.
    """
    key = np.full(MODE_SLOTS, -1, dtype=np.int64)  # every slot empty (run as Python too: 1 µs against 4 for a loop)
    lcp_index = np.empty(1 + 2 * m, dtype=np.int64)
    lcp_index[0] = 0
    return BoxWork(np.empty(m, dtype=np.int64), np.empty((m, m)), np.empty(m), key,
                   np.empty((MODE_SLOTS, m, m)), np.empty((MODE_SLOTS, m)), np.empty((m, m + 1)), np.empty(m),
                   np.empty(lcp_size(m)), lcp_index)


@_inline
def lcp_size(m):
    """Floats of the reduction's ``sign``, ``M_lcp``, ``offset``, ``z_base`` at most (:func:`lcp_views`, ``n ≤ 2m``)."""
    n = 2 * m
    return n + n * n + n + m


@_inline
def lcp_views(buf, n, m):
    """``(sign, M_lcp, offset, z_base)`` of the box VI's LCP of size ``n``, C-contiguous views into ``buf``.

    :func:`~nonsmooth.backends.lemke.box_reduction`'s arrays (``comp`` is in the box work's ``lcp_index``);
    ``sign`` at the start (``2m`` long: written before ``n`` is known).
    """
    a = 2 * m
    b = a + n * n
    c = b + n
    return buf[:n], buf[a:b].reshape((n, n)), buf[b:c], buf[c:c + m]


@_inline
def mode_code(mode):
    """The mode as a number ``Σ_i (mode_i + 1) 3^i ≥ 0`` (mode codes are −1, 0, 1)."""
    code = 0
    for i in range(mode.shape[0] - 1, -1, -1):
        code = 3 * code + np.int64(mode[i]) + 1
    return code


@_njit
def mode_operator(M, lb, ub, guess, Z, z0, idx, A, R):
    """``Z``, ``z0`` with ``z = Z q + z0`` the solution of the mode ``guess``'s equations for every ``q``.

    ``LOWER``/``UPPER`` components: ``z_i = lb_i`` / ``ub_i`` (rows of ``Z`` zero); ``INTERIOR`` ones:
    ``z_I = −M_II⁻¹ (q_I + M_IB z_B)`` — one elimination with ``m + 1`` right-hand sides. ``False``
    when a fixed component's bound is infinite or ``M_II`` is singular (the mode cannot hold).
    """
    m = M.shape[0]
    nI = 0
    for i in range(m):
        for c in range(m):
            Z[i, c] = 0.0
        if guess[i] == MODE_LOWER:
            if not np.isfinite(lb[i]):
                return False
            z0[i] = lb[i]
        elif guess[i] == MODE_UPPER:
            if not np.isfinite(ub[i]):
                return False
            z0[i] = ub[i]
        else:
            idx[nI] = i
            nI += 1
    if nI == 0:
        return True
    for a in range(nI):
        i = idx[a]
        for c in range(m + 1):
            R[a, c] = 0.0
        R[a, i] = -1.0
        acc = 0.0
        for j in range(m):
            if guess[j] != MODE_INTERIOR:
                acc -= M[i, j] * z0[j]
        R[a, m] = acc
        for c2 in range(nI):
            A[a, c2] = M[i, idx[c2]]
    if not gauss_solve(A, R, nI, m + 1):  # inlined: no library under this one to link (first compile)
        return False
    for a in range(nI):
        i = idx[a]
        for c in range(m):
            Z[i, c] = R[a, c]
        z0[i] = R[a, m]
    return True


@_inline
def holds_by_operator(M, q, lb, ub, guess, Z, z0, z, w, tol):
    """Whether the mode's solution ``z = Z q + z0`` (:func:`mode_operator`) holds; ``z`` and ``w = Mz + q`` filled.

    It holds when every interior ``z_i ∈ [lb_i, ub_i]`` (to ``tol``, :func:`zero_tolerance`'s; then clipped
    into the box) and every bound component's ``w_i`` has its branch's sign.
    """
    m = q.shape[0]
    for i in range(m):
        acc = z0[i]
        for c in range(m):
            acc += Z[i, c] * q[c]
        if guess[i] == MODE_INTERIOR:
            if not (lb[i] - tol <= acc <= ub[i] + tol):
                return False
            acc = min(max(acc, lb[i]), ub[i])
        z[i] = acc
    affine(M, q, z, w)
    for i in range(m):
        if (guess[i] == MODE_LOWER and w[i] < -tol) or (guess[i] == MODE_UPPER and w[i] > tol):
            return False
    return True


@_inline
def solve_scalar(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
    """The scalar step ``w = M z + q`` with scalars in and out: ``(solved, z, mode, ambiguous, residual)``.

    The monotone case (``M > 0``, no static interval) is the projection ``Π_[lb,ub](−q/M)``, inlined
    into the loops — passing scalars, not length-one arrays, is what keeps it at a few nanoseconds;
    otherwise :func:`scalar_branches` (the candidates and the mode policy) is called.
    """
    if M > 0.0 and slb == lb and sub == ub:
        z = min(max(-q / M, lb), ub)
        amb = False
    else:
        count, z = _entry.scalar_branches_far(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale)
        if count == 0:
            return False, prev_z, prev_mode, False, np.inf
        amb = count > 1
    w = M * z + q
    size = scale + abs(q)  # problem_size of the scalar problem
    return True, z, classify(w, ZERO_TOL * size), amb, branch_distance(w, z, lb, ub, slb, sub) / size


@_njit
def scalar_branches(M, q, lb, ub, slb, sub, prev_z, prev_mode, first, scale):
    """``(count, z)``: the scalar step's branch points (up to three) and the one the mode policy keeps."""
    Z = np.empty((3, 1))
    count = scalar_candidates(M, q, lb, ub, slb, sub, prev_z, Z, scale)
    if count <= 1:
        return count, Z[0, 0]
    # np.empty and a store, not np.full: np.full's implementation adds ~0.3 s to the first compile of every loop
    Ms = np.empty((1, 1))
    Ms[0, 0] = M
    qs = np.empty(1)
    qs[0] = q
    pm = np.empty(1, dtype=np.int8)
    pm[0] = prev_mode
    pz = np.empty(1)
    pz[0] = prev_z
    c = select(Z, count, Ms, qs, pm, pz, first, scale)
    return count, Z[c, 0]


@_inline
def lemke_lcp(M, q):
    """Lemke on ``LCP(M, q)`` with the pivot cap of its size: ``(z, code, pivots)`` (a complementarity step)."""
    return _lemke(M, q, _max_pivots(q.shape[0]))


@_njit
def lemke_box(M, q, lb, ub, lcp, lcp_index, constant):
    """Lemke on the box VI ``(M, q, lb, ub)``: ``(z, code, pivots)`` (:mod:`nonsmooth.backends.lemke`'s kernels).

    A complementarity problem (every ``lb = 0``, ``ub = ∞``) is its own LCP: Lemke on ``(M, q)``, the
    reduction's identity maps skipped (the same arithmetic: they add zeros). Other bounds are reduced to
    an LCP (:func:`~nonsmooth.backends.lemke.box_reduction`) kept in the flat ``lcp`` (:func:`lcp_views`;
    ``lcp_index = [n, comp…]``, ``n = 0`` when empty): with ``constant`` (the same ``M`` and bounds on every
    call with these arrays) built on the first call only, else on every call and marked as no constant call's. A
    Lemke call on the rectifier's four diodes (two pivots): 986 ns with the reduction at every call,
    446 ns kept, 308 ns as an LCP. The loops call it through its C entry point
    (:func:`nonsmooth.methods.entry.lemke_box_far`), compiled once per machine apart from them.
    """
    m = q.shape[0]
    lcp_form = True  # 0 ≤ z ⊥ w ≥ 0 already: the reduction is the identity (lemke's module docstring)
    for i in range(m):
        lcp_form = lcp_form and lb[i] == 0.0 and ub[i] == np.inf
    if lcp_form:
        return lemke_lcp(M, q)
    n = lcp_index[0] if constant else 0
    comp = lcp_index[1:]
    if n == 0:
        n = _box_lcp_map(lb, ub, comp, lcp[:2 * m])
        sign, M_lcp, offset, z_base = lcp_views(lcp, n, m)
        _box_lcp_fill(M, lb, ub, comp, sign, n, M_lcp, offset, z_base)
        lcp_index[0] = n if constant else 0
    sign, M_lcp, offset, z_base = lcp_views(lcp, n, m)
    return _lemke_affine(M_lcp, comp[:n], sign, offset, z_base, q, _max_pivots(n))


@_inline
def solve_box(Ms, qs, lb, ub, lam, mode, first, counters, work, constant, size):
    """m > 1, monotone: the previous step's mode, else Lemke on the box VI.

    The previous mode's solution is its affine map of ``q`` (:func:`mode_operator`), verified by
    :func:`holds_by_operator`. With ``constant`` (the same ``M`` and bounds on every call with this
    ``work``: an LTI system's steps of size ``h`` with constant bounds) the map is cached per mode
    (built the first time the mode is tried): a step is then a matrix-vector product, not an elimination;
    and Lemke's reduction of the box VI to an LCP is built once (:func:`lemke_box`).

    Returns ``(solved, ambiguous, pivots)``; ``work``: :func:`box_work` (no allocation per step). Lemke,
    not a search over the neighbouring modes, follows a failed guess: where a step's multipliers form a
    continuum (the rectifier's diodes, x unique) Lemke's vertex is Siconos' — a one-change search
    measured 1.6× faster on the diode bridge picked another λ there (6.4 against 0).
    """
    m = qs.shape[0]
    idx, A, held, key, Z, z0, R, w, lcp, lcp_index = work
    tol = ZERO_TOL * size  # size: problem_size(qs, scale), the caller's
    if not first:
        cached = constant and m <= 39  # 3^39 < 2^63: the code is exact
        mcode = mode_code(mode) if cached else -1
        slot = mcode % MODE_SLOTS if cached else 0
        if cached and (key[slot] == mcode or key[slot] == -2 - mcode):  # -2 - code: the mode's M_II is singular
            built = key[slot] == mcode
        else:  # not cached: this call's M, the operator in slot 0, marked as no mode's for a later constant call
            built = _entry.mode_operator_far(Ms, lb, ub, mode, Z[slot], z0[slot], idx, A, R)
            key[slot] = (mcode if built else -2 - mcode) if cached else -1
        # one call site of each (each site is compiled: inlined, or linked and code-generated again)
        ok = built and holds_by_operator(Ms, qs, lb, ub, mode, Z[slot], z0[slot], held, w, tol)
        if ok:
            for j in range(m):
                lam[j] = held[j]
            modes_from(w, mode, tol)  # w = M λ + q: holds_by_operator computed it
            counters[2] += 1
            return True, False, 0
    counters[3] += 1
    code, pivots = _entry.lemke_box_far(Ms, qs, lb, ub, lcp, lcp_index, constant, held)
    z = held
    if code != 0:
        return False, False, pivots
    for j in range(m):  # a loop, not lam[:] = z (whose shape check compiles numba's error formatting)
        lam[j] = z[j]
    affine(Ms, qs, lam, w)
    modes_from(w, mode, tol)
    return True, False, pivots


#: An iterate of full Newton is also accepted when the step's equations hold at it to this fraction of the
#: Newton tolerance (:func:`step_defect`, :func:`output_gap`): ``DEFECT_FRACTION · newton_tol (1 + ‖x⁺‖∞)``.
#: Its error is then ``≈ ‖J⁻¹‖`` times that, where the step test ``‖Δx‖∞ ≤ newton_tol (1 + ‖x‖∞)`` needs one
#: more linearisation to see it. The drill (h = 1e-3, T = 30; a replica in numpy): 1.72 → 1.10
#: linearisations a step, the trajectory moved by 3.2e-10 (1e-1 of the tolerance: 1.04 and 2.7e-9; 1e-4:
#: 1.21 and 1.8e-12).
DEFECT_FRACTION = 1e-2


@_inline
def step_defect(x, x_new, fx, Gx, lam, explicit, hk, theta):
    """``(‖d‖∞, ‖x⁺ − x‖∞)``: the defect of the step equations at ``x⁺`` and the step's size.

    ``d = x⁺ − x − h(θ f(t⁺, x⁺) + (1−θ) f(t, x)) − h G(t⁺, x⁺) λ``, with ``fx = f(t⁺, x⁺)``,
    ``Gx = G(t⁺, x⁺)`` and ``explicit = (1−θ) f(t, x)`` (or zeros); NaN anywhere gives a NaN defect.
    """
    defect = 0.0
    step = 0.0
    finite = True
    for i in range(x.shape[0]):
        acc = x_new[i] - x[i] - hk * (theta * fx[i] + explicit[i])
        for j in range(lam.shape[0]):
            acc -= hk * Gx[i, j] * lam[j]
        finite = finite and acc == acc
        defect = max(defect, abs(acc))
        step = max(step, abs(x_new[i] - x[i]))
    return (defect if finite else np.nan), step


@_inline
def output_gap(y_new, M, q, lam, sign):
    """``max_i |y_i(x⁺) − s_i (M λ + q)_i|``: the output at ``x⁺`` against the linearised one the step solved.

    ``y_new = g(t⁺, x⁺) + D λ``; ``M``, ``q`` the step problem (``s`` its signs; ones for an unsigned one), so
    the gap is the error of ``g``'s linearisation at the new iterate. NaN anywhere gives NaN.
    """
    gap = 0.0
    finite = True
    for i in range(q.shape[0]):
        acc = q[i]
        for j in range(lam.shape[0]):
            acc += M[i, j] * lam[j]
        d = abs(y_new[i] - sign[i] * acc)
        finite = finite and d == d
        gap = max(gap, d)
    return gap if finite else np.nan


@_njit
def once_step_holds(x, x_new, fx, Gx, lam, explicit, hk, theta, floor):
    """Whether a ``newton="once"`` step satisfies its own step equations to half the step.

    The defect (:func:`step_defect`) of the single linearisation is ``O(h ‖∂²f‖ ‖Δx‖²)`` where the
    linearisation is good; ``‖d‖∞ > ½ ‖x⁺ − x‖∞ + floor`` means it is not (a blow-up, a step far too large
    for the curvature), and the step is refused. ``explicit`` is ``(1−θ) f(t, x)`` (or zeros).
    """
    n = x.shape[0]
    if fx.shape[0] != n or Gx.shape[0] != n or Gx.shape[1] != lam.shape[0]:
        return False
    defect, step = step_defect(x, x_new, fx, Gx, lam, explicit, hk, theta)
    return defect <= 0.5 * step + floor


#: The explicit inverse of :func:`solve_dense` is used when ``|det A| ≥ COFACTOR_MIN_RATIO ∏_i max_j |a_ij|``
#: (``1`` for the identity; near ``0`` for nearly dependent rows), else elimination with pivoting.
COFACTOR_MIN_RATIO = 1e-3
#: The smallest normal double: below it ``det A`` would lose digits (or vanish) to underflow.
_TINY = float(np.finfo(np.float64).tiny)


@_inline
def solve_dense(A, X, n, r):
    r"""``A X = B`` for ``n × n`` ``A``, ``X = B`` overwritten; ``False`` for a singular or non-finite ``A``.

    For ``n = 2`` and ``n = 3`` the solution is ``X = adj(A) B / det A`` (the cofactors, as Eigen's
    fixed-size inverses), when ``A`` is far from singular: ``|det A| ≥ ρ ∏_i max_j |a_ij|`` with
    ``ρ =`` :data:`COFACTOR_MIN_RATIO`, that bound a normal number, and every entry of the inverse
    finite (no product overflowed). Its nine cofactors are independent products, and only ``det A``
    is divided by — where elimination is a chain of dependent divisions and updates, the latency a
    Newton iteration waits on (the drill's step with the 3×3 solve by elimination: 53 ns a solve in
    a chain of them, 36 ns by cofactors). Otherwise, and for every other ``n``, :func:`gauss_solve`
    (partial pivoting). ``A`` is work space: it holds no factorisation afterwards.

    ``A`` is ``n × n`` and ``X`` ``n × r`` (the whole arrays). Inlined: ``n`` is a compile-time constant
    where the loop is compiled for its dimensions, so only one branch remains; for ``n > 3`` the compiled
    loops call the elimination's entry point (:func:`nonsmooth.methods.entry.gauss_solve_far`: not compiled
    into each loop; a nonlinear ``m = 2``, ``n = 4`` system's first compile 10.5 → 9.8 s, its step 836–908 →
    773–805 ns, alternated).
    """
    if n == 3:
        a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
        a10, a11, a12 = A[1, 0], A[1, 1], A[1, 2]
        a20, a21, a22 = A[2, 0], A[2, 1], A[2, 2]
        c00 = a11 * a22 - a12 * a21
        c10 = a12 * a20 - a10 * a22
        c20 = a10 * a21 - a11 * a20
        det = a00 * c00 + a01 * c10 + a02 * c20
        floor = COFACTOR_MIN_RATIO * (max(abs(a00), max(abs(a01), abs(a02))) * max(abs(a10), max(abs(a11), abs(a12)))
                                      * max(abs(a20), max(abs(a21), abs(a22))))
        if np.isfinite(det) and abs(det) >= floor >= _TINY:
            d = 1.0 / det
            i00, i01, i02 = c00 * d, (a02 * a21 - a01 * a22) * d, (a01 * a12 - a02 * a11) * d
            i10, i11, i12 = c10 * d, (a00 * a22 - a02 * a20) * d, (a02 * a10 - a00 * a12) * d
            i20, i21, i22 = c20 * d, (a01 * a20 - a00 * a21) * d, (a00 * a11 - a01 * a10) * d
            if np.isfinite(i00 + i01 + i02 + i10 + i11 + i12 + i20 + i21 + i22):
                for j in range(r):
                    b0, b1, b2 = X[0, j], X[1, j], X[2, j]
                    X[0, j] = i00 * b0 + i01 * b1 + i02 * b2
                    X[1, j] = i10 * b0 + i11 * b1 + i12 * b2
                    X[2, j] = i20 * b0 + i21 * b1 + i22 * b2
                return True
    elif n == 2:
        a00, a01, a10, a11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
        det = a00 * a11 - a01 * a10
        floor = COFACTOR_MIN_RATIO * max(abs(a00), abs(a01)) * max(abs(a10), abs(a11))
        if np.isfinite(det) and abs(det) >= floor >= _TINY:
            d = 1.0 / det
            i00, i01, i10, i11 = a11 * d, -a01 * d, -a10 * d, a00 * d
            if np.isfinite(i00 + i01 + i10 + i11):
                for j in range(r):
                    b0, b1 = X[0, j], X[1, j]
                    X[0, j] = i00 * b0 + i01 * b1
                    X[1, j] = i10 * b0 + i11 * b1
                return True
    if n == 2 or n == 3:
        return gauss_by_copy(A, X, n, r)
    return _entry.gauss_solve_far(A, X)


@_inline
def gauss_by_copy(A, X, n, r):
    """:func:`gauss_solve` on copies of ``A`` and ``X``, the solution copied back.

    ``A`` and ``X`` themselves are then only indexed at constant positions for constant ``n`` and ``r`` (the
    pivoting's row swaps index at run time), and not passed on, which lets LLVM keep them in registers
    (:func:`~nonsmooth.methods.lowlevel.stack_array`). For the rare ill-conditioned step only: allocates.
    """
    LU = np.empty((n, n))
    B = np.empty((n, r))
    for i in range(n):
        for j in range(n):
            LU[i, j] = A[i, j]
        for j in range(r):
            B[i, j] = X[i, j]
    if not _entry.gauss_solve_far(LU, B):
        return False
    for i in range(n):
        for j in range(r):
            X[i, j] = B[i, j]
    return True


@_njit
def gauss_solve_inplace(LU, X):
    """Solve ``A X = B`` by Gaussian elimination with partial pivoting, ``LU = A`` and ``X = B`` overwritten.

    Hand-written because ``np.linalg.solve`` costs seconds of numba compile time
    (and allocates); returns ``False`` for a (numerically) singular or non-finite ``A``.
    """
    return gauss_solve(LU, X, LU.shape[0], X.shape[1])


@_inline
def gauss_solve(LU, X, n, r):
    """:func:`gauss_solve_inplace` for the leading ``n × n`` block and ``r`` right-hand sides.

    Inlined: where ``n`` and ``r`` are compile-time constants (a nonlinear model's dimensions,
    :func:`nonsmooth.methods.compiled.specialise`) LLVM unrolls the loops — 3× faster for ``n = 3``.
    """
    scale = 0.0
    for i in range(n):
        for j in range(n):
            a = abs(LU[i, j])
            if not a < np.inf:  # NaN or ±inf: max() would pass over a NaN
                return False
            scale = max(scale, a)
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(LU[i, col]) > abs(LU[piv, col]):
                piv = i
        if abs(LU[piv, col]) <= 1e-14 * scale or LU[piv, col] == 0.0:
            return False
        if piv != col:
            for j in range(n):
                LU[col, j], LU[piv, j] = LU[piv, j], LU[col, j]
            for j in range(r):
                X[col, j], X[piv, j] = X[piv, j], X[col, j]
        for i in range(col + 1, n):
            factor = LU[i, col] / LU[col, col]
            for j in range(col, n):
                LU[i, j] -= factor * LU[col, j]
            for j in range(r):
                X[i, j] -= factor * X[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(r):
            acc = X[col, j]
            for k in range(col + 1, n):
                acc -= LU[col, k] * X[k, j]
            X[col, j] = acc / LU[col, col]
    return True


from . import entry as _entry  # noqa: E402  (it calls lemke_box: imported after it)
