"""Lemke's complementary pivoting method with lexicographic degeneracy resolution.

For ``LCP(M, q)`` Lemke's method (Cottle–Pang–Stone 1992, §4.4) solves the
augmented system ::

    w − M z − e z₀ = q,     w, z, z₀ ≥ 0,     wᵢ zᵢ = 0,

with the covering vector ``e = (1, …, 1)``. Starting from ``z₀ = −min q`` it
pivots along an almost-complementary path until ``z₀`` leaves the basis (a
solution) or the entering column has no positive entry (a *secondary ray*: the
method stops without a solution; for copositive-plus ``M``, e.g. positive
semidefinite, this proves infeasibility; for other ``M`` it only means "not
found"). The ratio test breaks ties **lexicographically** on the rows of
``B⁻¹`` (the ``w``-columns of the tableau), so degenerate problems (``q = 0``,
ties in the minimum ratio) never cycle; when ``z₀`` is among the tied rows it
leaves at once.

Box VIs ``w = Mz + q, −w ∈ N_[lb,ub](z)`` are reduced to an LCP per component
(:func:`box_reduction`), which also covers infinite bounds:

=================  ======================  =====================================
bounds             LCP unknowns            LCP rows
=================  ======================  =====================================
lb finite, ub ∞    ``x = z − lb``          ``w``
lb −∞, ub finite   ``x = ub − z``          ``−w``
both finite        ``x = z − lb``, ``ν``   ``w + ν`` and ``ub − z`` (``ν`` ⊥ ``ub − z``)
both infinite      ``z = x⁺ − x⁻``         ``w`` and ``−w``
=================  ======================  =====================================

With every bound finite this is :func:`nonsmooth.onestep.relay_to_lcp` (size
``2m``, unknowns ``(z − lb, ν)``); with ``lb = 0, ub = ∞`` it is the LCP itself.
Every LCP index ``k`` stands for one component ``c_k`` with a sign ``s_k ∈ {1, −1, 0}``
(:func:`box_lcp_map`; 0 for a ``ν``), so the reduction is ``M_lcp[k, l] = s_k s_l M[c_k, c_l] + N_kl``
(``N`` the ``±1`` couplings of the doubly bounded components), ``q_lcp = offset + s_k q[c_k]`` and
``z = z_base + Σ_k s_k x_k e_{c_k}`` (:func:`box_lcp_fill`). For ``M`` positive semidefinite
``M_lcp`` is positive semidefinite too, so Lemke solves every monotone box VI
with finite bounds.

Kernels (plain Python loops on float64 contiguous arrays, no Python objects, compiled
unchanged by numba: explicit loops are what numba compiles best and quickest — no
broadcasting, no BLAS call, no shape-error formatting — and each function compiled is
one more to compile before a loop that calls Lemke runs):

* :func:`lemke_kernel` ``(M, q, max_pivots) -> (z, code, pivots)``, code 0
  solved, 1 secondary ray, 2 pivot cap;
* :func:`lemke_box_kernel` ``(M, q, lb, ub, max_pivots) -> (z, code, pivots)``,
  the reduction done inside;
* :func:`lemke_affine_kernel` ``(M_lcp, comp, sign, offset, z_base, q, max_pivots)``,
  the same with the reduction of :func:`box_reduction` precomputed;
* :func:`compiled_lemke`, :func:`compiled_lemke_box`, :func:`compiled_lemke_affine`:
  the numba versions, built once (``cache=True``), callable from other
  numba-compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive_int
from ..onestep import Status
from .base import Backend, Capabilities, RawSolution

#: Kernel return codes.
SOLVED, SECONDARY_RAY, PIVOT_CAP = 0, 1, 2

_MESSAGES = {
    SOLVED: "",
    SECONDARY_RAY: "secondary ray (no solution found)",
    PIVOT_CAP: "pivot cap reached",
}


def default_max_pivots(n: int) -> int:
    """Default pivot cap for an LCP of size ``n``: ``100 n + 1000``.

    Lemke needs ``2ⁿ − 1`` pivots on Murty's worst case but usually about ``n``.
    """
    return 100 * n + 1000


def _leaving_row(T, c, basis, rows):
    """Leaving row for entering column ``c`` (``-1``: no positive entry, a secondary ray).

    Minimum ratio ``b_i / d_i`` (``d`` the column ``c``, ``b`` the right-hand side) over
    ``d_i > 1e-12 max(1, ‖d‖∞)``; ties are ratios within ``1e-12 max(|min ratio|, ‖b‖∞ / ‖d‖∞)`` of the
    minimum (a tolerance that scales with ``q`` and with ``M``; exact when ``b = 0``). Among ties the row
    of ``z₀`` if present, else the lexicographic minimum of ``B⁻¹ᵢ / dᵢ``: column by column of ``B⁻¹`` (the
    ``w``-columns of the tableau) keep the rows within ``1e-12 · s`` of the minimum, ``s`` the largest
    ``|B⁻¹ᵢₖ / dᵢ|`` of the tied rows (entries at rounding level count as equal, whatever the scale of
    ``M``), until one row is left. ``rows``: work space of ``n`` integers.
    """
    n = T.shape[0]
    rhs = 2 * n + 1
    dmax = 0.0
    bmax = 0.0
    for i in range(n):
        dmax = max(dmax, abs(T[i, c]))
        bmax = max(bmax, abs(T[i, rhs]))
    ptol = 1e-12 * max(1.0, dmax)
    tmin = np.inf
    for i in range(n):
        if T[i, c] > ptol:
            t = T[i, rhs] / T[i, c]
            if t < tmin:
                tmin = t
    if tmin == np.inf:
        return -1
    tol = 1e-12 * max(abs(tmin), bmax / dmax)
    count = 0
    for i in range(n):
        if T[i, c] > ptol and T[i, rhs] / T[i, c] <= tmin + tol:
            if basis[i] == 2 * n:
                return i
            rows[count] = i
            count += 1
    if count == 1:  # no tie (the common case)
        return rows[0]
    big = 0.0  # the lexicographic rule among the tied rows
    for j in range(count):
        i = rows[j]
        for k in range(n):
            big = max(big, abs(T[i, k] / T[i, c]))
    tol = 1e-12 * big
    for k in range(n):
        best = np.inf
        for j in range(count):
            i = rows[j]
            best = min(best, T[i, k] / T[i, c])
        kept = 0
        for j in range(count):
            i = rows[j]
            if T[i, k] / T[i, c] <= best + tol:
                rows[kept] = i
                kept += 1
        count = kept
        if count == 1:
            break
    return rows[0]


def lemke_kernel(M, q, max_pivots):
    """Lemke's method on ``LCP(M, q)``; returns ``(z, code, pivots)``.

    Parameters
    ----------
    M : (n, n) float64 array, C-contiguous
    q : (n,) float64 array
    max_pivots : int
        Pivot cap (code 2 when reached).

    Returns
    -------
    z : (n,) float64 array
        The solution when ``code == 0`` (else the last almost-complementary point).
    code : int
        0 solved, 1 secondary ray, 2 pivot cap.
    pivots : int
        Number of pivots done.

    Notes
    -----
    Dense tableau ``[B⁻¹ | −B⁻¹M | −B⁻¹e | B⁻¹q]`` of shape ``(n, 2n + 2)``;
    variables ``0..n−1`` are ``w``, ``n..2n−1`` are ``z``, ``2n`` is ``z₀``.
    The first pivot brings ``z₀`` in at the most negative ``qᵢ``; exact ties go
    to the largest index, the lexicographic choice for ``B⁻¹ = I``. The leaving row
    is :func:`_leaving_row`'s. The final basic solution ``x_B = B⁻¹q`` gets one step of
    iterative refinement: with ``A = [I | −M | −e]`` the initial tableau, ``B = A[:, basis]``
    and ``B⁻¹`` read off the tableau, ``x_B += B⁻¹ (q − B x_B)`` recovers most digits lost
    to pivoting on an ill-conditioned ``M``.
    """
    n = q.shape[0]
    z = np.empty(n)
    r = -1
    best = 0.0
    for i in range(n):
        z[i] = 0.0
        if q[i] < 0.0 and q[i] <= best:
            best = q[i]
            r = i
    if r < 0:  # q ≥ 0: z = 0
        return z, SOLVED, 0
    z0 = 2 * n
    rhs = z0 + 1
    width = rhs + 1
    T = np.empty((n, width))
    A = np.empty((n, rhs))  # [I | −M | −e], for the final refinement
    basis = np.empty(n, dtype=np.int64)
    for i in range(n):
        for j in range(n):
            T[i, j] = 1.0 if i == j else 0.0
            T[i, n + j] = -M[i, j]
        T[i, z0] = -1.0
        T[i, rhs] = q[i]
        for j in range(rhs):
            A[i, j] = T[i, j]
        basis[i] = i  # the w variables basic
    rows = np.empty(n, dtype=np.int64)
    entering = z0
    pivots = 0
    code = PIVOT_CAP
    while pivots < max_pivots:
        p = T[r, entering]  # pivot on (r, entering): row r divided by p, the column eliminated
        for j in range(width):
            T[r, j] /= p
        for i in range(n):
            f = T[i, entering]
            if i != r and f != 0.0:
                for j in range(width):
                    T[i, j] -= f * T[r, j]
        leaving = basis[r]
        basis[r] = entering
        pivots += 1
        if leaving == z0:
            code = SOLVED
            break
        entering = leaving + n if leaving < n else leaving - n  # the complement enters
        r = _leaving_row(T, entering, basis, rows)
        if r < 0:
            code = SECONDARY_RAY
            break
    if code == SOLVED:  # one step of iterative refinement of x_B
        res = np.empty(n)
        for k in range(n):
            res[k] = q[k]
        for i in range(n):
            xi = T[i, rhs]
            v = basis[i]
            for k in range(n):
                res[k] -= A[k, v] * xi
        for i in range(n):
            acc = 0.0
            for k in range(n):
                acc += T[i, k] * res[k]
            T[i, rhs] += acc
    for i in range(n):
        if n <= basis[i] < z0:
            z[basis[i] - n] = max(T[i, rhs], 0.0)
    return z, code, pivots


def box_lcp_map(lb, ub, comp, sign):
    """The LCP form of the box VI with bounds ``(lb, ub)``: its size ``n``, ``comp[:n]`` and ``sign[:n]``.

    LCP index ``k`` stands for component ``comp[k]`` with sign ``sign[k]``: ``k = i < m`` for every
    component (sign ``−1`` when only ``ub`` is finite, else ``+1``), then one more index for every doubly
    bounded (sign 0: its ``ν``) or free component (sign ``−1``: ``x⁻``), in order
    (the module docstring's table). ``comp``, ``sign``: at least ``2m`` long.
    """
    m = lb.shape[0]
    n = m
    for i in range(m):
        lo = np.isfinite(lb[i])
        hi = np.isfinite(ub[i])
        comp[i] = i
        sign[i] = -1.0 if hi and not lo else 1.0
        if lo == hi:  # doubly bounded or free: a second unknown
            comp[n] = i
            sign[n] = 0.0 if lo else -1.0
            n += 1
    return n


def box_lcp_fill(M, lb, ub, comp, sign, n, M_lcp, offset, z_base):
    """The reduced LCP's ``M_lcp`` (``n × n``), ``offset`` (``n``) and ``z_base`` (``m``), in place.

    With ``(comp, sign)`` of :func:`box_lcp_map`: ``M_lcp[k, l] = sign_k sign_l M[comp_k, comp_l] + N_kl``,
    ``N`` the ``±1`` couplings ``N[i, e] = 1, N[e, i] = −1`` of a doubly bounded component ``i`` and its ``ν``
    (index ``e``); ``z_base`` is ``lb`` where finite, else ``ub`` where finite, else 0; ``offset[k] =
    sign_k (M z_base)[comp_k]`` plus ``ub_i − lb_i`` at a ``ν``.
    """
    m = lb.shape[0]
    for i in range(m):
        z_base[i] = lb[i] if np.isfinite(lb[i]) else (ub[i] if np.isfinite(ub[i]) else 0.0)
    for k in range(n):
        a = comp[k]
        acc = 0.0
        for j in range(m):
            acc += M[a, j] * z_base[j]
        offset[k] = (0.0 if sign[k] != 0.0 else ub[a] - lb[a]) + sign[k] * acc
        for j in range(n):
            M_lcp[k, j] = sign[k] * sign[j] * M[a, comp[j]]
    for k in range(m, n):
        if sign[k] == 0.0:
            M_lcp[comp[k], k] = 1.0
            M_lcp[k, comp[k]] = -1.0


def box_lcp_q(q, comp, sign, offset, out):
    """The reduced LCP's ``q``: ``out[k] = offset[k] + sign_k q[comp_k]`` (:func:`box_lcp_fill`)."""
    for k in range(out.shape[0]):
        out[k] = offset[k] + sign[k] * q[comp[k]]


def box_lcp_z(x, comp, sign, z_base, z):
    """The box VI's solution from the reduced LCP's: ``z = z_base + Σ_k sign_k x_k e_{comp_k}``."""
    for i in range(z.shape[0]):
        z[i] = z_base[i]
    for k in range(x.shape[0]):
        z[comp[k]] += sign[k] * x[k]


def box_reduction(M, lb, ub):
    """LCP form of the box VI ``(M, ·, lb, ub)``: ``(M_lcp, comp, sign, offset, z_base)``.

    For every ``q``: ``x`` solves ``LCP(M_lcp, offset + sign q[comp])`` iff ``z = z_base + Σ_k sign_k x_k
    e_{comp_k}`` solves the box VI (:func:`box_lcp_map`, :func:`box_lcp_fill`; the module docstring's
    table). Size ``n = m + #(both bounds finite) + #(both infinite)``.
    """
    m = lb.shape[0]
    comp = np.empty(2 * m, dtype=np.int64)
    sign = np.empty(2 * m)
    n = box_lcp_map(lb, ub, comp, sign)
    M_lcp = np.empty((n, n))
    offset = np.empty(n)
    z_base = np.empty(m)
    box_lcp_fill(M, lb, ub, comp[:n], sign[:n], n, M_lcp, offset, z_base)
    return M_lcp, comp[:n], sign[:n], offset, z_base


def lemke_affine_kernel(M_lcp, comp, sign, offset, z_base, q, max_pivots):
    """Solve the reduced LCP of :func:`box_reduction` for this ``q`` and map its solution back."""
    q_lcp = np.empty(offset.shape[0])
    box_lcp_q(q, comp, sign, offset, q_lcp)
    x, code, pivots = lemke_kernel(M_lcp, q_lcp, max_pivots)
    z = np.empty(z_base.shape[0])
    box_lcp_z(x, comp, sign, z_base, z)
    return z, code, pivots


def lemke_box_kernel(M, q, lb, ub, max_pivots):
    """Lemke on the box VI ``(M, q, lb, ub)`` (reduction inside); ``(z, code, pivots)``.

    ``max_pivots`` caps the pivots of the reduced LCP (size up to ``2m``).
    """
    M_lcp, comp, sign, offset, z_base = box_reduction(M, lb, ub)
    return lemke_affine_kernel(M_lcp, comp, sign, offset, z_base, q, max_pivots)


_JIT: dict = {}


def register_jitables() -> None:
    """Register the kernels and the functions they call as numba jitables (once), callable from compiled code."""
    if not _JIT:
        import numba
        from numba.extending import register_jitable

        for helper in (_leaving_row, lemke_kernel, box_lcp_map, box_lcp_fill, box_lcp_q, box_lcp_z, box_reduction,
                       lemke_affine_kernel):
            register_jitable(helper)
        for fn in (lemke_kernel, lemke_affine_kernel, lemke_box_kernel, box_reduction):
            _JIT[fn.__name__] = numba.njit(cache=True)(fn)


def _jit(name: str):
    """The numba-compiled kernel ``name``, built once."""
    register_jitables()
    return _JIT[name]


def compiled_lemke():
    """``numba.njit(cache=True)(lemke_kernel)``, built once (first call compiles, ~1–2 s)."""
    return _jit("lemke_kernel")


def compiled_lemke_box():
    """``numba.njit(cache=True)(lemke_box_kernel)``, built once."""
    return _jit("lemke_box_kernel")


def compiled_lemke_affine():
    """``numba.njit(cache=True)(lemke_affine_kernel)``, built once.

    For fixed bounds, call :func:`box_reduction` once and this per ``q`` (what :class:`LemkeBackend` does).
    """
    return _jit("lemke_affine_kernel")


@dataclass(frozen=True)
class LemkeOptions:
    """Options of :class:`LemkeBackend`.

    Attributes
    ----------
    max_pivots : int or None
        Pivot cap; ``None`` means :func:`default_max_pivots` of the (reduced) LCP size.
    compiled : bool
        Run the numba-compiled kernel (default) or the same kernel as plain Python (the same arithmetic:
        the same results, bit for bit; slow, for checking the compiled one).
    """

    max_pivots: int | None = None
    compiled: bool = True

    def __post_init__(self):
        if self.max_pivots is not None:
            positive_int(self.max_pivots, "max_pivots")
        if not isinstance(self.compiled, (bool, np.bool_)):
            raise ValueError(f"compiled must be True or False, got {self.compiled!r}")


class LemkeBackend(Backend):
    """Lemke's complementary pivoting (covering vector ``e``, lexicographic ties).

    Solves every P-matrix LCP and, through :func:`box_reduction`, every box VI
    with a positive semidefinite ``M`` and finite bounds, to machine precision;
    on other problems it may stop on a secondary ray, reported as
    ``Status.INFEASIBLE`` ("secondary ray (no solution found)") with no point.
    The reduced matrix is built once per :meth:`prepare`; a warm start ``z0`` is
    ignored (the pivoting always starts from the artificial basis).
    """

    name = "lemke"
    summary = "complementary pivoting, lexicographic (numba-compiled; box VIs via the 2m LCP)"
    capabilities = Capabilities()
    Options = LemkeOptions

    def _prepare(self, problem):
        opts = self.options
        if problem.is_lcp:
            M_lcp, affine = np.ascontiguousarray(problem.M), None
        else:
            reduce = _jit("box_reduction") if opts.compiled else box_reduction
            affine = reduce(np.ascontiguousarray(problem.M), problem.lb, problem.ub)
            M_lcp = affine[0]
        cap = opts.max_pivots if opts.max_pivots is not None else default_max_pivots(M_lcp.shape[0])
        if opts.compiled:
            kernel = compiled_lemke() if affine is None else compiled_lemke_affine()
        else:
            kernel = lemke_kernel if affine is None else lemke_affine_kernel
        return kernel, (M_lcp,) if affine is None else affine, int(cap)

    def _solve(self, state, problem, z0):
        kernel, args, cap = state
        z, code, pivots = kernel(*args, np.ascontiguousarray(problem.q), cap)
        if code == SOLVED:
            return RawSolution(z, iterations=pivots)
        status = Status.INFEASIBLE if code == SECONDARY_RAY else Status.MAX_ITERATIONS
        return RawSolution(None, status, iterations=pivots, message=_MESSAGES[code])
