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
    runs = (BackendRun("auto", "success", picked="closed_form (compiled)", steps=100, time_per_step=1e-6,
                       max_residual=1e-16),
            BackendRun("pgs", "step_failed", steps=10, time_per_step=5e-5, max_residual=1e-3),
            BackendRun("daqp", "not installed"))
    return Comparison("watt", 0.01, (0.0, 1.0), 1.0, 100, runs, best="auto")


def test_backend_comparison_bars_only_for_timed_runs():
    fig = plot.backend_comparison(_comparison())
    ax = fig.axes[0]
    widths = [b.get_width() for b in ax.patches]
    assert widths == pytest.approx([1.0, 50.0])
    assert [t.get_text() for t in ax.get_yticklabels()] == ["auto", "pgs"]
    assert ax.patches[1].get_hatch() == "//"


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


def test_overview_and_save(watt, tmp_path):
    p, res = watt
    fig = plot.overview(res, p, title="watt")
    assert len(fig.axes) == 3 and fig.axes[2].name == "3d"
    path = plot.save(fig, tmp_path / "sub" / "watt.png")
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
