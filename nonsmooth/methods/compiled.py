r"""The compiled step core: one loop skeleton for every system, specialised per model, cached per machine.

One step (Siconos' ``computeFreeState(); computeOneStepNSProblem(); update()``,
diffrax's ``loop`` over a named state)::

    provider:  (t_k, t_{k+1}, x_k, x^i, λ^i)  →  x_free, H, M = diag(s) W, q = diag(s) q_step
    solve:     λ ∈ Φ(q_step + W λ)            (kernels.solve_step: closed form / previous mode / Lemke)
    update:    x^{i+1} = x_free + H λ

repeated until Newton converges (once for LTI systems), then the finiteness
checks, the residual check and the recording — in one place, :func:`steps`.

Providers:

* **LTI** (:func:`lti_linearise`): ``x_free = P x_k + c_k``, ``H = h S B``,
  ``W = h C S B + D`` with ``S = (I − hθA)⁻¹`` precomputed (constant ``W``);
  ``c_k = h S (θ a(t_{k+1}) + (1 − θ) a(t_k))`` and ``e(t_{k+1})`` from the
  chunk's input tables when the inputs depend on time.
* **Nonlinear** (:func:`newton_linearise`): at the iterate ``x^i``,
  ``J = I − hθ ∂f/∂x − h ∂(Gλ^i)/∂x``, ``r = x^i − x_k − h(θ f(t_{k+1}, x^i) + (1−θ) f(t_k, x_k))``,
  ``x_free = x^i − J⁻¹ r``, ``H = h J⁻¹ G``, and ``g`` linearised at ``x^i``:
  ``q_step = g(x^i) + ∂g/∂x (x_free − x^i)``, ``W = ∂g/∂x H + D``.

**Specialisation and caching.** The model's functions (``f``, ``g``, their
Jacobians, ``G``) are not arguments of the loop — numba recompiles a function
for every function-valued argument it is given and cannot cache the result.
They are *globals* of a copy of this module's functions: :func:`specialise`
makes new function objects from the same code with a globals dict in which the
slot names (``USER_F``, …) are bound to the model's numba functions, gives
them a qualified name carrying a hash of the model's source files, and
compiles them with ``cache=True``. numba's cache then keys the machine code on
that name, the signature and this file's timestamp: the first process on a
machine compiles (seconds), every later one loads. Parameters ``p`` are data
(an array argument), so a new parameter value never compiles anything.

**No reference counting, no allocation in a step.** The work arrays are allocated before the loop
(:func:`make_work`) and :func:`steps` borrows every array it is given (:func:`~nonsmooth.methods.lowlevel.borrowed`:
numba's atomic reference counts cost the drill's loop a third of its time); the model's values are
copied into work arrays (:func:`~nonsmooth.methods.lowlevel.fill`), so a model written with tuples
allocates nothing per Newton iteration.

:func:`lti_scalar_run` is the measured special case of :func:`steps` for LTI
systems with ``m = 1`` (scalars instead of length-one arrays: 44 vs 276 ns per
saved Watt step). :func:`run_batch` maps the loop over a range of the members of a batch, compiled
``nogil`` for the threads of :mod:`nonsmooth.methods.batch`.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import inspect
import sys
import time
import types
from collections import namedtuple

import numba
import numpy as np

from ..results import MODE_INTERIOR
from ..systems import is_numba_function
from . import entry, kernels
from .compiling import loop_compile, sources_digest
from .kernels import problem_size, residual_from, solve_box, solve_scalar
from .lowlevel import borrowed, fill, fill_flat, stack_array

# -- named state (numba types them as named tuples; defined here so cached code can refer to them) ------

#: ``t_k = t0 + k h`` for ``k < n_steps``, ``t_{n_steps} = t1``.
StepGrid = namedtuple("StepGrid", "t0 h t1 n_steps")
#: θ, the residual tolerance, the Newton tolerance and iteration cap (1 for LTI and ``newton="once"``), and the
#: run's ``scale`` of ``y`` and ``λ`` (:func:`~nonsmooth.methods.kernels.problem_size`).
StepOptions = namedtuple("StepOptions", "theta tol newton_tol max_newton scale")
#: Law bounds per step row (``(R, m)``, ``R = 1`` when constant) and the LTI inputs ``a`` (at ``t_k``,
#: ``(R + 1, n)``) and ``e`` (at ``t_{k+1}``, ``(R, m)``), empty when constant.
Tables = namedtuple("Tables", "lb ub slb sub a e")
#: The state carried across steps and chunks: ``x``, ``λ``, the mode, and counters
#: ``[saved position, mode known, previous-mode guesses held, Lemke calls]``.
Carry = namedtuple("Carry", "x lam mode counters")
#: The saved steps (``idx``: step indices) and the arrays they go to.
Record = namedtuple("Record", "idx x lam y mode residual iterations newton ambiguous")
#: LTI step matrices for the step size ``h`` and for the last (shortened) step (``…l``), and the signed
#: step problem's ``q = Q x_k + q0 + diag(s) e`` straight from the state when ``a`` is constant
#: (``Q = diag(s) C P``, ``q0 = diag(s) C c0``: exact regroupings of ``diag(s)(C x_free + e)``, ``s = ±1``).
LTIData = namedtuple("LTIData", "P c0 Bh Ms Sh Pl c0l Bhl Msl Shl C D e sign Q q0 Ql q0l")
#: Nonlinear model data: constant ``G`` (``(0, 0)`` when ``G`` is a function), ``D``, the law's signs.
NonlinearData = namedtuple("NonlinearData", "G D sign")
#: User events (:mod:`nonsmooth.events`): their last values ``old`` and a work row ``new`` (``(E,)``), their
#: ``direction`` and ``terminal`` flags, and the buffer of occurrences found in the steps: ``count[0]``
#: entries of step index ``k``, event index ``which``, values ``g0 → g1`` and the states ``xk → xk1`` that
#: bracket them (``(cap, n)``), which the driver locates on the step's interpolant. ``E = 0``: no events.
EventState = namedtuple("EventState", "old new direction terminal count k which g0 g1 xk xk1")
#: How each member of a batch ended: its outcome code, the step it stopped at, the time it settled (NaN: not).
#: The batch kernels take their members' :data:`Carry` and :data:`Record` stacked on a leading member axis.
Ends = namedtuple("Ends", "codes steps settled")

COUNT_POS, COUNT_HAVE_MODE, COUNT_GUESS_HELD, COUNT_LEMKE = 0, 1, 2, 3

class StepOutcome(enum.IntEnum):
    """How a step, or a call of a loop, ended: the one outcome type of every loop (compiled, numpy, batch).

    Mapped to a run's :class:`~nonsmooth.results.RunStatus` and message by ``timestepping.OUTCOMES``.
    The compiled code returns the plain ``int`` copies below (numba freezes a global ``int`` as a
    constant); the Python drivers turn them back into members, ``StepOutcome(code)``.
    """

    OK = 0
    NO_SOLUTION = 1
    RESIDUAL = 2
    SINGULAR = 3
    NEWTON = 4
    NONFINITE_STATE = 5
    NONFINITE_MODEL = 6
    NONFINITE_EVENT = 7
    #: The step ``step - 1`` found a terminal event, or the event buffer is nearly full; the driver drains the
    #: buffer and, unless a terminal event ends the run, calls the loop again from ``step``.
    EVENTS_PENDING = 8
    #: Decided by the drivers, not by the compiled loop: a model function raised (or returned a wrong shape in
    #: the numpy loop), the wall-clock limit, the step cap.
    MODEL_ERROR = 9
    TIME_LIMIT = 10
    MAX_STEPS = 11
    #: A compiled model function returned an array of another shape than at the start (checked every call).
    MODEL_SHAPE = 12
    #: ``newton="once"``: the single linearisation's step does not satisfy the step equations
    #: (:func:`nonsmooth.methods.kernels.once_step_holds`).
    LINEARISATION = 13


(OK, NO_SOLUTION, RESIDUAL, SINGULAR, NEWTON, NONFINITE_STATE, NONFINITE_MODEL, NONFINITE_EVENT, EVENTS_PENDING,
 MODEL_ERROR, TIME_LIMIT, MAX_STEPS, MODEL_SHAPE, LINEARISATION) = (int(outcome) for outcome in StepOutcome)

# Slots: bound per model by :func:`specialise` (placeholders here, never called as such).
USER_F = USER_JAC_F = USER_G = USER_JAC_G = USER_GMAT = None
F = JAC_F = GOUT = JAC_G = GMAT = GLAM = JAC_GLAM = FD_TARGET = LINEARISE = BEGIN = OUTPUT = None
EVENTS = EVENT_HEAD = EVENT_TAIL = CHECK_EVENTS = ONCE_HOLDS = DEFECT_HOLDS = STEP_LOOP = ADVANCE = MAKE_WORK = None
#: :func:`~nonsmooth.methods.kernels.box_work`: the compiled one in compiled code, its Python function in Python.
BOX_WORK = kernels.box_work
HAS_ARGS = LINEAR = CONSTANT_G = False
#: The number of states and of law components when the loop is compiled for them (a nonlinear model: its
#: functions fix them), else 0 (read from the arrays). Compile-time constants: LLVM unrolls the small loops.
N_FIXED = M_FIXED = 0
#: ``M_FIXED + 1`` and ``2 N_FIXED`` as constants of their own (numba's arithmetic on two constants is not one).
M_FIXED_1 = 1
N_FIXED_2 = 0
#: Whether the nonlinear loop checks a single-linearisation step (``max_newton == 1``: ``newton="once"``)
#: against the step equations; a loop specialised for full Newton leaves the check out (compile time).
CHECK_ONCE = True
#: Whether the specialised loop is for ``m = 1`` (a compile-time constant: the other branch of the one-step
#: solve is pruned before typing, which halves the compile of a loop).
SCALAR_STEP = False
#: Whether the specialised loop has user events (a compile-time constant, as ``SCALAR_STEP``).
HAS_EVENTS = False
#: The level of LLVM's passes the loop is compiled at (:func:`~nonsmooth.methods.compiling.loop_compile`), ``None``:
#: the process's (``NUMBA_OPT``, 3 by default). 1 for the ``m > 1`` LTI loop: the diode bridge's first compile
#: 17.1 / 16.1 / 14.9 / 16.5 → 15.2 / 13.9 / 13.5 / 13.9 s and its step 127–137 → 124–126 ns (alternated); at 1
#: the drill's compile and step are unchanged and the Watt step 10 % slower (docs/performance.md).
LLVM_OPT = None


# -- the skeleton ------------------------------------------------------------------------------------


#: Layout of the per-run summary array (``summ``; empty: no summary kept).
SUMM_T_FROM, SUMM_STEPS, SUMM_SWITCHES, SUMM_INTERIOR, SUMM_ARRIVAL, SUMM_MIN = 0, 1, 2, 3, 4, 5


def summary_size(n: int) -> int:
    """Length of the summary array for ``n`` states: the counters, then ``min x`` and ``max x``."""
    return SUMM_MIN + 2 * n


@numba.njit(cache=True, inline="always")
def summarise(t, x, switched, interior, summ):
    """Fold one step at time ``t`` into ``summ`` when ``t ≥ summ[SUMM_T_FROM]``.

    Kept: the steps counted, mode switches, steps with a component in its interior mode
    (sliding, stuck) and the first such time, the min and max of each state.
    """
    if summ.shape[0] == 0 or t < summ[SUMM_T_FROM]:
        return
    n = x.shape[0]
    summ[SUMM_STEPS] += 1.0
    if switched:
        summ[SUMM_SWITCHES] += 1.0
    if interior:
        summ[SUMM_INTERIOR] += 1.0
        if np.isnan(summ[SUMM_ARRIVAL]):
            summ[SUMM_ARRIVAL] = t
    for i in range(n):
        summ[SUMM_MIN + i] = min(summ[SUMM_MIN + i], x[i])
        summ[SUMM_MIN + n + i] = max(summ[SUMM_MIN + n + i], x[i])


#: The largest dimension (``n`` and ``m``) for which a loop compiled for fixed dimensions keeps its step's
#: work arrays, state, λ and mode in its stack frame (:func:`stack_work`, :func:`steps`); ``n = 12``: the 12 × 12
#: ``J`` and ``∂f/∂x`` 1.2 KiB each. An LTI system's ``m > 1`` loop is compiled for its ``(n, m)`` up to it too
#: (``specialised_for``), for any above.
STACK_WORK_MAX = 12
STACK_WORK = False

#: The step loop's work arrays (:func:`make_work`): the iterate, the step's problem, and the model's values
#: ``f``, ``∂f/∂x``, ``G``, ``g``, ``∂g/∂x`` at the iterate (:func:`~nonsmooth.methods.lowlevel.fill`).
Work = namedtuple("Work", "xi lam_i mode_i explicit y x_free qs H M J rhs box fx Jf Gx gv gx")


def make_work(n, m):
    """:data:`Work` for ``n`` states and ``m`` law components (``explicit`` zero, the rest uninitialised).

    Compiled into :func:`run_batch`; run as Python (its numpy calls, ``BOX_WORK`` bound to the Python
    :func:`~nonsmooth.methods.kernels.box_work`) by the one-trajectory driver — one source for both.
    """
    if SCALAR_STEP:  # a compile-time constant: the scalar loops never type box_work (nor its solve)
        box = kernels.BoxWork(np.empty(0, dtype=np.int64), np.empty((0, 0)), np.empty(0), np.empty(0, dtype=np.int64),
                              np.empty((0, 0, 0)), np.empty((0, 0)), np.empty((0, 1)), np.empty(0), np.empty(0),
                              np.empty(0, dtype=np.int64))
    else:
        box = BOX_WORK(m)
    explicit = np.empty(n)
    for i in range(n):
        explicit[i] = 0.0
    return Work(np.empty(n), np.empty(m), np.empty(m, dtype=np.int8), explicit, np.empty(m), np.empty(n),
                np.empty(m), np.empty((n, m)), np.empty((m, m)), np.empty((n, n)), np.empty((n, m + 1)), box,
                np.empty(n), np.empty((n, n)), np.empty((n, m)), np.empty(m), np.empty((m, n)))


def reset_work(work) -> None:
    """A finished run's :func:`make_work` arrays as :func:`make_work` leaves them, for another run (any system).

    What a run leaves that the next would read: ``explicit`` (zero: θ = 1 never writes it), the box work's
    mode-operator cache ``key`` (empty: −1) and Lemke's kept reduction ``lcp_index[0]`` (0: not built) —
    :func:`~nonsmooth.methods.kernels.box_work`'s initial values; the rest is written before it is read.
    """
    work.explicit.fill(0.0)
    work.box.key.fill(-1)
    if work.box.lcp_index.size:  # the scalar loops' box work is empty
        work.box.lcp_index[0] = 0


@numba.njit(cache=True, inline="always")
def stack_work(work, n, m, m1):
    """:data:`Work` for ``n`` states and ``m`` law components in the caller's stack frame.

    ``m1 = m + 1``: the columns of ``rhs``; all three compile-time constants (numba's arithmetic on two
    constants is not one).

    The fields are :func:`~nonsmooth.methods.lowlevel.stack_array`'s, ``explicit`` zero as in
    :func:`make_work`; ``box`` (the ``m > 1`` solve's, passed to functions that are not inlined) is
    ``work``'s. Where every index into them is a constant LLVM keeps them in registers: the drill's step
    (``n = 3``, ``m = 1``, h = 1e-4) 136–145 → 110–116 ns, alternated with the work arrays passed in
    (docs/performance.md).
    """
    explicit = stack_array(work.xi, n, 0)
    for i in range(n):
        explicit[i] = 0.0
    return Work(stack_array(work.xi, n, 0), stack_array(work.lam_i, m, 0), stack_array(work.mode_i, m, 0), explicit,
                stack_array(work.y, m, 0), stack_array(work.x_free, n, 0), stack_array(work.qs, m, 0),
                stack_array(work.H, n, m), stack_array(work.M, m, m), stack_array(work.J, n, n),
                stack_array(work.rhs, n, m1), work.box, stack_array(work.fx, n, 0), stack_array(work.Jf, n, n),
                stack_array(work.Gx, n, m), stack_array(work.gv, m, 0), stack_array(work.gx, m, n))


def steps(k0, k1, grid, opts, data, p, tab, carry, rec, summ, ev, work):
    """Steps ``k0 ≤ k < k1``; returns ``(code, step)`` (``code == OK`` and ``step = k1`` when all succeeded).

    ``summ`` (see :func:`summarise`) is updated after every step when it is not empty; the user events
    ``ev`` (:data:`EventState`) are evaluated after every step when there are any (:func:`check_events`).
    ``work`` is :func:`make_work`'s (the one-trajectory driver makes it in Python or reuses a finished run's,
    :func:`reset_work`; :func:`run_batch` makes one per member); every array is borrowed
    (:func:`~nonsmooth.methods.lowlevel.borrowed`). With :data:`STACK_WORK` the state, λ and the mode are
    copied into the stack frame for :func:`advance` and back at its return.
    """
    data, p, tab, carry, rec, summ, ev, work = (borrowed(data), borrowed(p), borrowed(tab), borrowed(carry),
                                                borrowed(rec), borrowed(summ), borrowed(ev), borrowed(work))
    x, lam, mode, counters = carry
    if not STACK_WORK:
        return ADVANCE(k0, k1, grid, opts, data, p, tab, x, lam, mode, counters, rec, summ, ev, work)
    # A compile-time constant: fixed, small dimensions (specialise). The work arrays and the state, λ and the
    # mode are the stack frame's, copied in and out: no store of the record can alias them, so LLVM keeps them
    # in registers from step to step.
    xs, lams, modes = stack_array(x, N_FIXED, 0), stack_array(lam, M_FIXED, 0), stack_array(mode, M_FIXED, 0)
    for i in range(N_FIXED):
        xs[i] = x[i]
    for i in range(M_FIXED):
        lams[i], modes[i] = lam[i], mode[i]
    code, step = ADVANCE(k0, k1, grid, opts, data, p, tab, xs, lams, modes, counters, rec, summ, ev,
                         stack_work(work, N_FIXED, M_FIXED, M_FIXED_1))
    for i in range(N_FIXED):
        x[i] = xs[i]
    for i in range(M_FIXED):
        lam[i], mode[i] = lams[i], modes[i]
    return code, step


def advance(k0, k1, grid, opts, data, p, tab, x, lam, mode, counters, rec, summ, ev, work):
    """:func:`steps` on the state ``x``, multiplier ``λ``, mode and counters (updated step by step)."""
    n = N_FIXED if N_FIXED > 0 else x.shape[0]
    m = M_FIXED if M_FIXED > 0 else lam.shape[0]
    xi, lam_i, mode_i, y, x_free, qs, box = work.xi, work.lam_i, work.mode_i, work.y, work.x_free, work.qs, work.box
    lbs, ubs, slbs, subs, ta, te = tab
    idx, out_x, out_lam, out_y, out_mode, out_res, out_iter, out_newton, out_amb = rec
    theta, tol, newton_tol, max_newton, scale = opts
    t0, h, t1, n_steps = grid
    S = idx.shape[0]
    rows = lbs.shape[0]
    for k in range(k0, k1):
        tk = kernels.step_time(t0, h, t1, n_steps, k)
        tk1 = kernels.step_time(t0, h, t1, n_steps, k + 1)
        hk = tk1 - tk
        r = k - k0 if rows > 1 else 0
        if not BEGIN(tk, hk, x, p, data, theta, work):
            return MODEL_SHAPE, k
        for i in range(n):
            xi[i] = x[i]
        for i in range(m):
            lam_i[i] = lam[i]
            mode_i[i] = mode[i]
        converged = False
        total = 0
        amb = False
        res = 0.0
        it = 0
        while it < max_newton:
            it += 1
            code, H, Ms = LINEARISE(tk, tk1, hk, k == n_steps - 1, k - k0, x, xi, lam_i, p, data, ta, te, theta,
                                    work)
            if code != OK:
                return code, k
            for i in range(m):
                if not np.isfinite(qs[i]):
                    return NONFINITE_STATE, k
            first = counters[COUNT_HAVE_MODE] == 0
            if SCALAR_STEP:  # m = 1, scalars in and out (kernels.solve_scalar): the common case at a few ns
                solved, z, md, amb, res = solve_scalar(Ms[0, 0], qs[0], lbs[r, 0], ubs[r, 0], slbs[r, 0],
                                                       subs[r, 0], lam_i[0], mode_i[0], first, scale)
                lam_i[0] = z
                mode_i[0] = md
                iters = 0
            else:
                size = problem_size(qs, scale)
                solved, amb, iters = solve_box(Ms, qs, lbs[r], ubs[r], lam_i, mode_i, first, counters, box,
                                               LINEAR and rows == 1 and k != n_steps - 1, size)
                res = residual_from(box.w, lam_i, lbs, ubs, slbs, subs, r, size) if solved else np.inf
            counters[COUNT_HAVE_MODE] = 1
            total += iters
            if not solved:
                return NO_SOLUTION, k
            if not res <= tol:
                return RESIDUAL, k
            dx = 0.0
            xmax = 0.0
            for i in range(n):
                acc = x_free[i]
                for j in range(m):
                    acc += H[i, j] * lam_i[j]
                dx = max(dx, abs(acc - xi[i]))
                xmax = max(xmax, abs(acc))
                xi[i] = acc
            if not np.isfinite(xmax):
                return NONFINITE_STATE, k
            if LINEAR or max_newton == 1 or dx <= newton_tol * (1.0 + xmax):
                converged = True
                break
            if not LINEAR:  # a compile-time constant: full Newton also stops where the step equations hold,
                kept = True  # in a step that keeps the previous step's mode (a switch is confirmed by the step test)
                for i in range(m):
                    kept = kept and mode_i[i] == mode[i]
                if kept:
                    holds = DEFECT_HOLDS(tk1, hk, x, xi, lam_i, p, data, theta,
                                         kernels.DEFECT_FRACTION * newton_tol * (1.0 + xmax), work)
                    if holds < 0:
                        return MODEL_SHAPE, k
                    if holds > 0:
                        converged = True
                        break
        if not converged:
            return NEWTON, k
        if not LINEAR and CHECK_ONCE:  # CHECK_ONCE: a compile-time constant (specialise's check_once)
            if max_newton == 1:
                holds = ONCE_HOLDS(tk1, hk, x, xi, lam_i, p, data, theta, newton_tol, work)
                if holds < 0:
                    return MODEL_SHAPE, k
                if holds == 0:
                    return LINEARISATION, k
        events = 0
        if HAS_EVENTS:  # a compile-time constant: without events the check is not even compiled
            events = CHECK_EVENTS(k, tk1, x, xi, p, ev)
            if events < 0:
                return NONFINITE_EVENT, k
        for i in range(n):
            x[i] = xi[i]
        switched = False
        interior = False
        for i in range(m):
            lam[i] = lam_i[i]
            switched = switched or (mode[i] != mode_i[i] and k > 0)
            interior = interior or mode_i[i] == MODE_INTERIOR
            mode[i] = mode_i[i]
        summarise(tk1, x, switched, interior, summ)
        pos = counters[COUNT_POS]
        if pos < S and idx[pos] == k + 1:
            if not OUTPUT(tk1, k - k0, x, lam, p, data, te, work):
                return MODEL_SHAPE, k
            for i in range(n):
                out_x[pos, i] = x[i]
            for i in range(m):
                out_lam[pos, i] = lam[i]
                out_y[pos, i] = y[i]
                out_mode[pos, i] = mode[i]
            out_res[pos] = res
            out_iter[pos] = total
            out_newton[pos] = it
            out_amb[pos] = amb
            counters[COUNT_POS] = pos + 1
        if events > 0:
            return EVENTS_PENDING, k + 1
    return OK, k1


def check_events(k, tk1, x_old, x_new, p, ev):
    """Evaluate the user events at the end of step ``k``; buffer the ones that occurred in it.

    Returns 0, or 1 when the caller must return :data:`EVENTS_PENDING` (a terminal event occurred,
    or the buffer could not take another step's events), or −1 when an event value is not finite.
    The crossing rule is :func:`nonsmooth.events.crossed` (solve_ivp's).
    """
    E = ev.old.shape[0]
    if E == 0:
        return 0
    EVENTS(tk1, x_new, p, ev.new, 0)
    n = x_new.shape[0]
    cap = ev.k.shape[0]
    pending = 0
    for e in range(E):
        g1 = ev.new[e]
        if not np.isfinite(g1):
            return -1
        g0 = ev.old[e]
        if kernels.crossed(g0, g1, ev.direction[e]):
            c = ev.count[0]
            ev.k[c] = k
            ev.which[c] = e
            ev.g0[c] = g0
            ev.g1[c] = g1
            for i in range(n):
                ev.xk[c, i] = x_old[i]
                ev.xk1[c, i] = x_new[i]
            ev.count[0] = c + 1
            if ev.terminal[e]:
                pending = 1
        ev.old[e] = g1
    if ev.count[0] + E > cap:
        pending = 1
    return pending


def events_none(t, x, p, out, i):
    """The end of the chain of event functions (and the whole chain when there are none)."""


def events_link(t, x, p, out, i):
    """``out[i] = g_i(t, x[, p])``, then the rest of the chain (one copy per event function)."""
    if HAS_ARGS:
        out[i] = EVENT_HEAD(t, x, p)
    else:
        out[i] = EVENT_HEAD(t, x)
    EVENT_TAIL(t, x, p, out, i + 1)


# -- LTI provider --------------------------------------------------------------------------------------


def lti_begin(tk, hk, x, p, data, theta, work):
    """Nothing to do before an LTI step (the explicit part is inside ``P``)."""
    return True


def lti_linearise(tk, tk1, hk, last, r, x, xi, lam_i, p, data, ta, te, theta, work):
    """``x_free = P x_k + c_k`` and ``q = diag(s)(C x_free + e)`` into the work arrays.

    ``H = h S B`` and ``M = diag(s) W`` are the precomputed (constant) ones.
    """
    x_free, qs = work.x_free, work.qs
    P = data.Pl if last else data.P
    c0 = data.c0l if last else data.c0
    Sh = data.Shl if last else data.Sh
    n = x.shape[0]
    m = data.C.shape[0]
    timed_a = ta.shape[0] > 0
    for i in range(n):
        acc = 0.0
        if timed_a:
            for j in range(n):
                acc += Sh[i, j] * (theta * ta[r + 1, j] + (1.0 - theta) * ta[r, j])
        else:
            acc = c0[i]
        for j in range(n):
            acc += P[i, j] * x[j]
        x_free[i] = acc
    timed_e = te.shape[0] > 0
    if timed_a:
        for i in range(m):
            acc = te[r, i] if timed_e else data.e[i]
            for j in range(n):
                acc += data.C[i, j] * x_free[j]
            qs[i] = data.sign[i] * acc
    else:  # q from x_k, beside x_free: a product shorter on the step's critical path (LTIData)
        Q, q0 = (data.Ql, data.q0l) if last else (data.Q, data.q0)
        for i in range(m):
            acc = data.sign[i] * (te[r, i] if timed_e else data.e[i]) + q0[i]
            for j in range(n):
                acc += Q[i, j] * x[j]
            qs[i] = acc
    return OK, (data.Bhl if last else data.Bh), (data.Msl if last else data.Ms)


def lti_once_holds(tk1, hk, x, xi, lam, p, data, theta, newton_tol, work):
    """An LTI step is exact in one linear solve (never called: the loop tests ``LINEAR`` first)."""
    return 1


def lti_defect_holds(tk1, hk, x, xi, lam, p, data, theta, bound, work):
    """An LTI step is exact in one linear solve (never called: the loop tests ``LINEAR`` first)."""
    return 1


def lti_output(tk1, r, x, lam, p, data, te, work):
    """``y = C x_{k+1} + e + D λ`` into ``work.y``: the step's ``w``, unsigned.

    ``x_{k+1} = x_free + H λ`` and ``W = C H + D`` make ``C x_{k+1} + e + D λ = (C x_free + e) + W λ``, which
    :func:`~nonsmooth.methods.kernels.solve_box` left signed in ``box.w = diag(s)(W λ + C x_free + e)``
    (``s = ±1``). Equal to the product written out up to rounding; the diode bridge's step 4 % faster.
    """
    y, w = work.y, work.box.w
    for i in range(y.shape[0]):
        y[i] = data.sign[i] * w[i]
    return True


def lti_scalar_run(k0, k1, grid, opts, data, p, tab, carry, rec, summ, ev):
    """:func:`steps` for an LTI system with ``m = 1``: the multiplier, mode and bounds held as scalars.

    The measured special case of the skeleton (same step, same solve
    :func:`~nonsmooth.methods.kernels.solve_scalar`, same checks, same outcome
    codes), without the generic provider and the arrays of length one.
    """
    data, p, tab, carry, rec, summ, ev = (borrowed(data), borrowed(p), borrowed(tab), borrowed(carry), borrowed(rec),
                                          borrowed(summ), borrowed(ev))
    x_carry, lam_arr, mode_arr, counters = carry
    lbs, ubs, slbs, subs, ta, te = tab
    idx, out_x, out_lam, out_y, out_mode, out_res, out_iter, out_newton, out_amb = rec
    theta, tol, newton_tol, max_newton, scale = opts
    t0, h, t1, n_steps = grid
    n = N_FIXED  # always compiled for its n (specialise)
    x = stack_array(x_carry, N_FIXED, 0)
    xf = stack_array(x_carry, N_FIXED, 0)
    PP = stack_array(data.P, N_FIXED_2, N_FIXED)
    SS = stack_array(data.P, N_FIXED_2, N_FIXED)
    CB = stack_array(data.P, N_FIXED_2, 2)
    Q = stack_array(x_carry, N_FIXED_2, 0)
    for i in range(n):
        x[i] = x_carry[i]
    x_old = np.empty(n if HAS_EVENTS else 0)
    s = data.sign[0]
    M_main, M_last = data.Ms[0, 0], data.Msl[0, 0]
    C, e0, d0 = data.C, data.e[0], data.D[0, 0]
    timed_a = ta.shape[0] > 0
    timed_e = te.shape[0] > 0
    lam, mode = lam_arr[0], mode_arr[0]
    S = idx.shape[0]
    pos = counters[COUNT_POS]
    rows = lbs.shape[0]
    lb, ub, slb, sub = lbs[0, 0], ubs[0, 0], slbs[0, 0], subs[0, 0]
    # The main and the last step's matrices stacked (rows 0 … n−1 / n … 2n−1): choosing one by an index, not by
    # rebinding an array variable, keeps the reference counting out of the step (~10 ns of ~40). They, the state
    # and x_free are the stack frame's: no record store can alias them, so LLVM keeps them in registers (with q
    # from x_k directly, LTIData: Watt 25.3 → 17.4 ns a step, every step saved).
    for i in range(n):
        for j in range(n):
            PP[i, j], PP[n + i, j] = data.P[i, j], data.Pl[i, j]
            SS[i, j], SS[n + i, j] = data.Sh[i, j], data.Shl[i, j]
        CB[i, 0], CB[n + i, 0] = data.c0[i], data.c0l[i]
        CB[i, 1], CB[n + i, 1] = data.Bh[i, 0], data.Bhl[i, 0]
    for j in range(n):
        Q[j], Q[n + j] = data.Q[0, j], data.Ql[0, j]
    se0, q0_main, q0_last = s * e0, data.q0[0], data.q0l[0]
    code, step = OK, k1
    for k in range(k0, k1):
        r = k - k0
        if rows > 1:
            lb, ub, slb, sub = lbs[r, 0], ubs[r, 0], slbs[r, 0], subs[r, 0]
        last = k == n_steps - 1
        w = n if last else 0
        Ms = M_last if last else M_main
        if timed_a:
            q = te[r, 0] if timed_e else e0
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += SS[w + i, j] * (theta * ta[r + 1, j] + (1.0 - theta) * ta[r, j])
                for j in range(n):
                    acc += PP[w + i, j] * x[j]
                xf[i] = acc
                q += C[0, i] * acc
            qs = s * q
        else:  # q from x_k, beside x_free (LTIData's Q, q0): the shorter product on the critical path
            qs = (s * te[r, 0] if timed_e else se0) + (q0_last if last else q0_main)
            for j in range(n):
                qs += Q[w + j] * x[j]
            for i in range(n):
                acc = CB[w + i, 0]
                for j in range(n):
                    acc += PP[w + i, j] * x[j]
                xf[i] = acc
        if not np.isfinite(qs):
            code, step = NONFINITE_STATE, k
            break
        solved, z, md, amb, res = solve_scalar(Ms, qs, lb, ub, slb, sub, lam, mode,
                                               counters[COUNT_HAVE_MODE] == 0, scale)
        if not solved:
            code, step = NO_SOLUTION, k
            break
        counters[COUNT_HAVE_MODE] = 1
        if not res <= tol:
            code, step = RESIDUAL, k
            break
        xmax = 0.0
        if HAS_EVENTS:
            for i in range(n):
                x_old[i] = x[i]
        for i in range(n):
            x[i] = xf[i] + CB[w + i, 1] * z
            xmax = max(xmax, abs(x[i]))
        if not np.isfinite(xmax):
            code, step = NONFINITE_STATE, k
            break
        tk1 = kernels.step_time(t0, h, t1, n_steps, k + 1)
        events = 0
        if HAS_EVENTS:
            events = CHECK_EVENTS(k, tk1, x_old, x, p, ev)
            if events < 0:
                code, step = NONFINITE_EVENT, k
                break
        summarise(tk1, x, md != mode and k > 0, md == MODE_INTERIOR, summ)
        lam, mode = z, md
        if pos < S and idx[pos] == k + 1:
            acc = (te[r, 0] if timed_e else e0) + d0 * lam
            for j in range(n):
                out_x[pos, j] = x[j]
                acc += C[0, j] * x[j]
            out_y[pos, 0] = acc
            out_lam[pos, 0] = lam
            out_mode[pos, 0] = mode
            out_res[pos] = res
            out_iter[pos] = 0
            out_newton[pos] = 1
            out_amb[pos] = amb
            pos += 1
        if events > 0:
            code, step = EVENTS_PENDING, k + 1
            break
    for i in range(n):
        x_carry[i] = x[i]
    lam_arr[0], mode_arr[0] = lam, mode
    counters[COUNT_POS] = pos
    return code, step


# -- nonlinear provider (Newton) -----------------------------------------------------------------------


def newton_begin(tk, hk, x, p, data, theta, work):
    """``explicit = (1 − θ) f(t_k, x_k)`` (kept through the step's Newton iterations); ``False``: wrong shape."""
    if theta != 1.0:
        fk = work.fx
        if not fill(F(tk, x, work.lam_i, p, data), fk):
            return False
        for i in range(x.shape[0]):
            work.explicit[i] = (1.0 - theta) * fk[i]
    return True


def newton_linearise(tk, tk1, hk, last, r, x, xi, lam_i, p, data, ta, te, theta, work):
    """The step linearised at the iterate ``x^i`` (see the module docstring).

    Code ``SINGULAR``, ``NONFINITE_MODEL`` or ``MODEL_SHAPE`` when ``J`` is singular, a model function
    returned NaN/inf, or an array (or tuple) of the wrong shape. The model's values are copied into the
    work arrays (:func:`~nonsmooth.methods.lowlevel.fill`), so a short result is never read past its end.
    """
    n = N_FIXED if N_FIXED > 0 else x.shape[0]
    m = M_FIXED if M_FIXED > 0 else lam_i.shape[0]
    explicit, x_free, qs, H, Ms, J, rhs = work.explicit, work.x_free, work.qs, work.H, work.M, work.J, work.rhs
    fx, Jf, gv, gx = work.fx, work.Jf, work.gv, work.gx
    Gx = data.G if CONSTANT_G else work.Gx
    if not (fill(F(tk1, xi, lam_i, p, data), fx) and fill(JAC_F(tk1, xi, lam_i, p, data), Jf)
            and (CONSTANT_G or fill(GMAT(tk1, xi, lam_i, p, data), Gx)) and fill(GOUT(tk1, xi, lam_i, p, data), gv)
            and fill(JAC_G(tk1, xi, lam_i, p, data), gx)):
        return MODEL_SHAPE, H, Ms
    finite = True
    for i in range(n):
        for j in range(n):
            J[i, j] = (1.0 if i == j else 0.0) - hk * theta * Jf[i, j]
        rhs[i, 0] = xi[i] - x[i] - hk * (theta * fx[i] + explicit[i])
        for j in range(m):
            rhs[i, j + 1] = hk * Gx[i, j]
    if not CONSTANT_G:
        JG = JAC_GLAM(tk1, xi, lam_i, p, data)
        for i in range(n):
            for j in range(n):
                J[i, j] -= hk * JG[i, j]
    for i in range(n):
        finite = finite and np.isfinite(rhs[i, 0])
    for i in range(m):
        finite = finite and np.isfinite(gv[i])
        for j in range(n):
            finite = finite and np.isfinite(gx[i, j])
    if not finite:
        return NONFINITE_MODEL, H, Ms
    if not kernels.solve_dense(J, rhs, n, m + 1):
        return SINGULAR, H, Ms
    for i in range(n):
        x_free[i] = xi[i] - rhs[i, 0]
        for j in range(m):
            H[i, j] = rhs[i, j + 1]
    for i in range(m):
        acc = gv[i]
        for j in range(n):
            acc += gx[i, j] * (x_free[j] - xi[j])
        qs[i] = data.sign[i] * acc
        for j in range(m):
            acc = data.D[i, j]
            for k in range(n):
                acc += gx[i, k] * H[k, j]
            Ms[i, j] = data.sign[i] * acc
    return OK, H, Ms


def newton_once_holds(tk1, hk, x, xi, lam, p, data, theta, newton_tol, work):
    """:func:`~nonsmooth.methods.kernels.once_step_holds` at the step's end, ``f`` and ``G`` evaluated there.

    1: holds, 0: does not, −1: a model function returned the wrong shape.
    """
    xmax = 0.0
    for i in range(x.shape[0]):
        xmax = max(xmax, abs(xi[i]))
    Gx = data.G if CONSTANT_G else work.Gx
    if not (fill(F(tk1, xi, lam, p, data), work.fx) and (CONSTANT_G or fill(GMAT(tk1, xi, lam, p, data), Gx))):
        return -1
    return 1 if kernels.once_step_holds(x, xi, work.fx, Gx, lam, work.explicit, hk, theta,
                                        newton_tol * (1.0 + xmax)) else 0


def newton_defect_holds(tk1, hk, x, xi, lam, p, data, theta, bound, work):
    """Whether the iterate ``x^{i+1}`` (``xi``) already solves the step: 1, 0, or −1 (a model function's shape).

    Both the defect of the step equations (:func:`~nonsmooth.methods.kernels.step_defect`) and the gap
    between ``g(x^{i+1}) + D λ`` and the linearised output the step solved
    (:func:`~nonsmooth.methods.kernels.output_gap`) must be ``≤ bound``. ``f``, ``G`` and ``g`` are evaluated
    at ``x^{i+1}`` into ``fx``, ``Gx`` and ``y`` (the next linearisation or the output fill them again).
    """
    Gx = data.G if CONSTANT_G else work.Gx
    if not (fill(F(tk1, xi, lam, p, data), work.fx) and (CONSTANT_G or fill(GMAT(tk1, xi, lam, p, data), Gx))):
        return -1
    defect, _ = kernels.step_defect(x, xi, work.fx, Gx, lam, work.explicit, hk, theta)
    if not defect <= bound:
        return 0
    y = work.y
    if not fill(GOUT(tk1, xi, lam, p, data), y):
        return -1
    m = y.shape[0]
    for i in range(m):
        for j in range(m):
            y[i] += data.D[i, j] * lam[j]
    return 1 if kernels.output_gap(y, work.M, work.qs, lam, data.sign) <= bound else 0


def newton_output(tk1, r, x, lam, p, data, te, work):
    """``y = g(t, x) + D λ`` into ``work.y``; ``False``: ``g`` returned the wrong shape."""
    gv, y = work.gv, work.y
    if not fill(GOUT(tk1, x, lam, p, data), gv):
        return False
    m = y.shape[0]
    for i in range(m):
        acc = gv[i]
        for j in range(m):
            acc += data.D[i, j] * lam[j]
        y[i] = acc
    return True


# -- slot adapters: every model function is called as (t, x, λ, p, data) inside the loop ---------------


def f_user(t, x, lam, p, data):
    """The user's ``f(t, x, p)`` (or ``f(t, x)`` without ``args``)."""
    if HAS_ARGS:
        return USER_F(t, x, p)
    return USER_F(t, x)


def jac_f_user(t, x, lam, p, data):
    """The user's ``jac_f``."""
    if HAS_ARGS:
        return USER_JAC_F(t, x, p)
    return USER_JAC_F(t, x)


def g_user(t, x, lam, p, data):
    """The user's ``g``."""
    if HAS_ARGS:
        return USER_G(t, x, p)
    return USER_G(t, x)


def jac_g_user(t, x, lam, p, data):
    """The user's ``jac_g``."""
    if HAS_ARGS:
        return USER_JAC_G(t, x, p)
    return USER_JAC_G(t, x)


def gmat_user(t, x, lam, p, data):
    """The user's ``G(t, x[, p])``."""
    if HAS_ARGS:
        return USER_GMAT(t, x, p)
    return USER_GMAT(t, x)


def gmat_constant(t, x, lam, p, data):
    """A constant ``G`` (held in the model data)."""
    return data.G


def glam(t, x, lam, p, data):
    """``G(t, x) λ``: the finite-difference target of ``∂(Gλ)/∂x`` (its shape was checked by the step)."""
    Gx = np.empty((x.shape[0], lam.shape[0]))
    fill(GMAT(t, x, lam, p, data), Gx)
    out = np.zeros(Gx.shape[0])
    for i in range(Gx.shape[0]):
        for j in range(Gx.shape[1]):
            out[i] += Gx[i, j] * lam[j]
    return out


def fd_jacobian(t, x, lam, p, data):
    """Central differences of ``FD_TARGET`` in ``x``, step ``6e-6 max(1, |x_j|)`` (as the numpy path)."""
    f0 = FD_TARGET(t, x, lam, p, data)
    out = np.empty((len(f0), x.shape[0]))
    xp = x.copy()
    for j in range(x.shape[0]):
        step = 6e-6 * max(1.0, abs(x[j]))
        xp[j] = x[j] + step
        fp = FD_TARGET(t, xp, lam, p, data)
        xp[j] = x[j] - step
        fm = FD_TARGET(t, xp, lam, p, data)
        xp[j] = x[j]
        for i in range(len(f0)):
            out[i, j] = (fp[i] - fm[i]) / (2.0 * step)
    return out


def tabulate_bounds(times, p, lb, ub):
    """``lb[k, :] = USER_LB(times[k][, p])``, same for ``ub`` (a Relay's time-dependent bounds)."""
    for k in range(times.shape[0]):
        if HAS_ARGS:
            lo = USER_LB(times[k], p)
            hi = USER_UB(times[k], p)
        else:
            lo = USER_LB(times[k])
            hi = USER_UB(times[k])
        for i in range(lb.shape[1]):
            lb[k, i] = lo
            ub[k, i] = hi


def tabulate_input(times, p, out):
    """``out[k, :] = USER_INPUT(times[k][, p])``: an LTI system's numba ``a(t)`` or ``e(t)``, tabulated.

    Each value is read as the numpy loop reads it (:func:`~nonsmooth.methods.lowlevel.fill_flat`: a number,
    an array of any shape, a tuple).

    Returns −1, or the first ``k`` whose value does not have ``out``'s row size (the caller names it).
    """
    for k in range(times.shape[0]):
        if HAS_ARGS:
            ok = fill_flat(USER_INPUT(times[k], p), out[k])
        else:
            ok = fill_flat(USER_INPUT(times[k]), out[k])
        if not ok:
            return k
    return -1


#: The input tabulators built in this process, by ``(id(function), has_args)`` (:func:`input_tabulator`).
_INPUT_TABULATORS: dict = {}


def input_tabulator(fn, has_args: bool):
    """:func:`tabulate_input` compiled for the numba function ``fn``: once per function, cached on disk.

    Keyed on ``fn``'s source file as the loops are (:func:`specialise`), so a second process loads it.
    """
    key = (id(fn), bool(has_args))
    if key not in _INPUT_TABULATORS:
        text, cache = _source_key(fn)
        h = hashlib.sha256(repr((has_args, numba.__version__, text)).encode())
        h.update(_own_sources_digest())
        tag = h.hexdigest()[:20]
        g = {**globals(), "USER_INPUT": fn, "HAS_ARGS": bool(has_args)}
        if len(_INPUT_TABULATORS) >= BY_OBJECT_KEPT:
            del _INPUT_TABULATORS[next(iter(_INPUT_TABULATORS))]
        _INPUT_TABULATORS[key] = (fn, _bind(tabulate_input, g, "tabulate_input", tag, cache))
    return _INPUT_TABULATORS[key][1]


USER_INPUT = None
USER_LB = USER_UB = None
RUN = TABULATE = DATA_OF = None
#: Whether the batch calls :func:`steps` with work arrays (every kind but ``lti_scalar``: its ``RUN`` takes none).
WORK_ARGUMENT = True

#: What :func:`specialise` returns: the one-trajectory loop, the bounds tabulator (or None), the batch kernel,
#: and :func:`make_work` as Python, whose result the loop takes last (None: the scalar LTI loop takes none).
Specialised = namedtuple("Specialised", "loop tabulate batch make_work")


@numba.njit(cache=True)
def _no_bounds(times, p, lb, ub):
    """Stands in for the tabulator of a model without numba time-dependent bounds (never called)."""


# -- batches: the same loop, mapped over members -------------------------------------------------------


@functools.lru_cache(maxsize=64)
def no_events(n: int) -> "EventState":
    """An :data:`EventState` with no event functions (the loops then skip the event check).

    One per ``n``, shared: a loop without events never reads or writes it (``HAS_EVENTS`` is false).
    """
    return EventState(np.empty(0), np.empty(0), np.empty(0), np.empty(0, dtype=np.bool_), np.zeros(1, dtype=np.int64),
                      np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0), np.empty(0),
                      np.empty((0, n)), np.empty((0, n)))


def event_state(values, directions, terminal, n: int, cap: int = 256) -> EventState:
    """An :data:`EventState` for ``E`` events with their values at the start, room for ``cap ≥ E`` occurrences."""
    E = len(values)
    cap = max(cap, 2 * E)
    return EventState(np.array(values, dtype=float), np.empty(E), np.array(directions, dtype=float),
                      np.array(terminal, dtype=np.bool_), np.zeros(1, dtype=np.int64), np.empty(cap, dtype=np.int64),
                      np.empty(cap, dtype=np.int64), np.empty(cap), np.empty(cap), np.empty((cap, n)),
                      np.empty((cap, n)))


def lti_data_of(datas, member):
    """Member ``i``'s LTI step matrices (``datas`` holds them stacked on a leading axis; length 1: shared)."""
    i = member if datas.P.shape[0] > 1 else 0
    return LTIData(datas.P[i], datas.c0[i], datas.Bh[i], datas.Ms[i], datas.Sh[i], datas.Pl[i], datas.c0l[i],
                   datas.Bhl[i], datas.Msl[i], datas.Shl[i], datas.C[i], datas.D[i], datas.e[i], datas.sign[i],
                   datas.Q[i], datas.q0[i], datas.Ql[i], datas.q0l[i])


def nonlinear_data_of(datas, member):
    """Member ``i``'s nonlinear model data (shared when the leading axis has length 1)."""
    i = member if datas.D.shape[0] > 1 else 0
    return NonlinearData(datas.G[i], datas.D[i], datas.sign[i])


@numba.njit(cache=True)
def tables_from(tab, offset):
    """The rows of ``tab`` from ``offset`` on (constant one-row bounds and empty inputs unchanged)."""
    lb, ub, slb, sub, a, e = tab
    ob = offset if lb.shape[0] > 1 else 0
    oa = offset if a.shape[0] > 0 else 0
    return Tables(lb[ob:], ub[ob:], slb[ob:], sub[ob:], a[oa:], e[oa:])


def run_batch(lo, hi, grid, opts, datas, P, tabs, timed_bounds, chunk, carries, SUMM, recs, ends, ev, settle):
    """The step loop for the members ``lo ≤ i < hi``: each its own state, parameters, tables and records.

    ``carries`` (:data:`Carry`), ``recs`` (:data:`Record`) and ``ends`` (:data:`Ends`) hold the members' arrays
    stacked on a leading axis, as ``P`` (parameters) and ``SUMM`` (summaries) do. Compiled ``nogil``:
    :func:`nonsmooth.methods.batch.simulate_batch` runs ranges of members on threads (one compiled function,
    no ``prange``: numba's parallel lowering made every batch's first compile re-optimise the whole loop twice
    more). ``ev`` is :func:`no_events` (members have no user events; shared, never written).

    ``tabs`` holds the members' tables stacked on a leading axis (length 1 when shared). With
    ``timed_bounds`` the law's numba bounds are tabulated per member, ``chunk`` steps at a time, with
    the member's parameters — as the one-trajectory driver does — so every member's arithmetic is
    that of the one-trajectory loop on its own.

    ``settle = (tol, t_from, every)``: with ``tol > 0`` a member stops at the end of a segment of
    ``every`` steps that started at ``t ≥ t_from`` and over which its state moved by at most
    ``tol (1 + ‖x‖∞)`` (max norm); ``ends.settled[i]`` is then that time (left NaN otherwise).
    """
    # Borrowed (lowlevel.borrowed): the threads share datas, tabs and P, and counting references to them from
    # every core would make the cores fight over the cache lines of the counts.
    datas, P, tabs, carries, SUMM, recs, ends, ev = (borrowed(datas), borrowed(P), borrowed(tabs), borrowed(carries),
                                                     borrowed(SUMM), borrowed(recs), borrowed(ends), borrowed(ev))
    X, LAM, MODE, COUNTERS = carries
    rec_idx, OX, OLAM, OY, OMODE, ORES, OITER, ONEWT, OAMB = recs
    CODES, STEPS, SETTLED = ends
    n = X.shape[1]
    m = LAM.shape[1]
    t0, h, t1, n_steps = grid
    settle_tol, settle_from, settle_every = settle
    seg = settle_every if settle_tol > 0.0 else n_steps
    lb = np.empty((chunk if timed_bounds else 0, m))
    ub = np.empty((chunk if timed_bounds else 0, m))
    times = np.empty(chunk if timed_bounds else 0)
    x_start = np.empty(n)
    for i in range(lo, hi):
        w = i if tabs.lb.shape[0] > 1 else 0
        wa = i if tabs.a.shape[0] > 1 else 0
        data = DATA_OF(datas, i)
        carry = Carry(X[i], LAM[i], MODE[i], COUNTERS[i])
        rec = Record(rec_idx, OX[i], OLAM[i], OY[i], OMODE[i], ORES[i], OITER[i], ONEWT[i], OAMB[i])
        if WORK_ARGUMENT:  # a compile-time constant: the general loop takes work arrays (the member's own)
            work = MAKE_WORK(n, m)
        code, step = OK, n_steps
        done = False
        k0 = np.int64(0)  # not the literal 0: a call typed with Literal[int](0) and int64 compiles the loop twice
        while k0 < n_steps and not done:
            if timed_bounds:  # this chunk's bounds; the inputs (whole run) from the chunk's first step on
                k1 = min(n_steps, k0 + chunk)
                rows = k1 - k0
                for k in range(rows):
                    times[k] = kernels.step_time(t0, h, t1, n_steps, k0 + k + 1)
                TABULATE(times[:rows], P[i], lb[:rows], ub[:rows])
                bad = False
                for k in range(rows):
                    for j in range(m):
                        bad = bad or not (lb[k, j] <= ub[k, j])
                if bad:
                    code, step = NONFINITE_MODEL, k0
                    break
                ta = tabs.a[wa]
                te = tabs.e[wa]
                oa = k0 if ta.shape[0] > 0 else 0
                tab = Tables(lb[:rows], ub[:rows], lb[:rows], ub[:rows], ta[oa:], te[oa:])
                base = k0
            else:
                k1 = n_steps
                tab = Tables(tabs.lb[w], tabs.ub[w], tabs.slb[w], tabs.sub[w], tabs.a[wa], tabs.e[wa])
                base = 0
            a = k0
            while a < k1:
                b = min(k1, a + seg)
                for j in range(n):
                    x_start[j] = X[i, j]
                if WORK_ARGUMENT:
                    code, step = STEP_LOOP(a, b, grid, opts, data, P[i], tables_from(tab, a - base), carry, rec,
                                           SUMM[i], ev, work)
                else:
                    code, step = RUN(a, b, grid, opts, data, P[i], tables_from(tab, a - base), carry, rec, SUMM[i], ev)
                if code != OK:
                    done = True
                    break
                if settle_tol > 0.0 and b < n_steps and t0 + a * h >= settle_from:
                    moved = 0.0
                    size = 0.0
                    for j in range(n):
                        moved = max(moved, abs(X[i, j] - x_start[j]))
                        size = max(size, abs(X[i, j]))
                    if moved <= settle_tol * (1.0 + size):
                        SETTLED[i] = t0 + b * h
                        step = b
                        done = True
                        break
                a = b
            k0 = k1
        CODES[i] = code
        STEPS[i] = step

# -- specialisation ------------------------------------------------------------------------------------

#: Source files whose change must invalidate every specialised loop (numba tracks only the file of
#: the function it caches, not the functions it calls).
_OWN_SOURCES = (__file__, kernels.__file__, sys.modules[kernels._lemke_affine.py_func.__module__].__file__,
                sys.modules[kernels.crossed.py_func.__module__].__file__, sys.modules[borrowed.__module__].__file__,
                entry.__file__)
_SPECIALISED: dict = {}
#: The specialisations by the identity of the model's function objects (kept alive here, so no other object
#: takes their ids) and the options: what :func:`specialise` found for them before. At most
#: :data:`BY_OBJECT_KEPT` entries (the oldest dropped: plain Python event functions are compiled anew per run).
_BY_OBJECT: dict = {}
BY_OBJECT_KEPT = 256
#: Providers inlined into the loop (numba IR inlining lets it drop the per-call reference counting), and the
#: one-line wrappers of the model's functions: compiled on their own, each cost a compile and a finalised library
#: (the drill's first compile 11.7 → 11.2 s on average over five alternations; its step unchanged, 73–74 ns).
_INLINE = ("BEGIN", "LINEARISE", "OUTPUT", "DEFECT_HOLDS", "F", "GOUT", "GMAT", "JAC_F", "JAC_G")
#: Seconds spent specialising (compiling, or loading from numba's cache) in this process.
compile_time = 0.0


def _own_sources_digest() -> bytes:
    """The hash of :data:`_OWN_SOURCES` (:func:`~nonsmooth.methods.compiling.sources_digest`)."""
    return sources_digest(_OWN_SOURCES)


def _source_key(fn) -> tuple[str, bool]:
    """(text identifying ``fn``'s code, whether it can key a cache): its whole source file when it has one."""
    py = getattr(fn, "py_func", fn)
    cells = tuple(repr(c.cell_contents) for c in (py.__closure__ or ()))  # numba freezes closure values
    code = py.__code__  # which function of the file: two lambdas of one scope share their qualified name
    where = f"{code.co_firstlineno}:{hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()}"
    try:
        path = inspect.getsourcefile(py)
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8", "replace")
        return f"{py.__module__}:{py.__qualname__}:{where}:{cells}\n{text}", True
    except (TypeError, OSError):
        return f"{py.__module__}:{py.__qualname__}:{id(py)}", False


def _as_numba(fn, what: str):
    """``fn`` as a numba dispatcher (``numba.njit(fn)`` for a plain Python function)."""
    if is_numba_function(fn):
        return fn
    if not callable(fn):
        raise TypeError(f"{what} must be callable")
    return numba.njit(fn)


def _bind(pyfunc, g: dict, name: str, tag: str, cache: bool, inline: bool = False, nogil: bool = False):
    fn = types.FunctionType(pyfunc.__code__, g, name, pyfunc.__defaults__)
    fn.__qualname__ = f"{name}__{tag}"
    fn.__doc__ = pyfunc.__doc__
    return numba.njit(cache=cache, inline="always" if inline else "never", nogil=nogil)(fn)


def specialise(kind: str, user: dict, *, has_args: bool = False, constant_G: bool = True,
               bounds: dict | None = None, events: tuple = (), scalar: bool = False, dims: tuple = (0, 0),
               check_once: bool = True):
    """The compiled ``(run, tabulate_bounds)`` for a model; compiled on first use, cached on disk.

    Parameters
    ----------
    kind : {"lti", "lti_scalar", "nonlinear"}
        ``"lti_scalar"``: an LTI system with ``m = 1`` (:func:`lti_scalar_run`).
    user : dict
        Slot name (``USER_F``, ``USER_JAC_F``, ``USER_G``, ``USER_JAC_G``, ``USER_GMAT``) → callable;
        a missing Jacobian is replaced by central differences.
    has_args : bool
        Whether the callables take the parameter vector ``p`` last.
    constant_G : bool
        Whether ``G`` is the constant ``data.G`` (no ``∂(Gλ)/∂x`` term).
    bounds : dict, optional
        ``{"USER_LB": lb, "USER_UB": ub}``: a Relay's numba-compiled time-dependent bounds.
    events : tuple of callables
        User event functions ``g(t, x[, p])``, chained into one slot ``EVENTS(t, x, p, out, 0)`` that
        fills ``out[i] = g_i`` (:func:`events_link`).
    scalar : bool
        ``m = 1`` (kind ``"nonlinear"``): the loop compiles the scalar one-step solve only; otherwise the
        ``m > 1`` one only.
    dims : (n, m)
        Compile the loop for ``n`` states and ``m`` law components (constants LLVM unrolls the loops
        with: the drill's step 1.6× faster); ``(0, 0)``: any. Given for nonlinear models, whose functions
        fix the dimensions anyway, for the scalar LTI loop (required: ``(n, 1)``; the Watt step 1.3× faster, one
        compile per ``n``), and for the ``m > 1`` LTI loop up to :data:`STACK_WORK_MAX`
        (:func:`~nonsmooth.methods.timestepping.specialised_for`: the diode bridge's step 148–186 → 83–84 ns,
        then 80.6 → 54.7 ns with its work arrays and state in the stack frame; a 6–9 s first compile per
        ``(n, m)``, with Lemke and the mode operator entries compiled apart from the loops — the general
        loop's own: docs/performance.md).
    check_once : bool
        Compile the check of ``newton="once"`` steps (:func:`newton_once_holds`); ``False`` for a loop
        that will only run with ``max_newton > 1`` (the default Newton): 1 s less to compile.
    """
    if kind == "lti_scalar" and not int(dims[0]) > 0:
        raise ValueError(f"the scalar LTI loop is compiled for its number of states: dims = (n, 1), got {dims}")
    bounds = bounds or {}
    slots = {**user, **bounds, **{f"EVENT_{i:03d}": fn for i, fn in enumerate(events)}}
    scalar = scalar or kind == "lti_scalar"
    check_once = bool(check_once) or kind != "nonlinear"
    # The same function objects again (every simulate call of a model): the loop found for them before,
    # without reading and hashing their source files again (1.7 ms a call for the drill).
    by_object = (kind, has_args, constant_G, scalar, tuple(dims), check_once,
                 tuple(sorted((name, id(fn)) for name, fn in slots.items())))
    if by_object in _BY_OBJECT:
        return _BY_OBJECT[by_object][1]
    fns = {name: _as_numba(fn, name.removeprefix("USER_").lower()) for name, fn in slots.items()}
    keys = [(name, *_source_key(fn)) for name, fn in sorted(fns.items())]
    h = hashlib.sha256(repr((kind, has_args, constant_G, scalar, tuple(dims), check_once, numba.__version__,
                             [k[:2] for k in keys])).encode())
    h.update(_own_sources_digest())
    tag = h.hexdigest()[:20]
    if tag in _SPECIALISED:
        _remember(by_object, slots, _SPECIALISED[tag])
        return _SPECIALISED[tag]
    cache = all(k[2] for k in keys)
    g = dict(globals())
    g.update(fns)
    g.update(HAS_ARGS=has_args, CONSTANT_G=constant_G, LINEAR=kind != "nonlinear", SCALAR_STEP=scalar,
             HAS_EVENTS=len(events) > 0, N_FIXED=int(dims[0]), N_FIXED_2=2 * int(dims[0]), M_FIXED=int(dims[1]),
             M_FIXED_1=int(dims[1]) + 1, CHECK_ONCE=check_once, LLVM_OPT=1 if kind == "lti" else None,
             STACK_WORK=kind != "lti_scalar" and 0 < min(dims) and max(dims) <= STACK_WORK_MAX,
             WORK_ARGUMENT=kind != "lti_scalar")
    if kind == "lti_scalar":
        plan = []
    elif kind == "lti":
        plan = [("BEGIN", lti_begin), ("LINEARISE", lti_linearise), ("OUTPUT", lti_output),
                ("ONCE_HOLDS", lti_once_holds), ("DEFECT_HOLDS", lti_defect_holds)]
    else:
        plan = [("F", f_user), ("GOUT", g_user), ("GMAT", gmat_constant if constant_G else gmat_user),
                ("JAC_F", jac_f_user if "USER_JAC_F" in fns else ("F", fd_jacobian)),
                ("JAC_G", jac_g_user if "USER_JAC_G" in fns else ("GOUT", fd_jacobian)),
                ("GLAM", glam), ("JAC_GLAM", ("GLAM", fd_jacobian)),
                ("BEGIN", newton_begin), ("LINEARISE", newton_linearise), ("OUTPUT", newton_output),
                ("ONCE_HOLDS", newton_once_holds), ("DEFECT_HOLDS", newton_defect_holds)]
    for slot, what in plan:
        if isinstance(what, tuple):  # a finite-difference Jacobian of the slot named first
            target, pyfunc = what
            g[slot] = _bind(pyfunc, {**g, "FD_TARGET": g[target]}, slot.lower(), tag, cache)
        else:
            g[slot] = _bind(what, g, slot.lower(), tag, cache, inline=slot in _INLINE)
    chain = _bind(events_none, g, "events_none", tag, cache)
    for i in reversed(range(len(events))):
        chain = _bind(events_link, {**g, "EVENT_HEAD": fns[f"EVENT_{i:03d}"], "EVENT_TAIL": chain},
                      f"events_{i:03d}", tag, cache)
    g["EVENTS"] = chain
    g["CHECK_EVENTS"] = _bind(check_events, g, "check_events", tag, cache)
    if kind != "lti_scalar":
        g["MAKE_WORK"] = _bind(make_work, g, "make_work", tag, cache)
        g["ADVANCE"] = _bind(advance, g, "advance", tag, cache, inline=True)
        g["STEP_LOOP"] = _bind(steps, g, "steps", tag, cache)
        work_of = types.FunctionType(make_work.__code__, {**g, "BOX_WORK": kernels.box_work.py_func}, "make_work")
        loop = g["STEP_LOOP"]
    else:
        work_of = None
        g["RUN"] = loop = _bind(lti_scalar_run, g, "run", tag, cache)
    tabulate = _bind(tabulate_bounds, g, "tabulate_bounds", tag, cache) if bounds else None
    g.update(TABULATE=tabulate if tabulate is not None else _no_bounds)
    g["DATA_OF"] = _bind(lti_data_of if kind != "nonlinear" else nonlinear_data_of, g, "data_of", tag, cache)
    batch = _bind(run_batch, g, "run_batch", tag, cache, nogil=True)  # compiled on its first call only
    _SPECIALISED[tag] = Specialised(loop, tabulate, batch, work_of)
    _remember(by_object, slots, _SPECIALISED[tag])
    return _SPECIALISED[tag]


def _remember(by_object, slots: dict, spec) -> None:
    """Keep ``spec`` under ``by_object`` with the objects whose ids it names (so their ids stay theirs)."""
    if len(_BY_OBJECT) >= BY_OBJECT_KEPT:
        del _BY_OBJECT[next(iter(_BY_OBJECT))]
    _BY_OBJECT[by_object] = (tuple(slots.values()), spec)


def warm_up(loop, *example) -> float:
    """Compile (or load) ``loop`` for the example arguments' types; returns the seconds it took.

    Compiled in :func:`~nonsmooth.methods.compiling.loop_compile`, at the LLVM level its specialisation chose
    (:data:`LLVM_OPT`; ``None``: the process's). The entry points the loop calls
    (:func:`nonsmooth.methods.entry.used_by`: its ``SCALAR_STEP`` and ``LINEAR``) are loaded before it
    returns — compiled meanwhile in a second process when they are not in the cache.
    """
    global compile_time
    if loop.overloads:  # not loop.signatures: that property costs ≈ 70 µs a call (a tenth of a short run's)
        return 0.0
    t0 = time.perf_counter()
    g = getattr(loop, "py_func", loop).__globals__
    entries = entry.used_by(g["SCALAR_STEP"], g["LINEAR"])
    entry.start(entries)  # compiled in a second process meanwhile, if not in the cache
    with loop_compile(opt=g.get("LLVM_OPT")):
        loop.compile(tuple(numba.typeof(a) for a in example))
    entry.ensure(entries)
    dt = time.perf_counter() - t0
    compile_time += dt
    return dt
