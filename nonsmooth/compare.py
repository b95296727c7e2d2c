"""Backend comparison: one problem, every backend, one table.

:func:`compare_backends` runs the time-stepping of one problem once per one-step
backend (same ``h``, same ``θ``, same grid), every backend in the same numpy
loop, and tabulates, per backend, the time per step (the whole step), the
backend's own solve time per step (the one-step solves alone: the column that
compares backends like with like), the mean backend iterations per step, the
largest natural residual of any step, the deviation from the best run (the
successful run with the smallest residual: how far the backend's own tolerance
moves the trajectory) and, when the event-driven reference can solve the
problem, the error at ``t1`` against that reference (mostly the discretization
error, shared by all backends). Backends that are not installed or that reject
the step problems appear as rows with that status, never silently dropped.

The compiled loop (numba, its own built-in one-step solve; what ``backend="auto"``
runs by default) is timed once more and reported on a separate row,
``compiled loop``: its time per step is a whole compiled step, not comparable
with a backend's solve time in the numpy loop.

Every backend runs with a time limit per one-step solve (``solve_time_limit``,
default :data:`SOLVE_TIME_LIMIT`): native solvers that cannot stop themselves run
in a worker process killed at the limit (:mod:`nonsmooth.backends._isolated`), so a
solver that hangs on one step (HiGHS on a badly scaled box QP) ends its row with a
``step_failed`` status naming the limit, and the table is still printed.

Native solvers may print banners on the process's standard output (HiGHS
does); while the backends run, file descriptor 1 is pointed at standard error
(:func:`native_output_to_stderr`), so a table written to stdout stays clean.

This is what ``nonsmooth compare NAME`` and ``make demo`` print.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import textwrap
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .errors import BackendNotAvailable, BackendRejected, NonsmoothError, ProblemError

#: Default seconds allowed per one-step solve in a comparison.
SOLVE_TIME_LIMIT = 10.0


@dataclass(frozen=True)
class BackendRun:
    """One row of a comparison.

    Attributes
    ----------
    backend : str
        The name asked for (``auto`` rows say what was picked in ``picked``).
    status : str
        The simulation's status, or ``"not installed"``, ``"rejected"``, ``"error"``.
    picked : str
        The backend that actually solved the steps.
    steps : int
    wall_time : float (s)
    time_per_step : float (s), NaN if not run
        The whole step (forming the step problem, solving it, the update).
    mean_iterations : float
    max_residual : float
    deviation : float
        ``max_k ‖x_k − x_k^best‖∞`` over the grid (NaN if not comparable).
    error : float
        ``‖x(t1) − x_ref(t1)‖∞`` against the event-driven reference (NaN without one).
    message : str
    loop : str
        ``"numpy"`` (every backend's row) or ``"compiled"`` (the ``compiled loop`` row).
    solve_time_per_step : float (s)
        Time spent in the backend's one-step solves per step (numpy loop; NaN for the
        compiled loop, whose solve is inlined in the step).
    """

    backend: str
    status: str
    picked: str = ""
    steps: int = 0
    wall_time: float = math.nan
    time_per_step: float = math.nan
    mean_iterations: float = math.nan
    max_residual: float = math.nan
    deviation: float = math.nan
    error: float = math.nan
    message: str = ""
    loop: str = ""
    solve_time_per_step: float = math.nan

    @property
    def ok(self) -> bool:
        return self.status == "success"


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare_backends`: the rows and how they were made."""

    problem: str
    h: float
    t_span: tuple[float, float]
    theta: float
    steps: int
    runs: tuple[BackendRun, ...]
    best: str = ""
    reference: str = ""
    extras: dict[str, Any] = field(default_factory=dict)

    COLUMNS = ("backend", "status", "solve µs/step", "step µs/step", "iter/step", "max residual", "dev. vs best",
               "err vs ref")

    def rows(self) -> list[list[str]]:
        """Table cells as strings (one list per backend)."""

        def num(v, fmt):
            return "—" if v is None or not np.isfinite(v) else format(v, fmt)

        out = []
        for r in self.runs:
            out.append([run_label(r), r.status, num(r.solve_time_per_step * 1e6, ".2f"),
                        num(r.time_per_step * 1e6, ".2f"), num(r.mean_iterations, ".1f"), num(r.max_residual, ".1e"),
                        num(r.deviation, ".1e"), num(r.error, ".1e")])
        return out

    def header(self) -> str:
        t0, t1 = self.t_span
        note = self.extras.get("reference_note", "")
        ref = self.reference or ("none" + (f" {note}" if note.startswith("(") else f" ({note})" if note else ""))
        return (f"{self.problem}: time-stepping θ = {self.theta:g}, h = {self.h:g}, t in [{t0:g}, {t1:g}], "
                f"{self.steps} steps; best run: {self.best or 'none'}; reference: {ref}")

    def legend(self) -> str:
        """What the time columns measure (printed under the table)."""
        text = ("solve µs/step: the backend's one-step solves per step, every backend in the same numpy loop "
                "(compare these); step µs/step: the whole step.")
        if any(r.loop == "compiled" for r in self.runs):
            text += (" 'compiled loop': the numba loop with its built-in solve (backend='auto', the default), "
                     "a whole compiled step; not comparable with the solve times.")
        elif self.extras.get("compiled_note"):
            text += f" No compiled-loop row: {self.extras['compiled_note']}."
        return text

    def table(self) -> str:
        """Aligned plain-text table with a one-line header."""
        rows = [list(self.COLUMNS), *self.rows()]
        widths = [max(len(r[i]) for r in rows) for i in range(len(self.COLUMNS))]
        lines = [self.header(), ""]
        for j, r in enumerate(rows):
            lines.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
            if j == 0:
                lines.append("  ".join("-" * w for w in widths))
        lines += ["", *textwrap.wrap(self.legend(), 110)]
        notes = [f"  {r.backend}: {r.message}" for r in self.runs if r.message and not r.ok]
        if notes:
            lines += ["", "notes:", *notes]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """The table in Markdown (for docs and ``out/``)."""
        lines = [self.header(), "", "| " + " | ".join(self.COLUMNS) + " |",
                 "|" + "|".join(["---"] * 2 + ["---:"] * (len(self.COLUMNS) - 2)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows()]
        lines += ["", self.legend()]
        notes = [f"- `{r.backend}`: {r.message}" for r in self.runs if r.message and not r.ok]
        if notes:
            lines += ["", *notes]
        return "\n".join(lines) + "\n"

    def to_csv(self, header: bool = True) -> str:
        """Machine-readable rows (SI units, full precision), one per backend, the problem first."""
        keys = ("backend", "status", "picked", "steps", "wall_time", "time_per_step", "mean_iterations",
                "max_residual", "deviation", "error", "loop", "solve_time_per_step")
        lines = [",".join(("problem", "h") + keys)] if header else []
        for r in self.runs:
            lines.append(",".join([self.problem, repr(self.h)] + [str(getattr(r, k)) for k in keys]))
        return "\n".join(lines) + "\n"


def run_label(run: BackendRun) -> str:
    """How a row is named in tables and charts: ``auto (closed_form)``, ``compiled loop (closed_form)``."""
    picked = run.picked.replace(" (compiled)", "")
    if run.loop == "compiled":
        return f"{run.backend} ({picked})" if picked else run.backend
    return run.backend if not picked or picked == run.backend else f"{run.backend} ({picked})"


def default_backends() -> list[str]:
    """``auto`` followed by every registered backend, installed or not."""
    from . import backends

    return ["auto", *backends.all_names()]


@contextlib.contextmanager
def native_output_to_stderr():
    """Point file descriptor 1 at standard error for the duration of the block, then restore it.

    Native libraries write to the process's file descriptor 1 directly (HiGHS prints its
    banner there), past ``sys.stdout``; this keeps such output off standard output, so a
    table printed to stdout (``nonsmooth compare NAME > table.md``) holds only the table.
    Python's and C's buffered output are flushed on both sides of the switch, so nothing
    written inside the block reaches stdout after it. Without real file descriptors (an
    embedded interpreter, a captured ``sys.stdout`` without a ``fileno``) nothing is done.
    """
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        os.dup2(2, 1)
    except OSError:
        os.close(saved)
        yield
        return
    try:
        yield
    finally:
        _flush_c_stdio()
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        os.dup2(saved, 1)
        os.close(saved)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: C's buffered stdout (a pipe or a file is block-buffered) is written now, not at exit."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to call (e.g. some Windows builds)
        pass


class _SolveTimer:
    """Sums the solve time of every one-step result a backend instance returns.

    It wraps the instance's ``prepare`` (the prepared problem's ``solve``) and ``solve``,
    the two ways the numpy loop calls a backend, so the sum is the backend's own work
    (:attr:`~nonsmooth.OneStepResult.solve_time`), without forming the step problem, the
    mode policy or the state update.
    """

    def __init__(self, backend) -> None:
        self.total = 0.0
        self.calls = 0
        prepare, solve = backend.prepare, backend.solve

        def timed_prepare(*args, **kwargs):
            prepared = prepare(*args, **kwargs)
            inner = prepared.solve

            def timed_solve(*a, **kw):
                return self._add(inner(*a, **kw))

            prepared.solve = timed_solve
            return prepared

        backend.prepare = timed_prepare
        backend.solve = lambda *a, **kw: self._add(solve(*a, **kw))
        self.backend = backend

    def _add(self, result):
        self.total += float(getattr(result, "solve_time", 0.0) or 0.0)
        self.calls += 1
        return result

    def reset(self) -> None:
        self.total, self.calls = 0.0, 0


def _problem(problem, params):
    from .registry import Problem, get_problem

    if isinstance(problem, Problem):
        if params:
            raise ProblemError("params can only be given with a problem name")
        return problem
    return get_problem(problem, **(params or {}))


def _reference(problem, t_span, rtol, atol):
    """(x(t1) of the event-driven reference, description) or (None, why not)."""
    from .methods import simulate

    try:
        ref = simulate(problem.system, problem.x0, t_span, method="event", rtol=rtol, atol=atol)
    except ImportError:
        return None, ""
    except (NonsmoothError, ValueError, NotImplementedError) as exc:
        return None, f"(event-driven reference unavailable: {exc})"
    if not ref.success:
        return None, f"(event-driven reference failed: {ref.status})"
    return ref.x[-1], f"event-driven, rtol = {rtol:g}, atol = {atol:g}"


def _run(prob, span, h, theta, backend, warmup, options, **extra):
    """One timed run (a warm-up on a few steps first): the result, or a BackendRun row saying why not."""
    from .methods import simulate

    timer = backend if isinstance(backend, _SolveTimer) else None
    target = timer.backend if timer is not None else backend
    name = target if isinstance(target, str) else target.name
    try:
        if warmup:
            simulate(prob.system, prob.x0, (span[0], min(span[1], span[0] + 20 * h)), h=h, theta=theta,
                     backend=target, **extra, **options)
        if timer is not None:
            timer.reset()
        return simulate(prob.system, prob.x0, span, h=h, theta=theta, backend=target, **extra, **options)
    except BackendRejected as exc:
        return BackendRun(name, "rejected", message=str(exc))
    except BackendNotAvailable as exc:
        return BackendRun(name, "not installed", message=str(exc))
    except TypeError as exc:  # an engine option the caller passed is unknown
        raise ProblemError(str(exc)) from None
    except ProblemError:
        raise
    except Exception as exc:  # one backend's crash is that backend's row, not the end of the table
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return BackendRun(name, "error", message=f"{type(exc).__name__}: {text}")


def compare_backends(problem, *, h: float, t_end: float | None = None, theta: float = 1.0,
                     backends: Sequence[str] | None = None, params: dict | None = None, reference: bool = True,
                     rtol: float = 1e-10, atol: float = 1e-12, warmup: bool = True, compiled: bool = True,
                     progress: Callable[[int, int, str], None] | None = None,
                     solve_time_limit: float | None = SOLVE_TIME_LIMIT, **options) -> Comparison:
    """Run ``problem`` with every backend and tabulate cost and accuracy.

    Parameters
    ----------
    problem : str or Problem
        A registered problem name (``params`` override its defaults) or a Problem.
    h : float
        Step size (the same for every backend).
    t_end : float, optional
        End time (the problem's own by default).
    theta : float
        θ of the time-stepping scheme.
    backends : sequence of str, optional
        Default: ``auto`` and every registered backend (uninstalled ones get a
        ``not installed`` row). Each runs in the numpy loop, whose solve time per
        step is measured.
    reference : bool
        Also run the event-driven reference (``rtol``, ``atol``) and report the
        error at ``t1`` of each run.
    warmup : bool
        Run each backend once on a few steps first, so that one-off costs (imports,
        JIT compilation) are not counted in the time per step.
    compiled : bool
        Also time the compiled loop (``backend="auto"``, the default of
        :func:`~nonsmooth.simulate`) when the system has one: the last row,
        ``compiled loop``, with ``loop = "compiled"``.
    progress : callable ``(i, n, backend)``, optional
        Called before each run.
    solve_time_limit : float or None
        Seconds allowed per one-step solve for every backend (its ``time_limit`` option);
        a solve past it fails its run (the row's status says so) instead of hanging the
        table. ``None``: no limit.
    **options
        Passed to :func:`nonsmooth.simulate` (e.g. ``save_every``).

    Returns
    -------
    Comparison

    Raises
    ------
    ProblemError
        Unknown problem, parameter or option.
    """
    from . import backends as registry
    from ._validate import check_t_span, positive

    if solve_time_limit is not None:
        solve_time_limit = positive(solve_time_limit, "solve_time_limit")
    limit = {} if solve_time_limit is None else {"time_limit": solve_time_limit}
    prob = _problem(problem, params)
    t0, t1 = prob.t_span
    if t_end is not None:
        t1 = float(t_end)
    t0, t1 = check_t_span((t0, t1))
    if "compiled" in options or "backend" in options:
        raise ProblemError("compare_backends chooses the loop and the backend of each run itself (every backend in "
                           "the numpy loop, then the compiled loop); do not pass compiled= or backend=")
    options.setdefault("throw", False)  # a failing backend is a row with its status, not an exception
    names = list(backends) if backends is not None else default_backends()
    installed = set(registry.available()) | {"auto"}
    total = len(names) + bool(compiled)
    raw: list[tuple[str, Any, _SolveTimer | None]] = []
    extras: dict[str, Any] = {"measured": time.strftime("%Y-%m-%d")}
    with native_output_to_stderr():
        for i, name in enumerate(names):
            if progress is not None:
                progress(i, total, name)
            if name not in installed:
                try:
                    registry.get_backend(name)  # raises with the install hint (or ProblemError if unknown)
                    msg = "not installed"
                except (BackendNotAvailable, ImportError) as exc:
                    msg = str(exc)
                raw.append((name, BackendRun(name, "not installed", message=msg), None))
                continue
            try:
                timer = _SolveTimer(registry.get_backend(name, **limit))
            except BackendNotAvailable as exc:
                raw.append((name, BackendRun(name, "not installed", message=str(exc)), None))
                continue
            raw.append((name, _run(prob, (t0, t1), h, theta, timer, warmup, options, compiled=False), timer))
        if compiled:
            if progress is not None:
                progress(len(names), total, "compiled loop")
            res = _run(prob, (t0, t1), h, theta, "auto", warmup, options)
            if isinstance(res, BackendRun) or res.extras.get("loop") != "compiled":
                extras["compiled_note"] = ("the system has no compiled loop" if isinstance(res, BackendRun) else
                                           res.extras.get("loop_reason", "the system has no compiled loop"))
            else:
                raw.append(("compiled loop", res, None))
        x_ref, ref_text = None, ""
        if reference:
            x_ref, ref_text = _reference(prob, (t0, t1), rtol, atol)
            if x_ref is None:
                extras["reference_note"], ref_text = ref_text or "no event-driven method installed", ""

    results = {name: r for name, r, _ in raw if not isinstance(r, BackendRun)}
    ok = {name: r for name, r in results.items() if r.success}
    best = min(ok, key=lambda n: (ok[n].max_residual, n != "auto")) if ok else ""
    x_best = ok[best].x if best else None
    runs = []
    steps = 0
    for name, r, timer in raw:
        if isinstance(r, BackendRun):
            runs.append(r)
            continue
        steps = max(steps, r.n_steps)
        dev = float(np.max(np.abs(r.x - x_best))) if x_best is not None and r.x.shape == x_best.shape else math.nan
        err = float(np.max(np.abs(r.x[-1] - x_ref))) if x_ref is not None and r.success else math.nan
        it = r.iterations[np.isfinite(r.iterations)] if r.iterations.size else r.iterations
        per_step = max(r.n_steps, 1)
        runs.append(BackendRun(
            backend=name, status=r.status, picked=r.backend, steps=r.n_steps, wall_time=r.wall_time,
            time_per_step=r.wall_time / per_step, mean_iterations=float(np.mean(it)) if it.size else math.nan,
            max_residual=r.max_residual, deviation=dev, error=err, message=r.message,
            loop=str(r.extras.get("loop", "numpy")),
            solve_time_per_step=timer.total / per_step if timer is not None and timer.calls else math.nan,
        ))
    return Comparison(problem=prob.name, h=float(h), t_span=(t0, t1), theta=float(theta), steps=steps,
                      runs=tuple(runs), best=best, reference=ref_text, extras=extras)


__all__ = ["BackendRun", "Comparison", "compare_backends", "default_backends", "native_output_to_stderr", "run_label"]
