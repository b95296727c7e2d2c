r"""θ-method time-stepping, implicit in the multiplier (Moreau; Acary–Brogliato 2010).

::

    x_{k+1} = x_k + h [θ f(t_{k+1}, x_{k+1}) + (1 − θ) f(t_k, x_k)] + h G(t_{k+1}, x_{k+1}) λ_{k+1}
    y_{k+1} = g(t_{k+1}, x_{k+1}) + D λ_{k+1},        λ_{k+1} ∈ Φ(y_{k+1})

No event is detected: every step is one small one-step problem "find
``λ ∈ Φ(q + Wλ)``" (cast onto a box VI by :mod:`nonsmooth.modes`) solved by a
backend from :mod:`nonsmooth.backends`.

**LTI systems** (``f = Ax + a``, ``G = B``, ``g = Cx + e``): with
``S = (I − hθA)⁻¹`` (factored once per step size)::

    x_free = S (I + h(1−θ)A) x_k + h S a,     x_{k+1} = x_free + h S B λ
    y_{k+1} = q_k + W λ,    q_k = C x_free + e,    W = h C S B + D   (constant)

so the backend is prepared once and only ``q`` changes; time-dependent inputs
``a(t)``, ``e(t)`` change ``x_free`` and ``q`` only.

**Nonlinear systems**: Newton on the step equations. At an iterate ``x^i`` the
residual ``r = x^i − x_k − h[θ f(t_{k+1}, x^i) + (1−θ) f(t_k, x_k)]`` and
``J = I − hθ ∂f/∂x − h ∂(Gλ^i)/∂x`` give ``x = x^i − J⁻¹ r + h J⁻¹ G λ``;
linearizing ``g`` turns the step into the same kind of one-step problem, solved,
then iterated to ``‖Δx‖∞ ≤ newton_tol (1 + ‖x‖∞)``, or — in a step that keeps the previous
step's mode — until the step equations and ``g``'s linearization hold at the new iterate to
``DEFECT_FRACTION · newton_tol (1 + ‖x‖∞)`` (:data:`~nonsmooth.methods.kernels.DEFECT_FRACTION`;
one linearization fewer where they do).
``newton="once"`` does a single linearization per step (semi-implicit).

The grid is ``t_k = t0 + k h``; the last step is shortened to land on ``t1``.

**Continuous extension, output times, events.** Between ``t_k`` and ``t_{k+1}``
the scheme's state is the linear interpolant of ``x_k`` and ``x_{k+1}``;
``t_eval`` reports it at any times, and user events (:mod:`nonsmooth.events`)
are evaluated after every step inside the loop — in the compiled loop as
compiled functions — and located on that interpolant, so an event time is
within ``O(h)`` of the exact one (the scheme's own accuracy; halving ``h``
halves the error on a transversal crossing).

**Two loops, one step.** The compiled loop (:mod:`nonsmooth.methods.compiled`)
runs LTI systems, and nonlinear systems whose functions are numba functions,
with the built-in one-step solve (closed form for ``m = 1``; previous mode,
then Lemke, for ``m > 1``); the numpy loop (:mod:`nonsmooth.methods.stepping`)
runs any backend. Time-dependent law bounds and inputs are evaluated chunk by
chunk (:class:`StepTables`), so memory does not grow with the number of steps.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
import weakref
from dataclasses import dataclass

import numpy as np

from .._validate import fits_in_memory, positive, positive_int, unit_interval
from ..backends import get_backend
from ..errors import ProblemError, SolverError
from ..events import EventLog, crossed, evaluate, locate, normalise_events, value_of
from ..laws import Relay
from ..onestep import DEFAULT_TOL, is_p_matrix, is_psd
from ..results import RunStatus, SimulationResult
from ..systems import LinearSystem, NonlinearSystem, call, call_signature, is_numba_function
from . import blocks, kernels, stepping
from . import compiled as core
from .compiled import StepOutcome
from .lowlevel import fill

NEWTON_MODES = ("full", "once")
#: Steps per chunk of time-dependent tables (bounds, inputs).
CHUNK = 4096


def compiled_backend(m: int) -> str:
    """The backend the compiled loop solves ``m``-component steps with (m > 1: the previous mode, then Lemke)."""
    return "closed_form" if m == 1 else "lemke"


#: Outcome of a loop (:class:`~nonsmooth.methods.compiled.StepOutcome`) → (status, what happened).
OUTCOMES = {
    StepOutcome.NO_SOLUTION: (RunStatus.STEP_FAILED, "the one-step problem has no solution (or the solver failed)"),
    StepOutcome.RESIDUAL: (RunStatus.STEP_FAILED, "the one-step solution's residual exceeds tol"),
    StepOutcome.SINGULAR: (RunStatus.NEWTON_FAILED, "the Newton matrix I − hθ∂f/∂x − h∂(Gλ)/∂x is singular"),
    StepOutcome.NEWTON: (RunStatus.NEWTON_FAILED, "Newton did not converge"),
    StepOutcome.NONFINITE_STATE: (RunStatus.NONFINITE, "the state became NaN or inf (the run diverged)"),
    StepOutcome.NONFINITE_MODEL: (RunStatus.NONFINITE, "a model function returned NaN or inf"),
    StepOutcome.NONFINITE_EVENT: (RunStatus.NONFINITE, "an event function returned NaN or inf"),
    StepOutcome.MODEL_ERROR: (RunStatus.MODEL_ERROR, "a model function failed"),
    StepOutcome.LINEARISATION: (RunStatus.NEWTON_FAILED, "newton='once': the step's single linearisation leaves a "
                                                         "defect of the step equations above half the step (use "
                                                         "newton='full' or a smaller h)"),
    StepOutcome.MODEL_SHAPE: (RunStatus.MODEL_ERROR, "a model function (f, jac_f, G, g or jac_g) returned an array "
                                                     "of another shape than at the start"),
    StepOutcome.TIME_LIMIT: (RunStatus.TIME_LIMIT, "the wall-clock limit time_limit was reached"),
    StepOutcome.MAX_STEPS: (RunStatus.MAX_STEPS, "the step cap max_steps was reached before t1"),
}
#: Steps per call of the compiled loop when a wall-clock limit is set (the clock is read between calls).
TIME_SLICE = 1 << 16


@dataclass(frozen=True)
class Grid:
    """The time grid ``t_k = t0 + k h`` (k < K) and ``t_K = t1``."""

    t0: float
    t1: float
    h: float
    n_steps: int

    #: The most steps a grid may have (the loops count steps in int64).
    MAX_STEPS = 2**62

    @classmethod
    def build(cls, t_span, h: float) -> "Grid":
        t0, t1 = t_span
        steps = (t1 - t0) / h - 1e-9
        if not steps < cls.MAX_STEPS:  # also inf (a subnormal h) and NaN
            raise ProblemError(f"h = {h!r} gives {steps:.3g} steps over t_span = ({t0}, {t1}): more than "
                               f"{cls.MAX_STEPS:.3g}; choose a larger h")
        return cls(t0, t1, h, max(1, math.ceil(steps)))

    def time(self, k, out: np.ndarray | None = None, ascending: bool = False) -> np.ndarray | float:
        """``step_time`` of step ``k`` (an index or an array of them; ``out``: where to write an array's).

        ``ascending``: the caller knows the array is sorted (the kept steps), so the steps at or past
        ``n_steps`` are a tail found by bisection, not a mask over the whole array (a record of every
        step: 0.55 → 0.22 ms for 300 000).
        """
        k = np.asarray(k)
        if k.ndim == 0:
            return kernels.step_time.py_func(self.t0, self.h, self.t1, self.n_steps, int(k))
        t = np.multiply(k, self.h, out=out)  # step_time, elementwise: t0 + k h
        t += self.t0
        if ascending:
            t[np.searchsorted(k, self.n_steps):] = self.t1
        else:
            t[k >= self.n_steps] = self.t1
        return t

    @functools.cached_property
    def h_last(self) -> float:
        """The last step's size (``t1 - t_{K-1}``: shorter than ``h`` when ``h`` does not divide the span)."""
        return float(self.time(self.n_steps) - self.time(self.n_steps - 1))


def eval_times(grid: Grid, t_eval) -> np.ndarray | None:
    """``t_eval`` as a flat float array, checked (non-decreasing, finite, inside the grid's span); or ``None``."""
    if t_eval is None:
        return None
    try:
        times = np.asarray(t_eval, dtype=float).ravel()
    except (TypeError, ValueError):  # not numbers, or ragged
        raise ProblemError(f"t_eval must be an array of times, got {type(t_eval).__name__}") from None
    if (times.size == 0 or not np.all(np.isfinite(times)) or np.any(times < grid.t0) or np.any(times > grid.t1)
            or np.any(np.diff(times) < 0)):
        raise ProblemError(f"t_eval must be non-decreasing finite times inside t_span = ({grid.t0}, {grid.t1})")
    return times


def save_indices(grid: Grid, save_every: int, t_eval) -> tuple[np.ndarray, np.ndarray | None]:
    """Step indices whose state is kept, and (for ``t_eval``, see :func:`eval_times`) the requested times."""
    K = grid.n_steps
    if t_eval is not None:
        times = eval_times(grid, t_eval)
        k = np.clip(np.floor((times - grid.t0) / grid.h + 1e-9).astype(np.int64), 0, K)
        idx = np.unique(np.concatenate([k, np.minimum(k + 1, K)]))
        return idx, times
    positive_int(save_every, "save_every")
    idx = np.arange(0, K + 1, save_every, dtype=np.int64)
    if idx[-1] != K:
        idx = np.append(idx, K)
    return idx, None


class Recorder:
    """The kept steps, in preallocated time-first arrays (what both loops write into).

    All of them (and the kept steps' indices and times) are views of **one** allocation. numpy
    advises the kernel to back an allocation of 4 MiB or more with transparent huge pages, so a long
    record faults in 2 MiB pages, a few hundred times fewer faults than one 4 KiB page at a time
    for eight separate arrays below that size. Measured on the Watt governor, 300 000 steps all
    kept: 4 300-5 000 page faults and 86-137 ns/step with separate arrays, 1 000-2 000 faults on
    the first two calls (0 once the allocator reuses a freed record) and 35-80 ns/step with one. The price: a field a
    caller keeps holds the whole block (``nbytes``) alive. A block of 128 KiB or more comes from
    :func:`.blocks.take`, which hands out a finished run's block again once no result uses it: whether
    malloc reused a freed record or gave it back to the system changed from call to call.
    """

    #: (name, dtype, width): width ``"n"`` or ``"m"`` is per state or per law component.
    FIELDS = (("idx", np.int64, 1), ("t", np.float64, 1), ("x", np.float64, "n"), ("lam", np.float64, "m"),
              ("y", np.float64, "m"), ("residual", np.float64, 1), ("iterations", np.int64, 1),
              ("newton", np.int64, 1), ("mode", np.int8, "m"), ("ambiguous", np.bool_, 1))
    #: Each field starts at a multiple of this many bytes from the block's start (the block is float64,
    #: so numpy aligns it for the 8-byte fields; an unaligned array would be another numba type).
    ALIGN = 16

    @classmethod
    @functools.lru_cache(maxsize=64)  # a sweep of equal runs lays out the same block every call
    def _layout(cls, S: int, n: int, m: int) -> tuple[tuple, int]:
        """Each field's (name, dtype, shape, byte offset, bytes) in the block, and the block's size."""
        out, offset = [], 0
        for name, dtype, width in cls.FIELDS:
            shape = (S, n if width == "n" else m) if isinstance(width, str) else (S,)
            size = math.prod(shape) * np.dtype(dtype).itemsize
            out.append((name, dtype, shape, offset, size))
            offset += -(-size // cls.ALIGN) * cls.ALIGN
        return tuple(out), offset

    @classmethod
    def nbytes(cls, S: int, n: int, m: int) -> int:
        """Bytes the record of ``S`` kept steps takes (indices, t, x, λ, y, residual, two counters, mode, ambiguity)."""
        return -(-cls._layout(S, n, m)[1] // 8) * 8

    @classmethod
    def check_fits(cls, grid: Grid, save_every: int, t_eval, n: int, m: int) -> None:
        """Refuse, before anything is allocated, a run whose kept steps would not fit in memory."""
        S = 2 * np.size(t_eval) if t_eval is not None else grid.n_steps // max(int(save_every), 1) + 2
        nbytes = cls.nbytes(S, n, m)
        if nbytes > blocks.MAX_BYTES:  # not pooled: the pool's free blocks would take memory this record needs
            blocks.release_free()
        fits_in_memory(nbytes, f"keeping {S} steps of n = {n} states",
                       "keep fewer: save_every=k (every k-th step), or t_eval=times (the command line's --save-every)")

    def __init__(self, idx: np.ndarray, n: int, m: int):
        layout, size = self._layout(idx.size, n, m)
        block = blocks.take(-(-size // 8))  # a long record: memory a previous, finished run has mapped
        for name, dtype, shape, offset, _ in layout:
            setattr(self, name, np.ndarray(shape, dtype, block, offset))
        # Only the rows before ``pos`` are ever read (both loops write them in order): no fill needed.
        self.idx[:] = idx
        self.pos = 0

    def times(self, grid: Grid) -> np.ndarray:
        """The kept steps' times (``Grid.time`` of their indices), written into the block."""
        return grid.time(self.idx[:self.pos], out=self.t[:self.pos], ascending=True)

    def wants(self, k: int) -> bool:
        return self.pos < self.idx.size and self.idx[self.pos] == k

    def store(self, x, lam, y, mode, residual, iterations, newton, ambiguous):
        p = self.pos
        self.x[p], self.lam[p], self.y[p], self.mode[p] = x, lam, y, mode
        self.residual[p], self.iterations[p] = residual, iterations
        self.newton[p], self.ambiguous[p] = newton, ambiguous
        self.pos += 1

    def as_record(self) -> core.Record:
        return core.Record(self.idx, self.x, self.lam, self.y, self.mode, self.residual, self.iterations,
                           self.newton, self.ambiguous)


class StepTables:
    """The law's bounds at ``t_{k+1}`` and an LTI system's inputs, chunk by chunk (``CHUNK`` steps).

    Constant bounds are one row for the whole run; time-dependent ones are
    evaluated per chunk — by the compiled tabulator when the bounds are numba
    functions, else through :meth:`~nonsmooth.laws.Law.arrays_on` — and checked
    (finite where required, ``lb ≤ ub``) before the chunk runs.
    """

    def __init__(self, system, m: int, grid: Grid, tabulate=None, first=None):
        """``first``: ``system.law_arrays(m, grid.t0)`` when the caller has it already."""
        self.system, self.m, self.grid, self.tabulate = system, m, grid, tabulate
        self.args = getattr(system, "args", None)
        first = system.law_arrays(m, grid.t0) if first is None else first
        self.sign = np.ascontiguousarray(first.sign, dtype=float)
        self.monotone = first.monotone
        self.timed_law = system.law.is_time_dependent
        self.timed_inputs = bool(getattr(system, "has_timed_inputs", False))
        if not self.timed_law:
            self.const = tuple(np.ascontiguousarray(v, dtype=float)[None, :] for v in
                               (first.lb, first.ub, first.static_lb, first.static_ub))
        n = system.n if self.timed_inputs else 0
        self._none_a = np.zeros((0, max(n, 1)))
        self._none_e = np.zeros((0, m))

    def bounds(self, k0: int, k1: int):
        """``(lb, ub, slb, sub)`` for the steps ``k0 ≤ k < k1`` (one row when constant)."""
        if not self.timed_law:
            return self.const
        times = np.asarray(self.grid.time(np.arange(k0 + 1, k1 + 1)), dtype=float)
        if self.tabulate is not None:
            lb, ub = np.empty((times.size, self.m)), np.empty((times.size, self.m))
            self.tabulate(times, np.empty(0) if self.args is None else self.args, lb, ub)
            bad = np.isnan(lb) | np.isnan(ub) | (lb > ub)
            if bad.any():
                k = int(np.argmax(bad.any(axis=1)))
                raise ProblemError(f"the law's bounds at t = {times[k]:.6g} (step {k0 + k}) are invalid: "
                                   f"lb = {lb[k]}, ub = {ub[k]} (NaN, or lb > ub)")
            return lb, ub, lb.copy(), ub.copy()
        arrays = self.system.law.arrays_on(self.m, times, self.args)
        return tuple(np.ascontiguousarray(v, dtype=float) for v in (arrays.lb, arrays.ub, arrays.static_lb,
                                                                     arrays.static_ub))

    def inputs(self, k0: int, k1: int):
        """``(a, e)``: ``a`` at ``t_k0 … t_k1``, ``e`` at ``t_{k0+1} … t_k1`` (empty when constant)."""
        if not self.timed_inputs:
            return self._none_a, self._none_e
        sysm = self.system
        times = np.asarray(self.grid.time(np.arange(k0, k1 + 1)), dtype=float)
        a, e = sysm.input_table("a", times), sysm.input_table("e", times[1:])
        for name, arr, ts in (("a", a, times), ("e", e, times[1:])):
            if not np.all(np.isfinite(arr)):
                k = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
                raise ProblemError(f"the input {name}(t) is NaN or inf at t = {ts[k]:.6g}")
        return np.ascontiguousarray(a), np.ascontiguousarray(e)

    def ranges(self):
        """``(k0, k1)`` of the chunks (one for the whole run when nothing depends on time)."""
        K = self.grid.n_steps
        step = CHUNK if (self.timed_law or self.timed_inputs) else K
        return [(k0, min(K, k0 + step)) for k0 in range(0, K, step)]

    def compiled_chunks(self):
        for k0, k1 in self.ranges():
            lb, ub, slb, sub = self.bounds(k0, k1)
            a, e = self.inputs(k0, k1)
            yield k0, k1, core.Tables(lb, ub, slb, sub, a, e)

    def chunks(self):
        for k0, k1, tab in self.compiled_chunks():
            timed = tab.a.shape[0] > 0

            def input_rows(r, tab=tab, timed=timed):
                return (tab.a[r], tab.a[r + 1], tab.e[r]) if timed else (None, None, None)

            yield k0, k1, (tab.lb, tab.ub, tab.slb, tab.sub), input_rows


# -- choosing the loop -----------------------------------------------------------------------------------


def _model_functions(system) -> dict:
    """Slot name → the nonlinear system's callables (a constant ``G`` is data, not a slot)."""
    out = {"USER_F": system.f, "USER_G": system.g}
    if system.jac_f is not None:
        out["USER_JAC_F"] = system.jac_f
    if system.jac_g is not None:
        out["USER_JAC_G"] = system.jac_g
    if system._G_const is None:
        out["USER_GMAT"] = system.G
    return out


def _numba_bounds(law) -> dict | None:
    """A Relay's time-dependent bounds when both are numba functions (or one is constant)."""
    if not (isinstance(law, Relay) and law.is_time_dependent):
        return None
    bounds = {}
    for slot, value in (("USER_LB", law.lb), ("USER_UB", law.ub)):
        if callable(value):
            if not is_numba_function(value):
                return None
            bounds[slot] = value
        elif isinstance(value, tuple):
            return None
        else:
            bounds[slot] = _constant_bound(float(value))
    return bounds


_CONSTANT_BOUNDS: dict = {}


def _constant_bound(value: float):
    """A numba function of ``(t[, p])`` returning ``value`` (for a Relay with one constant bound)."""
    import numba

    if value not in _CONSTANT_BOUNDS:
        _CONSTANT_BOUNDS[value] = numba.njit(lambda t, p=None: value)
    return _CONSTANT_BOUNDS[value]


def compiled_support(system, m: int, monotone: bool) -> tuple[bool, str]:
    """Whether the compiled loop can run ``system`` (and why not)."""
    if not isinstance(system, (LinearSystem, NonlinearSystem)):
        return False, f"{type(system).__name__} has no compiled loop (LinearSystem and NonlinearSystem do)"
    if m > 1 and not monotone:
        return False, "a non-monotone law (Stiction) with m > 1 needs enumeration (the numpy loop)"
    return True, "m = 1: closed form" if m == 1 else f"m = {m}: previous mode, then Lemke"


def _numba_model(system) -> bool:
    """Whether every callable of a nonlinear system is already a numba function (the user opted in)."""
    return all(is_numba_function(fn) for fn in _model_functions(system).values())


def choose_loop(system, m, monotone, backend, backend_options, compiled) -> tuple[bool, str]:
    """(use the compiled loop, the reason when not) following the rules of :func:`simulate_timestepping`."""
    can, why = compiled_support(system, m, monotone)
    linear = getattr(system, "is_linear", False)
    if compiled is None:
        if not can:
            return False, why
        if backend != "auto" or backend_options:
            return False, f"backend={backend!r} runs in the numpy loop; backend='auto' runs the compiled one"
        if not (linear or _numba_model(system)):
            return False, "f/g are plain Python functions (numba functions run compiled; or pass compiled=True)"
        return True, ""
    if not compiled:
        return False, "compiled=False; the default (compiled=None) runs the compiled loop"
    if not can:
        raise ProblemError(f"compiled=True is not possible here: {why}")
    if backend not in ("auto", compiled_backend(m)):
        raise ProblemError(f"compiled=True runs the built-in one-step solve (closed form for m = 1, previous mode "
                           f"then Lemke for m > 1); backend={backend!r} with m = {m} needs compiled=False")
    if backend_options:
        raise ProblemError(f"compiled=True runs the built-in one-step solve, which takes no backend_options "
                           f"(got {sorted(backend_options)}); pass compiled=False to use them")
    return True, ""


# -- the compiled loop -------------------------------------------------------------------------------------


def specialised_for(system, m: int, events: tuple = (), n: int = 0, max_newton: int = 0) -> core.Specialised:
    """The compiled loop (and tabulator, batch kernel) of ``system``'s model and events: built once per model.

    ``n``: the number of states; a nonlinear model's loop is compiled for ``(n, m)``, an LTI system's for
    ``(n, m)`` when both are at most :data:`~nonsmooth.methods.compiled.STACK_WORK_MAX` (``n`` 0: for any; an
    LTI system with ``m = 1`` needs its ``n``).
    Fixed dimensions are compile-time constants of the loop's step: the diode bridge's (``n = 2``, ``m = 4``)
    148–186 → 83–84 ns a step at ``h = 10⁻⁷`` (alternated; 54.7 ns with the work in the stack frame,
    :data:`~nonsmooth.methods.compiled.STACK_WORK_MAX`), for one loop per ``(n, m)`` on a machine instead
    of one for all (its first compile 6.2 / 6.5 s dynamic, 7.3 / 6.3 s fixed, alternated). ``max_newton > 1``:
    the loop runs full Newton only and leaves out the check of single-linearisation steps (0: unknown, the check
    is compiled).
    """
    bounds = _numba_bounds(system.law)
    has_args = system.args is not None
    if system.is_linear:
        fixed = 0 < n and (m == 1 or max(n, m) <= core.STACK_WORK_MAX)
        return core.specialise("lti_scalar" if m == 1 else "lti", {}, has_args=has_args, bounds=bounds,
                               events=events, dims=(n, m) if fixed else (0, 0))
    return core.specialise("nonlinear", _model_functions(system), has_args=has_args,
                           constant_G=system._G_const is not None, bounds=bounds, events=events, scalar=m == 1,
                           dims=(n, m) if n > 0 else (0, 0), check_once=max_newton <= 1)


class StepEvents:
    """The user events of one time-stepping run (:mod:`nonsmooth.events`), for both loops.

    The values ``g_i(t_k, x_k)`` are carried from step to step; an occurrence in
    step ``k`` (solve_ivp's crossing rule) is located on the step's linear
    interpolant ``x(t) = x_k + (t − t_k)/(t_{k+1} − t_k) (x_{k+1} − x_k)``. Several
    occurrences in one step are logged in time order; the first terminal one
    that reaches its count ends the run (:attr:`stop`), later ones are dropped.
    """

    def __init__(self, specs, system, grid: Grid, x0: np.ndarray):
        self.specs, self.grid, self.args = specs, grid, system.args
        self.log = EventLog(specs, x0.size)
        self.values = np.array([evaluate(sp, grid.t0, x0, self.args) for sp in specs], dtype=float)
        self.directions = np.array([sp.direction for sp in specs], dtype=float)
        self.terminal = np.array([sp.terminal > 0 for sp in specs], dtype=bool)
        self.stop: tuple[int, float, np.ndarray] | None = None  #: (step, t, x) of the event that ended the run
        self.compiled = None  #: the numba dispatchers of the event functions, when the compiled loop runs them

    def _located(self, k, e, g0, g1, xk, xk1):
        ta, tb = float(self.grid.time(k)), float(self.grid.time(k + 1))

        def state(t):
            return xk + ((t - ta) / (tb - ta)) * (xk1 - xk)

        t = locate(self.specs[e], ta, tb, g0, g1, state, self.args)
        return t, state(t)

    def occurred(self, hits) -> bool:
        """Log the occurrences ``(k, e, g0, g1, x_k, x_{k+1})`` of steps in order; True when the run stops."""
        found = sorted((self._located(*hit) + (hit[0], hit[1]) for hit in hits), key=lambda r: (r[2], r[0]))
        for t, x, k, e in found:
            if self.log.record(e, t, x):
                self.stop = (k, t, x)
                return True
        return False

    def step(self, k, tk1, x_old, x_new) -> int:
        """The numpy loop's check after step ``k``: 0, 1 (a terminal event ended the run) or −1 (NaN/inf)."""
        hits = []
        for e, sp in enumerate(self.specs):
            g1 = value_of(sp, tk1, x_new, self.args, f" (step {k})")
            if not math.isfinite(g1):
                return -1
            if crossed(self.values[e], g1, self.directions[e]):
                hits.append((k, e, self.values[e], g1, x_old.copy(), x_new.copy()))
            self.values[e] = g1
        return 1 if hits and self.occurred(hits) else 0

    def state(self, n: int) -> core.EventState:
        """The compiled loop's :data:`~nonsmooth.methods.compiled.EventState`."""
        return core.event_state(self.values, self.directions, self.terminal, n)

    def drain(self, ev: core.EventState) -> bool:
        """Log the compiled loop's buffered occurrences and empty the buffer; True when the run stops."""
        c = int(ev.count[0])
        ev.count[0] = 0
        hits = [(int(ev.k[i]), int(ev.which[i]), float(ev.g0[i]), float(ev.g1[i]), ev.xk[i].copy(), ev.xk1[i].copy())
                for i in range(c)]
        stop = False
        for k in sorted({h[0] for h in hits}):  # step by step, so a terminal event drops what follows it
            if self.occurred([h for h in hits if h[0] == k]):
                stop = True
                break
        return stop


def compiled_events(specs, system, t0: float, x0: np.ndarray) -> tuple[tuple, str]:
    """The event functions as numba dispatchers for the compiled loop, or ``((), why not)``.

    A plain Python event function is compiled with ``numba.njit`` and called once at ``(t0, x0)``.
    """
    out = []
    for sp in specs:
        try:
            fn = core._as_numba(sp.fn, sp.name)
            float(fn(t0, x0) if system.args is None else fn(t0, x0, system.args))
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            return (), f"{sp.name} cannot be compiled by numba ({type(exc).__name__}: {first[:120]})"
        out.append(fn)
    return tuple(out), ""


_UNIQUENESS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: The systems whose compiled model functions passed :func:`check_model` (per number of states).
_MODEL_CHECKED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_STEP_DATA: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: What is kept per system object (the latest step sizes, θ and signs it ran with) in each of these.
PER_SYSTEM_KEPT = 8


def _per_system(kept: "weakref.WeakKeyDictionary", system, key, build):
    """``build()``, kept for ``system`` under ``key`` (at most :data:`PER_SYSTEM_KEPT` keys, the oldest dropped).

    Systems are frozen, so what a system's matrices give for ``(h, h_last, θ, signs)`` is computed once
    per system object: a sweep of runs, or many short ones, pays it once.
    """
    known = kept.setdefault(system, {})
    if key not in known:
        if len(known) >= PER_SYSTEM_KEPT:
            del known[next(iter(known))]
        known[key] = build()
    return known[key]


def lti_uniqueness(system, grid: Grid, theta: float, m: int, sign=None) -> tuple[bool | None, str]:
    """Whether an LTI system's step problems have one solution for every ``q``, and why not the compiled loop.

    ``diag(s) W`` a P-matrix (main and last step): one solution, the compiled loop's answer is the answer.
    Not P but with a positive semidefinite symmetric part (monotone, e.g. the diode bridge): the solution
    set is convex and the compiled loop keeps the previous mode's solution when it holds, else Lemke's
    (:func:`~nonsmooth.methods.kernels.solve_box`) — kept, and said in the result. Neither: a step may
    have several isolated solutions, which only the numpy loop's enumeration orders by the mode policy;
    the reason is returned.
    ``sign``: the law's signs when the caller has them (else read from the law at ``t0``).
    """
    sign = np.asarray(system.law_arrays(m, grid.t0).sign if sign is None else sign, dtype=float)

    def verdict():
        out = (True, "")
        for h in {grid.h, grid.h_last}:
            M = sign[:, None] * stepping.LTIStep.build(system, h, theta).W
            p = is_p_matrix(M)
            if p is not True and not is_psd(M, rtol=1e-12):
                return (p, f"the step matrix diag(s) W (h = {h:g}) is neither a P-matrix nor monotone: a step may "
                           f"have several solutions, which the numpy loop's enumeration orders by the mode policy")
            if p is not True:
                out = (None, "")
        return out

    return _per_system(_UNIQUENESS, system, (grid.h, grid.h_last, theta, sign.tobytes()), verdict)


def step_data(system, grid: Grid, theta: float, sign: np.ndarray, m: int):
    """The compiled loop's model data: the LTI step matrices (main and last step), or ``(G, D, sign)``.

    An LTI system's are kept per system object and ``(h, h_last, θ, signs)`` (:func:`_per_system`, as
    :func:`lti_uniqueness`'s verdicts): building them (two LAPACK solves) is a third of a short run's fixed cost.
    """
    if system.is_linear:
        return _per_system(_STEP_DATA, system, (grid.h, grid.h_last, theta, sign.tobytes(), m),
                           lambda: _lti_step_data(system, grid, theta, sign, m))
    G = system._G_const if system._G_const is not None else np.zeros((0, 0))
    D = np.ascontiguousarray(system.D_matrix(m), dtype=float)
    return core.NonlinearData(np.ascontiguousarray(G, dtype=float), D, sign)


def _lti_step_data(system, grid: Grid, theta: float, sign: np.ndarray, m: int) -> core.LTIData:
    """:func:`step_data` of an LTI system, built."""
    main = stepping.LTIStep.build(system, grid.h, theta)
    last = (main if math.isclose(grid.h_last, grid.h, rel_tol=1e-12)
            else stepping.LTIStep.build(system, grid.h_last, theta))
    Ms = np.ascontiguousarray(sign[:, None] * main.W)
    Msl = np.ascontiguousarray(sign[:, None] * last.W)
    SC = sign[:, None] * np.asarray(system.C, dtype=float)
    return core.LTIData(main.P, main.c0, main.Bh, Ms, main.Sh, last.P, last.c0, last.Bh, Msl, last.Sh,
                        np.ascontiguousarray(system.C), np.ascontiguousarray(system.D),
                        np.zeros(m) if callable(system.e) else np.ascontiguousarray(system.e), sign,
                        np.ascontiguousarray(SC @ main.P), SC @ main.c0, np.ascontiguousarray(SC @ last.P),
                        SC @ last.c0)


def step_options(system, theta, tol, newton, newton_tol, max_newton, scale=1.0) -> core.StepOptions:
    """θ, tol, the Newton settings and ``scale`` as the compiled loop takes them (one Newton step for LTI, "once")."""
    max_it = 1 if (system.is_linear or newton == "once") else max_newton
    return core.StepOptions(float(theta), float(tol), float(newton_tol), int(max_it), float(scale))


def _tail(tab: core.Tables, offset: int) -> core.Tables:
    """The chunk's tables from its row ``offset`` on (to resume a chunk in the middle)."""
    if offset == 0:
        return tab
    lb, ub, slb, sub, a, e = tab
    if lb.shape[0] > 1:
        lb, ub, slb, sub = lb[offset:], ub[offset:], slb[offset:], sub[offset:]
    if a.shape[0] > 0:
        a, e = a[offset:], e[offset:]
    return core.Tables(lb, ub, slb, sub, a, e)


#: Work arrays of finished runs (:func:`~nonsmooth.methods.compiled.reset_work`) per work maker (one per
#: loop) and dimensions, at most :data:`WORK_KEPT` each: making them is ≈ 6 µs of a short run's ≈ 80 µs.
_WORK_POOL: dict = {}
WORK_KEPT = 2


def _take_work(make_work, n: int, m: int):
    """:data:`~nonsmooth.methods.compiled.Work` for ``n`` states, ``m`` components: a finished run's, reset, or new."""
    try:
        work = _WORK_POOL[make_work, n, m].pop()  # atomic: threads running simulate at once never share one
    except (KeyError, IndexError):
        return make_work(n, m)
    core.reset_work(work)
    return work


def _give_back_work(make_work, n: int, m: int, work) -> None:
    """Keep a finished run's work arrays for the next run of that loop and size (:func:`_take_work`)."""
    if len(_WORK_POOL) >= 64 and (make_work, n, m) not in _WORK_POOL:  # many dimensions: forget the others
        _WORK_POOL.clear()
    kept = _WORK_POOL.setdefault((make_work, n, m), [])
    if len(kept) < WORK_KEPT:
        kept.append(work)


def _run_compiled(system, run: "Prepared", x0, rec, events, deadline):
    """The compiled loop of the prepared ``run`` over its chunks.

    Returns ``(code, step, compile_time, stats, carry, failure)``. Calls are cut at ``k_end`` (the step cap),
    every :data:`TIME_SLICE` steps when a ``deadline`` (``time.perf_counter`` value) is set, and resumed after
    the event buffer has been drained. An exception raised inside the loop by a model or event function
    (numba's ``raise``, a ``ZeroDivisionError``) ends the run with code ``MODEL_ERROR`` and ``failure`` the
    :class:`~nonsmooth.ProblemError` naming the function and step (:func:`raised_in_loop`).
    """
    t_c = time.perf_counter()
    m, k_end, opts, data, p, core_grid = run.m, run.k_end, run.opts, run.data, run.p, run.core_grid
    loop, tabulate, _, make_work = run.spec
    tables = StepTables(system, m, run.grid, tabulate, run.law0)
    work = (_take_work(make_work, x0.size, m),) if make_work is not None else ()
    carry = core.Carry(np.ascontiguousarray(x0, dtype=float).copy(), np.zeros(m), np.zeros(m, dtype=np.int8),
                       np.zeros(4, dtype=np.int64))
    carry.counters[core.COUNT_POS] = rec.pos
    record = rec.as_record()
    ev = events.state(x0.size) if events else run.no_events
    compile_time = None
    code, step, failure = core.OK, 0, None
    summ = np.empty(0)
    user_code = not system.is_linear or bool(events)  # user functions run inside the loop: they may raise
    for k0, k1, tab in tables.compiled_chunks():
        if k0 >= k_end:
            break
        k1 = min(k1, k_end)
        a = k0
        while a < k1 and code == core.OK:
            b = min(k1, a + TIME_SLICE) if deadline is not None else k1
            args = (a, b, core_grid, opts, data, p, _tail(tab, a - k0), carry, record, summ, ev, *work)
            if compile_time is None:
                compile_time = core.warm_up(loop, *args)
                compile_time = time.perf_counter() - t_c + run.specialise_time if compile_time else 0.0
            start = tuple(arr.copy() for arr in (*carry, *(ev if events else ()))) if user_code else ()
            try:
                code, step = loop(*args)
            except Exception as exc:
                if not user_code:
                    raise
                step, failure = raised_in_loop(system, run, loop, args, start, exc)
                code = core.MODEL_ERROR
                break
            if code == core.EVENTS_PENDING:
                if events.drain(ev):
                    break
                code = core.OK
            a = step
            if code == core.OK and deadline is not None and a < k_end and time.perf_counter() > deadline:
                code = core.TIME_LIMIT
        if code != core.OK:
            break
    if code == core.OK and events:
        events.drain(ev)
    if work:
        _give_back_work(make_work, x0.size, m, work[0])
    rec.pos = int(carry.counters[core.COUNT_POS])
    stats = {"previous_mode_held": int(carry.counters[core.COUNT_GUESS_HELD]),
             "lemke_calls": int(carry.counters[core.COUNT_LEMKE])}
    return StepOutcome(code), int(step), compile_time or 0.0, stats, carry, failure


def _model_outputs(system, t, x, m: int):
    """``(name, shape it must have, its value or the exception it raised)`` of each model function at ``(t, x)``."""
    n = x.size
    want = {"f": (n,), "g": (m,), "jac_f": (n, n), "jac_g": (m, n), "G": (n, m)}
    for slot, fn in _model_functions(system).items():
        name = slot.removeprefix("USER_").lower().replace("gmat", "G")
        try:
            out = call(fn, t, x, system.args)
        except Exception as exc:
            out = exc
        yield name, want[name], out


def check_model(system, x0, t0):
    """Call a compiled model's functions once from Python: shapes and types, errors naming the function.

    Run once per system object and number of states (``_MODEL_CHECKED``): the types and shapes a model's
    functions return do not change with the state, and the loop reports a later shape or value fault itself
    (:func:`model_fault` names the function then).
    """
    m = np.atleast_1d(system.g_at(t0, x0)).size
    for name, shape, out in _model_outputs(system, t0, x0, m):
        if isinstance(out, Exception):
            raise ProblemError(f"{name}{call_signature(True, system.args)} cannot be called at t = {t0:g}, x = x0 "
                               f"for the compiled loop: "
                               f"{type(out).__name__}: {str(out).splitlines()[0] if str(out) else ''}") from out
        kind = np.asarray(out).dtype.kind if isinstance(out, (np.ndarray, tuple)) else ""
        if kind not in ("f", "i", "u") or not fill(out, np.empty(shape)):
            raise ProblemError(f"{name} must return a real array or tuple of shape {shape} for the compiled "
                               f"loop, got {type(out).__name__} of shape {np.shape(out)}"
                               + (f" and dtype {out.dtype}" if isinstance(out, np.ndarray) else ""))


def model_fault(system, times, x, m: int) -> tuple[StepOutcome, str]:
    """``(code, message)`` naming the model function that misbehaves at ``x`` at one of ``times``; ``(OK, "")`` if none.

    The compiled loop reports that *a* function raised, returned another shape or NaN (or, a NaN in a
    Jacobian, that the Newton matrix is singular) at a step; called again from Python at the step's start
    state — where its first Newton iterate evaluates them, at the step's end time (and its start time, for
    θ < 1) — the functions say which one, as the numpy loop's messages do. Codes: ``MODEL_ERROR`` (raised),
    ``MODEL_SHAPE``, ``NONFINITE_MODEL``.
    """
    sig = call_signature(True, system.args)
    for t in times:
        for name, shape, out in _model_outputs(system, t, x, m):
            if isinstance(out, Exception):
                return StepOutcome.MODEL_ERROR, f"{name}{sig} raised {type(out).__name__} at t = {t:.6g}: {out}"
            value = np.empty(shape)
            try:
                fits = fill(out, value)
            except (TypeError, ValueError):
                fits = False
            if not fits:
                return (StepOutcome.MODEL_SHAPE,
                        f"{name}{sig} returned shape {np.shape(out)} at t = {t:.6g}, expected {shape}")
            if not np.all(np.isfinite(value)):
                return StepOutcome.NONFINITE_MODEL, f"{name}{sig} returned NaN or inf at t = {t:.6g}"
    return StepOutcome.OK, ""


#: Outcomes of the compiled loop that :func:`named_fault` looks into: "a model function", or the singular
#: Newton matrix that a NaN in a Jacobian gives.
_FAULTS_TO_NAME = (StepOutcome.MODEL_SHAPE, StepOutcome.NONFINITE_MODEL, StepOutcome.SINGULAR)


def _step_fault(system, grid: Grid, k: int, x, m: int) -> tuple[StepOutcome, str]:
    """:func:`model_fault` at step ``k``'s start state ``x``: at its end time, then its start time."""
    return model_fault(system, (float(grid.time(k + 1)), float(grid.time(k))), x, m)


def named_fault(system, grid: Grid, code, k: int, x, m: int) -> tuple[StepOutcome, str]:
    """``(outcome, detail)`` of a compiled loop that ended with ``code`` at step ``k`` from the state ``x``.

    A nonlinear model's shape or NaN fault, and a singular Newton matrix, are looked into (:func:`model_fault`):
    the detail names the function, and a NaN Jacobian's "singular" becomes ``NONFINITE_MODEL``, as the numpy
    loop reports it. Any other outcome is returned as it is, with no detail. (simulate and simulate_batch.)
    """
    if system.is_linear or code not in _FAULTS_TO_NAME:
        return code, ""
    found, detail = _step_fault(system, grid, k, x, m)
    return (found if found in (StepOutcome.MODEL_SHAPE, StepOutcome.NONFINITE_MODEL) else code), detail


def _replay_to_raise(loop, args, start) -> tuple[int, np.ndarray] | None:
    """``(step, state before it)`` where the compiled loop's call ``args`` raised; ``None`` if the replay does not.

    The call is replayed a step at a time from ``start`` (copies of the carry's arrays when it began, and of
    the event buffer's when there are events): numba's exception says what was raised, not at which step.
    """
    a, b, core_grid, opts, data, p, tab, carry, record, summ, ev, *work = args
    for dst, src in zip(tuple(carry) + tuple(ev), start):
        dst[...] = src
    for k in range(a, b):
        try:
            code, _ = loop(k, k + 1, core_grid, opts, data, p, _tail(tab, k - a), carry, record, summ, ev, *work)
        except Exception:
            return k, carry.x.copy()
        if code not in (core.OK, core.EVENTS_PENDING):
            return None
    return None


def raised_in_loop(system, run, loop, args, start, exc) -> tuple[int, ProblemError]:
    """``(step, error)`` for an exception ``exc`` a model or event function raised inside the compiled loop."""
    found = _replay_to_raise(loop, args, start)
    if found is None:
        return args[0], ProblemError(f"a model or event function raised {type(exc).__name__} inside the compiled "
                                     f"loop between t = {float(run.grid.time(args[0])):.6g} and "
                                     f"{float(run.grid.time(args[1])):.6g}: {exc}")
    k, x = found
    code, message = _step_fault(system, run.grid, k, x, run.m)
    if code != core.MODEL_ERROR:  # not at the step's first iterate: an event function at its end, perhaps
        for spec in run.specs:
            try:
                value_of(spec, float(run.grid.time(k + 1)), x, system.args, f" (step {k})")
            except ProblemError as named:
                return k, named
        message = (f"a model or event function raised {type(exc).__name__} inside the compiled loop at step {k} "
                   f"(t = {float(run.grid.time(k + 1)):.6g}), at a Newton iterate or an event: {exc} "
                   "(compiled=False runs the numpy loop, whose error names the function)")
    return k, ProblemError(message)


# -- entry point ----------------------------------------------------------------------------------------


def simulate_timestepping(
    system,
    x0: np.ndarray,
    t_span: tuple[float, float],
    *,
    h: float,
    theta: float = 1.0,
    backend="auto",
    backend_options: dict | None = None,
    tol: float = DEFAULT_TOL,
    scale: float = 1.0,
    compiled: bool | None = None,
    save_every: int = 1,
    t_eval=None,
    events=None,
    newton: str = "full",
    newton_tol: float = 1e-10,
    max_newton: int = 25,
    max_steps: int | None = None,
    time_limit: float | None = None,
    throw: bool = True,
    save_at=None,
) -> SimulationResult:
    """Time-stepping simulation (see the module docstring for the scheme).

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
    x0 : (n,) initial state
    t_span : (t0, t1)
    h : float
        Step size (required: there is no good default).
    theta : float in [0, 1]
        θ of the method for the smooth part (1 = implicit Euler; λ is always implicit).
    backend : str or Backend
        One-step backend. ``"auto"`` (default) with a system the compiled loop
        supports runs the compiled loop and its built-in solve; any other
        backend runs the numpy loop.
    backend_options : dict, optional
        Options of the backend (numpy loop).
    tol : float
        Acceptance threshold of every step's residual.
    scale : float
        The magnitude of the law's outputs ``y`` and multipliers ``λ`` in the model's units (default 1):
        a component counts as ``w_i = 0`` below ``ZERO_TOL (scale + ‖q‖∞)`` and a step's residual is
        its branch distance divided by ``scale + ‖q‖∞``. Like ``solve_ivp``'s ``atol`` it is a choice of
        units: a model whose ``y`` and ``λ`` are far from 1 (nanoamperes in amperes) needs its own, or
        its steps are judged against the absolute ``1`` (docs: *Units and scale*).
    compiled : bool, optional
        ``None`` (default): the compiled loop for LTI systems and for nonlinear
        systems whose functions are numba functions, when ``backend="auto"``.
        ``True``: the compiled loop (plain Python functions are compiled with
        numba; an error if the loop cannot honour the backend or its options).
        ``False``: the numpy loop.
    save_every : int
        Keep every k-th step (the last is always kept).
    t_eval : array_like, optional
        Times at which to report the state (the linear interpolant of the grid
        states, the scheme's continuous extension); overrides ``save_every``.
    events : callable or sequence of callables, optional
        User events ``g(t, x)`` (``g(t, x, p)`` with ``args``) with
        :func:`scipy.integrate.solve_ivp`'s ``terminal`` and ``direction``
        attributes (:mod:`nonsmooth.events`): evaluated after every step in the
        loop that runs (compiled as numba functions in the compiled loop; a
        function numba cannot compile sends the run to the numpy loop, or is an
        error with ``compiled=True``), located within ``O(h)`` on the step's
        interpolant. The result's ``t_events``/``x_events`` hold one array per
        function; a terminal event ends the run there (status ``terminated``).
    newton : {"full", "once"}
        Nonlinear systems: Newton to convergence, or one linearization per step.
    newton_tol, max_newton
        Newton tolerance on ``‖Δx‖∞ / (1 + ‖x‖∞)`` (in a step that keeps its mode, an iterate at which the
        step equations already hold to ``DEFECT_FRACTION = 1e-2`` of it is accepted too) and its iteration cap.
    max_steps : int, optional
        Stop after this many steps if ``t1`` is not reached: status ``max_steps``, ``success`` false, the
        partial result (returned, not raised, whatever ``throw``).
    time_limit : float, optional
        Wall-clock seconds for the stepping: status ``time_limit``, as for ``max_steps``.
    throw : bool
        Raise :class:`~nonsmooth.SolverError` when a step fails (default; the
        model's own :class:`~nonsmooth.ProblemError` when one of its functions
        raised); ``False`` returns the partial result with ``success=False``.
    save_at : array_like, optional
        Deprecated alias of ``t_eval``.

    Returns
    -------
    SimulationResult
        ``backend`` names what solved the steps (``"closed_form (compiled)"``,
        ``"lemke (compiled)"``, or the numpy loop's backend); ``extras`` holds
        ``loop`` ("compiled" or "numpy", with ``loop_reason`` for the numpy
        loop), the compile time and, for m > 1 compiled, how often the previous
        step's mode was the solution.
    """
    if save_at is not None:
        if t_eval is not None:
            raise ProblemError("give t_eval or its deprecated alias save_at, not both")
        warnings.warn("save_at is deprecated: use t_eval (the name of scipy and of every method here)",
                      DeprecationWarning, stacklevel=3)
        t_eval = save_at
    options = dict(h=h, theta=theta, backend=backend, backend_options=backend_options, tol=tol, scale=scale,
                   compiled=compiled, save_every=save_every, t_eval=t_eval, events=events, newton=newton,
                   newton_tol=newton_tol, max_newton=max_newton, max_steps=max_steps, time_limit=time_limit,
                   throw=throw)
    run = _prepared(system, x0, t_span, options)
    n, m, grid, theta, use_compiled = run.n, run.m, run.grid, run.theta, run.use_compiled
    step_events = run.step_events() if run.specs else None
    if step_events is not None and use_compiled:
        step_events.compiled = run.compiled_events
    Recorder.check_fits(grid, run.save_every, run.t_eval, n, m)  # again: a kept run's record, in today's memory
    rec = Recorder(run.idx, n, m)
    if rec.wants(0):
        y0 = system.g_at(grid.t0, x0) if not system.is_linear else system.C @ x0 + system.input_e(grid.t0)
        rec.store(x0, np.full(m, np.nan), y0, np.zeros(m, np.int8), 0.0, 0, 0, False)

    wall = time.perf_counter()
    deadline = None if run.time_limit is None else wall + run.time_limit
    extras: dict = {"h": run.h, "theta": theta, "loop": "compiled" if use_compiled else "numpy"}
    failure = None
    if use_compiled:
        code, step, compile_time, stats, carry, failure = _run_compiled(system, run, x0, rec, step_events, deadline)
        x_end, lam_end, mode_end = carry.x, carry.lam, carry.mode
        code, msg = named_fault(system, grid, code, step, carry.x, m)
        msg = str(failure) if failure is not None else msg
        backend_name = f"{compiled_backend(m)} (compiled)"
        extras["compile_time"] = compile_time
        if m > 1:
            extras.update(stats)
            if system.is_linear:  # True: one solution per step; None: monotone, a convex solution set
                extras["p_matrix"] = run.unique
    else:
        extras["loop_reason"] = run.reason
        tables = StepTables(system, m, grid, first=run.law0)
        solver = stepping.StepSolver(get_backend(backend, **(backend_options or {})), run.tol, system.is_linear,
                                     tables.sign, run.scale)
        provider = (stepping.LTIProvider(system, grid, theta) if system.is_linear
                    else stepping.NewtonProvider(system, m, theta))
        x_end, lam_end, mode_end = x0.astype(float).copy(), np.zeros(m), np.zeros(m, dtype=np.int8)
        max_it = 1 if (system.is_linear or run.newton == "once") else run.max_newton
        code, step, msg = stepping.run(provider, solver, tables, grid, theta, run.newton_tol, max_it, rec, x_end,
                                       lam_end, mode_end, np.zeros(2, dtype=np.int64), events=step_events,
                                       k_end=run.k_end, deadline=deadline)
        if code == core.MODEL_ERROR:
            failure, msg = msg, str(msg)
        backend_name = solver.name
    return _finish(system, run, rec, code, step, msg, failure, wall, extras, backend_name, step_events, x_end,
                   lam_end, mode_end)


def _finish(system, run, rec, code, step, msg, failure, wall, extras, backend_name, step_events, x_end, lam_end,
            mode_end) -> SimulationResult:
    """The result of a finished loop.

    Its status and message (raised as the run's error with ``throw``), and the kept steps (ended at a terminal
    event or where a limit stopped it; at ``t_eval``'s times).
    """
    grid, m, k_end, max_steps, time_limit = run.grid, run.m, run.k_end, run.max_steps, run.time_limit
    max_newton, throw, save_times = run.max_newton, run.throw, run.save_times
    wall = time.perf_counter() - wall
    if code == core.OK and k_end < grid.n_steps:
        code, step = StepOutcome.MAX_STEPS, k_end

    terminated = code == core.EVENTS_PENDING
    success = code == core.OK or terminated
    status, message = RunStatus.SUCCESS, ""
    if terminated:
        status, message = RunStatus.TERMINATED, step_events.log.stop_message()
    elif not success:
        status, what = OUTCOMES[code]
        if code in (core.TIME_LIMIT, core.MAX_STEPS):
            message = f"after step {step} (t = {float(grid.time(step)):.6g}): {what}"
            message += f" ({time_limit:g} s)" if code == core.TIME_LIMIT else f" ({max_steps} steps)"
        else:
            message = f"step {step} (t = {float(grid.time(step + 1)):.6g}): {what}" + (f" ({msg})" if msg else "")
        if code == core.NEWTON:
            message += f" in {max_newton} iterations"
        if throw and code not in (core.TIME_LIMIT, core.MAX_STEPS):  # limits the caller set: the partial run
            if failure is not None:
                raise failure
            raise SolverError(f"time-stepping failed: {message} (pass throw=False for the partial result)")
    S = rec.pos
    t = rec.times(grid)
    fields = dict(x=rec.x[:S], lam=rec.lam[:S], y=rec.y[:S], mode=rec.mode[:S], residual=rec.residual[:S],
                  iterations=rec.iterations[:S], newton_iterations=rec.newton[:S], ambiguous=rec.ambiguous[:S])
    if S > 1 and rec.idx[0] == 0:  # λ and the mode are undefined at t0: report the first step's there
        fields["lam"][0] = fields["lam"][1]
        fields["mode"][0] = fields["mode"][1]
    if terminated:
        t, fields = _end_at_event(system, m, step_events.stop, t, fields, rec, lam_end, mode_end)
    elif code in (core.TIME_LIMIT, core.MAX_STEPS) and S and rec.idx[S - 1] != step:  # where it stopped
        t, fields = _with_point(system, m, t, fields, float(grid.time(step)), x_end, lam_end, mode_end)
    if save_times is not None and t.size:
        t, fields = interpolate(save_times[save_times <= t[-1]], t, fields)
    n_taken = grid.n_steps if code == core.OK else int(step)
    return SimulationResult(
        t=t, success=success, status=status, message=message, method="timestepping", backend=backend_name,
        n_steps=n_taken, wall_time=wall, extras=extras,
        t_events=step_events.log.t_events() if step_events else (),
        x_events=step_events.log.x_events() if step_events else (), **fields,
    )


class Prepared:
    """What a run needs that its initial state's values do not change.

    The options checked, the grid and the kept steps, the law at ``t0``, the loop chosen (and why) and, for
    the compiled loop, its specialisation, tables, step data and parameters. Kept per system object (systems
    are frozen) and options when there are no events, ``t_eval`` or ``backend_options`` (:func:`_prepared`): a
    repeated call — a sweep, a benchmark, a script's loop — builds only its record, carry and result.
    """

    def __init__(self, system, x0, t_span, options):
        o = options
        self.h = h = positive(o["h"], "h")
        self.theta = theta = unit_interval(o["theta"], "theta")
        self.newton = newton = o["newton"]
        if newton not in NEWTON_MODES:
            raise ProblemError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
        self.tol = positive(o["tol"], "tol")
        self.scale = positive(o["scale"], "scale")
        self.newton_tol = positive(o["newton_tol"], "newton_tol")
        self.max_newton = positive_int(o["max_newton"], "max_newton")
        max_steps, time_limit, throw = o["max_steps"], o["time_limit"], o["throw"]
        self.max_steps = None if max_steps is None else positive_int(max_steps, "max_steps")
        self.time_limit = None if time_limit is None else positive(time_limit, "time_limit")
        if throw not in (True, False):
            raise ProblemError(f"throw must be True or False, got {throw!r}")
        self.throw = throw
        self.specs = specs = normalise_events(o["events"])
        if not hasattr(system, "dimensions"):
            raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
        compiled = o["compiled"]
        if compiled not in (None, True, False):
            raise ProblemError(f"compiled must be None, True or False, got {compiled!r}")
        self.n, self.m = n, m = system.dimensions(x0)
        if h > (t_span[1] - t_span[0]):
            raise ProblemError(f"h = {h} exceeds the length of t_span = {t_span}")
        self.grid = grid = Grid.build(t_span, h)
        self.k_end = grid.n_steps if self.max_steps is None else min(grid.n_steps, self.max_steps)
        self.save_every = save_every = positive_int(o["save_every"], "save_every")
        self.t_eval = t_eval = eval_times(grid, o["t_eval"])  # checked before check_fits counts it
        Recorder.check_fits(grid, save_every, t_eval, n, m)  # before save_indices allocates the kept indices
        self.idx, self.save_times = save_indices(grid, save_every, t_eval)
        self.law0 = law0 = system.law_arrays(m, grid.t0)
        use_compiled, reason = choose_loop(system, m, law0.monotone, o["backend"], o["backend_options"], compiled)
        self._events = StepEvents(specs, system, grid, x0) if specs else None
        self.compiled_events = ()
        if use_compiled and specs:
            self.compiled_events, why = compiled_events(specs, system, grid.t0, x0)
            if why:
                if compiled:
                    raise ProblemError(f"compiled=True is not possible here: {why}")
                use_compiled, reason = False, why + "; numba functions run compiled"
        self.unique = None
        if use_compiled and system.is_linear and m > 1:
            self.unique, why = lti_uniqueness(system, grid, theta, m, law0.sign)
            if why:
                if compiled:
                    raise ProblemError(f"compiled=True is not possible here: {why}")
                use_compiled, reason = False, why
        if use_compiled and not system.is_linear:
            _per_system(_MODEL_CHECKED, system, x0.size, lambda: check_model(system, x0, grid.t0))
        self.use_compiled, self.reason = use_compiled, reason
        if use_compiled:  # nothing here refers to the system: it keys the dictionary this is kept in, weakly
            self.opts = step_options(system, theta, self.tol, newton, self.newton_tol, self.max_newton, self.scale)
            t_s = time.perf_counter()
            self.spec = specialised_for(system, m, self.compiled_events, n=n, max_newton=self.opts.max_newton)
            self.specialise_time = time.perf_counter() - t_s  # part of a first run's compile time
            self.data = step_data(system, grid, theta, np.ascontiguousarray(law0.sign, dtype=float), m)
            self.p = np.empty(0) if system.args is None else np.ascontiguousarray(system.args, dtype=float)
            self.core_grid = core.StepGrid(float(grid.t0), float(grid.h), float(grid.t1), int(grid.n_steps))
            self.no_events = core.no_events(n)  # shared: the loop never writes it (no user events)

    def step_events(self):
        """The run's :class:`StepEvents` (only a run with events has them: such a run is never kept)."""
        events, self._events = self._events, None
        return events


#: :class:`Prepared` runs per system object (:func:`_per_system`).
_PREPARED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: Options whose value keys a kept :class:`Prepared` (with its type: ``1`` and ``True`` are not the same option).
_PREPARED_OPTIONS = ("h", "theta", "backend", "tol", "scale", "compiled", "save_every", "newton", "newton_tol",
                     "max_newton", "max_steps", "time_limit", "throw")
#: The option values a kept :class:`Prepared` is keyed on (hashable, compared by value).
_PLAIN = (int, float, str, bool, np.float64, np.int64)


def _prepared(system, x0, t_span, options) -> Prepared:
    """The :class:`Prepared` run of ``system`` for these options.

    Kept per system object and options (of plain values: numbers, strings, ``None``) when there are no
    events, no ``t_eval`` and no ``backend_options``.
    """
    values = tuple(options[name] for name in _PREPARED_OPTIONS) + (t_span[0], t_span[1])
    if (not isinstance(system, (LinearSystem, NonlinearSystem))  # not a system: Prepared names the error
            or options["events"] is not None or options["t_eval"] is not None
            or options["backend_options"] is not None or not all(v is None or type(v) in _PLAIN for v in values)):
        return Prepared(system, x0, t_span, options)
    key = (x0.shape,) + tuple((type(v), v) for v in values)
    return _per_system(_PREPARED, system, key, lambda: Prepared(system, x0, t_span, options))


def _end_at_event(system, m, stop, t, fields, rec, lam_end, mode_end):
    """The kept steps up to the terminal event's time, and the event's point ``(t*, x*)`` appended.

    ``x*`` is on the step's interpolant; λ and the mode are those of the step in which the event occurred;
    its residual and counters are the step's when it was kept.
    """
    k, t_stop, x_stop = stop
    keep = t < t_stop
    step_kept = rec.pos > 0 and rec.idx[rec.pos - 1] == k + 1
    stats = {name: fields[name][-1] for name in _STATS} if step_kept else None
    return _with_point(system, m, t[keep], {name: v[keep] for name, v in fields.items()}, t_stop, x_stop, lam_end,
                       mode_end, stats)


#: The per-step statistics of a kept step.
_STATS = ("residual", "iterations", "newton_iterations", "ambiguous")


def _with_point(system, m, t, fields, t_new, x_new, lam, mode, stats=None):
    """``(t, fields)`` with the point ``(t_new, x_new)`` appended.

    ``y = g(t, x) + D λ``; the step's statistics are ``stats`` (residual NaN and counters 0 when not known).
    """
    lam = np.asarray(lam, dtype=float).copy()
    point = dict(x=x_new, lam=lam, y=np.atleast_1d(system.g_at(t_new, x_new)) + system.D_matrix(m) @ lam, mode=mode,
                 **(stats or dict(residual=np.nan, iterations=0, newton_iterations=0, ambiguous=False)))
    out = {name: np.concatenate([v, np.asarray(point[name], dtype=v.dtype).reshape((1,) + v.shape[1:])])
           for name, v in fields.items()}
    return np.append(t, t_new), out


def interpolate(times, t, fields):
    """States linearly interpolated at ``times``; λ, y, mode and stats of the step containing each time."""
    j = np.clip(np.searchsorted(t, times, side="left"), 0, t.size - 1)
    i = np.maximum(j - 1, 0)
    span = np.where(t[j] > t[i], t[j] - t[i], 1.0)
    wgt = np.where(t[j] > t[i], (times - t[i]) / span, 1.0)[:, None]
    out = {k: v[j] for k, v in fields.items()}
    out["x"] = (1.0 - wgt) * fields["x"][i] + wgt * fields["x"][j]
    return times, out
