"""Plots of trajectories, laws, solution concepts, backend comparisons and sweeps.

matplotlib is an optional extra (``pip install nonsmooth[plot]``) and is imported
only when one of these functions is called. Every function returns the
:class:`matplotlib.figure.Figure` it drew on and, where one axes suffices, takes
an optional ``ax`` to draw into an existing figure.

The shading of sliding intervals uses the mode codes of
:class:`~nonsmooth.SimulationResult`: a saved step with ``mode == 0``
(:data:`~nonsmooth.results.MODE_INTERIOR`) has ``y = 0`` with ``λ`` inside its set
(sliding, stuck, in contact).

>>> import numpy as np
>>> from nonsmooth.plot import sliding_intervals
>>> sliding_intervals(np.array([0.0, 1, 2, 3, 4]), np.array([1, 0, 0, 1, 0]))
[(1.0, 2.0), (4.0, 4.0)]
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .errors import ProblemError
from .results import MODE_INTERIOR

#: Colour of shaded sliding intervals.
SLIDING_COLOR = "0.85"


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is in the [plot] extra
        raise ImportError("plotting needs matplotlib; install it with: pip install 'nonsmooth[plot]'") from None
    return plt


def _figure_and_ax(ax, *, projection: str | None = None, figsize=(7.0, 4.0)):
    if ax is not None:
        if projection == "3d" and getattr(ax, "name", "") != "3d":
            raise ProblemError("ax must be a 3-D axes (projection='3d') for a 3-D plot")
        return ax.figure, ax
    plt = _pyplot()
    fig = plt.figure(figsize=figsize)
    ax = fig.add_subplot(1, 1, 1, projection=projection) if projection else fig.add_subplot(1, 1, 1)
    return fig, ax


def _components(value, n: int, name: str) -> list[int]:
    comps = list(range(n)) if value is None else [int(c) for c in np.atleast_1d(value)]
    for c in comps:
        if not 0 <= c < n:
            raise ProblemError(f"{name} must be indices in [0, {n - 1}], got {c}")
    return comps


def sliding_intervals(t: np.ndarray, mode: np.ndarray, component: int | None = None) -> list[tuple[float, float]]:
    """Maximal runs of saved times on which ``mode == 0``.

    Parameters
    ----------
    t : (N,) times
    mode : (N,) or (N, m) mode codes
    component : int, optional
        Which column of a 2-D ``mode`` to use; ``None`` means *any* component
        (a run where at least one component slides).

    Returns
    -------
    list of (t_start, t_end)
        Times of the first and last saved step of each run.
    """
    t = np.asarray(t, dtype=float)
    mode = np.asarray(mode)
    if mode.ndim == 1:
        inside = mode == MODE_INTERIOR
    elif component is None:
        inside = np.any(mode == MODE_INTERIOR, axis=1)
    else:
        inside = mode[:, component] == MODE_INTERIOR
    if inside.shape != t.shape:
        raise ProblemError(f"mode must have {t.size} rows (one per saved time), got shape {mode.shape}")
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


def shade_sliding(ax, res, component: int | None = None, *, color: str = SLIDING_COLOR, label: str | None = "sliding"):
    """Shade the sliding intervals of ``res`` on ``ax`` (behind the lines)."""
    dt = np.diff(res.t)
    half = 0.5 * (float(np.median(dt)) if dt.size else 0.0)
    for i, (a, b) in enumerate(sliding_intervals(res.t, res.mode, component)):
        ax.axvspan(a - half, b + half, color=color, zorder=0, lw=0, label=label if i == 0 else None)


def time_series(res, *, components=None, labels: Sequence[str] | None = None, shade: bool = True,
                sliding_component: int | None = None, ax=None, title: str | None = None, **line_kw):
    """States against time, sliding intervals shaded.

    Parameters
    ----------
    res : SimulationResult
    components : int or sequence of int, optional
        State components to plot (all by default).
    labels : sequence of str, optional
        One label per plotted component (``x1, x2, ...`` by default).
    shade : bool
        Shade the intervals on which ``res.mode == 0``.
    sliding_component : int, optional
        Law component whose sliding is shaded (any component by default).
    ax : matplotlib Axes, optional
    title : str, optional
    **line_kw
        Passed to ``ax.plot``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_and_ax(ax)
    comps = _components(components, res.x.shape[1], "components")
    if labels is not None and len(labels) != len(comps):
        raise ProblemError(f"labels must have one entry per component ({len(comps)}), got {len(labels)}")
    if shade and res.mode.size:
        shade_sliding(ax, res, sliding_component)
    for i, c in enumerate(comps):
        ax.plot(res.t, res.x[:, c], label=labels[i] if labels else f"x{c + 1}", **line_kw)
    ax.set_xlabel("t")
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def phase_portrait(res, components=None, *, ax=None, labels: Sequence[str] | None = None,
                   mark_start: bool = True, title: str | None = None, **line_kw):
    """Phase portrait in two or three state components (3-D axes for three).

    Parameters
    ----------
    res : SimulationResult
    components : pair or triple of int, optional
        Default ``(0, 1, 2)`` when ``n ≥ 3``, else ``(0, 1)``.
    ax : matplotlib Axes (3-D for three components), optional
    labels : axis labels, optional
    mark_start : bool
        Mark the initial state.

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = res.x.shape[1]
    if components is None:
        components = (0, 1, 2) if n >= 3 else (0, 1)
    comps = _components(components, n, "components")
    if len(comps) not in (2, 3):
        raise ProblemError(f"a phase portrait needs 2 or 3 components, got {len(comps)}")
    three = len(comps) == 3
    fig, ax = _figure_and_ax(ax, projection="3d" if three else None, figsize=(6.0, 5.0))
    cols = [res.x[:, c] for c in comps]
    line_kw.setdefault("lw", 0.8)
    ax.plot(*cols, **line_kw)
    if mark_start:
        ax.plot(*[[c[0]] for c in cols], "o", color="k", ms=4, label="start")
    names = labels or [f"x{c + 1}" for c in comps]
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    if three:
        ax.set_zlabel(names[2])
    if title:
        ax.set_title(title)
    return fig


def _law_of(obj):
    law = getattr(obj, "law", obj)
    if not hasattr(law, "arrays"):
        raise ProblemError(f"expected a law or a system with a law, got {type(obj).__name__}")
    return law


def multiplier(res, law_or_system, *, component: int = 0, ax=None, shade: bool = True, title: str | None = None):
    """The multiplier ``λ_j(t)`` against its set ``[lb, ub]`` (and static set, if larger).

    Bounds come from ``law.arrays(m, t)`` at each saved time, so time-dependent
    bounds (the drill's load jump) are drawn as they change.

    Parameters
    ----------
    res : SimulationResult
    law_or_system : Law or a system with a ``law`` attribute
    component : int
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    law = _law_of(law_or_system)
    m = res.lam.shape[1]
    (component,) = _components(component, m, "component")
    fig, ax = _figure_and_ax(ax)
    def at(t):
        arr = law.arrays(m, float(t), getattr(law_or_system, "args", None))
        return [arr.lb[component], arr.ub[component], arr.static_lb[component], arr.static_ub[component]]

    if getattr(law, "is_time_dependent", True):
        bounds = np.array([at(t) for t in res.t]).reshape(-1, 4)
    else:
        bounds = np.tile(at(res.t[0]), (res.t.size, 1))
    if shade and res.mode.size:
        shade_sliding(ax, res, component)
    ax.plot(res.t, res.lam[:, component], color="C0", lw=1.0, label=f"λ{component + 1}" if m > 1 else "λ")
    finite = np.isfinite(bounds)
    for col, style, name in ((0, "--", "lb"), (1, "--", "ub")):
        if finite[:, col].any():
            ax.plot(res.t, np.where(finite[:, col], bounds[:, col], np.nan), style, color="C3", lw=0.9,
                    label="dynamic set" if col == 0 else None)
    if not np.allclose(bounds[:, 2:], bounds[:, :2], equal_nan=True):
        for col in (2, 3):
            ax.plot(res.t, np.where(finite[:, col], bounds[:, col], np.nan), ":", color="C2", lw=0.9,
                    label="static set" if col == 2 else None)
    ax.set_xlabel("t")
    ax.set_ylabel("λ")
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def law_characteristic(law, *, ax=None, y_range: tuple[float, float] = (-1.0, 1.0), component: int = 0,
                       t: float = 0.0, negate: bool = False, eps: Sequence[float] = (), label: str | None = None,
                       xlabel: str = "y", ylabel: str = "λ", title: str | None = None, **line_kw):
    """The graph of a set-valued law ``λ ∈ Φ(y)``, vertical segments included.

    Relay type (``sign = −1``): ``λ = lb`` for ``y < 0``, ``λ ∈ [lb_s, ub_s]`` at
    ``y = 0``, ``λ = ub`` for ``y > 0``. Complementarity type (``sign = +1``):
    ``λ = lb`` for ``y > 0``, ``[lb, ub]`` at ``y = 0``, ``λ = ub`` for ``y < 0``
    (absent when the bound is infinite). A static interval larger than the
    dynamic one (stiction) is drawn thicker. ``negate=True`` draws ``−λ`` (a
    friction torque opposing the motion); ``eps`` overlays the regularizations
    ``law.regularized(ε)`` (the Aizerman–Pyatnitskiy approximations).

    Returns
    -------
    matplotlib.figure.Figure
    """
    args = getattr(law, "args", None)  # a system with parameters: its bounds take them
    law = _law_of(law)
    size = getattr(law, "size", None) or (component + 1)
    arr = law.arrays(size, t, args)
    s, lb, ub = arr.sign[component], arr.lb[component], arr.ub[component]
    slb, sub = arr.static_lb[component], arr.static_ub[component]
    y0, y1 = (float(v) for v in y_range)
    if not y0 < 0 < y1:
        raise ProblemError(f"y_range must contain 0 strictly inside, got {y_range!r}")
    fig, ax = _figure_and_ax(ax, figsize=(4.0, 3.5))
    sgn = -1.0 if negate else 1.0
    finite = [v for v in (lb, ub, slb, sub) if np.isfinite(v)]
    span = (max(finite) - min(finite)) if len(finite) > 1 else 1.0
    cap = lambda v: float(np.clip(v, min(finite, default=0.0) - span, max(finite, default=0.0) + span))  # noqa: E731
    left, right = (lb, ub) if s < 0 else (ub, lb)
    line_kw.setdefault("color", "C0")
    line_kw.setdefault("lw", 2.0)
    if np.isfinite(left):
        ax.plot([y0, 0.0], [sgn * left, sgn * left], label=label, **line_kw)
        label = None
    if np.isfinite(right):
        ax.plot([0.0, y1], [sgn * right, sgn * right], label=label, **line_kw)
    ax.plot([0.0, 0.0], [sgn * cap(lb), sgn * cap(ub)], **line_kw)
    if slb < lb or sub > ub:
        kw = dict(line_kw, lw=line_kw["lw"] * 2.0, color="C3")
        ax.plot([0.0, 0.0], [sgn * cap(slb), sgn * cap(lb)], label="static", **kw)
        ax.plot([0.0, 0.0], [sgn * cap(ub), sgn * cap(sub)], **kw)
    if eps:
        ys = np.linspace(y0, y1, 801)
        for i, e in enumerate(eps):
            phi = law.regularized(float(e))
            vals = np.array([np.atleast_1d(phi(np.full(size, yy), t))[component] for yy in ys])
            ax.plot(ys, sgn * vals, lw=1.0, color=f"C{(i + 1) % 10}", label=f"ε = {e:g}")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.axvline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(("−" if negate else "") + ylabel)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def concepts(results: Mapping[str, Any], *, components=None, phase: bool = False, ax=None,
             title: str | None = None, labels: Sequence[str] | None = None):
    """Solutions of the same problem under different concepts on the same axes.

    Parameters
    ----------
    results : mapping label -> SimulationResult
        E.g. ``{"Filippov": event_result, "GLY (time-stepping)": ts, "AP ε=1e-2": ap}``.
    components : int or sequence, optional
        Time series: the state components (default 0). Phase: 2 or 3 components
        (default ``(0, 1, 2)`` when ``n ≥ 3``).
    phase : bool
        Phase portraits instead of time series.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not results:
        raise ProblemError("concepts() needs at least one result")
    first = next(iter(results.values()))
    n = first.x.shape[1]
    if phase:
        default = (0, 1, 2) if n >= 3 else (0, 1)
        comps = _components(components if components is not None else default, n, "components")
        if len(comps) not in (2, 3):
            raise ProblemError(f"a phase portrait needs 2 or 3 components, got {len(comps)}")
        fig, ax = _figure_and_ax(ax, projection="3d" if len(comps) == 3 else None, figsize=(6.0, 5.0))
        for i, (name, res) in enumerate(results.items()):
            ax.plot(*[res.x[:, c] for c in comps], lw=0.8, color=f"C{i % 10}", label=name)
        names = labels or [f"x{c + 1}" for c in comps]
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        if len(comps) == 3:
            ax.set_zlabel(names[2])
    else:
        comps = _components(0 if components is None else components, n, "components")
        fig, ax = _figure_and_ax(ax)
        styles = ("-", "--", "-.", ":")
        for i, (name, res) in enumerate(results.items()):
            for j, c in enumerate(comps):
                suffix = f" x{c + 1}" if len(comps) > 1 else ""
                ax.plot(res.t, res.x[:, c], styles[i % 4], color=f"C{j if len(comps) > 1 else i}", lw=1.0,
                        label=name + suffix)
        ax.set_xlabel("t")
        if len(comps) == 1:
            ax.set_ylabel((labels or [f"x{comps[0] + 1}"])[0])
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def backend_comparison(comparison, *, ax=None, title: str | None = None):
    """Bar chart of time per step for each backend of a :class:`~nonsmooth.compare.Comparison`.

    Bars of runs that did not succeed are hatched and labelled with their status;
    each successful bar is annotated with the run's maximal residual.

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = [r for r in comparison.runs if np.isfinite(r.time_per_step)]
    if not runs:
        raise ProblemError("the comparison has no timed run to plot")
    fig, ax = _figure_and_ax(ax, figsize=(7.0, 0.45 * len(runs) + 1.5))
    names = [r.backend for r in runs]
    us = np.array([r.time_per_step * 1e6 for r in runs])
    ok = [r.ok for r in runs]
    bars = ax.barh(range(len(runs)), us, color=["C0" if o else "C3" for o in ok])
    for bar, r, o in zip(bars, runs, ok):
        if not o:
            bar.set_hatch("//")
        note = f"  res {r.max_residual:.0e}" if o else f"  {r.status}"
        ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, note, va="center", fontsize="x-small")
    ax.set_yticks(range(len(runs)), names)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("µs per step")
    ax.set_title(title or f"{comparison.problem}: {comparison.steps} steps of h = {comparison.h:g}")
    ax.margins(x=0.3)
    return fig


def region_map(outcomes, x, y, *, ax=None, labels: Mapping[Any, str] | None = None, xlabel: str = "",
               ylabel: str = "", title: str | None = None, colors: Mapping[Any, str] | None = None):
    """Map of a sweep: a 2-D grid of categorical outcomes over two parameters.

    Parameters
    ----------
    outcomes : (len(y), len(x)) array of hashable outcomes (bool, int, str)
        ``outcomes[i, j]`` is the outcome at ``(x[j], y[i])``.
    x, y : 1-D arrays of the swept parameter values (increasing)
    labels : mapping outcome -> legend text, optional
    colors : mapping outcome -> colour, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    out = np.asarray(outcomes, dtype=object)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if out.ndim != 2 or out.shape != (y.size, x.size):
        raise ProblemError(f"outcomes must have shape (len(y), len(x)) = ({y.size}, {x.size}), got {out.shape}")
    values = sorted(set(out.ravel().tolist()), key=str)
    index = {v: i for i, v in enumerate(values)}
    codes = np.vectorize(index.__getitem__, otypes=[float])(out)
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    palette = [(colors or {}).get(v, f"C{i % 10}") for i, v in enumerate(values)]
    fig, ax = _figure_and_ax(ax, figsize=(5.5, 4.5))

    def edges(v):
        if v.size == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = (v[1:] + v[:-1]) / 2
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    ax.pcolormesh(edges(x), edges(y), codes, cmap=ListedColormap(palette), vmin=-0.5, vmax=len(values) - 0.5,
                  shading="flat")
    handles = [Patch(color=palette[i], label=(labels or {}).get(v, str(v))) for i, v in enumerate(values)]
    ax.legend(handles=handles, loc="best", fontsize="small")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return fig


def overview(res, system=None, *, title: str | None = None):
    """A summary figure of one run: time series, multiplier against its set, phase portrait.

    Parameters
    ----------
    res : SimulationResult
    system : system or Problem, optional
        Needed for the multiplier panel (its law gives the bounds).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    system = getattr(system, "system", system)
    law = getattr(system, "law", None)
    n = res.x.shape[1]
    panels = 1 + (law is not None and res.lam.shape[1] > 0) + (n >= 2)
    fig = plt.figure(figsize=(4.2 * panels, 3.8))
    k = 1
    time_series(res, ax=fig.add_subplot(1, panels, k))
    if law is not None and res.lam.shape[1] > 0:
        k += 1
        multiplier(res, system, ax=fig.add_subplot(1, panels, k))
    if n >= 2:
        k += 1
        phase_portrait(res, ax=fig.add_subplot(1, panels, k, projection="3d" if n >= 3 else None))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig, path, *, dpi: int = 100) -> str:
    """Save ``fig`` to ``path`` (format from the suffix), close it, and return the path."""
    import os

    directory = os.path.dirname(os.fspath(path))
    if directory:
        os.makedirs(directory, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    _pyplot().close(fig)
    return os.fspath(path)


__all__ = [
    "backend_comparison", "concepts", "law_characteristic", "multiplier", "overview", "phase_portrait",
    "region_map", "save", "shade_sliding", "sliding_intervals", "time_series",
]
