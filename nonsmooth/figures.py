"""The paper's figures, the per-problem overview figures and the demo.

Kiseleva, Kuznetsov and Leonov (2018) illustrate their points with a few figures;
:data:`PAPER_FIGURES` regenerates each from the registered problems:

* ``friction_laws`` — Coulomb friction, friction with stiction, the drill's asymmetric
  locking friction (the law graphs);
* ``sat_vs_sign`` — ``sat_ε`` against ``Sign`` (the Aizerman–Pyatnitskiy regularization);
* ``watt_ode45`` — the Watt governor integrated as an ordinary ODE with ``sign(0) = 0`` by an
  explicit Runge–Kutta method (the paper used Matlab's ode45): it shows oscillations;
* ``watt_filippov`` — the same system as a differential inclusion (time-stepping, and the
  event-driven Filippov reference when available): the solution reaches the rest segment
  ``{y1 = 0, y3 = 0, |y2| ≤ 1}`` and stays;
* ``drill_load_jump`` — the drill after the load jump ``γ0 → γ1`` at ``τ``: convergence to the
  ``γ1`` equilibrium for ``γ1 < a/2``, the stuck drill (``s = c``) for ``γ1 > a/2``;
* ``drill_safe_load`` — the safe load region over ``(c, γ1)``: where the paper's theorem
  guarantees convergence to the ``γ1`` equilibrium, and where the simulation shows it
  beyond the theorem (the paper's region 2);
* ``chua_hidden_attractor`` — Chua's system with a discontinuous characteristic: the
  time-stepping (Filippov/GLY) solution on the hidden attractor and Aizerman–Pyatnitskiy
  solutions for decreasing ``ε``;
* ``stiction_concepts`` — the same start under GLY (static interval kept) and under
  Filippov/AP (which cannot see it).

:func:`problem_figure` draws the overview of any registered problem, and
:func:`demo` is what ``make demo`` runs.
"""

from __future__ import annotations

import math
import os
import time
from typing import Callable

import numpy as np

#: Steps over each problem's span for the overview figures and the demo (quick: / 10):
#: linear systems run the compiled loop, nonlinear ones Newton in Python.
STEPS = {"linear": 20_000, "nonlinear": 3_000}
#: Per-problem settings that override ``h = span / steps`` for problems that carry no ``settings``
#: of their own (a registered Problem's ``settings`` come first: see :func:`run_settings`).
RUN_SETTINGS: dict[str, dict] = {
    # implicit Euler keeps the hidden attractor only for h <~ 5e-4; θ = 1/2 keeps it up to ~5e-3
    "chua": {"h": 1e-3, "theta": 0.5},
}


def run_settings(problem) -> dict:
    """The time-stepping settings of a problem: its own ``settings`` if it has them, else :data:`RUN_SETTINGS`."""
    own = getattr(problem, "settings", None)
    return dict(own) if own else dict(RUN_SETTINGS.get(problem.name, {}))


def _log_none(*_args, **_kw) -> None:
    return None


def _span(problem, quick: bool, t_end: float | None = None, quick_fraction: float = 1.0):
    t0, t1 = (float(v) for v in problem.t_span)
    if t_end is not None:
        t1 = t0 + float(t_end)
    if quick:
        t1 = t0 + (t1 - t0) * quick_fraction
    return t0, t1


def _h(span, quick: bool, steps: int = STEPS["linear"]) -> float:
    return (span[1] - span[0]) / (steps // 10 if quick else steps)


def ordinary_rhs(system) -> Callable:
    """Right-hand side with the set-valued law replaced by its *ordinary* single-valued reading.

    ``λ = (lb + ub)/2 + (ub − lb)/2 · sign(y)``, so ``Sign`` becomes the ordinary sign with
    ``sign(0) = 0`` — what a standard ODE solver integrates when given the equations as written.
    """
    law = system.law
    cache: dict = {}

    def rhs(t, x):
        y = np.atleast_1d(system.g_at(t, x))
        if law.is_time_dependent:
            arr = system.law_arrays(y.size, t)
        else:
            arr = cache.setdefault("arrays", system.law_arrays(y.size, t))
        lam = (arr.lb + arr.ub) / 2 + (arr.ub - arr.lb) / 2 * np.sign(y)
        return system.f_at(t, x) + system.G_at(t, x) @ lam

    return rhs


def rk4(rhs: Callable, x0, t_span, h: float):
    """Classical fixed-step explicit Runge–Kutta 4 on the grid ``t0 + k h``: ``(t, x)``."""
    t0, t1 = t_span
    n = int(round((t1 - t0) / h))
    t = t0 + (t1 - t0) * np.arange(n + 1) / n
    x = np.empty((n + 1, len(x0)))
    x[0] = x0
    for k in range(n):
        tk, xk, hk = t[k], x[k], t[k + 1] - t[k]
        k1 = rhs(tk, xk)
        k2 = rhs(tk + hk / 2, xk + hk / 2 * k1)
        k3 = rhs(tk + hk / 2, xk + hk / 2 * k2)
        k4 = rhs(tk + hk, xk + hk * k3)
        x[k + 1] = xk + hk / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return t, x


def _event_or_none(problem, span, rtol=1e-9, atol=1e-11, **options):
    """The event-driven reference, or None when it is not available for this problem."""
    from .errors import NonsmoothError
    from .methods import simulate

    try:
        res = simulate(problem.system, problem.x0, span, method="event", rtol=rtol, atol=atol, **options)
    except (ImportError, NonsmoothError, ValueError, NotImplementedError):
        return None
    return res if res.success else None


# ------------------------------------------------------------------------------ paper figures


def friction_laws(quick: bool = False):
    """Coulomb friction ``Sign``, stiction ``Stiction((−1, 1), (−α, α))``, asymmetric locking friction."""
    from . import plot
    from .laws import Relay, Sign, Stiction
    from .registry import get_problem

    plt = plot._pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.8), layout="constrained")
    plot.law_characteristic(Sign(), ax=axes[0], y_range=(-2, 2), negate=True, xlabel="ω", ylabel="λ = M_f",
                            title="Coulomb friction")
    alpha = float(get_problem("stiction").params.get("alpha", 1.5))
    plot.law_characteristic(Stiction(dynamic=(-1, 1), static=(-alpha, alpha)), ax=axes[1], y_range=(-2, 2),
                            negate=True, xlabel="σ", ylabel="φ", title=f"stiction, static [−{alpha:g}, {alpha:g}]",
                            legend="below")
    drill = get_problem("drill")
    gamma, M = float(drill.params["gamma1"]), float(drill.params["M"])
    plot.law_characteristic(Relay(-gamma, gamma * M), ax=axes[2], y_range=(-1, 1), negate=True,
                            xlabel="s − c", ylabel="M̃_f",
                            title=f"drill: asymmetric locking (γ = {gamma:g}, M = {M:g})")
    for ax in axes:
        ax.set_ylabel(ax.get_ylabel().lstrip("−"))
    return fig


def sat_vs_sign(quick: bool = False):
    """``sat_ε(x1)`` for a few ``ε`` against ``Sign(x1)``."""
    from . import plot
    from .laws import Sign

    fig = plot.law_characteristic(Sign(), y_range=(-1.5, 1.5), eps=(0.5, 0.2, 0.05), xlabel="x1", ylabel="sat_ε(x1)",
                                  label="Sign", title="sat_ε and Sign")
    return fig


def _watt(quick):
    from .registry import get_problem

    p = get_problem("watt")
    return p, _span(p, quick, quick_fraction=0.5)


def _turns(y: np.ndarray) -> int:
    """How often ``y`` changes direction (local extrema of a sampled curve)."""
    d = np.sign(np.diff(y))
    d = d[d != 0]
    return int(np.count_nonzero(d[1:] != d[:-1]))


def chatter_window(intervals, t, y, h: float, *, steps: int = 40) -> tuple[float, float]:
    """The zoom window of ``watt_ode45``: where the exact solution slides and the ODE's chattering shows most.

    Parameters
    ----------
    intervals : sequence of (start, end)
        Where the exact (time-stepping) solution slides, ``y1 = 0`` exactly
        (:func:`nonsmooth.plot.sliding_intervals` of its mode).
    t, y : arrays
        The ordinary-sign ODE's times and ``y1``, on its grid of step ``h``.
    steps : int
        Width of the window in ODE steps (at most a third of an interval).

    Returns
    -------
    (a, b)
        A window of that width inside a sliding interval, one width clear of both of its
        ends (the ODE solution arrives at 0 a little later than the exact one), at which
        the ODE's ``y1`` changes direction most often (the earliest such window on a tie).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0.0, 10.0, 0.01)
    >>> y = np.where((t > 4) & (t < 9), 1e-3 * (-1.0) ** np.arange(t.size), np.sin(t))
    >>> a, b = chatter_window([(0.5, 0.5), (4.0, 9.0)], t, y, 0.01)
    >>> 4.0 < a < b < 9.0, round(b - a, 6)
    (True, 0.4)
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    best, best_turns = None, -1
    for a, b in intervals:
        a, b = float(a), float(b)
        width = min(steps * float(h), (b - a) / 3)
        if width <= 2 * float(h):
            continue
        for start in np.arange(a + width, b - 2 * width + 1e-12, width / 2):
            inside = (t >= start) & (t <= start + width)
            turns = _turns(y[inside])
            if turns > best_turns:
                best, best_turns = (round(float(start), 12), round(float(start + width), 12)), turns
    if best is None:
        from .errors import ProblemError

        raise ProblemError("the exact solution has no sliding interval long enough to zoom into")
    return best


#: Step of the explicit integration of the ordinary-sign ODE in ``watt_ode45``.
ODE_STEP = 1e-2


def watt_ode45_data(quick: bool = False):
    """What ``watt_ode45`` draws: ``(t, x)`` of the ordinary-sign RK4, the exact solution, the zoom window."""
    from . import plot
    from .methods import simulate

    p, span = _watt(quick)
    t, x = rk4(ordinary_rhs(p.system), p.x0, span, ODE_STEP)
    exact = simulate(p.system, p.x0, span, h=1e-3)
    window = chatter_window(plot.sliding_intervals(exact.t, exact.mode[:, 0]), t, x[:, 0], ODE_STEP)
    return t, x, exact, window


def watt_ode45(quick: bool = False):
    """The Watt governor with the ordinary sign (``sign 0 = 0``) by an explicit Runge–Kutta method.

    An adaptive RK45 at ode45's default tolerances (rtol 1e-3, atol 1e-6) cannot pass the
    first sliding phase in reasonable time: its step collapses to ~3e-5 as ``y1`` chatters
    across 0 (about 5 000 steps to reach t = 4.4 here). A fixed step shows what such a
    solver produces: where the inclusion slides (``y1 = 0`` exactly), ``y1`` of the ODE
    chatters about 0 with amplitude O(h). The zoom is a window inside the longest sliding
    interval of the exact (time-stepping) solution (:func:`chatter_window`), drawn over it.
    """
    from . import plot

    t, x, exact, (a, b) = watt_ode45_data(quick)
    plt = plot._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 4.2), layout="constrained", width_ratios=[1.2, 1.0])
    ax = axes[0]
    for i in range(x.shape[1]):
        ax.plot(t, x[:, i], lw=0.9, label=f"y{i + 1}")
    ax.axvspan(a, b, color="C3", alpha=0.25, lw=0, label="zoom window")
    ax.set_xlabel("t")
    ax.set_ylabel("state")
    ax.set_title(f"ordinary sign (sign 0 = 0), explicit RK4, h = {ODE_STEP:g}", fontsize="medium")
    plot._legend(ax, "below", ncol=4)
    ax = axes[1]
    inside = (t >= a) & (t <= b)
    ax.axhline(0.0, color="0.6", lw=0.6)
    keep = (exact.t >= a) & (exact.t <= b)
    ax.plot(exact.t[keep], exact.x[keep, 0], color="k", lw=2.0, label="differential inclusion (time-stepping): "
                                                                      "slides, y1 = 0")
    ax.plot(t[inside], x[inside, 0], lw=0.8, color="C0", marker=".", ms=4, label="ODE with sign 0 = 0 (RK4)")
    amplitude = float(np.abs(x[inside, 0]).max()) if inside.any() else 0.0
    ax.set_xlim(a, b)
    ax.set_xlabel("t")
    ax.set_ylabel("y1")
    ax.set_title(f"zoom, t in [{a:.4g}, {b:.4g}]: the inclusion slides, the ODE chatters (|y1| up to "
                 f"{amplitude:.1e})", fontsize="medium")
    plot._legend(ax, "below", ncol=1)
    return fig


def watt_filippov(quick: bool = False):
    """The Watt governor as a differential inclusion: exact sliding, rest on the segment."""
    from . import plot
    from .methods import simulate

    p, span = _watt(quick)
    res = simulate(p.system, p.x0, span, h=_h(span, quick), backend="auto")
    ref = _event_or_none(p, span, t_eval=np.linspace(*span, 1500))
    plt = plot._pyplot()
    fig = plt.figure(figsize=(12.0, 4.6), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=[1.3, 1.0])
    ax = fig.add_subplot(grid[0, 0])
    plot.time_series(res, ax=ax, problem=p, legend=None,
                     title=f"time-stepping, h = {res.t[1] - res.t[0]:g}, backend {res.backend}")
    if ref is not None:
        for i in range(ref.x.shape[1]):
            ax.plot(ref.t, ref.x[:, i], ":", color="k", lw=0.8, label="event-driven (Filippov)" if i == 0 else None)
    plot._legend(ax, "right")
    ax3 = fig.add_subplot(grid[0, 1], projection="3d")
    plot.phase_portrait(res, ax=ax3, problem=p, mark_end=True, legend=None,
                        title="approaching the rest segment y1 = y3 = 0, |y2| ≤ 1")
    ax3.plot([0, 0], [-1, 1], [0, 0], color="C3", lw=3, label="rest segment")
    ax3.legend(loc="upper left", fontsize="small", frameon=False)
    return fig


def _drill_case(p, span, quick):
    from .methods import simulate

    return simulate(p.system, p.x0, span, h=_h(span, quick, STEPS["nonlinear"]))


def drill_load_jump(quick: bool = False):
    """The drill after the load jump: convergence for ``γ1 < a/2``, sticking for ``γ1 > a/2``."""
    from . import plot
    from .registry import get_problem

    base = get_problem("drill")
    a = float(base.params["a"])
    stuck = get_problem("drill", gamma1=0.6 * a)
    plt = plot._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 4.2), sharey=False, layout="constrained")
    for ax, p in zip(axes, (base, stuck)):
        span = _span(p, quick, quick_fraction=0.5)
        res = _drill_case(p, span, quick)
        g1, tau = float(p.params["gamma1"]), float(p.params["tau"])
        what = "converges to the γ1 equilibrium" if g1 < a / 2 else "stuck at s = c"
        plot.time_series(res, ax=ax, problem=p, legend=None,
                         title=f"γ1 = {g1:g} {'<' if g1 < a / 2 else '>'} a/2 = {a / 2:g}: {what}")
        ax.axvline(tau, color="k", lw=0.8, ls="--", label="load jump, t = τ")
        target = p.facts.get("equilibrium_after")
        if target is None:
            target = p.facts.get("sliding_equilibrium")
        if target is not None:
            for i, v in enumerate(np.asarray(target, dtype=float).ravel()):
                ax.axhline(v, color=f"C{i}", lw=0.8, ls=":", label="analytic equilibrium" if i == 0 else None)
        plot._legend(ax, "below", ncol=3)
    fig.suptitle("drill with locking friction: load jump γ0 → γ1 at t = τ; shaded: the drill is stuck (s = c, "
                 "it does not turn)", fontsize="medium")
    return fig


def chua_hidden_attractor(quick: bool = False):
    """Chua's hidden attractor: time-stepping, the event-driven Filippov solution, AP as ε decreases."""
    from . import plot
    from .methods import simulate
    from .registry import get_problem

    p = get_problem("chua")
    span = (0.0, 10.0 if quick else 25.0)
    runs = {}
    settings = {"h": 1e-3, "theta": 0.5, **run_settings(p)}
    runs[f"time-stepping θ = {settings['theta']:g}, h = {settings['h']:g}"] = simulate(p.system, p.x0, span, **settings)
    t_eval = np.linspace(*span, 1500 if quick else 5000)
    ref = _event_or_none(p, span, t_eval=t_eval)
    if ref is not None:
        runs["Filippov (event-driven)"] = ref
    for eps in ((0.1, 0.01) if quick else (0.1, 0.03, 0.01)):
        runs[f"AP ε = {eps:g}"] = simulate(p.system, p.x0, span, method="regularized", eps=eps, rtol=1e-6, atol=1e-8,
                                          t_eval=t_eval)
    plt = plot._pyplot()
    fig = plt.figure(figsize=(12.5, 4.8), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.25])
    plot.concepts(runs, phase=True, ax=fig.add_subplot(grid[0, 0], projection="3d"), problem=p, legend=None,
                  title="hidden attractor, the whole run")
    ax = fig.add_subplot(grid[0, 1])
    plot.concepts(runs, components=0, ax=ax, problem=p, title="x1(t), last fifth of the run")
    ax.set_xlim(span[1] - (span[1] - span[0]) / 5, span[1])
    return fig


def stiction_concepts(quick: bool = False):
    """GLY (the static interval kept) against Filippov and AP (which cannot see it)."""
    from . import plot
    from .methods import simulate
    from .registry import get_problem

    p = get_problem("stiction")
    span = _span(p, quick)
    h = _h(span, quick, 2_000)
    runs = {
        "GLY (time-stepping, Stiction law)": simulate(p.system, p.x0, span, h=h),
        "Filippov (time-stepping, law.filippov())": simulate(p.system.with_law(p.system.law.filippov()), p.x0, span,
                                                             h=h),
        "AP ε = 1e-3": simulate(p.system, p.x0, span, method="regularized", eps=1e-3, rtol=1e-6, atol=1e-9,
                                t_eval=np.linspace(*span, 2000)),
    }
    plt = plot._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 4.4), layout="constrained")
    plot.concepts(runs, components=0, ax=axes[0], problem=p, title="x1(t): GLY stays stuck, the others slip",
                  legend="below")
    plot.multiplier(runs["GLY (time-stepping, Stiction law)"], p, ax=axes[1], legend="below",
                    title="GLY multiplier inside its static set (stuck)")
    return fig


#: The region figures' runs: points per axis (full, quick) and the batch options. Each classification was
#: checked against a step five times finer and a run twice as long on a random sample (:func:`check_region`;
#: the numbers are in docs/sweeps.md).
REGIONS = {
    # settle: members at rest after the load jump (τ ≤ 1) stop early — the same classes (all 40 000 points of
    # both figures compared), 33 -> 13 s for the corollary's
    "drill_safe_load": {"n": (200, 16), "h": 0.1, "t_end": 100.0, "settle": (1e-10, 2.0)},
    "drill_safe_load_theorem": {"n": (200, 16), "h": 0.1, "t_end": 100.0, "settle": (1e-10, 2.0)},
    "chua_basin": {"n": (200, 16), "h": 1e-3, "theta": 0.5, "t_end": 50.0},
    "watt_andronov_mayer": {"n": (200, 16), "h": 1e-2, "t_end": 120.0},
}
#: The drill's parameters in the theorem's figure (c large enough that condition 3 bites for small M).
THEOREM_C, THEOREM_GAMMA0 = 1.5, 0.1


def region_grid(name: str, n: int) -> dict:
    """The sweep behind region figure ``name`` at ``n`` points per axis: ``problem``, ``grid``, ``x0``, ``axes``.

    ``axes`` are the two plotted axes' values (for Chua the plane's ``x1`` and ``x3``).
    """
    from .registry import get_problem

    if name == "drill_safe_load":  # the corollary: γ0 = 0, the load applied to the drill at rest at the origin
        a = float(get_problem("drill").params["a"])
        c, g = np.linspace(0.2, 1.5, n), np.linspace(0.0, 1.3 * a / 2, n + 1)[1:]
        return {"problem": "drill", "grid": {"c": c, "gamma1": g, "gamma0": [0.0], "tau": [0.0]},
                "x0": np.zeros(3), "axes": (c, g)}
    if name == "drill_safe_load_theorem":  # the theorem: from the γ0 equilibrium, the jump at τ
        a = float(get_problem("drill").params["a"])
        m, g = np.linspace(0.01, 1.5, n), np.linspace(THEOREM_GAMMA0, 1.3 * a / 2, n + 1)[1:]
        return {"problem": "drill", "grid": {"M": m, "gamma1": g, "c": [THEOREM_C], "gamma0": [THEOREM_GAMMA0]},
                "x0": None, "axes": (m, g)}
    if name == "chua_basin":
        x1, x3, starts, _ = chua_plane(n)
        return {"problem": "chua", "grid": {}, "x0": starts, "axes": (x1, x3)}
    if name == "watt_andronov_mayer":
        A, B = np.linspace(0.05, 3.0, n), np.linspace(0.05, 3.0, n)
        return {"problem": "watt", "grid": {"A": A, "B": B}, "x0": None, "axes": (A, B)}
    from .errors import ProblemError

    raise ProblemError(f"unknown region {name!r}; regions: {', '.join(REGIONS)}")


def _options(name: str, *, h_factor: float = 1.0, t_factor: float = 1.0) -> dict:
    cfg = REGIONS[name]
    opts = {"h": cfg["h"] * h_factor, "t_span": (0.0, cfg["t_end"] * t_factor)}
    if "theta" in cfg:
        opts["theta"] = cfg["theta"]
    if "settle" in cfg:
        opts["settle_tol"], opts["settle_from"] = cfg["settle"]
    return opts


def check_region(name: str, *, sample: int = 1000, seed: int = 0, finer: float = 5.0, longer: float = 2.0,
                 workers: int | None = None) -> dict:
    """How well region figure ``name``'s classification is converged, on ``sample`` random points of its grid.

    Classifies the points with the figure's step and horizon, with a step ``finer`` times smaller, and with a
    horizon ``longer`` times longer; returns ``{"points", "finer_h": points that agree, "longer_t": points
    that agree, "classes": counts at the figure's settings, "disagree": [(point, figure's, other's)]}``.
    """
    from .methods.batch import simulate_batch
    from .registry import get_problem

    spec = region_grid(name, REGIONS[name]["n"][0])
    rng = np.random.default_rng(seed)
    shape = tuple(np.size(v) for v in spec["grid"].values()) + ((len(spec["x0"]),) if spec["grid"] == {} else ())
    flat = rng.choice(int(np.prod(shape)), size=min(sample, int(np.prod(shape))), replace=False)
    index = np.unravel_index(flat, shape)
    if spec["grid"]:
        params = {k: np.asarray(v)[index[a]] for a, (k, v) in enumerate(spec["grid"].items())}
        x0, points = spec["x0"], np.stack([params[k] for k in spec["grid"] if np.size(spec["grid"][k]) > 1], 1)
    else:
        params, x0 = {}, spec["x0"][index[0]]
        points = x0
    classify = get_problem(spec["problem"]).facts["classify"]

    def codes(**kw):
        opts = _options(name, **kw)
        t0, t1 = opts.pop("t_span")
        batch = simulate_batch(spec["problem"], x0, (t0, t1), params=params or None, summary_from=t0 + 0.9 * (t1 - t0),
                               workers=workers, **opts)
        return classify(batch)

    base, fine, long = codes(), codes(h_factor=1 / finer), codes(t_factor=longer)
    labels = classify.labels
    disagree = [(points[i].tolist(), labels[base[i]], labels[other[i]], what)
                for other, what in ((fine, "finer h"), (long, "longer t")) for i in np.flatnonzero(other != base)]
    return {"points": int(base.size), "finer_h": int(np.sum(fine == base)), "longer_t": int(np.sum(long == base)),
            "classes": {labels[c]: int(np.sum(base == c)) for c in np.unique(base)}, "disagree": disagree}


#: Colours of the classifiers' outcomes (labels of the problems' CLASSES).
CLASS_COLORS = {"reaches the γ1 equilibrium": "#4daf4a", "stuck at s = c": "0.55", "still moving": "#ff7f00",
                "origin": "#377eb8", "hidden attractor": "#e41a1c", "diverges": "0.85", "undecided": "#ff7f00",
                "approaches the rest segment": "#4daf4a", "moves away": "0.7", "failed": "k", "chunk failed": "k"}


def _region(name: str, quick: bool):
    """``(result, plotted axes)`` of region figure ``name``: its grid swept with the problem's classifier."""
    from .sweep import sweep

    spec = region_grid(name, REGIONS[name]["n"][bool(quick)])
    res = sweep(spec["problem"], spec["grid"], x0=spec["x0"], outcome="classify", simulate_options=_options(name),
                progress=False)
    return res, spec["axes"]


def _extend_legend(ax, handles) -> None:
    """The region map's legend (outside the axes) with ``handles`` (the curves drawn on top) added."""
    ax.legend(handles=[*ax.get_legend().legend_handles, *handles], loc="upper left", bbox_to_anchor=(1.02, 1.0),
              borderaxespad=0.0, fontsize="small", frameon=False)


def _region_map(res, x, y, *, xlabel, ylabel, title):
    from . import plot

    cats = res.categories().reshape(x.size, y.size)
    return plot.region_map(cats.T, x, y, xlabel=xlabel, ylabel=ylabel, title=title, colors=CLASS_COLORS,
                           order=[*res.labels, "chunk failed"])


def _run_note(res, grid: str | None = None) -> str:
    o = res.options
    grid = grid or " × ".join(str(v.size) for v in res.values if v.size > 1)
    return (f"{grid} runs, h = {o['h']:g}, θ = {o['theta']:g}, "
            f"t ∈ [{o['t_span'][0]:g}, {o['t_span'][1]:g}], classified over t ≥ {o['summary_from']:g}")


def drill_safe_load(quick: bool = False):
    """The drill's safe load region as the paper draws it (its corollary: ``γ0 = 0``, started at ``s = y = x = 0``).

    Over ``(c, γ1)``, each point the drill after the load jump from rest: where it reaches its ``γ1``
    equilibrium, where it sticks at ``s = c``, where it still moves at the end. Region 1 — below
    ``γ1 = min(a/2, 2c²)`` — is the corollary's guarantee; region 2 — between ``2c²`` and ``a/2`` — is
    where the paper found convergence numerically.
    """
    from .registry import get_problem

    base = get_problem("drill")
    a, M = float(base.params["a"]), float(base.params["M"])
    res, (c_values, g_values) = _region("drill_safe_load", quick)
    fig = _region_map(res, c_values, g_values, xlabel="c = R/L", ylabel="γ1 (load after the jump)",
                      title=f"Drill: safe load region (corollary: γ0 = 0, start s = y = x = 0; a = {a:g}, M = {M:g})\n"
                            + _run_note(res))
    ax = fig.axes[0]
    cs = np.linspace(c_values[0], c_values[-1], 400)
    ax.plot(cs, np.minimum(a / 2, 2 * cs ** 2), color="k", lw=1.2)
    ax.plot(cs, 2 * cs ** 2, color="k", lw=0.8, ls=":")
    ax.axhline(a / 2, color="k", lw=0.8, ls="--")
    ax.set_ylim(g_values[0], g_values[-1])
    ax.text(cs[-1], a / 2, "a/2 ", va="bottom", ha="right", fontsize="small")
    c_knee = math.sqrt(a / 4)
    ax.text(0.5 * (c_knee + cs[-1]), 0.35 * a / 2, "1", fontsize="x-large", fontweight="bold", ha="center")
    ax.text(0.5 * (cs[0] + c_knee), 0.8 * a / 2, "2", fontsize="x-large", fontweight="bold", ha="center")
    ax.text(0.25, 0.25 * (a / 2), "γ1 = 2c²", fontsize="small", rotation=0)
    from matplotlib.lines import Line2D

    _extend_legend(ax, [Line2D([], [], color="k", lw=1.2, label="γ1 = min(a/2, 2c²): region 1 below (corollary)"),
                        Line2D([], [], color="k", lw=0.8, ls="--", label="γ1 = a/2: region 2 between (numerics)")])
    return fig


def drill_safe_load_theorem(quick: bool = False):
    """The theorem's version (``γ0 > 0``, from the ``γ0`` equilibrium) over ``(M, γ1)``, its conditions on top."""
    from .registry import get_problem

    c, gamma0 = THEOREM_C, THEOREM_GAMMA0
    base = get_problem("drill", c=c, gamma0=gamma0)
    a = float(base.params["a"])
    res, (m_values, g_values) = _region("drill_safe_load_theorem", quick)
    fig = _region_map(res, m_values, g_values, xlabel="M (locking friction: upper bound M γ)",
                      ylabel="γ1 (load after the jump)",
                      title=f"Drill: the theorem's conditions (γ0 = {gamma0:g}, from its equilibrium; a = {a:g}, "
                            f"c = {c:g}, τ = {base.params['tau']:g})\n" + _run_note(res))
    ax = fig.axes[0]
    ms = np.linspace(m_values[0], m_values[-1], 400)
    k = 3 * (ms ** 2 + 2 * ms)
    disc = 64 * c ** 4 - 4 * k * 3 * a * c * c
    with np.errstate(invalid="ignore"):
        lo = np.where(disc >= 0, (8 * c * c - np.sqrt(disc)) / (2 * k), np.nan)
    ax.plot(ms, np.where(np.isnan(lo), a / 2, np.minimum(lo, a / 2)), color="k", lw=1.2)
    ax.text(1.0, 0.45 * a / 2, "theorem", fontsize="large", fontweight="bold", ha="center")
    ax.text(0.16, 0.915 * a / 2, "numerics only", fontsize="small", fontweight="bold", ha="center", va="center")
    ax.axhline(min(a / 2, 2 * c * c), color="k", lw=0.8, ls="--")
    ax.set_ylim(g_values[0], g_values[-1])
    from matplotlib.lines import Line2D

    _extend_legend(ax, [Line2D([], [], color="k", lw=1.2,
                               label="3(M²+2M)γ1² − 8c²γ1 + 3ac² = 0:\nall three conditions hold below"),
                        Line2D([], [], color="k", lw=0.8, ls="--", label="γ1 = min(a/2, 2c²)")])
    return fig


def chua_plane(n: int):
    """Initial states on the plane ``x2 = (E2/E1) x1`` through Chua's three equilibria, ``(x1, x3)`` on a grid.

    Returns ``(x1 values, x3 values, (n*n, 3) states in C order over (x1, x3), equilibria)``.
    """
    from .registry import get_problem

    eq = get_problem("chua").facts["equilibria"]
    k = eq[1, 1] / eq[1, 0]
    x1, x3 = np.linspace(-9.0, 9.0, n), np.linspace(-11.0, 11.0, n)
    X1, X3 = np.meshgrid(x1, x3, indexing="ij")
    return x1, x3, np.stack([X1.ravel(), k * X1.ravel(), X3.ravel()], axis=1), eq


def chua_basin(quick: bool = False):
    """Chua: a plane of initial states through the three equilibria, classified; the hidden attractor's basin.

    Each start is classified origin / hidden attractor / diverges; the equilibria are marked with a circle of
    the radius of the basin's nearest point, so the picture shows that the basin does not meet their
    neighbourhoods.
    """
    from matplotlib.patches import Circle

    from .methods.batch import simulate_batch
    from .registry import get_problem

    res, (x1, x3) = _region("chua_basin", quick)
    n, eq = x1.size, get_problem("chua").facts["equilibria"]
    cats = res.categories().reshape(n, n)
    fig = _region_map(res, x1, x3, xlabel="x1", ylabel="x3",
                      title="Chua: where each start goes, on the plane x2 = (E2/E1)·x1 through the equilibria\n"
                            + _run_note(res, f"{n} × {n}"))
    ax = fig.axes[0]
    p = get_problem("chua")
    cycle = simulate_batch("chua", x0=np.asarray(p.facts["hidden_start"])[None], t_span=(0.0, 2.5),
                           t_eval=np.linspace(0.0, 2.5, 600), h=1e-3, theta=0.5)
    ax.plot(cycle.x[0, :, 0], cycle.x[0, :, 2], color="w", lw=0.8, label="the attractor's cycle (projected)")
    hidden = cats == "hidden attractor"
    X1, X3 = np.meshgrid(x1, x3, indexing="ij")
    lines = []
    for j, e in enumerate(eq):
        dist = np.hypot(X1 - e[0], X3 - e[2])[hidden].min() if hidden.any() else np.nan
        ax.plot(e[0], e[2], marker="*", color="k", ms=11, mec="w", zorder=5)
        if np.isfinite(dist):
            ax.add_patch(Circle((e[0], e[2]), dist, fill=False, color="k", lw=0.8, ls="--", zorder=4))
        lines.append(f"{'0' if j == 0 else ('+E' if j == 1 else '−E')}: {dist:.2f}")
    ax.set_aspect("equal")
    fig.set_size_inches(9.0, 6.5)
    from matplotlib.lines import Line2D

    _extend_legend(ax, [Line2D([], [], color="w", mec="w", marker="*", mfc="k", ls="", ms=11, label="equilibria 0, ±E"),
                        Line2D([], [], color="k", ls="--", lw=0.8, label="circles: distance to the basin's\nnearest "
                                                                         "start, " + ", ".join(lines)),
                        Line2D([], [], color="0.3", lw=0.8, label="the attractor's cycle\n(projected; white)")])
    return fig


def watt_andronov_mayer(quick: bool = False):
    """The Watt governor over ``(A, B)`` from the paper's start, against Andronov–Mayer's ``AB > 1``."""
    from .registry import get_problem

    x0 = get_problem("watt").x0
    res, (a_values, b_values) = _region("watt_andronov_mayer", quick)
    fig = _region_map(res, a_values, b_values, xlabel="A", ylabel="B",
                      title=f"Watt governor from y(0) = ({', '.join(f'{v:g}' for v in x0)}): does it go to the rest "
                            "segment?\n" + _run_note(res))
    ax = fig.axes[0]
    aa = np.linspace(1 / 3.0, 3.0, 400)
    ax.plot(aa, 1 / aa, color="k", lw=1.2)
    ax.set_xlim(a_values[0], a_values[-1])
    ax.set_ylim(b_values[0], b_values[-1])
    from matplotlib.lines import Line2D

    _extend_legend(ax, [Line2D([], [], color="k", lw=1.2, label="AB = 1: the rest segment is\nglobally stable "
                                                                 "above (Andronov–Mayer)")])
    return fig


#: name -> (caption, function(quick) -> Figure)
PAPER_FIGURES: dict[str, tuple[str, Callable]] = {
    "friction_laws": ("Friction characteristics: Coulomb, stiction, asymmetric locking", friction_laws),
    "sat_vs_sign": ("The regularization sat_ε against Sign", sat_vs_sign),
    "watt_ode45": ("Watt governor integrated as an ODE with the ordinary sign", watt_ode45),
    "watt_filippov": ("Watt governor as a differential inclusion", watt_filippov),
    "drill_load_jump": ("Drill: sudden load change", drill_load_jump),
    "drill_safe_load": ("Drill: safe load region as the paper draws it (corollary, γ0 = 0)", drill_safe_load),
    "drill_safe_load_theorem": ("Drill: the theorem's three conditions (γ0 > 0) over (M, γ1)",
                                drill_safe_load_theorem),
    "chua_hidden_attractor": ("Chua's hidden attractor: time-stepping against Aizerman–Pyatnitskiy",
                              chua_hidden_attractor),
    "stiction_concepts": ("Stiction: GLY against Filippov and Aizerman–Pyatnitskiy", stiction_concepts),
    "chua_basin": ("Chua: the hidden attractor's basin on a plane through the equilibria", chua_basin),
    "watt_andronov_mayer": ("Watt governor: the (A, B) plane against Andronov–Mayer's AB > 1",
                            watt_andronov_mayer),
}


# ------------------------------------------------------------------------------ per problem


def run_problem(name: str, *, quick: bool = False, **params):
    """Simulate registered problem ``name`` with the default method and backend.

    Time-stepping with ``backend="auto"`` and the problem's settings
    (:func:`run_settings`), else ``h = span / steps`` (:data:`STEPS`); the step is
    ten times larger when ``quick``; at most about 20 000 states are kept.
    Returns ``(problem, result)``.
    """
    from .methods import simulate
    from .registry import get_problem

    p = get_problem(name, **params)
    span = _span(p, False)
    settings = run_settings(p)
    steps = STEPS["linear" if getattr(p.system, "is_linear", False) else "nonlinear"]
    settings.setdefault("h", _h(span, False, steps))
    if quick:
        settings["h"] *= 10
    save_every = max(1, int(round((span[1] - span[0]) / settings["h"] / 20_000)))
    return p, simulate(p.system, p.x0, span, backend="auto", save_every=save_every, **settings)


def problem_figure(name: str, quick: bool = False):
    """Overview figure of registered problem ``name`` (default method and backend)."""
    from . import plot

    p, res = run_problem(name, quick=quick)
    return plot.overview(res, p)


def figure_names() -> list[str]:
    """Every figure :func:`paper_figures` can draw: the paper's, then ``problem_<name>``."""
    from .registry import list_problems

    return [*PAPER_FIGURES, *(f"problem_{n}" for n in list_problems())]


def draw(name: str, quick: bool = False):
    """The figure called ``name`` (see :func:`figure_names`)."""
    from .errors import ProblemError

    if name in PAPER_FIGURES:
        return PAPER_FIGURES[name][1](quick)
    if name.startswith("problem_"):
        return problem_figure(name[len("problem_"):], quick)
    raise ProblemError(f"unknown figure {name!r}; figures: {', '.join(figure_names())}")


def paper_figures(outdir, *, names=None, quick: bool = False, progress: Callable[[str], None] | None = None,
                  log: Callable[..., None] = _log_none, dpi: int = 90) -> list[str]:
    """Draw figures into ``outdir`` as ``<name>.png``; returns the paths written.

    Parameters
    ----------
    outdir : path
    names : list of str, optional
        Default: every name of :func:`figure_names`.
    quick : bool
        Coarser steps and shorter horizons (for tests).
    progress : callable(str), optional
    log : callable, optional
        Called with one line per figure written.
    """
    from . import plot
    from .errors import ProblemError

    all_names = figure_names()
    names = list(all_names if names is None else names)
    unknown = [n for n in names if n not in all_names]
    if unknown:
        raise ProblemError(f"unknown figure(s) {', '.join(map(repr, unknown))}; figures: {', '.join(all_names)}")
    os.makedirs(outdir, exist_ok=True)
    written = []
    for i, name in enumerate(names):
        if progress:
            progress(f"[{i + 1}/{len(names)}] {name}")
        t0 = time.perf_counter()
        path = plot.save(draw(name, quick), os.path.join(outdir, f"{name}.png"), dpi=dpi)
        log(f"{path}  ({time.perf_counter() - t0:.1f} s)")
        written.append(path)
    return written


# ------------------------------------------------------------------------------ demo

#: The paper's three systems, run by the demo.
DEMO_PROBLEMS = ("watt", "drill", "chua")
#: Demo figures drawn for each system, besides its overview.
DEMO_FIGURES = {"watt": ("watt_ode45", "watt_filippov"), "drill": ("drill_load_jump",),
                "chua": ("chua_hidden_attractor",)}
#: Backend comparison: (problem, step size, end time).
DEMO_COMPARE = (("watt", 1e-2, None), ("drill", 1e-2, 5.0), ("chua", 1e-3, 2.0))


def demo(out, *, quick: bool = False, progress: Callable[[str], None] | None = None,
         log: Callable[..., None] = _log_none) -> list[str]:
    """What ``make demo`` runs: the paper's three systems, their figures, the backend table.

    For each of watt, drill and chua: simulate with the default method and backend
    (time-stepping, ``backend="auto"``), save the trajectory (``<name>.npz``), its overview
    figure (``<name>.png``) and the paper's figures for that system. Then run every
    backend on each (:func:`nonsmooth.compare.compare_backends`) and write the tables to
    ``backends.md`` and ``backends.csv`` and the chart ``backends_<name>.png``.

    Returns the paths written.
    """
    from . import plot
    from .compare import compare_backends
    from .results import write_result

    os.makedirs(out, exist_ok=True)
    say = progress or (lambda text: None)
    written: list[str] = []
    for name in DEMO_PROBLEMS:
        say(f"simulating {name}")
        p, res = run_problem(name, quick=quick)
        log(f"== {name}: {p.description}")
        log(res.summary())
        written.append(write_result(res, os.path.join(out, f"{name}.npz")))
        fig = plot.overview(res, p)
        written.append(plot.save(fig, os.path.join(out, f"{name}.png")))
        for fig_name in DEMO_FIGURES[name]:
            say(f"figure {fig_name}")
            written.append(plot.save(draw(fig_name, quick), os.path.join(out, f"{fig_name}.png"), dpi=90))
        log("")
    md, csv = [], []
    for name, h, t_end in DEMO_COMPARE:
        from .registry import get_problem

        p = get_problem(name)
        span = _span(p, quick, t_end=t_end, quick_fraction=0.2)
        step = h if h is not None else (span[1] - span[0]) / 10_000
        if quick:
            step = max(step, (span[1] - span[0]) / 500)
        cmp = compare_backends(name, h=step, t_end=span[1], theta=run_settings(p).get("theta", 1.0),
                               progress=lambda i, n, b, name=name: say(
                                   f"comparing backends on {name}: [{i + 1}/{n}] {b}"))
        log(cmp.table())
        log("")
        md.append(cmp.to_markdown())
        csv.append(cmp.to_csv(header=not csv))
        if any(np.isfinite(r.time_per_step) for r in cmp.runs):
            written.append(plot.save(plot.backend_comparison(cmp), os.path.join(out, f"backends_{name}.png")))
    path = os.path.join(out, "backends.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("# Backend comparison\n\n" + "\n".join(md))
    written.append(path)
    path = os.path.join(out, "backends.csv")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("".join(csv))
    written.append(path)
    return written


__all__ = ["DEMO_PROBLEMS", "PAPER_FIGURES", "chatter_window", "demo", "draw", "figure_names", "ordinary_rhs",
           "paper_figures", "problem_figure", "rk4", "run_problem", "run_settings", "watt_ode45_data"]
