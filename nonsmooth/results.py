"""Results of simulations: fixed fields, arrays time-first.

``res.x[k]`` is the state at ``res.t[k]``, so ``plt.plot(res.t, res.x)`` plots
every component. Per-step statistics are arrays aligned with the saved grid.

A result also carries its method's continuous extension (:meth:`SimulationResult.sol`),
what is needed to rerun it (:attr:`SimulationResult.meta`), and saves itself
(:meth:`SimulationResult.save`, read back by :func:`load`: every array exactly) or
turns into an :class:`xarray.Dataset` (:meth:`SimulationResult.to_xarray`).
"""

from __future__ import annotations

import enum
import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ProblemError

#: Mode codes per component (``SimulationResult.mode``).
MODE_LOWER = -1  #: λ at its lower bound (relay: y < 0 side; complementarity: λ = 0)
MODE_INTERIOR = 0  #: y = 0 with λ inside its set (sliding, stuck, contact)
MODE_UPPER = 1  #: λ at its upper bound (relay: y > 0 side)


class RunStatus(str, enum.Enum):
    """How a simulation ended: one enum for every method (a ``str``, so ``status == "success"`` works).

    Decided where it happens (the step loop, the event runner, the integrator),
    never parsed back from a message; :attr:`SimulationResult.message` says
    where and why.
    """

    SUCCESS = "success"  #: reached t1
    STEP_FAILED = "step_failed"  #: a step's one-step problem has no solution, or its residual exceeds tol
    NEWTON_FAILED = "newton_failed"  #: Newton did not converge, or its matrix was singular
    NONFINITE = "nonfinite"  #: the state, the multiplier or a model function became NaN/inf
    MODEL_ERROR = "model_error"  #: a model function raised or returned the wrong shape
    ZENO = "zeno"  #: events accumulate (event-driven)
    DEGENERATE = "degenerate"  #: both fields tangent to the surface (event-driven)
    REPELLING = "repelling"  #: a repelling switching surface: the Filippov solution is not unique (event-driven)
    INTEGRATION_FAILED = "integration_failed"  #: the smooth integrator failed (event-driven, regularized)
    TERMINATED = "terminated"  #: a terminal user event stopped the run (a success; the message names the event)
    TIME_LIMIT = "time_limit"  #: the wall-clock limit (``time_limit=``) was reached; the result is the partial run
    MAX_STEPS = "max_steps"  #: the step cap (``max_steps=``) was reached before t1; the result is the partial run

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Event:
    """A switching event found by the event-driven reference."""

    t: float
    x: np.ndarray
    kind: str  #: "crossing", "sliding_onset", "sliding_exit", "stick", "slip", ...
    component: int = 0


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of a differential inclusion.

    Attributes
    ----------
    t : (N,) saved times
    x : (N, n) states
    lam : (N, m) multipliers (``λ_k`` is the one of the step that ended at ``t_k``; at ``t_0``, where no step
        has been taken, ``lam[0]`` and ``mode[0]`` repeat those of the next saved step)
    y : (N, m) outputs ``y = g(t, x) + D λ``
    mode : (N, m) int8, :data:`MODE_LOWER` / :data:`MODE_INTERIOR` / :data:`MODE_UPPER`
    residual : (N,) natural residual of each saved step's one-step problem
    iterations : (N,) backend iterations (pivots, sweeps, ...)
    newton_iterations : (N,) Newton iterations of each step (1 for linear systems)
    ambiguous : (N,) bool, the step's problem had several solutions and the mode policy chose
    success : bool
    status : RunStatus  (a str: "success", "step_failed", "newton_failed", "nonfinite", "zeno", ...)
    message : str
    method : str
    backend : str  (the backend that solved the steps; for ``auto``, the one picked)
    n_steps : int  (steps taken, saved or not)
    wall_time : float (seconds)
    events : tuple of Event (switching events found by the event-driven method)
    t_events : tuple of (k_i,) arrays, the times of each user event function (``events=``), as solve_ivp
    x_events : tuple of (k_i, n) arrays, the states there
    meta : dict, what is needed to rerun it (method, options, problem and parameters, x0, t_span, version, names),
        in plain JSON types; filled by :func:`~nonsmooth.simulate` (see :func:`nonsmooth.methods.run_metadata`)
    extras : dict (method-specific: compile time, dense output, ...)

    Notes
    -----
    :meth:`sol` evaluates the method's continuous extension. A method provides it as
    ``extras["dense"]``: a callable ``dense(t)`` taking a 1-D float array of times in
    ``[dense.t_min, dense.t_max]`` (two attributes it must have) and returning the
    ``(len(t), n)`` states there, time-first. The event-driven method stores its arcs'
    dense output (:class:`~nonsmooth.methods.event.EventSolution`), the regularized one
    scipy's ``OdeSolution`` (wrapped time-first). Without ``extras["dense"]`` — the
    time-stepping, and any result read back by :func:`load` (callables are not saved) —
    :meth:`sol` interpolates the saved states ``(t, x)`` linearly: with every step saved
    that *is* the scheme's interpolant (the θ-method's continuous extension); with
    ``save_every > 1`` or ``t_eval`` it interpolates between the saved points only.
    """

    t: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    y: np.ndarray
    mode: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    newton_iterations: np.ndarray
    ambiguous: np.ndarray
    success: bool
    status: str
    message: str
    method: str
    backend: str
    n_steps: int
    wall_time: float
    events: tuple = ()
    extras: dict[str, Any] = field(default_factory=dict)
    t_events: tuple = ()
    x_events: tuple = ()
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def max_residual(self) -> float:
        r = self.residual[np.isfinite(self.residual)]
        return float(r.max()) if r.size else float("nan")

    def _loop_line(self) -> list[str]:
        loop = self.extras.get("loop")
        if loop == "compiled":
            return ["loop        compiled (numba; compiled=False runs the numpy loop with any backend)"]
        if loop == "numpy":
            reason = self.extras.get("loop_reason", "")
            return [f"loop        numpy ({reason})" if reason else "loop        numpy"]
        return []

    # -- continuous extension --------------------------------------------------------
    def time_span(self) -> tuple[float, float]:
        """``(t_start, t_end)`` on which :meth:`sol` is defined (the run's start to where it stopped)."""
        dense = self.extras.get("dense")
        if dense is not None:
            return float(dense.t_min), float(dense.t_max)
        if self.t.size == 0:
            raise ProblemError("this result has no saved states (the run failed before its first output time)")
        return float(self.t[0]), float(self.t[-1])

    def sol(self, t) -> np.ndarray:
        """The state at ``t`` on the method's continuous extension (see the class docstring).

        Parameters
        ----------
        t : float or (k,) array_like
            Times in :meth:`time_span`.

        Returns
        -------
        ``(n,)`` for a scalar ``t``, ``(k, n)`` for ``k`` times (time-first, like ``x``).
        Right-continuous where the saved grid repeats a time (an event, where λ and the mode jump).
        """
        try:
            tt = np.array(t, dtype=float)
        except (TypeError, ValueError):
            raise ProblemError(f"sol(t): t must be a number or a 1-D array of numbers, got {t!r}") from None
        if tt.ndim > 1:
            raise ProblemError(f"sol(t): t must be a number or a 1-D array, got an array with shape {tt.shape}")
        flat = tt.reshape(-1)
        lo, hi = self.time_span()
        bad = flat[~((flat >= lo) & (flat <= hi))]  # NaN is bad too
        if bad.size:
            raise ProblemError(f"sol(t): t = {float(bad[0])!r} is outside the result's time span [{lo!r}, {hi!r}]"
                               + (f" ({bad.size} of the {flat.size} times are)" if flat.size > 1 else ""))
        dense = self.extras.get("dense")
        out = (np.asarray(dense(flat), dtype=float).reshape(flat.size, -1) if dense is not None
               else _linear(self.t, self.x, flat))
        return out[0] if tt.ndim == 0 else out

    # -- saving ----------------------------------------------------------------------
    def state_names(self) -> list[str]:
        """The states' names: ``meta["state_names"]`` when it fits, else ``x1 … xn``."""
        return _names(self.meta.get("state_names"), self.x.shape[1], "x")

    def output_names(self) -> list[str]:
        """The outputs' names (the components of ``y`` and ``λ``): ``meta["output_names"]``, else ``y1 … ym``."""
        return _names(self.meta.get("output_names"), self.lam.shape[1], "y")

    def save(self, path) -> str:
        """Write the result to ``path`` (``.npz`` or ``.csv``); :func:`load` reads it back exactly.

        ``.npz``: every array (``t``, ``x``, ``lam``, ``y``, ``mode``, the per-step
        statistics, ``t_events_i`` / ``x_events_i`` per event function, the switching
        events) with its dtype, and a JSON header (``header``) holding ``status``,
        ``message``, ``success``, ``method``, ``backend``, ``n_steps``, ``wall_time``,
        ``meta`` and the JSON-representable ``extras``.

        ``.csv``: one row per saved time, the columns ``t``, the states by name,
        ``lam[o]``, ``y[o]``, ``mode[o]`` per output ``o``, ``residual``, ``iterations``,
        ``newton_iterations``, ``ambiguous``; floats written with 17 significant digits
        (exact). The rest (the same header, the user events) is one last line
        ``# nonsmooth {json}``, skipped by ``np.loadtxt``/``pandas.read_csv(comment="#")``.

        Missing directories are created; returns the path written.
        """
        return _write(self, path)

    def to_xarray(self):
        """The trajectory as an :class:`xarray.Dataset` (needs xarray: ``pip install nonsmooth[io]``).

        Coordinates ``t`` (time), ``state`` (the states' names) and ``output`` (the
        outputs' names); variables ``x`` (t, state), ``lam``, ``y``, ``mode``
        (t, output) and ``residual``, ``iterations``, ``newton_iterations``,
        ``ambiguous`` (t). ``attrs`` hold ``method``, ``backend``, ``status``, ``message``,
        ``success`` (0/1) and ``meta`` as a JSON string (so ``to_netcdf`` works); the
        user events (ragged) stay on the result.
        """
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("SimulationResult.to_xarray() needs xarray, which is not installed: "
                              "pip install nonsmooth[io]") from None
        per_t = {k: ("t", getattr(self, k)) for k in ("residual", "iterations", "newton_iterations", "ambiguous")}
        data = {"x": (("t", "state"), self.x), "lam": (("t", "output"), self.lam),
                "y": (("t", "output"), self.y), "mode": (("t", "output"), self.mode), **per_t}
        attrs = {"method": self.method, "backend": self.backend, "status": str(self.status), "message": self.message,
                 "success": int(bool(self.success)), "meta": json.dumps(_plain(self.meta, strict=False))}
        ds = xr.Dataset(data, coords={"t": self.t, "state": self.state_names(), "output": self.output_names()},
                        attrs=attrs)
        ds["t"].attrs["long_name"] = "time"
        return ds

    def summary(self) -> str:
        """A few lines for humans (used by the command line)."""
        lines = [
            f"method      {self.method}  (backend {self.backend})",
            f"status      {self.status}{': ' + self.message if self.message else ''}",
            f"steps       {self.n_steps}  (saved {self.t.size})",
            *self._loop_line(),
            f"max residual {self.max_residual:.2e}",
            f"wall time   {self.wall_time:.3f} s"
            + (f"  (of which {self.extras['compile_time']:.3f} s numba compile / cache load)"
               if self.extras.get("compile_time") else ""),
            f"final t     {self.t[-1]:.6g}",
            f"final x     {np.array2string(self.x[-1], precision=6)}",
        ]
        if self.t_events:
            names = self.meta.get("events") or [f"events[{i}]" for i in range(len(self.t_events))]
            lines.append("user events " + ", ".join(f"{len(te)} × {name}" for te, name in zip(self.t_events, names)))
        if self.extras.get("expectation"):
            lines.append(f"WARNING     {self.extras['expectation']}")
        return "\n".join(lines)




def _linear(t: np.ndarray, x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Right-continuous linear interpolation of ``x`` (time-first) at ``times`` (exact at the nodes)."""
    if t.size == 1:
        return np.repeat(x[:1], times.size, axis=0)
    j = np.clip(np.searchsorted(t, times, side="right"), 1, t.size - 1)
    i = j - 1
    span = t[j] - t[i]
    w = np.where(span > 0, (times - t[i]) / np.where(span > 0, span, 1.0), 1.0)[:, None]
    return (1.0 - w) * x[i] + w * x[j]


def _names(given, size: int, prefix: str) -> list[str]:
    if given is not None and len(given) == size:
        return [str(v) for v in given]
    return [f"{prefix}{i + 1}" for i in range(size)]


# -- files ---------------------------------------------------------------------------

#: What the header of a saved result says it is (checked by :func:`load`).
FORMAT = "nonsmooth.SimulationResult"
FORMAT_VERSION = 1

#: Arrays with one entry (or row) per saved time, in the order of the CSV columns after ``t``.
_ROW_FIELDS = ("t", "x", "lam", "y", "mode", "residual", "iterations", "newton_iterations", "ambiguous")


class _NotPlain(Exception):
    pass


def _plain(value, *, strict: bool = True):
    """``value`` in JSON types (numpy scalars and arrays to numbers and lists, tuples to lists, enums to values).

    A value with no JSON form raises :class:`_NotPlain` when ``strict``, else becomes its ``repr``.
    """
    if isinstance(value, enum.Enum):
        value = value.value
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)):
        return value if type(value) in (int, float) else (int(value) if isinstance(value, int) else float(value))
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v, strict=strict) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {k: _plain(v, strict=strict) for k, v in value.items()}
    if strict:
        raise _NotPlain(type(value).__name__)
    return repr(value)


def _plain_extras(extras: dict) -> dict:
    """The entries of ``extras`` that have a JSON form (the dense output, arcs and other objects do not)."""
    out = {}
    for key, value in extras.items():
        try:
            out[key] = _plain(value)
        except _NotPlain:
            continue
    return out


def _header(res) -> dict:
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "success": bool(res.success), "status": str(res.status), "message": str(res.message),
        "method": str(res.method), "backend": str(res.backend), "n_steps": int(res.n_steps),
        "wall_time": float(res.wall_time), "n_event_functions": len(res.t_events),
        "n": int(res.x.shape[1]), "m": int(res.lam.shape[1]),
        "dtypes": {k: np.asarray(getattr(res, k)).dtype.str for k in _ROW_FIELDS},
        "meta": _plain(res.meta, strict=False), "extras": _plain_extras(res.extras),
    }


def _check_path(path) -> tuple[str, str]:
    try:
        path = os.fspath(path)
    except TypeError:
        raise ProblemError(f"path must be a str or os.PathLike, got {type(path).__name__}") from None
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".npz", ".csv"):
        raise ProblemError(f"the output path must end in .npz or .csv, got {path!r}")
    return path, suffix


def _write(res, path) -> str:
    path, suffix = _check_path(path)
    directory = os.path.dirname(path)
    if directory:
        os.makedirs(directory, exist_ok=True)
    header = _header(res)
    if suffix == ".npz":
        arrays = {k: np.asarray(getattr(res, k)) for k in _ROW_FIELDS}
        for i, (te, xe) in enumerate(zip(res.t_events, res.x_events)):
            arrays[f"t_events_{i}"] = np.asarray(te, dtype=float)
            arrays[f"x_events_{i}"] = np.asarray(xe, dtype=float).reshape(len(te), res.x.shape[1])
        ev = res.events
        arrays["events_t"] = np.array([e.t for e in ev], dtype=float)
        arrays["events_x"] = np.array([e.x for e in ev], dtype=float).reshape(len(ev), res.x.shape[1])
        arrays["events_kind"] = np.array([e.kind for e in ev], dtype=str) if ev else np.zeros(0, dtype="<U1")
        arrays["events_component"] = np.array([e.component for e in ev], dtype=np.int64)
        # the plain fields also as their own entries (np.load(path)["status"] reads without JSON)
        for k in ("status", "method", "backend", "message"):
            arrays[k] = np.array(header[k])
        arrays["header"] = np.array(json.dumps(header))
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path
    columns = (["t", *res.state_names()] + [f"{q}[{o}]" for q in ("lam", "y", "mode") for o in res.output_names()]
               + ["residual", "iterations", "newton_iterations", "ambiguous"])
    dup = sorted({c for c in columns if columns.count(c) > 1 or "," in c or "\n" in c})
    if dup:
        raise ProblemError(f"the CSV columns {', '.join(map(repr, dup))} are repeated or contain a comma or newline: "
                           "give the states and outputs distinct plain names (meta['state_names'], "
                           "meta['output_names'])")
    N = res.t.size
    data = np.column_stack([np.asarray(getattr(res, k), dtype=float).reshape(N, -1) for k in _ROW_FIELDS])
    header["columns"] = columns
    header["t_events"] = [_plain(np.asarray(te, dtype=float)) for te in res.t_events]
    header["x_events"] = [_plain(np.asarray(xe, dtype=float)) for xe in res.x_events]
    header["events"] = [{"t": float(e.t), "x": _plain(np.asarray(e.x, dtype=float)), "kind": e.kind,
                         "component": int(e.component)} for e in res.events]
    with open(path, "w", encoding="utf-8", newline="") as fh:
        np.savetxt(fh, data, delimiter=",", header=",".join(columns), comments="", fmt="%.17g")
        fh.write("# nonsmooth " + json.dumps(header) + "\n")
    return path


def write_result(res, path: str) -> str:
    """Write a SimulationResult to ``.npz`` or ``.csv``: :meth:`SimulationResult.save` (the one writer)."""
    return res.save(path)


def load(path) -> SimulationResult:
    """Read a result written by :meth:`SimulationResult.save` (``.npz`` or ``.csv``), every array exactly.

    The loaded result has the saved ``meta`` and the JSON-representable ``extras``;
    objects such as the event method's dense output are not saved, so its
    :meth:`~SimulationResult.sol` interpolates the saved states linearly.
    """
    path, suffix = _check_path(path)
    if not os.path.isfile(path):
        raise ProblemError(f"load: no such file {path!r}")
    return _load_npz(path) if suffix == ".npz" else _load_csv(path)


def _not_ours(path: str, why: str) -> ProblemError:
    return ProblemError(f"load: {path!r} is not a result written by SimulationResult.save ({why})")


def _checked_header(path: str, text: str) -> dict:
    try:
        header = json.loads(text)
    except ValueError as exc:
        raise _not_ours(path, f"its header is not JSON: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise _not_ours(path, "its header does not name the format")
    if header.get("format_version", 0) > FORMAT_VERSION:
        raise ProblemError(f"load: {path!r} was written by a newer nonsmooth (format version "
                           f"{header['format_version']}, this one reads {FORMAT_VERSION}); upgrade nonsmooth")
    return header


def _build(header: dict, rows: dict, t_events, x_events, events) -> SimulationResult:
    status = header["status"]
    status = RunStatus(status) if status in RunStatus._value2member_map_ else status
    return SimulationResult(
        **rows, success=bool(header["success"]), status=status, message=header["message"],
        method=header["method"], backend=header["backend"], n_steps=int(header["n_steps"]),
        wall_time=float(header["wall_time"]), events=tuple(events), extras=dict(header.get("extras", {})),
        t_events=tuple(t_events), x_events=tuple(x_events), meta=dict(header.get("meta", {})),
    )


def _load_npz(path: str) -> SimulationResult:
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise _not_ours(path, f"numpy cannot read it: {exc}") from None
    with data:
        if "header" not in data.files:
            raise _not_ours(path, "it has no 'header' entry")
        header = _checked_header(path, str(data["header"]))
        rows = {k: data[k] for k in _ROW_FIELDS}
        k = int(header["n_event_functions"])
        t_events = [data[f"t_events_{i}"] for i in range(k)]
        x_events = [data[f"x_events_{i}"] for i in range(k)]
        events = [Event(float(t), x, str(kind), int(c)) for t, x, kind, c in
                  zip(data["events_t"], data["events_x"], data["events_kind"], data["events_component"])]
    return _build(header, rows, t_events, x_events, events)


def _load_csv(path: str) -> SimulationResult:
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    tagged = [ln for ln in lines if ln.startswith("# nonsmooth ")]
    if not lines or not tagged:
        raise _not_ours(path, "it has no '# nonsmooth {...}' line")
    header = _checked_header(path, tagged[-1][len("# nonsmooth "):])
    n, m, dtypes = int(header["n"]), int(header["m"]), header["dtypes"]
    rows_text = [ln for ln in lines[1:] if ln and not ln.startswith("#")]
    width = 1 + n + 3 * m + 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # loadtxt warns on a file with no rows
        table = np.loadtxt(rows_text, delimiter=",", ndmin=2) if rows_text else np.zeros((0, width))
    if table.shape[1] != width:
        raise _not_ours(path, f"it has {table.shape[1]} columns, its header says {width}")
    widths = {"t": 1, "x": n, "lam": m, "y": m, "mode": m, "residual": 1, "iterations": 1,
              "newton_iterations": 1, "ambiguous": 1}
    rows, col = {}, 0
    for k in _ROW_FIELDS:
        block = table[:, col:col + widths[k]]
        col += widths[k]
        if k in ("t", "residual", "iterations", "newton_iterations", "ambiguous"):
            block = block[:, 0]
        rows[k] = block.astype(np.dtype(dtypes[k]))
    t_events = [np.asarray(te, dtype=float) for te in header["t_events"]]
    x_events = [np.asarray(xe, dtype=float).reshape(len(te), n) for te, xe in zip(t_events, header["x_events"])]
    events = [Event(float(e["t"]), np.asarray(e["x"], dtype=float), e["kind"], int(e["component"]))
              for e in header["events"]]
    return _build(header, rows, t_events, x_events, events)
