"""Plots of trajectories, laws, solution concepts, backend comparisons and sweeps.

matplotlib is an optional extra (``pip install nonsmooth[plot]``) and is imported
only when one of these functions is called. Every function returns the
:class:`matplotlib.figure.Figure` it drew on and, where one axes suffices, takes
an optional ``ax`` to draw into an existing figure.

The shading of ``mode == 0`` phases uses the mode codes of
:class:`~nonsmooth.SimulationResult`: a saved step with ``mode == 0``
(:data:`~nonsmooth.results.MODE_INTERIOR`) has ``y = 0`` with ``λ`` inside its set.
What that phase is called depends on what ``y`` is, so the plots name it by one
rule (:func:`phase_name`): **stuck** where ``y`` is a velocity or a slip held at
zero by friction (the drill at ``s = c`` does not turn; a mass at rest), listed
per problem in its ``phase_name``; **sliding** otherwise (the default: ``y = 0``
is a motion along the switching surface, as for the Watt governor, Chua's system
and relay feedback). Every plotting function takes ``phase_label=`` to say it
otherwise. States are named as the problem's paper names them (the problem's
``state_names``, :func:`state_names`), ``x1, x2, ...`` for other systems.

Legends are drawn outside the data (right of the axes by default; ``legend=``
takes ``"right"``, ``"below"``, ``"inside"`` or ``None``).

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

#: The word for a ``mode == 0`` phase of any other system: ``y = 0`` along the switching surface.
DEFAULT_PHASE_NAME = "sliding"

#: Legend placements accepted by the ``legend=`` argument.
LEGEND_PLACES = ("right", "below", "inside", None)


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError:  # matplotlib is in the [plot] extra
        raise ImportError("plotting needs matplotlib, which is not installed; install it with: "
                          "pip install 'nonsmooth[plot]'") from None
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


def _legend(ax, where: str | None = "right", *, ncol: int | None = None):
    """Draw ``ax``'s legend outside its data: right of the axes, below them, or inside (``"inside"``: best spot)."""
    if where not in LEGEND_PLACES:
        raise ProblemError(f"legend must be one of {LEGEND_PLACES}, got {where!r}")
    handles, _ = ax.get_legend_handles_labels()
    if where is None or not handles:
        return None
    if where == "inside":
        return ax.legend(loc="best", fontsize="small")
    if where == "right":
        return ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize="small",
                         frameon=False)
    # below: under the tick labels and the axis label
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), borderaxespad=0.0, fontsize="small",
                     frameon=False, ncol=ncol or min(len(handles), 4))


def _problem_name(obj) -> str | None:
    """The registered name behind ``obj``: a name, a Problem, or a result of ``simulate(problem)``."""
    if isinstance(obj, str):
        return obj
    if hasattr(obj, "system") and isinstance(getattr(obj, "name", None), str):  # a Problem
        return obj.name
    extras = getattr(obj, "extras", None)  # a SimulationResult; simulate(problem) records the problem
    if isinstance(extras, dict) and isinstance(extras.get("problem"), dict):
        return extras["problem"].get("name")
    return None


def _registered(problem):
    """The Problem behind ``problem`` (itself, or the registered problem of that name), else None."""
    if hasattr(problem, "system") and hasattr(problem, "state_names"):
        return problem
    name = _problem_name(problem)
    if name is None:
        return None
    from .registry import get_problem, list_problems

    return get_problem(name) if name in list_problems() else None


def state_names(problem=None, n: int | None = None) -> list[str]:
    """Names of the states: the problem's ``state_names`` (the paper's), else ``x1, ..., xn``.

    Parameters
    ----------
    problem : Problem, str, SimulationResult or None
        A registered problem, its name, or a result of ``simulate(problem)``.
    n : int, optional
        The number of states; names of another length are replaced by ``x1, ..., xn``.

    Examples
    --------
    >>> state_names("drill", 3), state_names(None, 2)
    (['s', 'y', 'x'], ['x1', 'x2'])
    """
    found = _registered(problem)
    names = [str(v) for v in found.state_names] if found is not None else []
    if n is not None and len(names) != n:
        names = [f"x{i + 1}" for i in range(n)]
    return names


def phase_name(problem=None) -> str:
    """What a ``mode == 0`` phase of ``problem`` is called in plots: ``"stuck"`` or ``"sliding"``.

    The problem's ``phase_name``, else :data:`DEFAULT_PHASE_NAME` (see the module's docstring for the rule).

    Examples
    --------
    >>> phase_name("drill"), phase_name("watt"), phase_name(None)
    ('stuck', 'sliding', 'sliding')
    """
    found = _registered(problem)
    return found.phase_name if found is not None else DEFAULT_PHASE_NAME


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


def switching_window(res, max_switches: int = 16) -> tuple[float, float] | None:
    """The end of a run that switches often: the span of its last ``max_switches`` mode switches.

    ``None`` when the run switches at most ``max_switches`` times (it is readable whole).
    A long oscillating run (Chua's system over 100 time units) drawn whole is a solid
    block; the overview draws this window instead and says so.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> t = np.arange(10.0)
    >>> run = SimpleNamespace(t=t, mode=np.array([1, -1] * 5))
    >>> switching_window(run, 3), switching_window(run, 20)
    ((6.0, 9.0), None)
    """
    mode = np.asarray(res.mode)
    if mode.ndim == 1:
        mode = mode[:, None]
    if mode.shape[0] < 2:
        return None
    switches = np.flatnonzero(np.any(mode[1:] != mode[:-1], axis=1))  # a switch between saved steps k and k + 1
    if switches.size <= max_switches:
        return None
    t = np.asarray(res.t, dtype=float)
    return float(t[switches[-max_switches]]), float(t[-1])


def shade_sliding(ax, res, component: int | None = None, *, color: str = SLIDING_COLOR, label: str | None = "sliding"):
    """Shade the ``mode == 0`` intervals of ``res`` on ``ax`` (behind the lines), labelled ``label``."""
    dt = np.diff(res.t)
    half = 0.5 * (float(np.median(dt)) if dt.size else 0.0)
    for i, (a, b) in enumerate(sliding_intervals(res.t, res.mode, component)):
        ax.axvspan(a - half, b + half, color=color, zorder=0, lw=0, label=label if i == 0 else None)


def time_series(res, *, components=None, labels: Sequence[str] | None = None, shade: bool = True,
                sliding_component: int | None = None, ax=None, title: str | None = None, problem=None,
                phase_label: str | None = None, ylabel: str | None = None, legend: str | None = "right", **line_kw):
    """States against time, ``mode == 0`` phases shaded.

    Parameters
    ----------
    res : SimulationResult
    components : int or sequence of int, optional
        State components to plot (all by default).
    labels : sequence of str, optional
        One label per plotted component (default: the problem's state names,
        :func:`state_names`, else ``x1, x2, ...``).
    shade : bool
        Shade the intervals on which ``res.mode == 0``.
    sliding_component : int, optional
        Law component whose ``mode == 0`` phases are shaded (any component by default).
    ax : matplotlib Axes, optional
    title : str, optional
    problem : Problem or str, optional
        Names the states and the shaded phase (default: the problem ``res`` was run from, if any).
    phase_label : str, optional
        Legend text of the shading (default :func:`phase_name`: "stuck" or "sliding").
    ylabel : str, optional
        Default: the state's name for one component, else "state".
    legend : {"right", "below", "inside", None}
    **line_kw
        Passed to ``ax.plot``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_and_ax(ax)
    n = res.x.shape[1]
    comps = _components(components, n, "components")
    if labels is not None and len(labels) != len(comps):
        raise ProblemError(f"labels must have one entry per component ({len(comps)}), got {len(labels)}")
    source = problem if problem is not None else res
    names = list(labels) if labels is not None else [state_names(source, n)[c] for c in comps]
    if shade and res.mode.size:
        shade_sliding(ax, res, sliding_component, label=phase_label or phase_name(source))
    for i, c in enumerate(comps):
        ax.plot(res.t, res.x[:, c], label=names[i], **line_kw)
    ax.set_xlabel("t")
    ax.set_ylabel(ylabel if ylabel is not None else (names[0] if len(comps) == 1 else "state"))
    _legend(ax, legend)
    if title:
        ax.set_title(title)
    return fig


def _label_axes(ax, names: Sequence[str], three: bool) -> None:
    """Axis labels; on 3-D axes padded clear of the tick labels."""
    if three:
        ax.set_xlabel(names[0], labelpad=10)
        ax.set_ylabel(names[1], labelpad=10)
        ax.set_zlabel(names[2], labelpad=8)
        ax.tick_params(labelsize="small", pad=2)
        ax.set_box_aspect(None, zoom=0.88)  # room for the z label inside the axes' box
    else:
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])


def phase_portrait(res, components=None, *, ax=None, labels: Sequence[str] | None = None,
                   mark_start: bool = True, mark_end: bool = False, title: str | None = None, problem=None,
                   legend: str | None = "right", **line_kw):
    """Phase portrait in two or three state components (3-D axes for three).

    Parameters
    ----------
    res : SimulationResult
    components : pair or triple of int, optional
        Default ``(0, 1, 2)`` when ``n ≥ 3``, else ``(0, 1)``.
    ax : matplotlib Axes (3-D for three components), optional
    labels : axis labels, optional
        Default: the problem's state names (:func:`state_names`).
    mark_start, mark_end : bool
        Mark the initial and the final state.
    problem : Problem or str, optional
        Names the axes (default: the problem ``res`` was run from, if any).
    legend : {"right", "below", "inside", None}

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
    if mark_end:
        ax.plot(*[[c[-1]] for c in cols], "s", color="C3", ms=4, label="end")
    all_names = state_names(problem if problem is not None else res, n)
    _label_axes(ax, labels or [all_names[c] for c in comps], three)
    _legend(ax, legend)
    if title:
        ax.set_title(title)
    return fig


def _law_of(obj):
    law = getattr(obj, "law", obj)
    if not hasattr(law, "arrays"):
        raise ProblemError(f"expected a law or a system with a law, got {type(obj).__name__}")
    return law


def multiplier(res, law_or_system, *, component: int = 0, ax=None, shade: bool = True, title: str | None = None,
               phase_label: str | None = None, legend: str | None = "right"):
    """The multiplier ``λ_j(t)`` against its set ``[lb, ub]`` (and static set, if larger).

    Bounds come from ``law.arrays(m, t)`` at each saved time, so time-dependent
    bounds (the drill's load jump) are drawn as they change.

    Parameters
    ----------
    res : SimulationResult
    law_or_system : Law, a system with a ``law`` attribute, or a Problem
    component : int
    ax : matplotlib Axes, optional
    phase_label : str, optional
        Legend text of the shading (default :func:`phase_name`).
    legend : {"right", "below", "inside", None}

    Returns
    -------
    matplotlib.figure.Figure
    """
    problem = law_or_system if hasattr(law_or_system, "system") else None
    law_or_system = getattr(law_or_system, "system", law_or_system)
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
        shade_sliding(ax, res, component, label=phase_label or phase_name(problem if problem is not None else res))
    name = f"λ{component + 1}" if m > 1 else "λ"
    ax.plot(res.t, res.lam[:, component], color="C0", lw=1.0, label=name)
    finite = np.isfinite(bounds)
    for col, style in ((0, "--"), (1, "--")):
        if finite[:, col].any():
            ax.plot(res.t, np.where(finite[:, col], bounds[:, col], np.nan), style, color="C3", lw=0.9,
                    label="dynamic set" if col == 0 else None)
    if not np.allclose(bounds[:, 2:], bounds[:, :2], equal_nan=True):
        for col in (2, 3):
            ax.plot(res.t, np.where(finite[:, col], bounds[:, col], np.nan), ":", color="C2", lw=0.9,
                    label="static set" if col == 2 else None)
    ax.set_xlabel("t")
    ax.set_ylabel(name)
    _legend(ax, legend)
    if title:
        ax.set_title(title)
    return fig


def law_characteristic(law, *, ax=None, y_range: tuple[float, float] = (-1.0, 1.0), component: int = 0,
                       t: float = 0.0, negate: bool = False, eps: Sequence[float] = (), label: str | None = None,
                       xlabel: str = "y", ylabel: str = "λ", title: str | None = None, legend: str | None = "right",
                       **line_kw):
    """The graph of a set-valued law ``λ ∈ Φ(y)``, vertical segments included.

    Relay type (``sign = −1``): ``λ = lb`` for ``y < 0``, ``λ ∈ [lb_s, ub_s]`` at
    ``y = 0``, ``λ = ub`` for ``y > 0``. Complementarity type (``sign = +1``):
    ``λ = lb`` for ``y > 0``, ``[lb, ub]`` at ``y = 0``, ``λ = ub`` for ``y < 0``
    (absent when the bound is infinite). A static interval larger than the
    dynamic one (stiction) is drawn thicker. ``negate=True`` draws ``−λ`` (a
    friction torque opposing the motion); ``eps`` overlays the regularizations
    ``law.regularized(ε)`` (the Aizerman–Pyatnitskiy approximations). ``legend``:
    ``"right"``, ``"below"``, ``"inside"`` or ``None``.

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
    _legend(ax, legend)
    if title:
        ax.set_title(title)
    return fig


def concepts(results: Mapping[str, Any], *, components=None, phase: bool = False, ax=None,
             title: str | None = None, labels: Sequence[str] | None = None, problem=None,
             legend: str | None = "right"):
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
    labels : sequence of str, optional
        Axis labels (phase) or the y label (one time-series component); default the
        problem's state names (:func:`state_names`).
    problem : Problem or str, optional
        Names the states (default: the problem the first result was run from, if any).
    legend : {"right", "below", "inside", None}

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not results:
        raise ProblemError("concepts() needs at least one result")
    first = next(iter(results.values()))
    n = first.x.shape[1]
    all_names = state_names(problem if problem is not None else first, n)
    if phase:
        default = (0, 1, 2) if n >= 3 else (0, 1)
        comps = _components(components if components is not None else default, n, "components")
        if len(comps) not in (2, 3):
            raise ProblemError(f"a phase portrait needs 2 or 3 components, got {len(comps)}")
        fig, ax = _figure_and_ax(ax, projection="3d" if len(comps) == 3 else None, figsize=(6.0, 5.0))
        for i, (name, res) in enumerate(results.items()):
            ax.plot(*[res.x[:, c] for c in comps], lw=0.8, color=f"C{i % 10}", label=name)
        _label_axes(ax, labels or [all_names[c] for c in comps], len(comps) == 3)
    else:
        comps = _components(0 if components is None else components, n, "components")
        fig, ax = _figure_and_ax(ax)
        styles = ("-", "--", "-.", ":")
        for i, (name, res) in enumerate(results.items()):
            for j, c in enumerate(comps):
                suffix = f" {all_names[c]}" if len(comps) > 1 else ""
                ax.plot(res.t, res.x[:, c], styles[i % 4], color=f"C{j if len(comps) > 1 else i}", lw=1.0,
                        label=name + suffix)
        ax.set_xlabel("t")
        ax.set_ylabel((labels or [all_names[comps[0]]])[0] if len(comps) == 1 else "state")
    _legend(ax, legend)
    if title:
        ax.set_title(title)
    return fig


def backend_comparison(comparison, *, title: str | None = None):
    """Bar charts of a :class:`~nonsmooth.compare.Comparison` that compare like with like.

    The main panel shows each backend's one-step **solve time per step**, every backend
    run in the same numpy loop (``solve_time_per_step``); a separate panel below, on the
    same time axis for scale, shows the **compiled loop**'s whole step (numba, its built-in
    solve), which is not a backend's solve and is labelled so. A comparison without
    measured solve times (rows made by hand) shows the whole time per step instead, and
    says so on the axis. Bars of runs that did not succeed are red, hatched and labelled
    with their status; each successful bar is annotated with the run's largest residual
    and its whole time per step.

    Returns
    -------
    matplotlib.figure.Figure
    """
    numpy_runs = [r for r in comparison.runs if getattr(r, "loop", "") != "compiled"]
    compiled_runs = [r for r in comparison.runs
                     if getattr(r, "loop", "") == "compiled" and np.isfinite(r.time_per_step)]
    solve = [getattr(r, "solve_time_per_step", np.nan) for r in numpy_runs]
    measured = any(np.isfinite(v) for v in solve)
    values = solve if measured else [r.time_per_step for r in numpy_runs]
    bars = [(r, v) for r, v in zip(numpy_runs, values) if np.isfinite(v)]
    if not bars and not compiled_runs:
        raise ProblemError("the comparison has no timed run to plot")
    from .compare import run_label

    plt = _pyplot()
    rows = [len(bars), len(compiled_runs)]
    heights = [max(k, 1) * 0.42 + 0.9 for k in rows if k]
    fig = plt.figure(figsize=(8.0, sum(heights) + 0.8), layout="constrained")
    axes = fig.subplots(len(heights), 1, sharex=True, height_ratios=heights, squeeze=False)[:, 0]

    def us(seconds: float) -> str:
        v = seconds * 1e6
        return f"{v:.0f}" if v >= 100 else f"{v:.3g}"

    def draw(ax, items, color, what):
        drawn = ax.barh(range(len(items)), [v * 1e6 for _, v in items],
                        color=[color if r.ok else "C3" for r, _ in items])
        for bar, (r, _) in zip(drawn, items):
            if not r.ok:
                bar.set_hatch("//")
            step = f", whole step {us(r.time_per_step)} µs" if what == "solve" and np.isfinite(r.time_per_step) else ""
            note = f"  res {r.max_residual:.0e}{step}" if r.ok else f"  {r.status}"
            ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, note, va="center", fontsize="x-small")
        ax.set_yticks(range(len(items)), [run_label(r) for r, _ in items])
        ax.invert_yaxis()
        ax.set_xscale("log")

    k = 0
    if bars:
        draw(axes[k], bars, "C0", "solve" if measured else "step")
        axes[k].set_title("numpy loop, every backend: one-step solve time per step" if measured
                          else "numpy loop: time per step (whole step)", fontsize="medium", loc="left")
        k += 1
    if compiled_runs:
        draw(axes[k], [(r, r.time_per_step) for r in compiled_runs], "C2", "step")
        axes[k].set_title("compiled loop (numba, built-in solve; backend='auto'): whole step, for scale",
                          fontsize="medium", loc="left")
    smallest = min(v for _, v in [*bars, *((r, r.time_per_step) for r in compiled_runs)]) * 1e6
    largest = max(v for _, v in [*bars, *((r, r.time_per_step) for r in compiled_runs)]) * 1e6
    # bars from a power of ten at least 3× below the smallest (a bar just above a power of ten stays
    # visible: the compiled drill step at 1.05 µs had a bar from 1 µs), room for the notes
    axes[-1].set_xlim(10 ** np.floor(np.log10(smallest / 3)), largest * 30)
    axes[-1].set_xlabel("µs per step (log scale)")
    fig.suptitle(title or f"{comparison.problem}: {comparison.steps} steps of h = {comparison.h:g}, "
                          f"θ = {comparison.theta:g}")
    return fig


def region_map(outcomes, x, y, *, ax=None, labels: Mapping[Any, str] | None = None, xlabel: str = "",
               ylabel: str = "", title: str | None = None, colors: Mapping[Any, str] | None = None,
               order: Sequence[Any] | None = None):
    """Map of a sweep: a 2-D grid of categorical outcomes over two parameters.

    Parameters
    ----------
    outcomes : (len(y), len(x)) array of hashable outcomes (bool, int, str)
        ``outcomes[i, j]`` is the outcome at ``(x[j], y[i])``.
    x, y : 1-D arrays of the swept parameter values (increasing)
    labels : mapping outcome -> legend text, optional
    colors : mapping outcome -> colour, optional
    order : sequence of outcomes, optional
        The legend's order (e.g. a classifier's labels; outcomes not present are left out, others
        follow sorted). Default: sorted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    out = np.asarray(outcomes, dtype=object)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if out.ndim != 2 or out.shape != (y.size, x.size):
        raise ProblemError(f"outcomes must have shape (len(y), len(x)) = ({y.size}, {x.size}), got {out.shape}")
    present = set(out.ravel().tolist())
    values = [v for v in (order or ()) if v in present]
    values += sorted(present - set(values), key=str)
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
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize="small",
              frameon=False)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return fig


def _run_line(res) -> str:
    """One line saying how ``res`` was computed (method, backend, step, θ)."""
    parts = [res.method, f"backend {res.backend}"] if res.backend else [res.method]
    h, theta = res.extras.get("h"), res.extras.get("theta")
    if h is not None:
        parts.append(f"h = {h:g}")
    if theta is not None:
        parts.append(f"θ = {theta:g}")
    parts.append(f"{res.n_steps} steps" if res.n_steps else f"{res.t.size} points")
    return ", ".join(parts)


def overview(res, system=None, *, title: str | None = None, labels: Sequence[str] | None = None,
             phase_label: str | None = None, max_switches: int = 16):
    """A summary figure of one run: states and multiplier against time, and the phase portrait.

    The states (``mode == 0`` phases shaded and named, :func:`phase_name`) and the
    multiplier against its set share the time axis on the left; the phase portrait
    (3-D for three or more states) is on the right. A run that switches more than
    ``max_switches`` times is drawn over the window of its last ``max_switches``
    switches (:func:`switching_window`; the panel's title says so), the phase portrait
    over the whole run.

    Parameters
    ----------
    res : SimulationResult
    system : Problem or system, optional
        A Problem titles the figure (its name and description) and names the states
        (:func:`state_names`); a system (or a Problem) gives the multiplier panel its
        set (its law's bounds).
    title : str, optional
        Default: ``"name: description"`` of the problem, with a line saying how the
        run was computed.
    labels : sequence of str, optional
        State names (default :func:`state_names`).
    phase_label : str, optional
        Name of the shaded phases (default :func:`phase_name`).
    max_switches : int
        More switches than this and the time panels show the end of the run only.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    problem = system if hasattr(system, "system") else None
    system = getattr(system, "system", system)
    law = getattr(system, "law", None)
    n = res.x.shape[1]
    source = problem if problem is not None else res
    names = list(labels) if labels is not None else state_names(source, n)
    if len(names) != n:
        raise ProblemError(f"labels must name the {n} states, got {len(names)}")
    word = phase_label or phase_name(source)
    with_lam = law is not None and res.lam.shape[1] > 0
    with_phase = n >= 2
    fig = plt.figure(figsize=(12.5 if with_phase else 8.0, 6.6), layout="constrained")
    grid = fig.add_gridspec(2, 2 if with_phase else 1, width_ratios=[1.25, 1.0] if with_phase else None)
    ax_x = fig.add_subplot(grid[0, 0] if with_lam else grid[:, 0])
    window = switching_window(res, max_switches) if res.mode.size else None
    time_series(res, ax=ax_x, labels=names, phase_label=word)
    ax_x.set_xlabel("t" if not with_lam else "")
    span = f"t in [{window[0]:.4g}, {window[1]:.4g}]: the last {max_switches} switches" if window else ""
    ax_x.set_title("states" + (f", {span}" if span else ""), fontsize="medium", loc="left")
    if window:
        ax_x.set_xlim(*window)
    if with_lam:
        ax_l = fig.add_subplot(grid[1, 0], sharex=ax_x)
        multiplier(res, system, ax=ax_l, phase_label=word)
        ax_l.set_title("multiplier λ and its set", fontsize="medium", loc="left")
        if window:
            ax_l.set_xlim(*window)
    if with_phase:
        three = n >= 3
        ax_p = fig.add_subplot(grid[:, 1], projection="3d" if three else None)
        phase_portrait(res, ax=ax_p, labels=[names[c] for c in ((0, 1, 2) if three else (0, 1))], mark_end=True,
                       legend=None)
        if three:  # a corner of the 3-D box, clear of the curve
            ax_p.legend(loc="upper left", fontsize="small", frameon=False)
        else:
            _legend(ax_p, "below", ncol=2)
        ax_p.set_title("phase portrait, the whole run" if window else "phase portrait", fontsize="medium")
    if title is None and problem is not None:
        title = f"{problem.name}: {problem.description}"
    if title:
        fig.suptitle(f"{title}\n{_run_line(res)}", fontsize="medium")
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
    "DEFAULT_PHASE_NAME", "backend_comparison", "concepts", "law_characteristic",
    "multiplier", "overview", "phase_name", "phase_portrait", "region_map", "save", "shade_sliding",
    "sliding_intervals", "state_names", "switching_window", "time_series",
]
