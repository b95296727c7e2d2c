"""Results a scientist can use: the continuous extension, files with provenance, xarray (issue 13)."""

import json
import sys

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER, RunStatus, write_result

ROW_FIELDS = ("t", "x", "lam", "y", "mode", "residual", "iterations", "newton_iterations", "ambiguous")


@pytest.fixture(scope="module")
def watt():
    return ns.get_problem("watt")


@pytest.fixture(scope="module")
def stepped(watt):
    return ns.simulate(watt, t_span=(0.0, 4.0), h=1e-2)


def y2_level(t, x):
    return x[1] - 1.5


@pytest.fixture(scope="module")
def event_run(watt):
    """The event method with a user event and sliding phases (switching events too)."""
    return ns.simulate(watt, t_span=(0.0, 12.0), method="event", rtol=1e-10, atol=1e-12, events=[y2_level])


@pytest.fixture(scope="module")
def regularized_run(watt):
    return ns.simulate(watt, t_span=(0.0, 4.0), method="regularized", eps=1e-3, rtol=1e-8, atol=1e-10)


def assert_same_result(a, b):
    for k in ROW_FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert np.array_equal(x, y, equal_nan=True), k
    assert len(a.t_events) == len(b.t_events)
    for (ta, xa), (tb, xb) in zip(zip(a.t_events, a.x_events), zip(b.t_events, b.x_events)):
        assert np.array_equal(ta, tb) and np.array_equal(xa, xb) and xa.shape == xb.shape
    assert [(e.t, e.kind, e.component) for e in a.events] == [(e.t, e.kind, e.component) for e in b.events]
    assert all(np.array_equal(e.x, f.x) for e, f in zip(a.events, b.events))
    assert (a.success, a.status, a.message, a.method, a.backend, a.n_steps, a.wall_time) == \
           (b.success, b.status, b.message, b.method, b.backend, b.n_steps, b.wall_time)
    assert a.meta == b.meta


# -- sol(t) -------------------------------------------------------------------------------------

def test_timestepping_sol_is_the_linear_interpolant_of_the_steps(stepped):
    res = stepped
    assert np.array_equal(res.sol(res.t), res.x)  # exact at the steps
    mid = 0.5 * (res.t[:-1] + res.t[1:])
    np.testing.assert_allclose(res.sol(mid), 0.5 * (res.x[:-1] + res.x[1:]), rtol=0, atol=1e-14)
    assert res.sol(1.005).shape == (3,) and res.sol([1.0, 2.0]).shape == (2, 3)


def test_event_sol_is_the_dense_output_and_sliding_is_on_the_surface(event_run):
    res = event_run
    assert res.extras["dense"] is not None
    np.testing.assert_allclose(res.sol(res.t), res.x, rtol=0, atol=1e-10)
    # between the saved points it follows the arcs, not a chord: compare with a t_eval run
    times = np.linspace(0.0, 12.0, 977)
    again = ns.simulate(ns.get_problem("watt"), t_span=(0.0, 12.0), method="event", rtol=1e-10, atol=1e-12,
                        t_eval=times)
    np.testing.assert_allclose(res.sol(times), again.x, rtol=0, atol=1e-12)
    sliding = res.extras["dense"].mode(times) == MODE_INTERIOR
    assert sliding.sum() > 100  # the Watt governor slides
    assert np.max(np.abs(res.sol(times[sliding])[:, 0])) < 1e-15  # y = y1 = 0 exactly there


def test_event_default_output_is_dense_enough_to_plot(event_run):
    res = event_run
    assert res.t.size >= 1000
    assert np.max(np.diff(res.t)) <= 12.0 / 1000 * (1 + 1e-12)
    for ev in res.events:  # every event time twice: λ and the mode jump there
        assert np.count_nonzero(res.t == ev.t) == 2


def test_regularized_sol_is_scipys_dense_output(regularized_run):
    res = regularized_run
    np.testing.assert_allclose(res.sol(res.t), res.x, rtol=0, atol=1e-12)
    mid = 0.5 * (res.t[:-1] + res.t[1:])
    chord = 0.5 * (res.x[:-1] + res.x[1:])
    assert np.max(np.abs(res.sol(mid) - chord)) > 1e-6  # a curve through the steps, not the chords


@pytest.mark.parametrize("t", [-0.1, 4.5, np.nan, [1.0, 5.0]])
def test_sol_outside_the_run_names_the_time(stepped, t):
    with pytest.raises(ns.ProblemError, match=r"sol\(t\): t = .* is outside the result's time span \[0.0, 4.0\]"):
        stepped.sol(t)


def test_sol_rejects_non_times(stepped):
    with pytest.raises(ns.ProblemError, match="1-D array"):
        stepped.sol(np.zeros((2, 2)))
    with pytest.raises(ns.ProblemError, match="must be a number"):
        stepped.sol("later")


def test_sol_after_a_terminal_event_ends_at_the_event(watt):
    def y2_up(t, x):
        return x[1] - 1.5

    y2_up.terminal = True
    res = ns.simulate(watt, method="event", rtol=1e-10, atol=1e-12, events=y2_up)
    assert res.time_span() == (0.0, res.t_events[0][0])
    with pytest.raises(ns.ProblemError, match="outside"):
        res.sol(res.t_events[0][0] + 1e-3)


def test_summary_counts_the_user_events(event_run, stepped):
    assert f"user events {event_run.t_events[0].size} × events[0] (y2_level)" in event_run.summary()
    assert "user events" not in stepped.summary()


# -- metadata ---------------------------------------------------------------------------------

def test_meta_says_how_to_rerun(stepped, event_run):
    meta = stepped.meta
    assert meta["method"] == "timestepping" and meta["problem"] == {"name": "watt", "params": {"A": 1.5, "B": 1.1}}
    assert meta["options"]["h"] == 1e-2 and meta["options"]["theta"] == 1.0 and meta["options"]["backend"] == "auto"
    assert meta["x0"] == [-0.5, 1.0, 1.2] and meta["t_span"] == [0.0, 4.0]
    assert meta["state_names"] == ["y1", "y2", "y3"] and meta["output_names"] == ["y1"]
    assert meta["nonsmooth_version"] == ns.__version__
    json.dumps(meta, allow_nan=False)  # plain JSON types
    ev = event_run.meta
    assert ev["options"]["rtol"] == 1e-10 and ev["options"]["integrator"] == "DOP853"
    assert ev["events"] == ["events[0] (y2_level)"] and "events" not in ev["options"]


def test_meta_records_deprecated_save_at_as_t_eval(watt):
    with pytest.warns(DeprecationWarning, match="save_at"):
        res = ns.simulate(watt, t_span=(0.0, 1.0), h=1e-2, save_at=[0.0, 0.5, 1.0])
    assert res.meta["options"]["t_eval"] == [0.0, 0.5, 1.0] and "save_at" not in res.meta["options"]


def test_a_run_stopped_by_a_terminal_event_is_not_judged_by_the_problems_facts(watt):
    def y2_up(t, x):
        return x[1] - 1.5

    y2_up.terminal = True
    res = ns.simulate(watt, h=1e-3, events=y2_up)  # the governor's own start and span, stopped at t ≈ 0.37
    assert res.status == RunStatus.TERMINATED and "expectation" not in res.extras
    assert "WARNING" not in res.summary()


def test_meta_of_a_bare_system_names_states_x1_to_xn():
    sys_ = ns.LinearSystem(A=[[0.0, 1.0], [-1.0, 0.0]], B=[[0.0], [-1.0]], C=[[0.0, 1.0]], law=ns.Sign())
    res = ns.simulate(sys_, [1.0, 0.0], (0.0, 1.0), h=0.1, compiled=False)
    assert res.meta["problem"] is None and res.meta["system"] == "LinearSystem"
    assert res.meta["state_names"] == ["x1", "x2"] and res.meta["output_names"] == ["y1"]
    assert res.meta["options"]["compiled"] is False


# -- files ------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".npz", ".csv"])
@pytest.mark.parametrize("which", ["stepped", "event_run", "regularized_run"])
def test_save_and_load_round_trip_exactly(which, suffix, tmp_path, request):
    res = request.getfixturevalue(which)
    path = res.save(tmp_path / "sub" / f"run{suffix}")
    back = ns.load(path)
    assert_same_result(res, back)
    assert isinstance(back.status, RunStatus)


def test_terminated_run_round_trips_its_status_and_events(watt, tmp_path):
    def y2_level_twice(t, x):
        return x[1] - 1.5

    y2_level_twice.terminal = 2
    res = ns.simulate(watt, method="event", rtol=1e-9, atol=1e-11, events=[y2_level_twice, y2_level])
    assert res.status == RunStatus.TERMINATED and len(res.t_events[0]) == 2
    for suffix in (".npz", ".csv"):
        back = ns.load(res.save(tmp_path / f"term{suffix}"))
        assert_same_result(res, back)
        assert back.status == RunStatus.TERMINATED and "y2_level_twice" in back.message


def test_csv_has_the_states_names_as_columns_and_loads_with_numpy(stepped, tmp_path):
    path = stepped.save(tmp_path / "w.csv")
    header = open(path).readline().strip().split(",")
    assert header == ["t", "y1", "y2", "y3", "lam[y1]", "y[y1]", "mode[y1]", "residual", "iterations",
                      "newton_iterations", "ambiguous"]
    table = np.loadtxt(path, delimiter=",", skiprows=1)  # the metadata line is a '#' comment
    assert np.array_equal(table[:, 1:4], stepped.x)


def test_write_result_is_save(stepped, tmp_path):
    assert_same_result(ns.load(write_result(stepped, tmp_path / "a.npz")), ns.load(stepped.save(tmp_path / "b.npz")))
    data = np.load(tmp_path / "a.npz")
    assert str(data["status"]) == "success" and np.array_equal(data["x"], stepped.x)


@pytest.mark.parametrize("method, options", [
    ("timestepping", dict(h=1e-2)),
    ("event", dict(rtol=1e-9, atol=1e-11)),
    ("regularized", dict(eps=1e-3, rtol=1e-7, atol=1e-9)),
])
def test_rerun_from_the_metadata_of_a_loaded_file_gives_the_same_trajectory(method, options, tmp_path):
    res = ns.simulate(ns.get_problem("watt", A=2.0), t_span=(0.0, 3.0), method=method, **options)
    meta = ns.load(res.save(tmp_path / "r.npz")).meta
    problem = ns.get_problem(meta["problem"]["name"], **meta["problem"]["params"])
    again = ns.simulate(problem, meta["x0"], meta["t_span"], method=meta["method"], **meta["options"])
    assert np.array_equal(again.t, res.t) and np.array_equal(again.x, res.x)


def test_load_refuses_what_it_did_not_write(tmp_path):
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ns.ProblemError, match="not a result written by SimulationResult.save"):
        ns.load(tmp_path / "other.npz")
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ns.ProblemError, match="not a result written by SimulationResult.save"):
        ns.load(tmp_path / "other.csv")
    with pytest.raises(ns.ProblemError, match="must end in .npz or .csv"):
        ns.load(tmp_path / "run.txt")
    with pytest.raises(ns.ProblemError, match="no such file"):
        ns.load(tmp_path / "missing.npz")


def test_save_refuses_other_suffixes_and_colliding_columns(stepped, tmp_path):
    with pytest.raises(ns.ProblemError, match="must end in .npz or .csv"):
        stepped.save(tmp_path / "run.json")
    import dataclasses

    clash = dataclasses.replace(stepped, meta={**stepped.meta, "state_names": ["a", "a", "b"]})
    with pytest.raises(ns.ProblemError, match="'a'"):
        clash.save(tmp_path / "clash.csv")


# -- xarray -----------------------------------------------------------------------------------

def test_to_xarray_has_time_and_named_states(stepped):
    pytest.importorskip("xarray")
    ds = stepped.to_xarray()
    assert list(ds["state"].values) == ["y1", "y2", "y3"] and list(ds["output"].values) == ["y1"]
    assert np.array_equal(ds["t"].values, stepped.t)
    assert np.array_equal(ds["x"].sel(state="y2").values, stepped.x[:, 1])
    assert np.array_equal(ds["lam"].sel(output="y1").values, stepped.lam[:, 0])
    assert np.array_equal(ds["y"].values, stepped.y) and ds["mode"].dtype == np.int8
    assert ds.attrs["method"] == "timestepping" and json.loads(ds.attrs["meta"]) == stepped.meta


def test_to_xarray_without_xarray_says_how_to_install(stepped, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray now raises ImportError
    with pytest.raises(ImportError, match=r"pip install nonsmooth\[io\]"):
        stepped.to_xarray()


# -- what the regularized method reports (issue 14) -------------------------------------------

def test_regularized_complementarity_reports_the_lower_bound_and_the_penetration():
    # a ball on the ground: 0 <= height ⊥ contact force >= 0, the force a penalty max(0, -y)/eps
    ball = ns.LinearSystem(A=[[0.0, 1.0], [0.0, 0.0]], B=[[0.0], [1.0]], C=[[1.0, 0.0]],
                           law=ns.Complementarity(), a=[0.0, -9.81])
    eps = 1e-3
    res = ns.simulate(ball, [0.5, 0.0], (0.0, 1.0), method="regularized", eps=eps, rtol=1e-9, atol=1e-11)
    free = res.y[:, 0] > 0
    assert free.any() and (~free).any()
    assert np.all(res.mode[free, 0] == MODE_LOWER) and np.all(res.lam[free, 0] == 0)  # λ = 0: the lower bound
    assert not np.any(res.mode == MODE_UPPER)  # [0, ∞) has no upper bound to be at
    contact = res.lam[:, 0] > 0
    assert np.all(res.mode[contact, 0] == MODE_INTERIOR)
    # what it satisfies: the law up to the penetration |y| = eps λ, not exactly
    np.testing.assert_allclose(res.residual[contact], np.abs(res.y[contact, 0]), rtol=1e-12)
    np.testing.assert_allclose(res.residual[contact], eps * res.lam[contact, 0], rtol=1e-9)
    assert np.all(res.residual[free] == 0) and res.max_residual > 1e-3


def test_regularized_relay_residual_is_the_boundary_layer(regularized_run):
    res = regularized_run
    layer = np.abs(res.y[:, 0]) < 1e-3
    assert layer.sum() > 3 and np.all(res.mode[layer, 0] == MODE_INTERIOR)
    # λ = y/ε there: it misses Sign(y) = sign(y) by |y| in λ + y, or by 1 − |λ| when that is less
    y, lam = res.y[layer, 0], res.lam[layer, 0]
    np.testing.assert_allclose(lam, y / 1e-3, rtol=1e-12)
    np.testing.assert_allclose(res.residual[layer], np.minimum(np.abs(y), 1 - np.abs(lam)), rtol=1e-9)
    outside = ~layer
    assert np.all(res.residual[outside] == 0)
    assert np.all(res.mode[outside, 0] == np.where(res.y[outside, 0] > 0, MODE_UPPER, MODE_LOWER))
