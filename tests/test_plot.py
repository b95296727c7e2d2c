"""nonsmooth.plot: every function draws what it says, on the Agg backend."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import nonsmooth as ns  # noqa: E402
from nonsmooth import plot  # noqa: E402
from nonsmooth.compare import BackendRun, Comparison  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def scalar_sliding():
    """x' ∈ −Sign(x) + 0.5 sin t: reaches 0 at t ≈ 1 and slides there (|0.5 sin t| < 1)."""
    system = ns.NonlinearSystem(f=lambda t, x: np.array([0.5 * np.sin(t)]), G=[[-1.0]], g=lambda t, x: x,
                                law=ns.Sign())
    return system, ns.simulate(system, [1.0], (0.0, 4.0), h=0.01)


@pytest.fixture(scope="module")
def watt():
    p = ns.get_problem("watt", t_span=(0.0, 12.0))
    return p, ns.simulate(p, h=1e-2)


def test_sliding_intervals_runs_and_components():
    t = np.arange(6.0)
    mode = np.array([[1, 0], [0, 0], [0, 1], [1, 1], [0, 1], [0, 1]])
    assert plot.sliding_intervals(t, mode[:, 0]) == [(1.0, 2.0), (4.0, 5.0)]
    assert plot.sliding_intervals(t, mode, component=1) == [(0.0, 1.0)]
    assert plot.sliding_intervals(t, mode) == [(0.0, 2.0), (4.0, 5.0)]  # any component
    assert plot.sliding_intervals(t, np.ones(6)) == []
    with pytest.raises(ns.ProblemError, match="rows"):
        plot.sliding_intervals(t, np.zeros(5))


def test_time_series_shades_the_sliding_interval(scalar_sliding):
    system, res = scalar_sliding
    fig = plot.time_series(res)
    ax = fig.axes[0]
    spans = [p for p in ax.patches]  # axvspan patches
    assert len(spans) == 1
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    arrival = res.t[np.argmax(res.x[:, 0] == 0.0)]
    assert x0 == pytest.approx(arrival, abs=0.011) and x1 == pytest.approx(4.0, abs=0.011)
    assert [line.get_label() for line in ax.lines] == ["x1"]
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), res.x[:, 0])


def test_time_series_into_given_ax_with_labels(watt):
    _, res = watt
    fig, axes = plt.subplots(1, 2)
    out = plot.time_series(res, components=[0, 2], labels=["y1", "y3"], ax=axes[1], shade=False)
    assert out is fig and not axes[0].lines
    assert [line.get_label() for line in axes[1].lines] == ["y1", "y3"] and not axes[1].patches
    with pytest.raises(ns.ProblemError, match="labels"):
        plot.time_series(res, components=[0], labels=["a", "b"])
    with pytest.raises(ns.ProblemError, match="components"):
        plot.time_series(res, components=[3])


def test_phase_portrait_is_3d_for_three_states(watt):
    _, res = watt
    fig = plot.phase_portrait(res)
    assert fig.axes[0].name == "3d"
    x, y, z = fig.axes[0].lines[0].get_data_3d()
    np.testing.assert_array_equal(z, res.x[:, 2])
    fig2 = plot.phase_portrait(res, components=(0, 1))
    assert fig2.axes[0].name == "rectilinear"
    with pytest.raises(ns.ProblemError, match="2 or 3"):
        plot.phase_portrait(res, components=(0,))
    _, ax = plt.subplots()
    with pytest.raises(ns.ProblemError, match="3-D axes"):
        plot.phase_portrait(res, ax=ax)


def test_multiplier_draws_time_dependent_bounds():
    # λ ∈ Relay(-γ(t), γ(t)) with γ jumping from 1 to 2 at t = 1
    law = ns.Relay(lambda t: -1.0 if t < 1 else -2.0, lambda t: 1.0 if t < 1 else 2.0)
    system = ns.LinearSystem(A=[[0.0]], B=[[-1.0]], C=[[1.0]], law=law, a=[1.5])
    res = ns.simulate(system, [0.0], (0.0, 3.0), h=0.1)
    fig = plot.multiplier(res, system)
    lines = {line.get_label(): line for line in fig.axes[0].lines}
    lam = lines["λ"].get_ydata()
    np.testing.assert_allclose(lam, res.lam[:, 0])
    ub = fig.axes[0].lines[2].get_ydata()
    np.testing.assert_array_equal(ub, np.where(res.t < 1, 1.0, 2.0))
    # x' = 1.5 − λ, y = x: while γ = 1 the drift beats friction (λ = 1, x' = 0.5, x(1) = 0.5); with
    # γ = 2 friction wins (λ = 2, x' = −0.5) until x = 0 at t = 2, where it sticks with λ = 1.5
    assert lam[(res.t > 0.05) & (res.t < 0.95)] == pytest.approx(1.0)
    assert lam[(res.t > 1.05) & (res.t < 1.85)] == pytest.approx(2.0)
    assert lam[res.t > 2.05] == pytest.approx(1.5)


def test_multiplier_shows_static_set_of_stiction():
    p = ns.get_problem("stiction")
    res = ns.simulate(p, h=0.05)
    fig = plot.multiplier(res, p.system)
    labels = [line.get_label() for line in fig.axes[0].lines]
    assert "static set" in labels and "dynamic set" in labels


def test_law_characteristic_relay_stiction_complementarity():
    ax_lines = lambda fig: [(tuple(ln.get_xdata()), tuple(ln.get_ydata())) for ln in fig.axes[0].lines]  # noqa: E731
    fig = plot.law_characteristic(ns.Relay(-0.5, 2.0), y_range=(-1, 1))
    segs = ax_lines(fig)
    assert ((-1.0, 0.0), (-0.5, -0.5)) in segs and ((0.0, 1.0), (2.0, 2.0)) in segs
    assert ((0.0, 0.0), (-0.5, 2.0)) in segs
    fig = plot.law_characteristic(ns.Relay(-0.5, 2.0), negate=True)
    assert ((-1.0, 0.0), (0.5, 0.5)) in ax_lines(fig)
    fig = plot.law_characteristic(ns.Stiction(dynamic=(-1, 1), static=(-1.5, 1.5)))
    static = [ln for ln in fig.axes[0].lines if ln.get_label() == "static"]
    assert static and min(static[0].get_ydata()) == -1.5
    fig = plot.law_characteristic(ns.Complementarity(), y_range=(-1, 1))
    segs = ax_lines(fig)
    assert ((0.0, 1.0), (0.0, 0.0)) in segs  # y > 0: λ = 0; no branch for y < 0 (ub = ∞)
    assert not any(x == (-1.0, 0.0) for x, _ in segs)
    with pytest.raises(ns.ProblemError, match="y_range"):
        plot.law_characteristic(ns.Sign(), y_range=(0.0, 1.0))


def test_law_characteristic_overlays_regularizations():
    fig = plot.law_characteristic(ns.Sign(), eps=(0.5, 0.1), y_range=(-1, 1))
    reg = {ln.get_label(): ln for ln in fig.axes[0].lines if ln.get_label().startswith("ε")}
    assert set(reg) == {"ε = 0.5", "ε = 0.1"}
    y, v = reg["ε = 0.5"].get_xdata(), reg["ε = 0.5"].get_ydata()
    np.testing.assert_allclose(v, np.clip(y / 0.5, -1, 1))


def test_concepts_one_line_per_result(watt):
    _, res = watt
    fig = plot.concepts({"a": res, "b": res}, components=[0, 1])
    assert len(fig.axes[0].lines) == 4
    fig = plot.concepts({"a": res, "b": res, "c": res}, phase=True)
    assert fig.axes[0].name == "3d" and len(fig.axes[0].lines) == 3
    with pytest.raises(ns.ProblemError, match="at least one"):
        plot.concepts({})


def _comparison():
    runs = (BackendRun("auto", "success", picked="closed_form", steps=100, time_per_step=4e-5, max_residual=1e-16,
                       loop="numpy", solve_time_per_step=2e-6),
            BackendRun("pgs", "step_failed", steps=10, time_per_step=9e-5, max_residual=1e-3, loop="numpy",
                       solve_time_per_step=5e-5),
            BackendRun("daqp", "not installed"),
            BackendRun("compiled loop", "success", picked="closed_form (compiled)", steps=100, time_per_step=1e-6,
                       max_residual=1e-16, loop="compiled"))
    return Comparison("watt", 0.01, (0.0, 1.0), 1.0, 100, runs, best="auto")


def test_backend_comparison_compares_solve_times_and_shows_the_compiled_loop_apart():
    fig = plot.backend_comparison(_comparison())
    numpy_ax, compiled_ax = fig.axes
    assert [b.get_width() for b in numpy_ax.patches] == pytest.approx([2.0, 50.0])  # solve times, not whole steps
    assert [t.get_text() for t in numpy_ax.get_yticklabels()] == ["auto (closed_form)", "pgs"]
    assert numpy_ax.patches[1].get_hatch() == "//"
    assert "solve time per step" in numpy_ax.get_title(loc="left")
    assert [b.get_width() for b in compiled_ax.patches] == pytest.approx([1.0])
    assert [t.get_text() for t in compiled_ax.get_yticklabels()] == ["compiled loop (closed_form)"]
    assert "compiled loop" in compiled_ax.get_title(loc="left") and "whole step" in compiled_ax.get_title(loc="left")
    texts = [t.get_text() for t in numpy_ax.texts]
    assert "whole step 40 µs" in texts[0]
    # every bar visible: the axis starts at least 3× below the smallest (here 1 µs, a power of ten)
    assert compiled_ax.get_xlim()[0] <= 1.0 / 3


def test_backend_comparison_of_whole_steps_when_no_solve_time_was_measured():
    runs = (BackendRun("lemke", "success", steps=10, time_per_step=3e-5, max_residual=0.0),)
    fig = plot.backend_comparison(Comparison("watt", 0.1, (0.0, 1.0), 1.0, 10, runs))
    assert len(fig.axes) == 1 and "whole step" in fig.axes[0].get_title(loc="left")
    with pytest.raises(ns.ProblemError, match="no timed run"):
        plot.backend_comparison(Comparison("watt", 0.1, (0.0, 1.0), 1.0, 0, (BackendRun("daqp", "not installed"),)))


def test_compare_backends_times_the_solves_in_one_loop_and_the_compiled_loop_apart():
    from nonsmooth.compare import compare_backends

    cmp = compare_backends("watt", h=0.01, t_end=1.0, backends=["auto", "lemke"], reference=False)
    auto, lemke, compiled = cmp.runs
    assert auto.loop == lemke.loop == "numpy" and compiled.loop == "compiled"
    assert compiled.backend == "compiled loop" and compiled.picked == "closed_form (compiled)"
    for r in (auto, lemke):
        assert r.ok and 0 < r.solve_time_per_step < r.time_per_step
    assert np.isnan(compiled.solve_time_per_step)
    no_compiled = compare_backends("watt", h=0.01, t_end=0.5, backends=["lemke"], reference=False, compiled=False)
    assert [r.loop for r in no_compiled.runs] == ["numpy"]


def test_region_map_colours_each_outcome():
    x, y = np.array([0.0, 1.0, 2.0]), np.array([10.0, 20.0])
    outcomes = np.array([["stuck", "converges", "converges"], ["stuck", "stuck", "converges"]], dtype=object)
    fig = plot.region_map(outcomes, x, y, labels={"stuck": "drill stuck"})
    mesh = fig.axes[0].collections[0]
    codes = np.asarray(mesh.get_array()).reshape(2, 3)
    np.testing.assert_array_equal(codes, [[1, 0, 0], [1, 1, 0]])  # sorted: converges=0, stuck=1
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["converges", "drill stuck"]
    with pytest.raises(ns.ProblemError, match="shape"):
        plot.region_map(outcomes.T, x, y)
    ordered = plot.region_map(outcomes, x, y, order=["stuck", "absent", "converges"])  # a classifier's order
    codes = np.asarray(ordered.axes[0].collections[0].get_array()).reshape(2, 3)
    np.testing.assert_array_equal(codes, [[0, 1, 1], [0, 0, 1]])
    assert [t.get_text() for t in ordered.axes[0].get_legend().get_texts()] == ["stuck", "converges"]


@pytest.mark.parametrize("name, title, xlabel, ylabel, curve", [
    ("drill_safe_load", "corollary: γ0 = 0, start s = y = x = 0", "c = R/L", "γ1 (load after the jump)",
     "γ1 = min(a/2, 2c²)"),
    ("drill_safe_load_theorem", "the theorem's conditions", "M (locking friction: upper bound M γ)",
     "γ1 (load after the jump)", "3(M²+2M)γ1² − 8c²γ1 + 3ac² = 0"),
    ("chua_basin", "through the equilibria", "x1", "x3", "equilibria 0, ±E"),
    ("watt_andronov_mayer", "rest segment", "A", "B", "AB = 1"),
])
def test_region_figures_quick(name, title, xlabel, ylabel, curve):
    from nonsmooth import figures

    fig = figures.draw(name, quick=True)
    ax = fig.axes[0]
    assert title in ax.get_title() and ax.get_xlabel() == xlabel and ax.get_ylabel() == ylabel
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(curve in text for text in legend), legend
    n = figures.REGIONS[name]["n"][1]
    assert np.asarray(ax.collections[0].get_array()).size == n * n  # the quick grid, every point classified


def _inside(inner, outer, tol=1.0):
    return (inner.x0 >= outer.x0 - tol and inner.x1 <= outer.x1 + tol and inner.y0 >= outer.y0 - tol
            and inner.y1 <= outer.y1 + tol)


def _overlaps(a, b):
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_overview_and_save(watt, tmp_path):
    p, res = watt
    fig = plot.overview(res, p)
    assert len(fig.axes) == 3 and fig.axes[2].name == "3d"
    assert fig._suptitle.get_text().startswith(f"watt: {p.description}\n")  # the problem's name and description
    states, lam, phase = fig.axes
    assert [line.get_label() for line in states.lines] == ["y1", "y2", "y3"]  # the paper's names
    assert states.get_ylabel() == "state" and lam.get_xlabel() == "t" and lam.get_ylabel() == "λ"
    assert (phase.get_xlabel(), phase.get_ylabel(), phase.get_zlabel()) == ("y1", "y2", "y3")
    assert min(phase.xaxis.labelpad, phase.yaxis.labelpad, phase.zaxis.labelpad) >= 8  # clear of the ticks
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in (states, lam):  # legends outside the data
        legend = ax.get_legend()
        assert legend is not None and not _overlaps(legend.get_window_extent(renderer), ax.get_window_extent(renderer))
    assert [t.get_text() for t in states.get_legend().get_texts()][0] == "sliding"
    path = plot.save(fig, tmp_path / "sub" / "watt.png")
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_overview_of_a_long_oscillating_run_shows_a_window():
    p = ns.get_problem("chua", t_span=(0.0, 40.0))
    res = ns.simulate(p.system, p.x0, p.t_span, h=1e-3, theta=0.5)
    window = plot.switching_window(res)
    assert window is not None and 0.0 < window[0] < window[1] == 40.0
    fig = plot.overview(res, p)
    states, lam, phase = fig.axes
    assert states.get_xlim() == pytest.approx(window) and lam.get_xlim() == pytest.approx(window)
    assert "the last 16 switches" in states.get_title(loc="left") and "whole run" in phase.get_title()
    assert [line.get_label() for line in states.lines] == ["x1", "x2", "x3"]
    assert plot.switching_window(ns.simulate(ns.get_problem("watt"), h=1e-2)) is None  # a few switches: all of it


def test_state_names_and_phase_names_per_problem():
    assert plot.state_names("drill", 3) == ["s", "y", "x"] and plot.state_names("watt", 3) == ["y1", "y2", "y3"]
    assert plot.state_names("chua", 3) == ["x1", "x2", "x3"]
    assert plot.state_names("drill", 4) == ["x1", "x2", "x3", "x4"]  # names of another length are not used
    assert plot.state_names(ns.get_problem("two_masses"), 4) == ["x1", "x2", "v1", "v2"]
    for name in ns.list_problems():  # every registered problem names its states
        p = ns.get_problem(name)
        assert len(p.state_names) == p.x0.size and p.phase_name in ("sliding", "stuck")
    assert plot.phase_name("drill") == plot.phase_name("stiction") == plot.phase_name("two_masses") == "stuck"
    assert plot.phase_name("watt") == plot.phase_name("chua") == plot.phase_name(None) == "sliding"


def test_a_stuck_drill_is_shaded_stuck():
    p = ns.get_problem("drill", gamma1=1.2, t_span=(0.0, 8.0))
    res = ns.simulate(p.system, p.x0, p.t_span, h=1e-2)
    assert res.mode[-1, 0] == 0  # stuck at s = c
    fig = plot.time_series(res, problem=p)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["stuck", "s", "y", "x"]
    fig = plot.multiplier(res, p)
    assert "stuck" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    fig = plot.time_series(res, problem=p, phase_label="at rest")
    assert fig.axes[0].get_legend().get_texts()[0].get_text() == "at rest"


def test_watt_ode45_zooms_where_the_inclusion_slides_and_the_ode_chatters():
    from nonsmooth import figures

    t, x, exact, (a, b) = figures.watt_ode45_data(quick=True)
    intervals = plot.sliding_intervals(exact.t, exact.mode[:, 0])
    assert any(lo < a < b < hi for lo, hi in intervals)  # inside one sliding interval of the exact solution
    keep = (exact.t >= a) & (exact.t <= b)
    assert np.abs(exact.x[keep, 0]).max() < 1e-15  # the inclusion: y1 = 0 there (to rounding)
    y = x[(t >= a) & (t <= b), 0]
    assert 0 < np.abs(y).max() < 5 * figures.ODE_STEP  # the ODE stays near 0 ...
    assert figures._turns(y) >= 10  # ... and chatters (changes direction again and again), it does not rise
    fig = figures.watt_ode45(quick=True)
    assert fig.axes[1].get_xlim() == pytest.approx((a, b)) and "chatters" in fig.axes[1].get_title()


def test_chatter_window_avoids_the_first_crossing_and_short_intervals():
    from nonsmooth import figures

    t = np.arange(0.0, 20.0, 0.01)
    y = np.where(t > 8, 1e-3 * (-1.0) ** np.arange(t.size), 0.1 * t)
    a, b = figures.chatter_window([(0.2, 0.2), (3.0, 3.05), (8.0, 20.0)], t, y, 0.01)
    assert 8.0 < a < b < 20.0 and b - a == pytest.approx(0.4)
    with pytest.raises(ns.ProblemError, match="no sliding interval"):
        figures.chatter_window([(0.2, 0.2)], t, y, 0.01)
