"""Region sweeps: a registered problem over a grid of parameters (and initial states), in batches.

The grid's points run in *chunks* — blocks of the grid, each one
:func:`~nonsmooth.simulate_batch` call (compiled, every core) — and each chunk's
:class:`~nonsmooth.methods.batch.BatchResult` is reduced by an ``outcome`` function
to one row per member: the final state by default, or a problem's classifier
(``outcome="classify"``: the drill reaches its γ1 equilibrium, sticks at ``s = c``
or still moves; Chua's start goes to the origin, to the hidden attractor or
diverges; the Watt governor reaches its rest segment or not).

With ``store=`` a directory, the sweep is a zarr (v3) group: the grid axes and
the outcomes are arrays (with dimension names, so ``xarray.open_zarr`` reads it
as a labelled dataset), the problem, the options and the package version are
attributes. Each chunk is written when it finishes; calling ``sweep`` again with
the same store computes only the chunks not yet written, and a store made with
another problem, grid, outcome or options is refused. With ``client=`` a
``distributed.Client`` (or a scheduler address) the chunks are Dask tasks.

Example: the drill's safe-load region of the paper's corollary (γ0 = 0, started at
the origin)::

    res = nonsmooth.sweep("drill", {"c": np.linspace(0.2, 1.5, 200), "gamma1": np.linspace(0, 1.3, 200),
                                    "gamma0": [0.0], "tau": [0.0]},
                          x0=[0.0, 0.0, 0.0], outcome="classify",
                          simulate_options={"h": 0.1, "t_span": (0.0, 100.0)}, store="region.zarr")
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ._validate import as_matrix, as_vector, check_t_span, number_in, positive, positive_int
from .errors import ProblemError

#: The options of :func:`~nonsmooth.simulate_batch` a sweep passes on.
OPTIONS = ("h", "theta", "t_span", "summary_from", "t_eval", "tol", "scale", "newton", "newton_tol", "max_newton",
           "workers", "settle_tol", "settle_from", "settle_every")
#: Problem parameters that are not grid axes (``x0`` is the sweep's own argument, ``t_span`` an option).
NOT_AXES = ("x0", "t_span")
#: Points per chunk when ``chunk_size`` is not given.
DEFAULT_CHUNK_SIZE = 2048
#: Version of the store layout (attribute ``nonsmooth_sweep.format``).
STORE_FORMAT = 1
#: The row of a chunk that failed twice (every point of it is in ``failures``): NaN, or this code.
FAILED_CODE = -1


def final_state(batch) -> np.ndarray:
    """Default outcome: each member's state at the end of ``t_span`` (NaN for a member that failed)."""
    return np.where(batch.success[:, None], batch.x_final, np.nan)


final_state.dims = ("state",)


@dataclass(frozen=True)
class SweepResult:
    """Outcomes on a grid: ``outcomes[i, j, ...]`` belongs to the point ``(values[0][i], values[1][j], ...)``.

    Attributes
    ----------
    problem : str
    names : tuple of str
        The axes: the grid's parameters in the order given, then ``"x0"`` when initial states are an axis.
    values : tuple of arrays
        Each axis' values (``arange(K)`` for the ``x0`` axis; the states are :attr:`x0`).
    outcomes : array
        Shape ``grid shape + row shape``: ``(..., n)`` states for the default outcome, ``(...)`` integer codes
        for a classifier (:attr:`labels`; ``-1`` where a chunk failed).
    failures : dict
        Grid index → message, for every point whose run did not reach the end of ``t_span`` (a bad
        parameter value, a failed step, a blow-up) or whose chunk failed twice. A classifier still
        classifies such runs where it can (a Chua start that blows up *diverges*).
    labels : tuple of str or None
        What each code of a classifier's outcome means.
    x0 : (K, n) array or None
        The initial states of the ``x0`` axis.
    options : dict
        The options every batch ran with (``h``, ``theta``, ``t_span``, ``summary_from``, ...).
    outcome : str
        The outcome function's name (``module:qualname``).
    n_loaded, n_computed : int
        Points read from the store and points computed by this call.
    wall_time : float
        Seconds.
    store : str or None
    extras : dict
        ``row_dims`` (names of the outcome's own axes), ``state_names``, ``chunk_shape``, ``steps``
        (trajectory-steps computed), ``batch_time`` (seconds inside the batches; on Dask summed over
        workers), ``probe_time`` (the one-point batch run first, when the store is new or absent, to check
        the options and the outcome's shape), ``compile_time`` (compiling or loading kernels, in both),
        ``client`` (the scheduler's address, if any).
    """

    problem: str
    names: tuple[str, ...]
    values: tuple[np.ndarray, ...]
    outcomes: np.ndarray
    failures: dict[tuple[int, ...], str]
    labels: tuple[str, ...] | None
    x0: np.ndarray | None
    options: dict
    outcome: str
    n_loaded: int
    n_computed: int
    wall_time: float
    store: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid's shape (the outcomes' leading axes)."""
        return tuple(v.size for v in self.values)

    def categories(self) -> np.ndarray:
        """A classifier's outcomes as their labels (object array of the grid's shape; ``"chunk failed"`` for -1)."""
        if self.labels is None:
            raise ProblemError(f"the outcome {self.outcome} is not a classifier (it has no labels)")
        table = np.array([*self.labels, "chunk failed"], dtype=object)
        return table[np.where(self.outcomes < 0, len(self.labels), self.outcomes)]

    def counts(self) -> dict[str, int]:
        """How many points each label has (a classifier's outcome)."""
        cats = self.categories()
        return {label: int(np.sum(cats == label)) for label in [*self.labels, "chunk failed"] if np.any(cats == label)}

    def to_xarray(self):
        """An ``xarray.Dataset``: ``outcome`` over the grid axes (coordinates), ``success`` and ``message``.

        A classifier's ``outcome`` carries CF ``flag_values``/``flag_meanings``; the ``x0`` axis' states are
        ``initial_state`` (``x0``, ``state``).
        """
        import xarray as xr

        row_dims = tuple(self.extras.get("row_dims", ()))
        coords: dict[str, Any] = {n: (n, v) for n, v in zip(self.names, self.values)}
        state_names = list(self.extras.get("state_names", ()))
        if "state" in row_dims or self.x0 is not None:
            coords["state"] = ("state", state_names)
        success = np.ones(self.shape, dtype=bool)
        message = np.full(self.shape, "", dtype=object)
        for idx, text in self.failures.items():
            success[idx], message[idx] = False, text
        data = {"outcome": ((*self.names, *row_dims), self.outcomes), "success": (self.names, success),
                "message": (self.names, message.astype(str))}
        if self.x0 is not None:
            data["initial_state"] = (("x0", "state"), self.x0)
        ds = xr.Dataset(data, coords=coords, attrs=_attributes(self))
        if self.labels is not None:
            ds["outcome"].attrs.update(flag_values=list(range(len(self.labels))),
                                       flag_meanings=" ".join(lab.replace(" ", "_") for lab in self.labels),
                                       labels=list(self.labels))
        return ds

    def summary(self) -> str:
        """A few lines for humans."""
        points = int(np.prod(self.shape))
        lines = [f"{self.problem}: {' × '.join(f'{n} ({v.size})' for n, v in zip(self.names, self.values))} = "
                 f"{points} points, outcome {self.outcome}",
                 f"computed {self.n_computed}, loaded {self.n_loaded}"
                 + (f" from {self.store}" if self.store else "") + f", {len(self.failures)} failed runs, "
                 f"{self.wall_time:.1f} s"]
        steps, inside = self.extras.get("steps", 0), self.extras.get("batch_time", 0.0)
        if steps and inside > 0:
            lines.append(f"{steps:.4g} trajectory-steps, {steps / inside:.3g} per second inside the batches "
                         f"({self.extras.get('compile_time', 0.0):.1f} s of compile / cache load)")
        if self.labels is not None:
            lines += [f"  {label:24s} {count}" for label, count in self.counts().items()]
        return "\n".join(lines)


def _attributes(res: SweepResult) -> dict:
    from . import __version__

    return {"problem": res.problem, "outcome_function": res.outcome, "options": json.dumps(res.options),
            "package_version": __version__}


# ------------------------------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class _Plan:
    """Everything a sweep's points depend on, normalised, as it is recorded in a store."""

    problem: str
    names: tuple[str, ...]  # grid axes only
    values: tuple[np.ndarray, ...]
    x0: np.ndarray | None  # (K, n) axis, or None
    x0_shared: np.ndarray | None  # (n,) the same start for every point
    options: dict
    outcome: Callable
    outcome_name: str
    state_names: tuple[str, ...]

    @property
    def axes(self) -> tuple[str, ...]:
        return (*self.names, "x0") if self.x0 is not None else self.names

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.values) + ((self.x0.shape[0],) if self.x0 is not None else ())

    def meta(self, labels, row_dims, chunk_shape) -> dict:
        from . import __version__

        return {"format": STORE_FORMAT, "problem": self.problem, "names": list(self.names),
                "x0_axis": self.x0 is not None,
                "x0_shared": None if self.x0_shared is None else self.x0_shared.tolist(),
                "options": self.options, "outcome": self.outcome_name,
                "labels": None if labels is None else list(labels), "row_dims": list(row_dims),
                "state_names": list(self.state_names), "chunk_shape": list(chunk_shape),
                "package_version": __version__}


def _plan(problem, grid, x0, simulate_options, outcome) -> _Plan:
    from .registry import get_problem, problem_parameters

    if not isinstance(problem, str):
        raise ProblemError(f"sweep needs a registered problem's name (see nonsmooth.list_problems()), got "
                           f"{type(problem).__name__}")
    valid = [k for k in problem_parameters(problem) if k not in NOT_AXES]
    if not isinstance(grid, Mapping) or (not grid and (x0 is None or np.ndim(x0) != 2)):
        raise ProblemError(f"grid must be a dict {{parameter name: values}}, non-empty unless x0 is a (K, n) axis "
                           f"of initial states; {problem!r} has the parameters {', '.join(valid)}")
    unknown = sorted(set(grid) - set(valid))
    if unknown:
        raise ProblemError(f"problem {problem!r} has no parameter {', '.join(map(repr, unknown))} to sweep; its "
                           f"parameters: {', '.join(valid)}" + (" (initial states are the x0= argument, the time "
                                                                "span an option)" if set(unknown) & set(NOT_AXES)
                                                                else ""))
    names = tuple(grid)
    values = []
    for name in names:
        arr = as_vector(np.atleast_1d(np.asarray(grid[name], dtype=object)), f"grid[{name!r}]")
        if arr.size == 0:
            raise ProblemError(f"grid[{name!r}] is empty: every axis needs at least one value")
        values.append(arr)
    base = get_problem(problem)
    n = base.x0.size
    x0_axis = x0_shared = None
    if x0 is not None:
        if np.ndim(x0) == 1:
            x0_shared = as_vector(x0, "x0", size=n)
        else:
            x0_axis = as_matrix(x0, "x0", shape=(None, n))
            if x0_axis.shape[0] == 0:
                raise ProblemError(f"x0 must be (K, {n}) initial states with K >= 1, got none")
    options = _options(simulate_options, base)
    fn, fn_name = _outcome(outcome, base)
    return _Plan(problem, names, tuple(values), x0_axis, x0_shared, options, fn, fn_name,
                 tuple(base.state_names or (f"x{i + 1}" for i in range(n))))


def _options(simulate_options, base) -> dict:
    """The batch options, every default filled in from the problem, as JSON-able values."""
    opts = dict(simulate_options or {})
    unknown = sorted(set(opts) - set(OPTIONS))
    if unknown:
        raise ProblemError(f"unknown simulate_options {', '.join(map(repr, unknown))}; a sweep's batches take "
                           f"{', '.join(OPTIONS)}")
    t0, t1 = check_t_span(opts.get("t_span", base.t_span))
    out: dict[str, Any] = {"t_span": [t0, t1]}
    settings = dict(base.settings or {})
    if opts.get("h", settings.get("h")) is None:
        raise ProblemError(f"simulate_options needs h: problem {base.name!r} recommends no step")
    out["h"] = positive(opts.get("h", settings.get("h")), "h")
    out["theta"] = float(opts.get("theta", settings.get("theta", 1.0)))
    summary_from = opts.get("summary_from")
    out["summary_from"] = t0 + 0.9 * (t1 - t0) if summary_from is None else float(summary_from)
    if opts.get("t_eval") is not None:
        out["t_eval"] = as_vector(opts["t_eval"], "t_eval").tolist()
    for key in ("tol", "scale", "newton_tol"):
        if key in opts:
            out[key] = positive(opts[key], key)
    if "max_newton" in opts:
        out["max_newton"] = positive_int(opts["max_newton"], "max_newton")
    if "newton" in opts:
        out["newton"] = str(opts["newton"])
    if opts.get("workers") is not None:
        out["workers"] = positive_int(opts["workers"], "workers")
    if opts.get("settle_tol") is not None:  # members at rest stop early (simulate_batch checks the rest)
        out["settle_tol"] = positive(opts["settle_tol"], "settle_tol")
        out["settle_from"] = number_in(opts.get("settle_from", t0), "settle_from", -np.inf, np.inf)
        out["settle_every"] = positive_int(opts.get("settle_every", 256), "settle_every")
    return out


def _outcome(outcome, base) -> tuple[Callable, str]:
    if outcome is None or outcome == "final_state":
        outcome = final_state
    elif outcome == "classify":
        outcome = base.facts.get("classify")
        if outcome is None:
            raise ProblemError(f"problem {base.name!r} has no classifier (facts['classify']); give outcome= a "
                               "function of a BatchResult")
    elif isinstance(outcome, str):
        raise ProblemError(f"outcome must be 'final_state', 'classify' or a function of a BatchResult returning "
                           f"one row per member, got {outcome!r}")
    if not callable(outcome):
        raise ProblemError(f"outcome must be callable (a function of a BatchResult), got {type(outcome).__name__}")
    return outcome, f"{getattr(outcome, '__module__', '?')}:{getattr(outcome, '__qualname__', repr(outcome))}"


def _block_shape(shape: tuple[int, ...], chunk_size: int) -> tuple[int, ...]:
    """Blocks of at most ``chunk_size`` points, whole along the last axes."""
    block, size = [1] * len(shape), 1
    for ax in reversed(range(len(shape))):
        take = max(1, min(shape[ax], chunk_size // size))
        block[ax], size = take, size * take
        if take < shape[ax]:
            break
    return tuple(block)


def _blocks(shape, block):
    for start in itertools.product(*(range(0, s, b) for s, b in zip(shape, block))):
        yield tuple(slice(a, min(a + b, s)) for a, b, s in zip(start, block, shape))


# ------------------------------------------------------------------------------------------------- a chunk


def _members(plan: _Plan, block) -> tuple[dict, np.ndarray | None]:
    """The block's parameter columns and initial states, members in C order over the block."""
    grids = np.meshgrid(*(np.arange(s.start, s.stop) for s in block), indexing="ij")
    flat = [g.ravel() for g in grids]
    columns = {name: plan.values[a][flat[a]] for a, name in enumerate(plan.names)}
    if plan.x0 is not None:
        return columns, plan.x0[flat[-1]]
    return columns, plan.x0_shared


def run_chunk(problem: str, columns: dict, x0, options: dict, outcome: Callable) -> dict:
    """One chunk: a batch over its members and their outcome rows (module-level, for Dask workers).

    Returns ``{"rows": (M, ...), "message": (M,) str ('' for a success), "steps": int, "wall": float,
    "compile": float}`` (the batch's seconds, and of them its compile or cache load).
    """
    from .methods.batch import simulate_batch

    opts = dict(options)
    t_span = tuple(opts.pop("t_span"))
    batch = simulate_batch(problem, x0, t_span, params=columns, **opts)
    rows = np.asarray(outcome(batch))
    if rows.ndim == 0 or rows.shape[0] != batch.size:
        raise ProblemError(f"the outcome function must return one row per member ({batch.size}), got an array "
                           f"of shape {rows.shape}")
    message = np.array(["" if ok else f"{st}: {msg}" for ok, st, msg in zip(batch.success, batch.status,
                                                                             batch.message)], dtype=object)
    return {"rows": rows, "message": message, "steps": int(batch.n_steps.sum()), "wall": batch.wall_time,
            "compile": batch.compile_time}


def _chunk_args(plan: _Plan, block):
    columns, x0 = _members(plan, block)
    return plan.problem, columns, x0, plan.options, plan.outcome


# ------------------------------------------------------------------------------------------------- storage


class _Arrays:
    """The sweep's arrays — outcome, message, done — in memory or in a zarr group."""

    def __init__(self, outcome, message, done, group=None):
        self.outcome, self.message, self.done, self.group = outcome, message, done, group

    def write_failed(self, block, why: str) -> None:
        """Every point of ``block`` a failure: NaN or :data:`FAILED_CODE` rows, the message ``why``."""
        n = math.prod(s.stop - s.start for s in block)
        dtype = np.dtype(self.outcome.dtype)
        rows = np.full((n,) + tuple(self.outcome.shape[len(block):]),
                       np.nan if np.issubdtype(dtype, np.floating) else FAILED_CODE, dtype=dtype)
        self.write(block, rows, np.full(n, f"chunk failed: {why}", dtype=object))

    def write(self, block, rows, message) -> None:
        shape = tuple(s.stop - s.start for s in block)
        self.outcome[block] = rows.reshape(shape + rows.shape[1:])
        self.message[block] = np.asarray(message, dtype=object).reshape(shape).astype(str)
        self.done[block] = True  # last: a chunk whose write was cut short counts as missing

    def load(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.asarray(self.outcome[...]), np.asarray(self.message[...]), np.asarray(self.done[...])


def _memory_arrays(shape, row_shape, dtype) -> _Arrays:
    fill = np.nan if np.issubdtype(dtype, np.floating) else FAILED_CODE
    return _Arrays(np.full(shape + row_shape, fill, dtype=dtype), np.full(shape, "", dtype=object),
                   np.zeros(shape, dtype=bool))


def _store_path(store) -> str:
    path = os.fspath(store)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ProblemError(f"store must be a directory (a zarr group), {path!r} is a file")
    return path


def _open_store(path: str, plan: _Plan, chunk_size: int | None):
    """``(group, meta)`` of an existing store after checking it matches ``plan``; ``(None, None)`` if none."""
    import zarr

    if not os.path.isdir(path) or not os.listdir(path):
        return None, None
    try:
        group = zarr.open_group(path, mode="r+", zarr_format=3)
        meta = dict(group.attrs["nonsmooth_sweep"])
    except Exception as exc:
        raise ProblemError(f"{path!r} is not a sweep store ({type(exc).__name__}: {exc}); give another store "
                           "path, or an empty or new directory") from None
    mine = plan.meta(meta.get("labels"), meta.get("row_dims", ()), meta.get("chunk_shape", ()))
    diffs = [f"{key}: the store has {meta.get(key)!r}, this sweep {mine[key]!r}" for key in
             ("format", "problem", "names", "x0_axis", "x0_shared", "options", "outcome", "package_version")
             if _canonical(meta.get(key)) != _canonical(mine[key])]
    if not diffs:
        for name, vals in zip(plan.names, plan.values):
            if not np.array_equal(np.asarray(group[name][...]), vals):
                diffs.append(f"grid[{name!r}]: the store's values differ from this sweep's")
        if plan.x0 is not None and not np.array_equal(np.asarray(group["initial_state"][...]), plan.x0):
            diffs.append("x0: the store's initial states differ from this sweep's")
    if chunk_size is not None and not diffs:
        want = _block_shape(plan.shape, chunk_size)
        if tuple(meta["chunk_shape"]) != want:
            diffs.append(f"chunk_size: the store's chunks are {tuple(meta['chunk_shape'])}, chunk_size={chunk_size} "
                         f"gives {want} (leave chunk_size out to resume)")
    if diffs:
        raise ProblemError(f"the store {path!r} was made by another sweep — " + "; ".join(diffs)
                           + ". Use another store path, or delete this one to start again (stores are never mixed)")
    return group, meta


def _canonical(value):
    return json.loads(json.dumps(value))


def _create_store(path, plan: _Plan, block, row_shape, dtype, labels, row_dims) -> _Arrays:
    import zarr

    group = zarr.open_group(path, mode="w", zarr_format=3)
    for name, vals in zip(plan.names, plan.values):
        group.create_array(name, data=vals, dimension_names=[name])
    axes = plan.axes
    if plan.x0 is not None:
        group.create_array("x0", data=np.arange(plan.x0.shape[0]), dimension_names=["x0"])
        group.create_array("initial_state", data=plan.x0, dimension_names=["x0", "state"])
    if plan.x0 is not None or "state" in row_dims:
        names = group.create_array("state", shape=(len(plan.state_names),), dtype=str, dimension_names=["state"])
        names[:] = np.array(plan.state_names, dtype=object)
    shape = plan.shape
    fill = np.nan if np.issubdtype(dtype, np.floating) else FAILED_CODE
    out = group.create_array("outcome", shape=shape + row_shape, chunks=block + row_shape, dtype=dtype,
                             fill_value=fill, dimension_names=[*axes, *row_dims])
    if labels is not None:
        out.attrs.update(flag_values=list(range(len(labels))),
                         flag_meanings=" ".join(lab.replace(" ", "_") for lab in labels), labels=list(labels))
    message = group.create_array("message", shape=shape, chunks=block, dtype=str, fill_value="",
                                 dimension_names=list(axes))
    done = group.create_array("done", shape=shape, chunks=block, dtype=bool, fill_value=False,
                              dimension_names=list(axes))
    group.attrs["nonsmooth_sweep"] = plan.meta(labels, row_dims, block)
    return _Arrays(out, message, done, group)


# ------------------------------------------------------------------------------------------------- the sweep


def sweep(problem: str, grid: Mapping[str, Any], *, x0=None, simulate_options: Mapping | None = None,
          outcome: Callable | str | None = None, store=None, chunk_size: int | None = None, client=None,
          progress: bool | None = None, time_limit: float | None = None) -> SweepResult:
    """Run a registered problem over the Cartesian product of parameter values, in chunked batches.

    Parameters
    ----------
    problem : str
        A registered problem's name.
    grid : dict
        Parameter name → values (a single value fixes a parameter, e.g. ``"gamma0": [0.0]``); the
        names as in :func:`nonsmooth.get_problem` (not ``x0`` or ``t_span``).
    x0 : (K, n) or (n,) array_like, optional
        ``(K, n)``: initial states as one more axis (last, called ``"x0"``); ``(n,)``: one start for
        every point. Default: each point's problem's own start.
    simulate_options : dict, optional
        For :func:`~nonsmooth.simulate_batch`: ``h``, ``theta``, ``t_span`` (default: the problem's),
        ``summary_from`` (default: the last tenth of ``t_span``, where classifiers look), ``t_eval``,
        ``tol``, ``scale``, ``newton``, ``newton_tol``, ``max_newton``, ``workers``.
    outcome : callable, "final_state" or "classify", optional
        A function of a chunk's :class:`~nonsmooth.methods.batch.BatchResult` returning one row per
        member (default :func:`final_state`, so ``outcomes.shape == grid shape + (n,)``);
        ``"classify"`` is the problem's classifier (``problem.facts["classify"]``), whose integer codes
        mean its ``labels``. It must be a module-level function for Dask workers. An attribute ``dims``
        names the row's axes.
    store : path, optional
        A directory for a zarr v3 group holding the sweep; written chunk by chunk, resumed when it exists.
    chunk_size : int, optional
        Points per chunk (default :data:`DEFAULT_CHUNK_SIZE`, or the store's own chunks when resuming).
    client : distributed.Client or str, optional
        Run the chunks as Dask tasks (a str is a scheduler address). Default: in this process, the
        batch using every core.
    progress : bool, optional
        A tqdm bar on stderr; default: when stderr is a terminal.
    time_limit : float, optional
        With ``client``: seconds without any chunk finishing after which the running chunks count as
        hung — cancelled and recorded as failures. (A chunk in this process cannot be interrupted: the
        compiled loop runs its fixed number of steps.)

    Returns
    -------
    SweepResult
    """
    wall = time.perf_counter()
    plan = _plan(problem, grid, x0, simulate_options, outcome)
    if chunk_size is not None:
        chunk_size = positive_int(chunk_size, "chunk_size")
    if time_limit is not None:
        time_limit = positive(time_limit, "time_limit")
        if client is None:
            raise ProblemError("time_limit needs client= (a Dask scheduler): a chunk running in this process "
                               "cannot be interrupted")
    path = _store_path(store) if store is not None else None
    group, meta = _open_store(path, plan, chunk_size) if path is not None else (None, None)
    shape = plan.shape
    probe = None
    if group is not None:
        block = tuple(meta["chunk_shape"])
        labels = None if meta["labels"] is None else tuple(meta["labels"])
        row_dims = tuple(meta["row_dims"])
        arrays = _Arrays(group["outcome"], group["message"], group["done"], group)
    else:
        block = _block_shape(shape, chunk_size or DEFAULT_CHUNK_SIZE)
        probe = run_chunk(*_chunk_args(plan, tuple(slice(0, 1) for _ in shape)))  # checks options, outcome
        row_shape, dtype = probe["rows"].shape[1:], probe["rows"].dtype
        if dtype.kind not in "fiub":
            raise ProblemError(f"the outcome function must return numbers (floats, integer codes or booleans), "
                               f"got dtype {dtype}")
        labels = getattr(plan.outcome, "labels", None)
        labels = None if labels is None else tuple(str(lab) for lab in labels)
        row_dims = tuple(getattr(plan.outcome, "dims", ()))[:len(row_shape)]
        row_dims += tuple(f"outcome_dim_{i}" for i in range(len(row_dims), len(row_shape)))
        if path is not None:
            arrays = _create_store(path, plan, block, row_shape, dtype, labels, row_dims)
        else:
            arrays = _memory_arrays(shape, row_shape, dtype)
    done = np.asarray(arrays.done[...])
    n_loaded = int(done.sum())
    pending = [b for b in _blocks(shape, block) if not done[b].all()]
    timing = _run(plan, pending, arrays, client, progress, time_limit)
    if probe is not None:  # its kernel compile (or cache load) counts: it is the first batch of the process
        timing["probe_time"], timing["compile_time"] = probe["wall"], timing["compile_time"] + probe["compile"]
    outcomes, message, done = arrays.load()
    failures = {idx: str(message[idx]) for idx in zip(*np.nonzero(message != ""))}
    failures = {tuple(int(i) for i in idx): text for idx, text in failures.items()}
    values = plan.values + ((np.arange(plan.x0.shape[0]),) if plan.x0 is not None else ())
    return SweepResult(
        problem=plan.problem, names=plan.axes, values=values, outcomes=outcomes, failures=failures, labels=labels,
        x0=plan.x0, options=plan.options, outcome=plan.outcome_name, n_loaded=n_loaded,
        n_computed=int(done.sum()) - n_loaded, wall_time=time.perf_counter() - wall, store=path,
        extras={"row_dims": row_dims, "state_names": plan.state_names, "chunk_shape": block, **timing,
                "client": _address(client)})


def _address(client):
    if client is None or isinstance(client, str):
        return client
    return getattr(getattr(client, "scheduler", None), "address", None)


def _bar(total: int, progress: bool | None):
    enabled = sys.stderr.isatty() if progress is None else bool(progress)
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="pt", desc="sweep", file=sys.stderr)


def _run(plan: _Plan, pending, arrays: _Arrays, client, progress, time_limit) -> dict:
    """Compute the pending blocks, writing each when it finishes.

    Returns ``{"steps": trajectory-steps, "batch_time": seconds in the batches, "compile_time": of which
    compiling or loading kernels}``.
    """
    total = sum(math.prod(s.stop - s.start for s in b) for b in pending)
    bar = _bar(total, progress) if pending else None
    timing = {"steps": 0, "batch_time": 0.0, "compile_time": 0.0}

    def finished(block, result: dict) -> None:
        if "failed" in result:
            arrays.write_failed(block, result["failed"])
        else:
            arrays.write(block, result["rows"], result["message"])
            timing["steps"] += result["steps"]
            timing["batch_time"] += result["wall"]
            timing["compile_time"] += result["compile"]
        if bar is not None:
            bar.update(math.prod(s.stop - s.start for s in block))

    try:
        with _signals_as_interrupt():
            if client is None:
                for block in pending:
                    finished(block, _local_chunk(plan, block))
            else:
                _dask_chunks(plan, pending, client, finished, time_limit)
    finally:
        if bar is not None:
            bar.close()
    return timing


def _local_chunk(plan: _Plan, block) -> dict:
    """A chunk in this process, retried once if it raises; then every point of it is a recorded failure."""
    args = _chunk_args(plan, block)
    for attempt in (1, 2):
        try:
            return run_chunk(*args)
        except (KeyboardInterrupt, MemoryError):
            raise
        except Exception as exc:
            why = f"{type(exc).__name__}: {exc} (after {attempt} attempts)"
    return {"failed": why}


def _dask_chunks(plan: _Plan, pending, client, finished, time_limit) -> None:
    """The blocks as Dask tasks (each retried once by the scheduler), written as they finish."""
    from distributed import Client, wait

    own = isinstance(client, str)
    if own:
        client = Client(client)
    futures = {}
    try:
        for block in pending:
            futures[client.submit(run_chunk, *_chunk_args(plan, block), pure=False, retries=1)] = block
        remaining = set(futures)
        while remaining:
            try:
                done, remaining = wait(remaining, timeout=time_limit, return_when="FIRST_COMPLETED")
            except TimeoutError:
                for fut in remaining:
                    fut.cancel()
                    finished(futures[fut], {"failed": f"no chunk finished in time_limit = {time_limit:g} s: "
                                                      "cancelled as hung"})
                return
            for fut in done:
                if fut.status == "finished":
                    finished(futures[fut], fut.result())
                    continue
                try:
                    fut.result()
                    why = str(fut.status)
                except Exception as exc:
                    why = f"{type(exc).__name__}: {exc}"
                finished(futures[fut], {"failed": f"{why} (after 2 attempts)"})
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
        if own:
            client.close()


class _signals_as_interrupt:
    """SIGTERM raises KeyboardInterrupt in the main thread while a sweep runs (so its clean-up runs)."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)
        return False


__all__ = ["DEFAULT_CHUNK_SIZE", "OPTIONS", "SweepResult", "final_state", "run_chunk", "sweep"]
