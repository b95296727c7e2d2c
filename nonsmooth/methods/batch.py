r"""Batches: many trajectories of one system family at once, on every core.

``simulate_batch`` runs the compiled step core of :mod:`nonsmooth.methods.compiled`
— the very loop ``simulate`` runs for one trajectory — once per member, ranges of
members on threads (diffrax's ``vmap`` of a single solve, in numba; the kernel is compiled ``nogil``,
so the threads run it on every core at once, :func:`_run_on_threads`).
Members differ by their initial state and their parameters: for a registered
problem, ``params={name: (N,) values}`` builds each member's system from the
problem's function (its own default ``x0`` too, e.g. the drill's γ0
equilibrium); for a system with ``args``, ``params`` is an ``(N, k)`` array of
argument vectors. LTI members with equal matrices share them.

Memory does not grow with the number of steps: without ``t_eval`` a member
keeps its final state and a summary folded in every step
(:func:`nonsmooth.methods.compiled.summarise`). Members are independent: one
that fails (no solution, Newton divergence, blow-up, a bad parameter value) is
marked in ``success``/``status``/``message``; the others run on.

LTI members with one scalar law and constant bounds and inputs (the Watt governor's sweeps) run in
lockstep instead (:mod:`nonsmooth.methods.lockstep`): blocks of members take each step together, so
the core overlaps their steps — the same arithmetic per member, ≈ 1.8× the trajectory-steps per second.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from .._validate import check_t_span, number_in, positive, positive_int, unit_interval
from ..errors import ProblemError
from ..onestep import DEFAULT_TOL
from ..results import RunStatus
from . import compiled as core
from . import lockstep
from .timestepping import (
    CHUNK,
    NEWTON_MODES,
    OUTCOMES,
    Grid,
    check_model,
    choose_loop,
    interpolate,
    named_fault,
    save_indices,
    simulate_timestepping,
    specialised_for,
    step_data,
    step_options,
)

#: Whether eligible batches (LTI, ``m = 1``, constant bounds and inputs: :func:`.lockstep.eligible`) run the
#: lockstep block kernel (:mod:`nonsmooth.methods.lockstep`); ``False``: the per-member kernel, with the same
#: results (the tests compare the two).
USE_LOCKSTEP = True


@dataclass(frozen=True)
class BatchResult:
    """The members of a batch: final states, statuses and per-member summaries (arrays member-first).

    Attributes
    ----------
    x_final : (N, n) states at the end of each member's run (at its failure for a failed member)
    lam_final, mode_final : (N, m) the last step's multiplier and mode
    success : (N,) bool
    status : (N,) object array of :class:`~nonsmooth.RunStatus`
    message : (N,) object array, empty for a success, else where and why it stopped
    n_steps : (N,) steps taken
    x_min, x_max : (N, n) extremes of each state over the steps with ``t ≥ summary_from``
    n_switches : (N,) steps at which the mode vector changed
    sliding_fraction : (N,) fraction of the summarised steps with a component in its interior mode
        (sliding, stuck, in contact)
    first_arrival : (N,) first time a component was in its interior mode (NaN: never)
    t : (S,) the ``t_eval`` times, and ``x`` : (N, S, n) the states there (``None`` without ``t_eval``)
    params : dict of the per-member parameter arrays (``{}`` when none varied)
    settled_at : (N,) time at which a member was stopped as settled (``settle_tol``), NaN otherwise
    wall_time, compile_time : float seconds
    extras : dict: ``problem`` (the name, for a registered problem), ``h``, ``n_steps``, ``x0`` (the (N, n)
        initial states)
    """

    x_final: np.ndarray
    lam_final: np.ndarray
    mode_final: np.ndarray
    success: np.ndarray
    status: np.ndarray
    message: np.ndarray
    n_steps: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    n_switches: np.ndarray
    sliding_fraction: np.ndarray
    first_arrival: np.ndarray
    t: np.ndarray | None
    x: np.ndarray | None
    params: dict[str, Any]
    wall_time: float
    compile_time: float
    extras: dict[str, Any] = field(default_factory=dict)
    settled_at: np.ndarray | None = None

    @property
    def size(self) -> int:
        """Number of members."""
        return self.x_final.shape[0]

    def save(self, path) -> str:
        """Write the batch to ``.npz`` (every array, the parameters as ``param_<name>``) or ``.csv``.

        The CSV has one row per member: its parameters, success, status, final state, sliding
        fraction, switches and first arrival.
        """
        import os

        path = os.fspath(path)
        if os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        n = self.x_final.shape[1]
        params = {f"param_{k}": np.asarray(v) for k, v in self.params.items()}
        if path.endswith(".npz"):
            arrays = {k: getattr(self, k) for k in ("x_final", "lam_final", "mode_final", "success", "n_steps", "x_min",
                                                    "x_max", "n_switches", "sliding_fraction", "first_arrival")}
            extra = {} if self.t is None else {"t": self.t, "x": self.x}
            if self.settled_at is not None:
                extra["settled_at"] = self.settled_at
            np.savez_compressed(path, **arrays, **extra, **params, status=self.status.astype(str),
                                message=self.message.astype(str))
        elif path.endswith(".csv"):
            import csv

            names = [k for k in params if np.ndim(params[k]) == 1]
            with open(path, "w", encoding="utf-8", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow([*(k.removeprefix("param_") for k in names), "success", "status",
                                 *(f"x{j + 1}_final" for j in range(n)), "sliding_fraction", "n_switches",
                                 "first_arrival"])
                for i in range(self.size):
                    writer.writerow([*(repr(float(params[k][i])) for k in names), int(self.success[i]),
                                     str(self.status[i]), *(repr(float(v)) for v in self.x_final[i]),
                                     repr(float(self.sliding_fraction[i])), int(self.n_switches[i]),
                                     repr(float(self.first_arrival[i]))])
        else:
            raise ProblemError(f"the output path must end in .npz or .csv, got {path!r}")
        return path

    def summary(self) -> str:
        """A few lines for humans."""
        ok = int(self.success.sum())
        steps = int(self.n_steps.sum())
        lines = [f"members     {self.size}  ({ok} succeeded, {self.size - ok} failed)",
                 f"steps       {steps} trajectory-steps",
                 f"wall time   {self.wall_time:.3f} s  ({steps / max(self.wall_time, 1e-12):.3g} trajectory-steps/s; "
                 f"{self.compile_time:.3f} s compile / cache load)"]
        for status in sorted({str(s) for s in self.status} - {"success"}):
            first = int(np.argmax(self.status.astype(str) == status))
            lines.append(f"{status:11s} {int(np.sum(self.status.astype(str) == status))} members, e.g. member {first}: "
                         f"{self.message[first]}")
        return "\n".join(lines)


def _members(system_or_problem, x0, t_span, params):
    """``(systems, x0s (N, n), t_span, params, failures {i: message}, settings, name)``."""
    from ..registry import Problem, get_problem, problem_function, problem_parameters

    failures: dict[int, str] = {}
    if x0 is not None:
        try:
            x0 = np.asarray(x0, dtype=float)
        except (TypeError, ValueError):  # not numbers, or ragged rows
            raise ProblemError(f"x0 must be an (n,) or (N, n) array of numbers, got {type(x0).__name__}") from None
    if isinstance(system_or_problem, str):
        name = system_or_problem
        valid = problem_parameters(name)
        if params is not None and not isinstance(params, Mapping):
            raise ProblemError(f"params for a registered problem must be a dict {{parameter name: (N,) values}}, "
                               f"got {type(params).__name__}")
        params = {} if params is None else dict(params)
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ProblemError(f"problem {name!r} has no parameter {', '.join(map(repr, unknown))}; "
                               f"its parameters: {', '.join(valid)}")
        columns = {k: np.atleast_1d(np.asarray(v)) for k, v in params.items()}
        sizes = {k: c.shape[0] for k, c in columns.items() if c.shape[0] != 1}  # a single value is shared
        N = _batch_size(sizes or {k: 1 for k in columns}, x0)
        columns = {k: np.broadcast_to(c, (N,) + c.shape[1:]) if c.shape[0] == 1 else c for k, c in columns.items()}
        base = get_problem(name)
        build = problem_function(name)  # the names are checked once above, not once per member
        problems = []
        for i in range(N):
            try:
                problems.append(build(**{k: c[i].item() for k, c in columns.items()}) if columns else base)
            except ProblemError as exc:
                failures[i] = f"invalid parameters: {exc}"
                problems.append(base)
        systems = [p.system for p in problems]
        default_x0 = np.array([p.x0 for p in problems])
        t_span = base.t_span if t_span is None else t_span
        return systems, _initial_states(x0, default_x0, N), t_span, columns, failures, base.settings, name
    if isinstance(system_or_problem, Problem):
        p = system_or_problem
        systems, columns = _system_members(p.system, params)
        N = len(systems) if columns else _batch_size({}, x0)
        systems = systems * N if len(systems) == 1 else systems
        return (systems, _initial_states(x0, p.x0[None, :], N), p.t_span if t_span is None else t_span, columns,
                failures, p.settings, p.name)
    if t_span is None or x0 is None:
        raise ProblemError("simulate_batch(system, x0, t_span, ...) needs x0 and t_span (or pass a problem)")
    systems, columns = _system_members(system_or_problem, params)
    N = _batch_size({"params": len(systems)} if columns else {}, x0)
    systems = systems * N if len(systems) == 1 else systems
    return systems, _initial_states(x0, None, N), t_span, columns, failures, {}, ""


def _system_members(system, params):
    if params is None:
        return [system], {}
    if getattr(system, "args", None) is None:
        raise ProblemError("params on a system need a system with args (its callables take p); this system has none "
                           "— build it with args=..., or pass a registered problem's name")
    P = np.asarray(params, dtype=float)
    k = system.args.size
    if P.ndim != 2 or P.shape[1] != k:
        raise ProblemError(f"params for a system with args of length {k} must be an (N, {k}) array, got shape "
                           f"{P.shape}")
    if not np.all(np.isfinite(P)):
        raise ProblemError("params must be finite")
    return [system.with_args(row) for row in P], {"args": P}


def _batch_size(sizes: dict, x0) -> int:
    if len(set(sizes.values())) > 1:
        raise ProblemError(f"every params array must have the same length N, got {sizes}")
    N = next(iter(sizes.values()), None)
    if x0 is not None and np.ndim(x0) == 2:
        n_x0 = np.shape(x0)[0]
        if N is not None and n_x0 != N:
            raise ProblemError(f"x0 has {n_x0} rows but params have N = {N} members")
        N = n_x0
    if N is None:
        raise ProblemError("a batch needs members: an (N, n) x0 or params with N values each")
    if N < 1:
        raise ProblemError("a batch needs at least one member")
    return N


def _initial_states(x0, default, N):
    if x0 is None:
        if default is None:
            raise ProblemError("x0 is required for a system")
        X = np.broadcast_to(default, (N, default.shape[-1]))
    else:
        arr = np.asarray(x0, dtype=float)
        if arr.ndim == 1:
            arr = np.broadcast_to(arr, (N, arr.size))
        elif arr.ndim != 2:
            raise ProblemError(f"x0 must be (n,) or (N, n), got shape {arr.shape}")
        X = arr
    if not np.all(np.isfinite(X)):
        bad = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
        raise ProblemError(f"x0 must be finite; member {bad} has {X[bad]}")
    return np.ascontiguousarray(X, dtype=float)


def _stack(items: list):
    """Named tuples of arrays as one of arrays stacked on a new leading axis (C-contiguous).

    When every item is the same object the leading axis has length 1: the kernel shares it.
    """
    first = items[0]
    if all(it is first for it in items):
        return type(first)(*(np.ascontiguousarray(a)[None] for a in first))
    return type(first)(*(np.ascontiguousarray(np.stack([it[j] for it in items])) for j in range(len(first))))


def _dedup(values: list, key) -> list:
    """``values`` with equal items (by ``key``) replaced by one shared object, so :func:`_stack` can broadcast."""
    if all(v is values[0] for v in values):
        return values
    seen: dict = {}
    return [seen.setdefault(key(v), v) for v in values]


def _per_unique(items: list, fn, key=id) -> list:
    """``[fn(item) for item in items]``, ``fn`` called once per distinct ``key(item)`` (shared results)."""
    done: dict = {}
    out = []
    for it in items:
        k = key(it)
        out.append(done[k] if k in done else done.setdefault(k, fn(it)))
    return out


def _value_key(obj):
    """``obj`` as a dictionary key by value (equal laws are one key), or by identity when it is unhashable."""
    try:
        hash(obj)
    except TypeError:
        return ("id", id(obj))
    return obj


def _array_key(arrays) -> bytes:
    return b"|".join(np.ascontiguousarray(a).tobytes() + str(np.shape(a)).encode() for a in arrays)


def simulate_batch(system_or_problem, x0=None, t_span=None, *, params=None, h: float | None = None,
                   theta: float | None = None, t_eval=None, summary_from: float | None = None,
                   workers: int | None = None, tol: float = DEFAULT_TOL, scale: float = 1.0, newton: str = "full",
                   newton_tol: float = 1e-10, max_newton: int = 25, settle_tol: float | None = None,
                   settle_from: float | None = None, settle_every: int = 256) -> BatchResult:
    """Simulate ``N`` members of one system family with the compiled time-stepping, in parallel.

    Parameters
    ----------
    system_or_problem : LinearSystem, NonlinearSystem, Problem or str
        A registered problem's name lets ``params`` vary its keyword parameters.
    x0 : (N, n) or (n,) array_like, optional
        Initial states (default: each member's problem's own).
    t_span : (t0, t1), optional
        Default: the problem's.
    params : dict or (N, k) array, optional
        ``{parameter name: (N,) values}`` for a problem name (a single value is shared by every member);
        an ``(N, k)`` array of ``args`` vectors for a system with ``args``.
    h, theta : float, optional
        Step and θ (default: the problem's settings; ``h`` is required for a bare system).
    t_eval : array_like, optional
        Times at which every member's state is kept (``x`` of shape ``(N, S, n)``), interpolated as
        ``simulate(t_eval=...)`` does.
    summary_from : float, optional
        Summaries (min/max, switches, sliding fraction, first arrival) over ``t ≥ summary_from``
        (default: the whole run).
    workers : int, optional
        Threads (default: every core numba sees).
    tol, scale, newton, newton_tol, max_newton
        As for :func:`~nonsmooth.methods.timestepping.simulate_timestepping`.
    settle_tol : float, optional
        Stop a member once it has settled: over a segment of ``settle_every`` steps starting at
        ``t ≥ settle_from`` its state moved by at most ``settle_tol (1 + ‖x‖∞)`` (max norm). Its
        ``x_final`` is then the state at the segment's end, ``settled_at`` that time, and its
        summaries cover the steps taken. For region sweeps, where most members come to rest long
        before ``t1``. Not with ``t_eval`` (the states after the stop are not computed).
    settle_from : float, optional
        Earliest start of a settling segment (default ``t0``): put it after the last change of the
        inputs (the drill's load jump at ``τ``), or a member at rest before it stops there.
    settle_every : int
        Steps per settling segment (default 256).

    Returns
    -------
    BatchResult
        Member ``i`` is what ``simulate`` gives for that member alone (the same compiled step).
    """
    wall = time.perf_counter()
    systems, X0, t_span, columns, failures, settings, name = _members(system_or_problem, x0, t_span, params)
    t_span = check_t_span(t_span)
    if h is None and "h" not in settings:
        raise ProblemError("h is required (a bare system has no recommended settings)")
    h = positive(h if h is not None else settings["h"], "h")
    theta = unit_interval(theta if theta is not None else settings.get("theta", 1.0), "theta")
    if newton not in NEWTON_MODES:
        raise ProblemError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
    tol, scale, newton_tol = positive(tol, "tol"), positive(scale, "scale"), positive(newton_tol, "newton_tol")
    max_newton = positive_int(max_newton, "max_newton")
    settle_every = positive_int(settle_every, "settle_every")
    workers = None if workers is None else positive_int(workers, "workers")
    if settle_tol is not None:
        settle_tol = positive(settle_tol, "settle_tol")
        if t_eval is not None:
            raise ProblemError("settle_tol stops members early, so it cannot be combined with t_eval "
                               "(the states after the stop are not computed)")
    if settle_from is not None and settle_tol is None:
        raise ProblemError("settle_from needs settle_tol (the tolerance of a settled member)")
    settle_from = t_span[0] if settle_from is None else number_in(settle_from, "settle_from", -np.inf, np.inf)
    if h > t_span[1] - t_span[0]:
        raise ProblemError(f"h = {h} exceeds the length of t_span = {t_span}")
    N = X0.shape[0]
    first = systems[0]
    n, m = first.dimensions(np.array(X0[0]))
    for i, s in enumerate(systems):
        if type(s) is not type(first) or (not first.is_linear and s.f is not first.f) or s.law.__class__ is not \
                first.law.__class__:
            raise ProblemError(f"member {i} is not of the same system family as member 0 (type, functions, law)")
    monotone = first.law_arrays(m, t_span[0]).monotone
    use_compiled, why = choose_loop(first, m, monotone, "auto", None, None)
    if not use_compiled:
        raise ProblemError(f"simulate_batch runs the compiled loop, which this system cannot take: {why}")
    if not first.is_linear:
        check_model(first, X0[0], t_span[0])
    grid = Grid.build(t_span, h)
    idx, save_times = save_indices(grid, 1, t_eval) if t_eval is not None else (np.zeros(0, np.int64), None)

    opts = step_options(first, theta, tol, newton, newton_tol, max_newton, scale)
    t_c = time.perf_counter()
    spec = specialised_for(first, m, n=n, max_newton=opts.max_newton)  # a nonlinear model's: its (n, m)
    compile_time = time.perf_counter() - t_c
    timed_bounds = spec.tabulate is not None
    tabs = _member_tables(systems, m, grid, timed_bounds)
    # a law's sign depends on neither t nor args: once per distinct law (a problem function builds an equal law
    # per member, and evaluating its callable bounds from Python costs ≈ 70 µs a member)
    signs = _per_unique(systems, lambda s: np.ascontiguousarray(s.law_arrays(m, grid.t0).sign, float),
                        key=lambda s: _value_key(s.law))
    members = list(zip(systems, signs))
    datas = _stack(_dedup(_per_unique(members, lambda sys_sign: step_data(sys_sign[0], grid, theta, sys_sign[1], m),
                                      key=lambda sys_sign: id(sys_sign[0])), _array_key))
    P = np.ascontiguousarray(columns["args"]) if "args" in columns else np.array(
        [np.empty(0) if s.args is None else s.args for s in systems], dtype=float).reshape(N, -1)
    core_grid = core.StepGrid(float(grid.t0), float(grid.h), float(grid.t1), int(grid.n_steps))

    S = idx.size
    X, LAM, MODE = X0.copy(), np.zeros((N, m)), np.zeros((N, m), dtype=np.int8)
    COUNTERS = np.zeros((N, 4), dtype=np.int64)
    SUMM = np.empty((N, core.summary_size(n)))
    SUMM[:, core.SUMM_T_FROM] = -np.inf if summary_from is None else float(summary_from)
    SUMM[:, core.SUMM_STEPS:core.SUMM_ARRIVAL] = 0.0
    SUMM[:, core.SUMM_ARRIVAL] = np.nan
    SUMM[:, core.SUMM_MIN:core.SUMM_MIN + n] = np.inf
    SUMM[:, core.SUMM_MIN + n:] = -np.inf
    OX, OLAM, OY = np.full((N, S, n), np.nan), np.full((N, S, m), np.nan), np.full((N, S, m), np.nan)
    OMODE, ORES = np.zeros((N, S, m), dtype=np.int8), np.zeros((N, S))
    OITER, ONEWT, OAMB = np.zeros((N, S), dtype=np.int64), np.zeros((N, S), dtype=np.int64), np.zeros((N, S), bool)
    if S and idx[0] == 0:
        OX[:, 0] = X0
        COUNTERS[:, core.COUNT_POS] = 1
    CODES, STEPS = np.full(N, UNRUN, dtype=np.int64), np.zeros(N, dtype=np.int64)
    SETTLED = np.full(N, np.nan)
    settle = (float(settle_tol or 0.0), float(settle_from), int(settle_every))
    carries = core.Carry(X, LAM, MODE, COUNTERS)  # the members' arrays stacked: the kernels' named arguments
    recs = core.Record(idx, OX, OLAM, OY, OMODE, ORES, OITER, ONEWT, OAMB)
    ends = core.Ends(CODES, STEPS, SETTLED)
    if USE_LOCKSTEP and lockstep.eligible("lti_scalar" if first.is_linear and m == 1 else "", timed_bounds, tabs):
        # blocks of members stepped together (the same arithmetic per member), sharing one set of matrices or not
        kernel = lockstep.kernel(n, shared=datas.P.shape[0] == 1 and tabs.lb.shape[0] == 1)
        align = lockstep.BLOCK  # the kernel's block: ranges of whole blocks
        args = (core_grid, opts, datas, tabs, carries, SUMM, recs, ends, settle)
    else:
        kernel = spec.batch
        align = 1
        args = (core_grid, opts, datas, P, tabs, timed_bounds, CHUNK, carries, SUMM, recs, ends, core.no_events(n),
                settle)
    compile_time += core.warm_up(kernel, 0, 0, *args)
    raised = _run_on_threads(kernel, args, N, workers, align, CODES if not first.is_linear else None)
    for i, exc in sorted(raised.items()):  # the member alone names the function, the step and the time
        alone = simulate_timestepping(systems[i], X0[i], t_span, h=h, theta=theta, tol=tol, scale=scale,
                                      newton=newton, newton_tol=newton_tol, max_newton=max_newton,
                                      save_every=grid.n_steps, throw=False)
        named = alone.status == RunStatus.MODEL_ERROR
        failures[i] = alone.message if named else (f"a model function raised {type(exc).__name__} inside the "
                                                   f"batch kernel: {exc}")
        STEPS[i] = alone.n_steps if named else 0
    details = {}  # as simulate does: the function that returned another shape or NaN, called again from Python
    for i in np.flatnonzero(CODES != core.OK):
        if i not in failures:
            code = core.StepOutcome(int(CODES[i]))
            CODES[i], details[i] = named_fault(systems[i], grid, code, int(STEPS[i]), X[i], m)
    wall = time.perf_counter() - wall
    return _result(X, LAM, MODE, CODES, STEPS, SUMM, failures, details, grid, n, idx, save_times, OX, OLAM, OY, OMODE,
                   ORES, OITER, ONEWT, OAMB, columns, wall, compile_time, name, X0, SETTLED)


#: Largest total size (bytes) of per-member tables of Python-callable time-dependent bounds or inputs.
TABLE_BYTES_LIMIT = 2 << 30


def _member_tables(systems, m, grid, timed_bounds):
    """The law bounds and LTI inputs of every member, stacked (broadcast when all members have the same).

    Numba time-dependent bounds are tabulated inside the batch kernel (``timed_bounds``); Python
    callables are tabulated here over the whole horizon, per member — refused beyond
    :data:`TABLE_BYTES_LIMIT`.
    """
    from .timestepping import StepTables

    K = grid.n_steps
    same_inputs = _dedup(systems, lambda s: (id(s.law), _array_key([] if s.args is None else [s.args]),
                                             id(getattr(s, "a", None)), id(getattr(s, "e", None))))
    first = StepTables(systems[0], m, grid)
    per_table = (K if (first.timed_law and not timed_bounds) else 1) * 4 * m + (
        (K + 1) * systems[0].n + K * m if first.timed_inputs else 0)
    size = per_table * 8 * len({id(s) for s in same_inputs})
    if size > TABLE_BYTES_LIMIT:
        raise ProblemError(f"the members' time-dependent bounds/inputs are Python functions: their tables over "
                           f"{K} steps would take {size / 2**30:.1f} GiB; write them as numba functions "
                           "(tabulated inside the kernel) or run fewer members or steps")

    def tables_of(system):
        tables = StepTables(system, m, grid)
        lb, ub, slb, sub = (np.zeros((1, m)),) * 4 if timed_bounds else tables.bounds(0, K)
        a, e = tables.inputs(0, K)
        return core.Tables(lb, ub, slb, sub, a, e)

    if timed_bounds and not first.timed_inputs:  # bounds tabulated in the kernel, no inputs: one table for all
        return _stack([tables_of(systems[0])] * len(systems))
    return _stack(_dedup(_per_unique(same_inputs, tables_of), _array_key))


#: Ranges of members per thread: enough for the threads to even out members of unequal cost (a member that
#: fails or settles early), few enough that the call's overhead (≈ 50 µs to read the arguments) stays small.
RANGES_PER_THREAD = 8


#: ``CODES`` of a member the kernel has not finished (it sets each member's code when the member ends).
UNRUN = -1


def _run_on_threads(kernel, args, N, workers, align, codes=None) -> dict:
    """``kernel(lo, hi, *args)`` over the members ``0 ≤ i < N`` on ``workers`` threads (default: the cores).

    The kernel is compiled ``nogil``: each thread runs machine code on its own range of members while the
    others do. The ranges are multiples of ``align`` members (the lockstep kernel's block) and are taken by
    the threads as they become free. ``workers=1`` (or one range) runs on the calling thread.

    With ``codes`` (the members' outcome codes, :data:`UNRUN` before the run; only for kernels that call a
    model's functions) an exception raised inside the kernel is a member's failure, not the batch's: the
    first unfinished member of the range is the one whose function raised, and the range resumes after it.
    Returns ``{member: exception}``.
    """
    workers = numba.config.NUMBA_NUM_THREADS if workers is None else workers  # its default: every core
    size = max(align, -(-N // (workers * RANGES_PER_THREAD * align)) * align)
    ranges = [(lo, min(N, lo + size)) for lo in range(0, N, size)]
    raised: dict = {}

    def run_range(lo, hi):
        while lo < hi:
            try:
                kernel(lo, hi, *args)
                return
            except Exception as exc:
                unfinished = np.flatnonzero(codes[lo:hi] == UNRUN) if codes is not None else ()
                if not len(unfinished):
                    raise
                i = lo + int(unfinished[0])
                raised[i] = exc  # one key per member: threads never share a member
                codes[i] = core.MODEL_ERROR
                lo = i + 1

    if workers == 1 or len(ranges) == 1:
        run_range(0, N)
        return raised
    with ThreadPoolExecutor(max_workers=min(workers, len(ranges))) as pool:
        for future in [pool.submit(run_range, lo, hi) for lo, hi in ranges]:
            future.result()
    return raised


def _result(X, LAM, MODE, CODES, STEPS, SUMM, failures, details, grid, n, idx, save_times, OX, OLAM, OY, OMODE, ORES,
            OITER, ONEWT, OAMB, columns, wall, compile_time, name, X0, SETTLED) -> BatchResult:
    """The batch's result; ``failures``: member → message (model errors); ``details``: member → its message's detail."""
    N = X.shape[0]
    status = np.empty(N, dtype=object)
    message = np.empty(N, dtype=object)
    for i in range(N):
        if i in failures:
            status[i], message[i] = RunStatus.MODEL_ERROR, failures[i]
        elif CODES[i] == core.OK:
            status[i], message[i] = RunStatus.SUCCESS, ""
        else:
            st, what = OUTCOMES[core.StepOutcome(int(CODES[i]))]
            status[i] = st
            message[i] = f"step {int(STEPS[i])} (t = {float(grid.time(STEPS[i] + 1)):.6g}): {what}" + (
                f" ({details[i]})" if details.get(i) else "")
    success = np.array([s == RunStatus.SUCCESS for s in status], dtype=bool)
    steps = np.maximum(SUMM[:, core.SUMM_STEPS], 1.0)
    t = x = None
    if save_times is not None:
        t = save_times
        x = np.full((N, save_times.size, n), np.nan)
        tk = np.asarray(grid.time(idx), dtype=float)
        for i in np.flatnonzero(success):
            _, fields = interpolate(save_times, tk, {"x": OX[i]})
            x[i] = fields["x"]
    return BatchResult(
        x_final=X, lam_final=LAM, mode_final=MODE, success=success, status=status, message=message,
        n_steps=np.where(success & np.isnan(SETTLED), grid.n_steps, STEPS),
        x_min=SUMM[:, core.SUMM_MIN:core.SUMM_MIN + n].copy(),
        x_max=SUMM[:, core.SUMM_MIN + n:].copy(), n_switches=SUMM[:, core.SUMM_SWITCHES].astype(np.int64),
        sliding_fraction=SUMM[:, core.SUMM_INTERIOR] / steps, first_arrival=SUMM[:, core.SUMM_ARRIVAL].copy(),
        t=t, x=x, params={k: v for k, v in columns.items()}, wall_time=wall, compile_time=compile_time,
        extras={"problem": name, "h": grid.h, "n_steps": grid.n_steps, "x0": X0}, settled_at=SETTLED,
    )
