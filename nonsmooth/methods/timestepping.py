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
then iterated to ``‖Δx‖∞ ≤ newton_tol (1 + ‖x‖∞)`` with an unchanged mode.
``newton="once"`` does a single linearization per step (semi-implicit).

The grid is ``t_k = t0 + k h``; the last step is shortened to land on ``t1``.

**Two loops, one step.** The compiled loop (:mod:`nonsmooth.methods.compiled`)
runs LTI systems, and nonlinear systems whose functions are numba functions,
with the built-in one-step solve (closed form for ``m = 1``; previous mode,
then Lemke, for ``m > 1``); the numpy loop (:mod:`nonsmooth.methods.stepping`)
runs any backend. Time-dependent law bounds and inputs are evaluated chunk by
chunk (:class:`StepTables`), so memory does not grow with the number of steps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .._validate import positive, positive_int
from ..backends import get_backend
from ..errors import ProblemError, SolverError
from ..onestep import DEFAULT_TOL
from ..results import RunStatus, SimulationResult
from . import compiled as core
from . import stepping

NEWTON_MODES = ("full", "once")
#: Steps per chunk of time-dependent tables (bounds, inputs).
CHUNK = 4096
#: Backends the compiled loop implements (m = 1: closed form; m > 1: previous mode, then Lemke).
COMPILED_BACKENDS = ("auto", "closed_form", "lemke")

#: Outcome code of a loop → (status, what happened).
OUTCOMES = {
    core.NO_SOLUTION: (RunStatus.STEP_FAILED, "the one-step problem has no solution (or the solver failed)"),
    core.RESIDUAL: (RunStatus.STEP_FAILED, "the one-step solution's residual exceeds tol"),
    core.SINGULAR: (RunStatus.NEWTON_FAILED, "the Newton matrix I − hθ∂f/∂x − h∂(Gλ)/∂x is singular"),
    core.NEWTON: (RunStatus.NEWTON_FAILED, "Newton did not converge"),
    core.NONFINITE_STATE: (RunStatus.NONFINITE, "the state became NaN or inf (the run diverged)"),
    core.NONFINITE_MODEL: (RunStatus.NONFINITE, "a model function returned NaN or inf"),
}


@dataclass(frozen=True)
class Grid:
    """The time grid ``t_k = t0 + k h`` (k < K) and ``t_K = t1``."""

    t0: float
    t1: float
    h: float
    n_steps: int

    @classmethod
    def build(cls, t_span, h: float) -> "Grid":
        t0, t1 = t_span
        n = max(1, math.ceil((t1 - t0) / h - 1e-9))
        return cls(t0, t1, h, n)

    def time(self, k) -> np.ndarray | float:
        k = np.asarray(k)
        return np.where(k >= self.n_steps, self.t1, self.t0 + k * self.h)

    @property
    def h_last(self) -> float:
        return float(self.time(self.n_steps) - self.time(self.n_steps - 1))


def save_indices(grid: Grid, save_every: int, save_at) -> tuple[np.ndarray, np.ndarray | None]:
    """Step indices whose state is kept, and (for ``save_at``) the requested times."""
    K = grid.n_steps
    if save_at is not None:
        times = np.asarray(save_at, dtype=float).ravel()
        if times.size == 0 or np.any(times < grid.t0) or np.any(times > grid.t1) or np.any(np.diff(times) < 0):
            raise ProblemError(f"save_at must be non-decreasing times inside t_span = ({grid.t0}, {grid.t1})")
        k = np.clip(np.floor((times - grid.t0) / grid.h + 1e-9).astype(np.int64), 0, K)
        idx = np.unique(np.concatenate([k, np.minimum(k + 1, K)]))
        return idx, times
    positive_int(save_every, "save_every")
    idx = np.arange(0, K + 1, save_every, dtype=np.int64)
    if idx[-1] != K:
        idx = np.append(idx, K)
    return idx, None


class Recorder:
    """The kept steps, in preallocated time-first arrays (what both loops write into)."""

    def __init__(self, idx: np.ndarray, n: int, m: int):
        S = idx.size
        self.idx = idx
        self.x = np.full((S, n), np.nan)
        self.lam = np.full((S, m), np.nan)
        self.y = np.full((S, m), np.nan)
        self.mode = np.zeros((S, m), dtype=np.int8)
        self.residual = np.zeros(S)
        self.iterations = np.zeros(S, dtype=np.int64)
        self.newton = np.zeros(S, dtype=np.int64)
        self.ambiguous = np.zeros(S, dtype=bool)
        self.pos = 0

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

    def __init__(self, system, m: int, grid: Grid, tabulate=None):
        self.system, self.m, self.grid, self.tabulate = system, m, grid, tabulate
        self.args = getattr(system, "args", None)
        first = system.law_arrays(m, grid.t0)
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
        a = np.array([sysm.input_a(t) for t in times]) if callable(sysm.a) else np.tile(sysm.a, (times.size, 1))
        e = np.array([sysm.input_e(t) for t in times[1:]]) if callable(sysm.e) else np.tile(sysm.e, (times.size - 1, 1))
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


def _is_numba(fn) -> bool:
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover
        return False
    return isinstance(fn, CPUDispatcher)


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
    from ..laws import Relay

    if not (isinstance(law, Relay) and law.is_time_dependent):
        return None
    bounds = {}
    for slot, value in (("USER_LB", law.lb), ("USER_UB", law.ub)):
        if callable(value):
            if not _is_numba(value):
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
    from ..systems import LinearSystem, NonlinearSystem

    if not isinstance(system, (LinearSystem, NonlinearSystem)):
        return False, f"{type(system).__name__} has no compiled loop (LinearSystem and NonlinearSystem do)"
    if m > 1 and not monotone:
        return False, "a non-monotone law (Stiction) with m > 1 needs enumeration (the numpy loop)"
    return True, "m = 1: closed form" if m == 1 else f"m = {m}: previous mode, then Lemke"


def _numba_model(system) -> bool:
    """Whether every callable of a nonlinear system is already a numba function (the user opted in)."""
    return all(_is_numba(fn) for fn in _model_functions(system).values())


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
    if backend not in COMPILED_BACKENDS or (backend == "closed_form" and m > 1):
        raise ProblemError(f"compiled=True runs the built-in one-step solve (closed form for m = 1, previous mode "
                           f"then Lemke for m > 1); backend={backend!r} with m = {m} needs compiled=False")
    if backend_options:
        raise ProblemError(f"compiled=True runs the built-in one-step solve, which takes no backend_options "
                           f"(got {sorted(backend_options)}); pass compiled=False to use them")
    return True, ""


# -- the compiled loop -------------------------------------------------------------------------------------


def specialised_for(system, m: int) -> core.Specialised:
    """The compiled loop (and tabulator, batch kernel) of ``system``'s model: built once per model."""
    bounds = _numba_bounds(system.law)
    has_args = system.args is not None
    if system.is_linear:
        return core.specialise("lti_scalar" if m == 1 else "lti", {}, has_args=has_args, bounds=bounds)
    return core.specialise("nonlinear", _model_functions(system), has_args=has_args,
                           constant_G=system._G_const is not None, bounds=bounds)


def step_data(system, grid: Grid, theta: float, sign: np.ndarray, m: int):
    """The compiled loop's model data: the LTI step matrices (main and last step), or ``(G, D, sign)``."""
    if system.is_linear:
        main = stepping.LTIStep.build(system, grid.h, theta)
        last = (main if math.isclose(grid.h_last, grid.h, rel_tol=1e-12)
                else stepping.LTIStep.build(system, grid.h_last, theta))
        Ms = np.ascontiguousarray(sign[:, None] * main.W)
        Msl = np.ascontiguousarray(sign[:, None] * last.W)
        return core.LTIData(main.P, main.c0, main.Bh, Ms, main.Sh, last.P, last.c0, last.Bh, Msl, last.Sh,
                            np.ascontiguousarray(system.C), np.ascontiguousarray(system.D),
                            np.zeros(m) if callable(system.e) else np.ascontiguousarray(system.e), sign)
    G = system._G_const if system._G_const is not None else np.zeros((0, 0))
    D = np.ascontiguousarray(system.D_matrix(m), dtype=float)
    return core.NonlinearData(np.ascontiguousarray(G, dtype=float), D, sign)


def step_options(system, theta, tol, newton, newton_tol, max_newton) -> core.StepOptions:
    """θ, tol and the Newton settings as the compiled loop takes them (one iteration for LTI and "once")."""
    max_it = 1 if (system.is_linear or newton == "once") else max_newton
    return core.StepOptions(float(theta), float(tol), float(newton_tol), int(max_it))


def _run_compiled(system, x0, grid, theta, tol, newton, newton_tol, max_newton, rec, m):
    t_c = time.perf_counter()
    loop, tabulate, _ = specialised_for(system, m)
    tables = StepTables(system, m, grid, tabulate)
    data = step_data(system, grid, theta, tables.sign, m)
    p = np.empty(0) if system.args is None else np.ascontiguousarray(system.args, dtype=float)
    opts = step_options(system, theta, tol, newton, newton_tol, max_newton)
    core_grid = core.StepGrid(float(grid.t0), float(grid.h), float(grid.t1), int(grid.n_steps))
    carry = core.Carry(np.ascontiguousarray(x0, dtype=float).copy(), np.zeros(m), np.zeros(m, dtype=np.int8),
                       np.zeros(4, dtype=np.int64))
    carry.counters[core.COUNT_POS] = rec.pos
    record = rec.as_record()
    compile_time = None
    code, step = core.OK, grid.n_steps
    summ = np.empty(0)
    for k0, k1, tab in tables.compiled_chunks():
        if compile_time is None:
            compile_time = core.warm_up(loop, k0, k1, core_grid, opts, data, p, tab, carry, record, summ)
            compile_time = time.perf_counter() - t_c if compile_time else 0.0
        code, step = loop(k0, k1, core_grid, opts, data, p, tab, carry, record, summ)
        if code != core.OK:
            break
    rec.pos = int(carry.counters[core.COUNT_POS])
    stats = {"previous_mode_held": int(carry.counters[core.COUNT_GUESS_HELD]),
             "lemke_calls": int(carry.counters[core.COUNT_LEMKE])}
    return code, int(step), "", compile_time or 0.0, stats


def check_model(system, x0, t0):
    """Call a compiled model's functions once from Python: shapes and finiteness, errors naming the function."""
    n = x0.size
    m = np.atleast_1d(system.g_at(t0, x0)).size
    want = {"f": (n,), "g": (m,), "jac_f": (n, n), "jac_g": (m, n), "G": (n, m)}
    for slot, fn in _model_functions(system).items():
        name = slot.removeprefix("USER_").lower().replace("gmat", "G")
        try:
            out = fn(t0, x0) if system.args is None else fn(t0, x0, system.args)
        except Exception as exc:
            sig = "(t, x, p)" if system.args is not None else "(t, x)"
            raise ProblemError(f"{name}{sig} cannot be called at t = {t0:g}, x = x0 for the compiled loop: "
                               f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from exc
        shape = np.shape(out)
        if not isinstance(out, np.ndarray) or out.dtype != np.float64 or shape != want[name]:
            raise ProblemError(f"{name} must return a float64 array of shape {want[name]} for the compiled loop, got "
                               f"{type(out).__name__} of shape {shape}"
                               + (f" and dtype {out.dtype}" if isinstance(out, np.ndarray) else ""))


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
    compiled: bool | None = None,
    save_every: int = 1,
    save_at=None,
    newton: str = "full",
    newton_tol: float = 1e-10,
    max_newton: int = 25,
    throw: bool = True,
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
    compiled : bool, optional
        ``None`` (default): the compiled loop for LTI systems and for nonlinear
        systems whose functions are numba functions, when ``backend="auto"``.
        ``True``: the compiled loop (plain Python functions are compiled with
        numba; an error if the loop cannot honour the backend or its options).
        ``False``: the numpy loop.
    save_every : int
        Keep every k-th step (the last is always kept).
    save_at : array_like, optional
        Times at which to report the state (linear interpolation of the grid
        states, the natural continuous extension of the scheme); overrides
        ``save_every``.
    newton : {"full", "once"}
        Nonlinear systems: Newton to convergence, or one linearization per step.
    newton_tol, max_newton
        Newton tolerance on ``‖Δx‖∞ / (1 + ‖x‖∞)`` and its iteration cap.
    throw : bool
        Raise :class:`~nonsmooth.SolverError` when a step fails (default);
        ``False`` returns the partial result with ``success=False``.

    Returns
    -------
    SimulationResult
        ``backend`` names what solved the steps (``"closed_form (compiled)"``,
        ``"lemke (compiled)"``, or the numpy loop's backend); ``extras`` holds
        ``loop`` ("compiled" or "numpy", with ``loop_reason`` for the numpy
        loop), the compile time and, for m > 1 compiled, how often the previous
        step's mode was the solution.
    """
    h = positive(h, "h")
    try:
        theta = float(theta)
    except (TypeError, ValueError):
        raise ProblemError(f"theta must be a number in [0, 1], got {theta!r}") from None
    if not 0.0 <= theta <= 1.0:
        raise ProblemError(f"theta must be in [0, 1], got {theta}")
    if newton not in NEWTON_MODES:
        raise ProblemError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
    tol = positive(tol, "tol")
    newton_tol = positive(newton_tol, "newton_tol")
    max_newton = positive_int(max_newton, "max_newton")
    if not hasattr(system, "dimensions"):
        raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
    if compiled not in (None, True, False):
        raise ProblemError(f"compiled must be None, True or False, got {compiled!r}")
    n, m = system.dimensions(x0)
    if h > (t_span[1] - t_span[0]):
        raise ProblemError(f"h = {h} exceeds the length of t_span = {t_span}")
    grid = Grid.build(t_span, h)
    idx, save_times = save_indices(grid, save_every, save_at)
    rec = Recorder(idx, n, m)
    monotone = system.law_arrays(m, grid.t0).monotone
    use_compiled, reason = choose_loop(system, m, monotone, backend, backend_options, compiled)
    if use_compiled and not system.is_linear:
        check_model(system, x0, grid.t0)
    if rec.wants(0):
        y0 = system.g_at(grid.t0, x0) if not system.is_linear else system.C @ x0 + system.input_e(grid.t0)
        rec.store(x0, np.full(m, np.nan), y0, np.zeros(m, np.int8), 0.0, 0, 0, False)

    wall = time.perf_counter()
    extras: dict = {"h": h, "theta": theta, "loop": "compiled" if use_compiled else "numpy"}
    if use_compiled:
        code, step, msg, compile_time, stats = _run_compiled(system, x0, grid, theta, tol, newton, newton_tol,
                                                             max_newton, rec, m)
        backend_name = "closed_form (compiled)" if m == 1 else "lemke (compiled)"
        extras["compile_time"] = compile_time
        if m > 1:
            extras.update(stats)
    else:
        extras["loop_reason"] = reason
        tables = StepTables(system, m, grid)
        solver = stepping.StepSolver(get_backend(backend, **(backend_options or {})), tol, system.is_linear,
                                     tables.sign)
        provider = (stepping.LTIProvider(system, grid, theta) if system.is_linear
                    else stepping.NewtonProvider(system, m, theta))
        x, lam, mode = x0.astype(float).copy(), np.zeros(m), np.zeros(m, dtype=np.int8)
        max_it = 1 if (system.is_linear or newton == "once") else max_newton
        code, step, msg = stepping.run(provider, solver, tables, grid, theta, newton_tol, max_it, rec, x, lam,
                                       mode, np.zeros(2, dtype=np.int64))
        backend_name = solver.name
    wall = time.perf_counter() - wall

    success = code == core.OK
    status, message = RunStatus.SUCCESS, ""
    if not success:
        status, what = OUTCOMES[code]
        t_fail = float(grid.time(step + 1))
        message = f"step {step} (t = {t_fail:.6g}): {what}" + (f" ({msg})" if msg else "")
        if code == core.NEWTON:
            message += f" in {max_newton} iterations"
        if throw:
            raise SolverError(f"time-stepping failed: {message} (pass throw=False for the partial result)")
    S = rec.pos
    t = np.asarray(grid.time(rec.idx[:S]), dtype=float)
    fields = dict(x=rec.x[:S], lam=rec.lam[:S], y=rec.y[:S], mode=rec.mode[:S], residual=rec.residual[:S],
                  iterations=rec.iterations[:S], newton_iterations=rec.newton[:S], ambiguous=rec.ambiguous[:S])
    if S > 1 and rec.idx[0] == 0:  # λ and the mode are undefined at t0: report the first step's there
        fields["lam"][0] = fields["lam"][1]
        fields["mode"][0] = fields["mode"][1]
    if save_times is not None and success:
        t, fields = interpolate(save_times, t, fields)
    return SimulationResult(
        t=t, success=success, status=status, message=message, method="timestepping", backend=backend_name,
        n_steps=grid.n_steps if success else int(step), wall_time=wall, extras=extras, **fields,
    )


def interpolate(times, t, fields):
    """States linearly interpolated at ``times``; λ, y, mode and stats of the step containing each time."""
    j = np.clip(np.searchsorted(t, times, side="left"), 0, t.size - 1)
    i = np.maximum(j - 1, 0)
    span = np.where(t[j] > t[i], t[j] - t[i], 1.0)
    wgt = np.where(t[j] > t[i], (times - t[i]) / span, 1.0)[:, None]
    out = {k: v[j] for k, v in fields.items()}
    out["x"] = (1.0 - wgt) * fields["x"][i] + wgt * fields["x"][j]
    return times, out
