r"""Lockstep batches: the members of an LTI batch with one scalar law advanced a block at a time.

The per-member batch kernel (:func:`nonsmooth.methods.compiled.run_batch`) runs each member's whole
trajectory with :func:`~nonsmooth.methods.compiled.lti_scalar_run`. One step of one member is a chain of
dependent operations —

.. math::

    x^{\mathrm{free}} = P x_k + c_0, \qquad
    q_s = s\,(e + C x^{\mathrm{free}}), \qquad
    z = \Pi_{[lb,\,ub]}(-q_s / M) \ \text{(or the branch points of}\ w = M z + q_s\text{)}, \qquad
    x_{k+1} = x^{\mathrm{free}} + h S B\, z

— whose latency (≈ 30 ns per Watt step here), not the core's throughput, sets the pace. Here the
members are taken in *blocks* of :data:`BLOCK` (the block's *lanes*), and every running lane takes step
``k`` before any takes step ``k + 1``: the lanes' chains are independent, so the core overlaps them
(≈ 18 ns per Watt step and core with blocks of 8 to 32 members: :data:`BLOCK`).

**Same arithmetic.** Each lane's step is :func:`~nonsmooth.methods.compiled.lti_scalar_run`'s, in the
same operation order (``acc = c_0[i]``, then ``acc += P[i, j] x_j`` for ``j = 0 … n−1``; ``q = e``, then
``q += C_i x^free_i``; ``q_s = s q``), with the same solve (:func:`~nonsmooth.methods.kernels.solve_scalar`),
the same checks and outcome codes (``NONFINITE_STATE`` for a non-finite ``q_s`` or ``x_{k+1}``,
``NO_SOLUTION``, ``RESIDUAL``), the same summary fold (:func:`fold_summary`: that of
:func:`~nonsmooth.methods.compiled.summarise`, into its layout) and the same records at the ``t_eval``
indices: a member's results are bitwise those of the per-member kernel, hence of ``simulate``. A member
that fails or settles leaves its block — its code, step, state, ``λ``, mode, counters and summary
written as the per-member loop leaves them — and the block's other lanes go on.

**Settling** (``settle = (tol, t_from, every)``, ``tol > 0``) as in
:func:`~nonsmooth.methods.compiled.run_batch`: the steps are cut into segments of ``every`` steps;
at the end ``b < K`` of a segment that started at ``t_a ≥ t_from`` a member whose state moved by
``max_j |x_j(t_b) − x_j(t_a)| ≤ tol (1 + ‖x(t_b)‖∞)`` stops there (code ``OK``, step ``b``,
``SETTLED[i] = t_0 + b h``).

**Eligible batches** (:func:`eligible`): an LTI system with ``m = 1`` (kind ``"lti_scalar"``), no
events, constant law bounds (one row) and constant inputs ``a``, ``e``. The members may have their own
step matrices and bounds (a problem's parameters varied per member); when they all share one set
(members differing by ``x0`` only) the kernel holds it in registers instead of in every lane. Not
taken: time-dependent bounds (numba bounds tabulated per chunk in the kernel, or Python callables
tabulated per step) and time-dependent inputs —
:func:`nonsmooth.methods.batch.simulate_batch` runs those batches through the per-member kernel.

**Compilation.** A kernel per number of states ``n``, block size and whether the members share their
matrices (compile-time constants: the loops over states are unrolled); the matrices themselves are
data. Compiled with ``cache=True`` under qualified names carrying a hash of this file and of the
sources the compiled core hashes (:func:`~nonsmooth.methods.compiled._own_sources_digest`:
``solve_scalar`` and ``borrowed`` live there), since numba's cache does not notice a change in a
called function's file (:func:`kernel`).
"""

from __future__ import annotations

import hashlib
from collections import namedtuple

import numba
import numpy as np
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..results import MODE_INTERIOR
from . import compiled as core
from .compiled import (
    COUNT_HAVE_MODE,
    COUNT_POS,
    NO_SOLUTION,
    NONFINITE_STATE,
    OK,
    RESIDUAL,
    SUMM_ARRIVAL,
    SUMM_INTERIOR,
    SUMM_MIN,
    SUMM_STEPS,
    SUMM_SWITCHES,
    SUMM_T_FROM,
)
from .kernels import solve_scalar, step_time
from .lowlevel import borrowed, stack_array

#: Members per block (the lanes), a compile-time constant of a kernel (:func:`kernel`). Watt on one core
#: (ns per trajectory-step; the per-member kernel: 31–37): 1 lane → 36, 2 → 23, 4 → 19.4, 8 → 17.8,
#: 16 → 17.9, 32 → 18.1, 64 → 21.1 (the block's records, ≈ 0.5 kB a lane for n = 3, outgrow the
#: first-level cache). 16: the middle of the plateau; on two cores, N = 10⁴: 1.07–1.19e8 trajectory-steps/s.
BLOCK = 16

#: The per-lane record of a block (:func:`run_block`): one row of floats per lane, its columns named
#: here for ``n`` states. Per member: the step matrix ``P`` (``n × n``, row-major), ``c_0``, ``h S B``
#: (``Bh``), ``C``, the same three for the last step (``*_LAST``), ``M``, the sign, ``e``, ``D`` and the
#: bounds; per step: the state ``X``, the free state, the step problem ``q_s``, the solve's ``z`` and
#: residual, the state at the start of a settling segment, and the member's summary
#: (:func:`~nonsmooth.methods.compiled.summary_size` entries in its layout).
Layout = namedtuple("Layout", "P P_LAST C0 C0_LAST BH BH_LAST C X X_FREE X_START MS MS_LAST SIGN E0 D0 LB UB SLB SUB "
                              "LAM QS Z RES SUMM WIDTH")
#: The per-lane flags (int8): the mode, the solve's new mode, whether a mode is known (a step was solved),
#: whether the solve was ambiguous, whether the lane stopped in this step.
F_MODE, F_MODE_NEW, F_HAVE_MODE, F_AMBIGUOUS, F_STOPPED, F_WIDTH = range(6)


def layout(n: int) -> Layout:
    """The columns of the lane record for ``n`` states."""
    sizes = dict(P=n * n, P_LAST=n * n, C0=n, C0_LAST=n, BH=n, BH_LAST=n, C=n, X=n, X_FREE=n, X_START=n, MS=1,
                 MS_LAST=1, SIGN=1, E0=1, D0=1, LB=1, UB=1, SLB=1, SUB=1, LAM=1, QS=1, Z=1, RES=1,
                 SUMM=core.summary_size(n))
    offsets, col = {}, 0
    for name, size in sizes.items():
        offsets[name] = col
        col += size
    return Layout(**offsets, WIDTH=col)


# Bound by :func:`kernel` (compile-time constants of one kernel): the states, the lanes, the record's
# columns (:func:`layout`, as ``COL``), and the compiled functions that call each other.
NSTATE, LANES, SHARED = 3, 8, False
#: The lane record's columns (``COL.WIDTH`` as a constant of its own), and whether the block's records live in
#: the kernel's stack frame: memory LLVM knows no other array aliases, so it need not reload a lane's values
#: after every store into the members' arrays (Watt, one core: 16.6–17.8 → 15.0–16.0 ns per trajectory-step,
#: alternated). Up to :data:`STACK_LANES_MAX_BYTES`: 16 lanes of ``n = 3`` take 8.4 kB, ``n ≥ 14`` does not fit;
#: larger records stay on the heap, away from the threads' stacks.
WIDTH = 1
STACK_LANES = False
STACK_LANES_MAX_BYTES = 64 * 1024
N_SQUARED = NSTATE * NSTATE
COL = layout(NSTATE)
RUN_BLOCK = None


def eligible(kind: str, timed_bounds: bool, tabs: core.Tables, has_events: bool = False) -> bool:
    """Whether the lockstep kernel takes a batch: ``"lti_scalar"``, no events, constant bounds and inputs.

    ``tabs`` are the members' tables stacked on a leading axis (:func:`nonsmooth.methods.batch._member_tables`):
    constant bounds are one row, constant inputs none.
    """
    return (kind == "lti_scalar" and not has_events and not timed_bounds and tabs.lb.shape[1] == 1
            and tabs.a.shape[1] == 0 and tabs.e.shape[1] == 0)


def run(lo, hi, grid, opts, datas, tabs, carries, SUMM, recs, ends, settle):
    """The members ``lo ≤ i < hi`` of an eligible batch, in blocks of :data:`LANES` members.

    The arguments are :func:`~nonsmooth.methods.compiled.run_batch`'s without the parameters, the
    bounds tabulator and the events, which an eligible batch does not use; compiled ``nogil`` like it,
    for the threads of :func:`~nonsmooth.methods.batch.simulate_batch`. Every member starts at the
    same saved position ``carries.counters[:, COUNT_POS]`` (the members share ``recs.idx``), as
    :func:`~nonsmooth.methods.batch.simulate_batch` sets them.
    """
    # Borrowed: the threads share datas and tabs, and counting references to them from every core would make
    # the cores fight over the cache lines of the counts.
    datas, tabs, carries, SUMM, recs, ends = (borrowed(datas), borrowed(tabs), borrowed(carries), borrowed(SUMM),
                                              borrowed(recs), borrowed(ends))
    for start in range(lo, hi, LANES):
        RUN_BLOCK(start, min(hi, start + LANES) - start, grid, opts, datas, tabs, carries, SUMM, recs, ends, settle)


def run_block(start, count, grid, opts, datas, tabs, carries, SUMM, recs, ends, settle):
    """The members ``start ≤ i < start + count`` in lockstep: each step taken by every member still running.

    Lane ``b`` is member ``start + b``; its data and state are the row ``lane[b]`` (columns :data:`COL`),
    its mode and flags ``flag[b]``, and the lanes still running are ``live[:alive]``. A step is two passes
    over them, each a set of independent chains the core overlaps:

    1. ``q_s`` finite, :func:`~nonsmooth.methods.kernels.solve_scalar` (the previous step's ``λ`` and
       mode), the residual;
    2. ``x = x_free + h S B z`` and its finiteness, the summary (:func:`fold_summary`), ``λ`` and the
       mode, at a ``t_eval`` index the record, and the next step's ``x_free``, ``q_s`` (:func:`free_state`,
       computed for the first step before the loop).

    The last step's matrices (of a shortened last step) take the place of the main ones where that step
    uses them. A lane stops (:func:`leave`) where the per-member loop returns.
    """
    X, LAM, MODE, COUNTERS = carries
    rec_idx, OX, OLAM, OY, OMODE, ORES, OITER, ONEWT, OAMB = recs
    CODES, STEPS, SETTLED = ends
    n, L, c = NSTATE, LANES, COL
    tol, scale = opts.tol, opts.scale
    t0, h, t1, n_steps = grid
    settle_tol, settle_from, settle_every = settle
    seg = settle_every if settle_tol > 0.0 else n_steps
    S = rec_idx.shape[0]
    summarised = SUMM.shape[1] > 0
    if STACK_LANES:  # a compile-time constant (kernel)
        lane = stack_array(X, LANES, WIDTH)
        flag = stack_array(MODE, LANES, F_WIDTH)
        for b in range(L):
            for j in range(F_WIDTH):
                flag[b, j] = 0
    else:
        lane = np.empty((L, c.WIDTH))
        flag = np.zeros((L, F_WIDTH), dtype=np.int8)
    live = np.empty(L, dtype=np.uint64)
    for b in range(count):
        i = start + b
        d = i if datas.P.shape[0] > 1 else 0
        w = i if tabs.lb.shape[0] > 1 else 0
        for r in range(n):
            for j in range(n):
                lane[b, c.P + r * n + j], lane[b, c.P_LAST + r * n + j] = datas.P[d, r, j], datas.Pl[d, r, j]
            lane[b, c.C0 + r], lane[b, c.C0_LAST + r] = datas.c0[d, r], datas.c0l[d, r]
            lane[b, c.BH + r], lane[b, c.BH_LAST + r] = datas.Bh[d, r, 0], datas.Bhl[d, r, 0]
            lane[b, c.C + r] = datas.C[d, 0, r]
            lane[b, c.X + r] = X[i, r]
        lane[b, c.MS], lane[b, c.MS_LAST] = datas.Ms[d, 0, 0], datas.Msl[d, 0, 0]
        lane[b, c.SIGN], lane[b, c.E0], lane[b, c.D0] = datas.sign[d, 0], datas.e[d, 0], datas.D[d, 0, 0]
        lane[b, c.LB], lane[b, c.UB] = tabs.lb[w, 0, 0], tabs.ub[w, 0, 0]
        lane[b, c.SLB], lane[b, c.SUB] = tabs.slb[w, 0, 0], tabs.sub[w, 0, 0]
        lane[b, c.LAM] = LAM[i, 0]
        flag[b, F_MODE] = MODE[i, 0]
        flag[b, F_HAVE_MODE] = COUNTERS[i, COUNT_HAVE_MODE] != 0
        for col in range(SUMM.shape[1]):
            lane[b, c.SUMM + col] = SUMM[i, col]
        live[b] = b
    alive = count
    # With SHARED (every member has the same step matrices and bounds) the coefficients are held in
    # registers (tuples) instead of being read from every lane's columns.
    P_t, c0_t, Bh_t, C_t = (to_fixed_tuple(np.ascontiguousarray(lane[0, c.P:c.P + n * n]), N_SQUARED),
                            to_fixed_tuple(np.ascontiguousarray(lane[0, c.C0:c.C0 + n]), NSTATE),
                            to_fixed_tuple(np.ascontiguousarray(lane[0, c.BH:c.BH + n]), NSTATE),
                            to_fixed_tuple(np.ascontiguousarray(lane[0, c.C:c.C + n]), NSTATE))
    M_s, sign_s, e0_s = lane[0, c.MS], lane[0, c.SIGN], lane[0, c.E0]
    lb_s, ub_s, slb_s, sub_s = lane[0, c.LB], lane[0, c.UB], lane[0, c.SLB], lane[0, c.SUB]
    pos = COUNTERS[start, COUNT_POS]
    if n_steps == 1:
        P_t, c0_t = last_step_free(lane, count)
    for b in range(count):
        free_state(lane, b, P_t, c0_t, C_t, sign_s, e0_s)
    a = 0
    while a < n_steps and alive > 0:
        end = min(n_steps, a + seg)
        if settle_tol > 0.0:
            for b in range(count):
                for j in range(n):
                    lane[b, c.X_START + j] = lane[b, c.X + j]
        for k in range(a, end):
            if k == n_steps - 1:  # this step's solve and update: the last step's (its own length)
                Bh_t, M_s = last_step_update(lane, count)
            if k + 1 == n_steps - 1:  # the free state computed in this step, for the next: the last step's
                P_t, c0_t = last_step_free(lane, count)
            tk1 = step_time(t0, h, t1, n_steps, k + 1)
            stopped = False
            for slot in range(alive):  # the solve
                b = live[slot]
                qs = lane[b, c.QS]
                code = OK
                if not np.isfinite(qs):
                    code = NONFINITE_STATE
                else:
                    if SHARED:
                        solved, z, md, amb, res = solve_scalar(M_s, qs, lb_s, ub_s, slb_s, sub_s, lane[b, c.LAM],
                                                               flag[b, F_MODE], flag[b, F_HAVE_MODE] == 0, scale)
                    else:
                        solved, z, md, amb, res = solve_scalar(lane[b, c.MS], qs, lane[b, c.LB], lane[b, c.UB],
                                                               lane[b, c.SLB], lane[b, c.SUB], lane[b, c.LAM],
                                                               flag[b, F_MODE], flag[b, F_HAVE_MODE] == 0, scale)
                    if not solved:
                        code = NO_SOLUTION
                    else:
                        flag[b, F_HAVE_MODE] = 1
                        if not res <= tol:
                            code = RESIDUAL
                    lane[b, c.Z], lane[b, c.RES] = z, res
                    flag[b, F_MODE_NEW], flag[b, F_AMBIGUOUS] = md, amb
                if code != OK:
                    leave(lane, flag, b, start + b, code, k, pos, X, LAM, MODE, COUNTERS, SUMM, CODES, STEPS)
                    stopped = True
            if stopped:
                alive = compact(live, alive, flag)
                stopped = False
            record = pos < S and rec_idx[pos] == k + 1
            for slot in range(alive):  # the update, its check, the summary, the record, the next free state
                b = live[slot]
                z = lane[b, c.Z]
                xmax = 0.0
                for r in range(n):
                    lane[b, c.X + r] = lane[b, c.X_FREE + r] + (Bh_t[r] if SHARED else lane[b, c.BH + r]) * z
                    xmax = max(xmax, abs(lane[b, c.X + r]))
                if not np.isfinite(xmax):
                    leave(lane, flag, b, start + b, NONFINITE_STATE, k, pos, X, LAM, MODE, COUNTERS, SUMM, CODES,
                          STEPS)
                    stopped = True
                    continue
                md = flag[b, F_MODE_NEW]
                if summarised:
                    fold_summary(tk1, lane, b, c.X, c.SUMM, n, md != flag[b, F_MODE] and k > 0, md == MODE_INTERIOR)
                lane[b, c.LAM] = z
                flag[b, F_MODE] = md
                if record:
                    store_record(lane, flag, b, start + b, pos, OX, OLAM, OY, OMODE, ORES, OITER, ONEWT, OAMB)
                free_state(lane, b, P_t, c0_t, C_t, sign_s, e0_s)
            if record:
                pos += 1
            if stopped:
                alive = compact(live, alive, flag)
            if alive == 0:
                break
        if settle_tol > 0.0 and end < n_steps and t0 + a * h >= settle_from:
            for slot in range(alive):
                b = live[slot]
                moved = 0.0
                size = 0.0
                for j in range(n):
                    moved = max(moved, abs(lane[b, c.X + j] - lane[b, c.X_START + j]))
                    size = max(size, abs(lane[b, c.X + j]))
                if moved <= settle_tol * (1.0 + size):
                    SETTLED[start + b] = t0 + end * h
                    leave(lane, flag, b, start + b, OK, end, pos, X, LAM, MODE, COUNTERS, SUMM, CODES, STEPS)
            alive = compact(live, alive, flag)
        a = end
    for slot in range(alive):
        b = live[slot]
        leave(lane, flag, b, start + b, OK, n_steps, pos, X, LAM, MODE, COUNTERS, SUMM, CODES, STEPS)


def free_state(lane, b, P_t, c0_t, C_t, sign_s, e0_s):
    """Lane ``b``'s next step problem from its state: ``x_free = P x + c_0``, ``q_s = s (e + C x_free)``.

    In :func:`~nonsmooth.methods.compiled.lti_scalar_run`'s operation order. With :data:`SHARED` the
    coefficients are the tuples passed (held in registers), otherwise the lane's columns.
    """
    n, c = NSTATE, COL
    q = e0_s if SHARED else lane[b, c.E0]
    for r in range(n):
        acc = c0_t[r] if SHARED else lane[b, c.C0 + r]
        for j in range(n):
            acc += (P_t[r * n + j] if SHARED else lane[b, c.P + r * n + j]) * lane[b, c.X + j]
        lane[b, c.X_FREE + r] = acc
        q += (C_t[r] if SHARED else lane[b, c.C + r]) * acc
    lane[b, c.QS] = (sign_s if SHARED else lane[b, c.SIGN]) * q


def last_step_free(lane, count):
    """The last step's ``P`` and ``c_0`` in place of the main ones (lanes' columns); the shared tuples of them."""
    n, c = NSTATE, COL
    for b in range(count):
        for j in range(n * n):
            lane[b, c.P + j] = lane[b, c.P_LAST + j]
        for j in range(n):
            lane[b, c.C0 + j] = lane[b, c.C0_LAST + j]
    return (to_fixed_tuple(np.ascontiguousarray(lane[0, c.P:c.P + n * n]), N_SQUARED),
            to_fixed_tuple(np.ascontiguousarray(lane[0, c.C0:c.C0 + n]), NSTATE))


def last_step_update(lane, count):
    """The last step's ``h S B`` and ``M`` in place of the main ones; the shared tuple and value of them."""
    n, c = NSTATE, COL
    for b in range(count):
        for j in range(n):
            lane[b, c.BH + j] = lane[b, c.BH_LAST + j]
        lane[b, c.MS] = lane[b, c.MS_LAST]
    return to_fixed_tuple(np.ascontiguousarray(lane[0, c.BH:c.BH + n]), NSTATE), lane[0, c.MS]


@numba.njit(cache=True, inline="always")
def fold_summary(t, lane, b, x_col, summ_col, n, switched, interior):
    """:func:`~nonsmooth.methods.compiled.summarise` on lane ``b`` of a block's record ``lane``.

    The same fold, with the same comparisons, into the same layout (``SUMM_*``): the state is
    ``lane[b, x_col:x_col + n]``, the summary ``lane[b, summ_col:]``. Indexed rather than given the two
    slices ``summarise`` takes: the slices of a local array count references (atomically) every step,
    and borrowed ones still leave a call per slice in the step, which spills the registers — measured
    7 % of the Watt step.
    """
    s = summ_col
    if t < lane[b, s + SUMM_T_FROM]:
        return
    lane[b, s + SUMM_STEPS] += 1.0
    if switched:
        lane[b, s + SUMM_SWITCHES] += 1.0
    if interior:
        lane[b, s + SUMM_INTERIOR] += 1.0
        if np.isnan(lane[b, s + SUMM_ARRIVAL]):
            lane[b, s + SUMM_ARRIVAL] = t
    for i in range(n):
        lane[b, s + SUMM_MIN + i] = min(lane[b, s + SUMM_MIN + i], lane[b, x_col + i])
        lane[b, s + SUMM_MIN + n + i] = max(lane[b, s + SUMM_MIN + n + i], lane[b, x_col + i])


def store_record(lane, flag, b, i, pos, OX, OLAM, OY, OMODE, ORES, OITER, ONEWT, OAMB):
    """Lane ``b``'s step into member ``i``'s record ``pos``: ``x``, ``λ``, ``y = e + C x + D λ``, mode, residual."""
    n, c = NSTATE, COL
    acc = lane[b, c.E0] + lane[b, c.D0] * lane[b, c.LAM]
    for j in range(n):
        OX[i, pos, j] = lane[b, c.X + j]
        acc += lane[b, c.C + j] * lane[b, c.X + j]
    OY[i, pos, 0] = acc
    OLAM[i, pos, 0] = lane[b, c.LAM]
    OMODE[i, pos, 0] = flag[b, F_MODE]
    ORES[i, pos] = lane[b, c.RES]
    OITER[i, pos] = 0
    ONEWT[i, pos] = 1
    OAMB[i, pos] = flag[b, F_AMBIGUOUS] != 0


def leave(lane, flag, b, i, code, step, pos, X, LAM, MODE, COUNTERS, SUMM, CODES, STEPS):
    """Lane ``b`` (member ``i``) stops with ``(code, step)``, flagged stopped.

    Its state, multiplier, mode, counters and summary are written to the member's rows as the
    per-member loop leaves them.
    """
    n, c = NSTATE, COL
    for j in range(n):
        X[i, j] = lane[b, c.X + j]
    LAM[i, 0], MODE[i, 0] = lane[b, c.LAM], flag[b, F_MODE]
    COUNTERS[i, COUNT_POS] = pos
    if flag[b, F_HAVE_MODE]:
        COUNTERS[i, COUNT_HAVE_MODE] = 1
    for col in range(SUMM.shape[1]):
        SUMM[i, col] = lane[b, c.SUMM + col]
    CODES[i], STEPS[i] = code, step
    flag[b, F_STOPPED] = 1


@numba.njit(cache=True)
def compact(live, alive, flag):
    """``live[:alive]`` without its stopped lanes (order kept); returns their number."""
    kept = 0
    for slot in range(alive):
        if not flag[live[slot], F_STOPPED]:
            live[kept] = live[slot]
            kept += 1
    return kept


_KERNELS: dict = {}


def kernel(n: int, shared: bool, lanes: int | None = None):
    """The compiled :func:`run` for ``n`` states and blocks of ``lanes`` members (default :data:`BLOCK`).

    Both are compile-time constants of the kernel (its loops unrolled). Built once per process; numba's
    cache keys it on a qualified name carrying the hash of this file, of the compiled core's sources
    (:func:`~nonsmooth.methods.compiled._own_sources_digest`), ``n`` and the lane count.
    """
    lanes = BLOCK if lanes is None else int(lanes)
    width = layout(n).WIDTH
    key = (n, bool(shared), lanes, lanes * width * 8 <= STACK_LANES_MAX_BYTES)
    if key not in _KERNELS:
        digest = hashlib.sha256(core._own_sources_digest())
        with open(__file__, "rb") as fh:
            digest.update(fh.read())
        digest.update(repr((numba.__version__, key)).encode())
        tag = digest.hexdigest()[:20]
        g = dict(globals())
        g.update(LANES=lanes, NSTATE=n, N_SQUARED=n * n, SHARED=bool(shared), COL=layout(n), WIDTH=width,
                 STACK_LANES=key[3], SCALAR_STEP=True, LINEAR=True)  # the entries it calls (compiled.warm_up)
        for name in ("leave", "store_record", "last_step_free", "last_step_update"):
            g[name] = core._bind(globals()[name], g, name, tag, cache=True)
        g["free_state"] = core._bind(free_state, g, "free_state", tag, cache=True, inline=True)
        g["RUN_BLOCK"] = core._bind(run_block, g, "run_block", tag, cache=True)
        _KERNELS[key] = core._bind(run, g, "run", tag, cache=True, nogil=True)
    return _KERNELS[key]
