"""Backend comparison: one problem, every backend, one table.

:func:`compare_backends` runs the time-stepping of one problem once per one-step
backend (same ``h``, same ``θ``, same grid) and tabulates, per backend, the
time per step, the mean backend iterations per step, the largest natural
residual of any step, the deviation from the best run (the successful run with
the smallest residual: how far the backend's own tolerance moves the trajectory)
and, when the event-driven reference can solve the problem, the error at ``t1``
against that reference (mostly the discretization error, shared by all
backends). Backends that are not installed or that reject the step problems
appear as rows with that status, never silently dropped.

This is what ``nonsmooth compare NAME`` and ``make demo`` print.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .errors import BackendNotAvailable, BackendRejected, NonsmoothError, ProblemError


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
    mean_iterations : float
    max_residual : float
    deviation : float
        ``max_k ‖x_k − x_k^best‖∞`` over the grid (NaN if not comparable).
    error : float
        ``‖x(t1) − x_ref(t1)‖∞`` against the event-driven reference (NaN without one).
    message : str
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

    COLUMNS = ("backend", "status", "µs/step", "iter/step", "max residual", "dev. vs best", "err vs ref")

    def rows(self) -> list[list[str]]:
        """Table cells as strings (one list per backend)."""

        def num(v, fmt):
            return "—" if v is None or not np.isfinite(v) else format(v, fmt)

        out = []
        for r in self.runs:
            name = r.backend if not r.picked or r.picked == r.backend else f"{r.backend} ({r.picked})"
            out.append([name, r.status, num(r.time_per_step * 1e6, ".2f"), num(r.mean_iterations, ".1f"),
                        num(r.max_residual, ".1e"), num(r.deviation, ".1e"), num(r.error, ".1e")])
        return out

    def header(self) -> str:
        t0, t1 = self.t_span
        note = self.extras.get("reference_note", "")
        ref = self.reference or ("none" + (f" {note}" if note.startswith("(") else f" ({note})" if note else ""))
        return (f"{self.problem}: time-stepping θ = {self.theta:g}, h = {self.h:g}, t in [{t0:g}, {t1:g}], "
                f"{self.steps} steps; best run: {self.best or 'none'}; reference: {ref}")

    def table(self) -> str:
        """Aligned plain-text table with a one-line header."""
        rows = [list(self.COLUMNS), *self.rows()]
        widths = [max(len(r[i]) for r in rows) for i in range(len(self.COLUMNS))]
        lines = [self.header(), ""]
        for j, r in enumerate(rows):
            lines.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
            if j == 0:
                lines.append("  ".join("-" * w for w in widths))
        notes = [f"  {r.backend}: {r.message}" for r in self.runs if r.message and not r.ok]
        if notes:
            lines += ["", "notes:", *notes]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """The table in Markdown (for docs and ``out/``)."""
        lines = [self.header(), "", "| " + " | ".join(self.COLUMNS) + " |",
                 "|" + "|".join(["---"] * 2 + ["---:"] * (len(self.COLUMNS) - 2)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows()]
        notes = [f"- `{r.backend}`: {r.message}" for r in self.runs if r.message and not r.ok]
        if notes:
            lines += ["", *notes]
        return "\n".join(lines) + "\n"

    def to_csv(self, header: bool = True) -> str:
        """Machine-readable rows (SI units, full precision), one per backend, the problem first."""
        keys = ("backend", "status", "picked", "steps", "wall_time", "time_per_step", "mean_iterations",
                "max_residual", "deviation", "error")
        lines = [",".join(("problem", "h") + keys)] if header else []
        for r in self.runs:
            lines.append(",".join([self.problem, repr(self.h)] + [str(getattr(r, k)) for k in keys]))
        return "\n".join(lines) + "\n"


def default_backends() -> list[str]:
    """``auto`` followed by every registered backend, installed or not."""
    from . import backends

    return ["auto", *backends.all_names()]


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


def compare_backends(problem, *, h: float, t_end: float | None = None, theta: float = 1.0,
                     backends: Sequence[str] | None = None, params: dict | None = None, reference: bool = True,
                     rtol: float = 1e-10, atol: float = 1e-12, warmup: bool = True,
                     progress: Callable[[int, int, str], None] | None = None, **options) -> Comparison:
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
        ``not installed`` row).
    reference : bool
        Also run the event-driven reference (``rtol``, ``atol``) and report the
        error at ``t1`` of each run.
    warmup : bool
        Run each backend once on a few steps first, so that one-off costs (imports,
        JIT compilation) are not counted in the time per step.
    progress : callable ``(i, n, backend)``, optional
        Called before each run.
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
    from ._validate import check_t_span
    from .methods import simulate

    prob = _problem(problem, params)
    t0, t1 = prob.t_span
    if t_end is not None:
        t1 = float(t_end)
    t0, t1 = check_t_span((t0, t1))
    options.setdefault("throw", False)  # a failing backend is a row with its status, not an exception
    names = list(backends) if backends is not None else default_backends()
    installed = set(registry.available()) | {"auto"}
    raw: list[tuple[str, Any]] = []
    for i, name in enumerate(names):
        if progress is not None:
            progress(i, len(names), name)
        if name not in installed:
            try:
                registry.get_backend(name)  # raises with the install hint (or ProblemError if unknown)
                msg = "not installed"
            except (BackendNotAvailable, ImportError) as exc:
                msg = str(exc)
            raw.append((name, BackendRun(name, "not installed", message=msg)))
            continue
        try:
            if warmup:
                simulate(prob.system, prob.x0, (t0, min(t1, t0 + 20 * h)), h=h, theta=theta, backend=name, **options)
            res = simulate(prob.system, prob.x0, (t0, t1), h=h, theta=theta, backend=name, **options)
        except BackendRejected as exc:
            raw.append((name, BackendRun(name, "rejected", message=str(exc))))
            continue
        except BackendNotAvailable as exc:
            raw.append((name, BackendRun(name, "not installed", message=str(exc))))
            continue
        except TypeError as exc:  # an engine option the caller passed is unknown
            raise ProblemError(str(exc)) from None
        except ProblemError:
            raise
        except Exception as exc:  # one backend's crash is that backend's row, not the end of the table
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raw.append((name, BackendRun(name, "error", message=f"{type(exc).__name__}: {text}")))
            continue
        raw.append((name, res))

    results = {name: r for name, r in raw if not isinstance(r, BackendRun)}
    ok = {name: r for name, r in results.items() if r.success}
    best = min(ok, key=lambda n: (ok[n].max_residual, n != "auto")) if ok else ""
    x_best = ok[best].x if best else None
    x_ref, ref_text, extras = None, "", {"measured": time.strftime("%Y-%m-%d")}
    if reference:
        x_ref, ref_text = _reference(prob, (t0, t1), rtol, atol)
        if x_ref is None:
            extras["reference_note"], ref_text = ref_text or "no event-driven method installed", ""
    runs = []
    steps = 0
    for name, r in raw:
        if isinstance(r, BackendRun):
            runs.append(r)
            continue
        steps = max(steps, r.n_steps)
        dev = float(np.max(np.abs(r.x - x_best))) if x_best is not None and r.x.shape == x_best.shape else math.nan
        err = float(np.max(np.abs(r.x[-1] - x_ref))) if x_ref is not None and r.success else math.nan
        it = r.iterations[np.isfinite(r.iterations)] if r.iterations.size else r.iterations
        runs.append(BackendRun(
            backend=name, status=r.status, picked=r.backend, steps=r.n_steps, wall_time=r.wall_time,
            time_per_step=r.wall_time / max(r.n_steps, 1), mean_iterations=float(np.mean(it)) if it.size else math.nan,
            max_residual=r.max_residual, deviation=dev, error=err, message=r.message,
        ))
    return Comparison(problem=prob.name, h=float(h), t_span=(t0, t1), theta=float(theta), steps=steps,
                      runs=tuple(runs), best=best, reference=ref_text, extras=extras)


__all__ = ["BackendRun", "Comparison", "compare_backends", "default_backends"]
