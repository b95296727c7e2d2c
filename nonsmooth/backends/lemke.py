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
In matrix form: ``z = z_base + P x`` and the LCP is ``(M_lcp, R q + q_off)`` with
``M_lcp = R M P + N``, where ``R, P`` hold the signs and ``N`` the ``±1``
couplings of the doubly bounded components. For ``M`` positive semidefinite
``M_lcp`` is positive semidefinite too, so Lemke solves every monotone box VI
with finite bounds.

Kernels (plain Python/numpy, compiled unchanged by numba; float64 contiguous
arrays, no Python objects):

* :func:`lemke_kernel` ``(M, q, max_pivots) -> (z, code, pivots)``, code 0
  solved, 1 secondary ray, 2 pivot cap;
* :func:`lemke_box_kernel` ``(M, q, lb, ub, max_pivots) -> (z, code, pivots)``,
  the reduction done inside;
* :func:`lemke_affine_kernel` ``(M_lcp, R, q_off, P, z_base, q, max_pivots)``,
  the same with the reduction of :func:`box_reduction` precomputed;
* :func:`compiled_lemke`, :func:`compiled_lemke_box`, :func:`compiled_lemke_affine`:
  the numba versions, built once (``cache=True``), callable from other
  numba-compiled code.
"""

from __future__ import annotations

import functools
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


def _lex_min_row(T, d, rows, count, n):
    """Among ``rows[:count]`` (tied in the ratio test) the lexicographic minimum of ``B⁻¹ᵢ / dᵢ``.

    Column by column of ``B⁻¹``, keep the rows within ``1e-12 · s`` of the
    minimum, ``s`` the largest ``|B⁻¹ᵢₖ / dᵢ|`` of the tied rows (so entries at
    rounding level count as equal, whatever the scale of ``M``), until one row is left.
    """
    big = 0.0
    for j in range(count):
        i = rows[j]
        for k in range(n):
            big = max(big, abs(T[i, k] / d[i]))
    tol = 1e-12 * big
    for k in range(n):
        best = np.inf
        for j in range(count):
            i = rows[j]
            best = min(best, T[i, k] / d[i])
        kept = 0
        for j in range(count):
            i = rows[j]
            if T[i, k] / d[i] <= best + tol:
                rows[kept] = i
                kept += 1
        count = kept
        if count == 1:
            break
    return rows[0]


# The inner operations of the kernel, each in two implementations that do the
# same floating-point operations: vectorized numpy (fast in plain Python) and
# explicit loops (what numba compiles best — and quickest: no broadcasting, no BLAS
# call, no shape-error formatting — registered by ``_jit`` as their numba
# overloads). The kernel itself is one function for both.


def _pivot(T, r, c):
    """Pivot the tableau on ``(r, c)``: row ``r`` divided by ``T[r, c]``, column ``c`` eliminated."""
    row = T[r]
    row /= row[c]
    col = T[:, c].copy()
    col[r] = 0.0
    T -= col[:, None] * row


def _pivot_loops(T, r, c):
    n, width = T.shape
    p = T[r, c]
    for j in range(width):
        T[r, j] /= p
    for i in range(n):
        f = T[i, c]
        if i != r and f != 0.0:
            for j in range(width):
                T[i, j] -= f * T[r, j]


def _ratio_row(T, c, basis, rows):
    """Leaving row for entering column ``c`` (``-1``: no positive entry, a secondary ray).

    Minimum ratio ``b_i / d_i`` over ``d_i > 1e-12 max(1, ‖d‖∞)``; ties are ratios
    within ``1e-12 max(|min ratio|, ‖b‖∞ / ‖d‖∞)`` of the minimum (a tolerance that
    scales with ``q`` and with ``M``; exact when ``b = 0``). Among ties the row of
    ``z₀`` if present, else the lexicographic minimum of ``B⁻¹ᵢ / dᵢ``.
    """
    n = T.shape[0]
    d = T[:, c]
    b = T[:, 2 * n + 1]
    dmax = float(np.abs(d).max())
    cand = d > 1e-12 * (dmax if dmax > 1.0 else 1.0)
    ratios = np.full(n, np.inf)
    np.divide(b, d, out=ratios, where=cand)
    tmin = float(ratios.min())
    if tmin == np.inf:
        return -1
    tied = (ratios <= tmin + 1e-12 * max(abs(tmin), float(np.abs(b).max()) / dmax)).nonzero()[0]
    if tied.shape[0] == 1:
        return int(tied[0])
    for i in tied:
        if basis[i] == 2 * n:
            return int(i)
    count = tied.shape[0]
    rows[:count] = tied
    return _lex_min_row(T, d, rows, count, n)


def _ratio_row_loops(T, c, basis, rows):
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
    if count == 1:
        return rows[0]
    return _lex_min_row(T, T[:, c], rows, count, n)


def _fill_tableau(T, M, q):
    """``T = [I | −M | −e | q]`` (``T`` zero on entry)."""
    n = q.shape[0]
    T[:, :n] = np.eye(n)
    T[:, n:2 * n] = -M
    T[:, 2 * n] = -1.0
    T[:, 2 * n + 1] = q


def _fill_tableau_loops(T, M, q):
    n = q.shape[0]
    for i in range(n):
        T[i, i] = 1.0
        for j in range(n):
            T[i, n + j] = -M[i, j]
        T[i, 2 * n] = -1.0
        T[i, 2 * n + 1] = q[i]


def _product(A, B):
    """``A @ B``."""
    return A @ B


def _product_loops(A, B):
    out = _zeros_2d(A.shape[0], B.shape[1])
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]
    return out


def _product_plus(A, B, C):
    """``A @ B + C``."""
    return A @ B + C


def _product_plus_loops(A, B, C):
    out = _product(A, B)
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] += C[i, j]
    return out


def _affine(A, x, c):
    """``A @ x + c``."""
    return A @ x + c


def _affine_loops(A, x, c):
    out = np.empty(A.shape[0])
    for i in range(A.shape[0]):
        acc = c[i]
        for k in range(A.shape[1]):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


def _refine(T, A, basis, q):
    """One step of iterative refinement of the basic solution ``x_B = B⁻¹q`` (in place).

    ``A = [I | −M | −e]`` is the initial tableau, so the basis matrix is
    ``B = A[:, basis]``; with ``B⁻¹`` read off the tableau, ``x_B += B⁻¹ (q − B x_B)``
    recovers most digits lost to pivoting on an ill-conditioned ``M``.
    """
    n = q.shape[0]
    x = T[:, 2 * n + 1]
    x += T[:, :n] @ (q - A[:, basis] @ x)


def _refine_loops(T, A, basis, q):
    n = q.shape[0]
    rhs = 2 * n + 1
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


def _first_row(q):
    """The row where ``z₀`` enters: the most negative ``qᵢ``, exact ties to the largest index; −1 when ``q ≥ 0``."""
    n = q.shape[0]
    if n == 0 or q.min() >= 0.0:
        return -1
    return int(n - 1 - q[::-1].argmin())


def _first_row_loops(q):
    r = -1
    best = 0.0
    for i in range(q.shape[0]):
        if q[i] < 0.0 and q[i] <= best:
            best = q[i]
            r = i
    return r


def _zeros(n):
    """``np.zeros(n)``."""
    return np.zeros(n)


def _zeros_loops(n):
    out = np.empty(n)
    for i in range(n):
        out[i] = 0.0
    return out


def _zeros_2d(n, k):
    """``np.zeros((n, k))``."""
    return np.zeros((n, k))


def _zeros_2d_loops(n, k):
    out = np.empty((n, k))
    for i in range(n):
        for j in range(k):
            out[i, j] = 0.0
    return out


def _leading_columns(T, k):
    """A copy of ``T[:, :k]``."""
    return T[:, :k].copy()


def _leading_columns_loops(T, k):
    out = np.empty((T.shape[0], k))
    for i in range(T.shape[0]):
        for j in range(k):
            out[i, j] = T[i, j]
    return out


def _identity_basis(n):
    """``np.arange(n)``: the ``w`` variables basic."""
    return np.arange(n)


def _identity_basis_loops(n):
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        out[i] = i
    return out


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
    to the largest index, the lexicographic choice for ``B⁻¹ = I``. The final
    basic solution gets one step of iterative refinement (:func:`_refine`).
    """
    n = q.shape[0]
    z = _zeros(n)
    r = _first_row(q)
    if r < 0:
        return z, 0, 0
    z0 = 2 * n
    T = _zeros_2d(n, 2 * n + 2)
    _fill_tableau(T, M, q)
    A = _leading_columns(T, z0 + 1)  # [I | −M | −e], for the final refinement
    basis = _identity_basis(n)
    rows = np.empty(n, dtype=np.int64)
    entering = z0
    pivots = 0
    code = PIVOT_CAP
    while pivots < max_pivots:
        _pivot(T, r, entering)
        leaving = basis[r]
        basis[r] = entering
        pivots += 1
        if leaving == z0:
            code = SOLVED
            break
        entering = leaving + n if leaving < n else leaving - n  # the complement enters
        r = _ratio_row(T, entering, basis, rows)
        if r < 0:
            code = SECONDARY_RAY
            break
    if code == SOLVED:
        _refine(T, A, basis, q)
    for i in range(n):
        if n <= basis[i] < z0:
            z[basis[i] - n] = max(T[i, z0 + 1], 0.0)
    return z, code, pivots


def box_reduction(M, lb, ub):
    """LCP form of the box VI ``(M, ·, lb, ub)``: ``(M_lcp, R, q_off, P, z_base)``.

    For every ``q``: ``x`` solves ``LCP(M_lcp, R q + q_off)`` iff
    ``z = z_base + P x`` solves the box VI (see the module docstring for the
    per-component rules). Size ``n = m + #(both bounds finite) + #(both infinite)``.
    """
    m = lb.shape[0]
    extra = np.empty(m, dtype=np.int64)
    n = m
    for i in range(m):
        extra[i] = -1
        if np.isfinite(lb[i]) == np.isfinite(ub[i]):  # doubly bounded or free: a second unknown
            extra[i] = n
            n += 1
    R = _zeros_2d(n, m)
    P = _zeros_2d(m, n)
    N = _zeros_2d(n, n)
    c = _zeros(n)
    z_base = _zeros(m)
    for i in range(m):
        lo = np.isfinite(lb[i])
        hi = np.isfinite(ub[i])
        e = extra[i]
        if lo:  # x_i = z_i − lb_i, row w_i (+ ν_i if ub is finite)
            z_base[i] = lb[i]
            P[i, i] = 1.0
            R[i, i] = 1.0
            if hi:  # ν_i ⊥ ub_i − z_i
                N[i, e] = 1.0
                N[e, i] = -1.0
                c[e] = ub[i] - lb[i]
        elif hi:  # x_i = ub_i − z_i, row −w_i
            z_base[i] = ub[i]
            P[i, i] = -1.0
            R[i, i] = -1.0
        else:  # z_i = x_i − x_e, rows w_i and −w_i
            P[i, i] = 1.0
            P[i, e] = -1.0
            R[i, i] = 1.0
            R[e, i] = -1.0
    M_lcp = _product_plus(R, _product(M, P), N)
    q_off = _affine(R, _affine(M, z_base, _zeros(m)), c)
    return M_lcp, R, q_off, P, z_base


def lemke_affine_kernel(M_lcp, R, q_off, P, z_base, q, max_pivots):
    """Solve the reduced LCP ``(M_lcp, R q + q_off)`` and map back ``z = z_base + P x``."""
    x, code, pivots = lemke_kernel(M_lcp, _affine(R, q, q_off), max_pivots)
    return _affine(P, x, z_base), code, pivots


def lemke_box_kernel(M, q, lb, ub, max_pivots):
    """Lemke on the box VI ``(M, q, lb, ub)`` (reduction inside); ``(z, code, pivots)``.

    ``max_pivots`` caps the pivots of the reduced LCP (size up to ``2m``).
    """
    M_lcp, R, q_off, P, z_base = box_reduction(M, lb, ub)
    return lemke_affine_kernel(M_lcp, R, q_off, P, z_base, q, max_pivots)


_JIT: dict = {}


def _typed_as(impl):
    """An overload's typing function returning ``impl`` for any argument types, with ``impl``'s signature."""
    @functools.wraps(impl)
    def typing(*args):
        return impl
    return typing


def _jit(name: str):
    """The numba-compiled kernel ``name``, built once (helpers registered as jitable)."""
    if not _JIT:
        import numba
        from numba.extending import overload, register_jitable

        for numpy_form, loops in ((_pivot, _pivot_loops), (_ratio_row, _ratio_row_loops), (_refine, _refine_loops),
                                  (_fill_tableau, _fill_tableau_loops), (_product, _product_loops),
                                  (_product_plus, _product_plus_loops), (_affine, _affine_loops),
                                  (_first_row, _first_row_loops), (_zeros, _zeros_loops),
                                  (_zeros_2d, _zeros_2d_loops), (_leading_columns, _leading_columns_loops),
                                  (_identity_basis, _identity_basis_loops)):
            overload(numpy_form)(_typed_as(loops))
        for helper in (_lex_min_row, lemke_kernel, box_reduction, lemke_affine_kernel):
            register_jitable(helper)
        for fn in (lemke_kernel, lemke_affine_kernel, lemke_box_kernel):
            _JIT[fn.__name__] = numba.njit(cache=True)(fn)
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
        Run the numba-compiled kernel (default) or the same kernel as plain Python/numpy.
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
            M_lcp, R, q_off, P, z_base = box_reduction(problem.M, problem.lb, problem.ub)
            affine = (M_lcp, R, q_off, P, z_base)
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
