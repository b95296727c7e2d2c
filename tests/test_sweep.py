"""Region sweeps: chunked batches, outcomes and classifiers, the store, xarray and Dask.

The store is resumed after a SIGKILL and refused when made by another sweep; a real Dask
cluster on loopback gives the local result.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import nonsmooth as ns
from nonsmooth.sweep import final_state, sweep

pytest.importorskip("zarr")

WATT = {"A": [0.5, 1.5, 2.5], "B": [1.1, 2.0]}
SHORT = {"h": 1e-2, "t_span": (0.0, 5.0)}


def test_default_outcome_is_the_final_state_of_each_point():
    res = sweep("watt", WATT, simulate_options=SHORT, chunk_size=4)
    assert res.outcomes.shape == (3, 2, 3) and res.names == ("A", "B") and not res.failures
    assert res.n_computed == 6 and res.n_loaded == 0 and res.labels is None
    alone = ns.simulate_batch("watt", params={"A": [2.5], "B": [1.1]}, t_span=(0.0, 5.0), h=1e-2)
    np.testing.assert_array_equal(res.outcomes[2, 0], alone.x_final[0])  # chunks do not mix members
    assert not np.array_equal(res.outcomes[2, 0], res.outcomes[2, 1])


def test_scale_reaches_the_batches():
    """``simulate_options["scale"]`` is checked up front and is among the options every batch ran with."""
    with pytest.raises(ns.ProblemError, match="scale must be a positive"):
        sweep("watt", WATT, simulate_options={**SHORT, "scale": 0.0})
    res = sweep("watt", {"A": [2.5], "B": [1.1]}, simulate_options={**SHORT, "scale": 1e8})
    assert res.options["scale"] == 1e8


def test_initial_states_are_an_axis():
    x0 = np.array([[-0.5, 1.0, 1.2], [0.3, 0.0, -0.4]])
    res = sweep("watt", {"A": [1.5, 2.0]}, x0=x0, simulate_options=SHORT)
    assert res.names == ("A", "x0") and res.outcomes.shape == (2, 2, 3)
    np.testing.assert_array_equal(res.x0, x0)
    alone = ns.simulate_batch("watt", x0=x0[1:], params={"A": [2.0]}, t_span=(0.0, 5.0), h=1e-2)
    np.testing.assert_array_equal(res.outcomes[1, 1], alone.x_final[0])
    starts_only = sweep("chua", {}, x0=x0, simulate_options={"t_span": (0.0, 1.0)})  # no parameter axis at all
    assert starts_only.names == ("x0",) and starts_only.outcomes.shape == (2, 3)


def test_drill_classifier_on_known_points():
    # the corollary's setting: γ0 = 0, the load applied at t = 0 to the drill at rest at s = y = x = 0
    grid = {"c": [1.0], "gamma1": [0.5, 1.2], "gamma0": [0.0], "tau": [0.0]}
    res = sweep("drill", grid, x0=[0.0, 0.0, 0.0], outcome="classify",
                simulate_options={"h": 0.05, "t_span": (0.0, 100.0)})
    assert res.labels[0] == "reaches the γ1 equilibrium" and res.labels[1] == "stuck at s = c"
    assert res.outcomes.dtype == np.int8 and res.outcomes[0, :, 0, 0].tolist() == [0, 1]
    early = sweep("drill", grid, x0=[0.0, 0.0, 0.0], outcome="classify",
                  simulate_options={"h": 0.05, "t_span": (0.0, 2.0)})
    assert early.categories()[0, 0, 0, 0] == "still moving"  # γ1 = 0.5 has not arrived by t = 2


def test_chua_classifier_on_known_starts():
    p = ns.get_problem("chua")
    starts = np.array([p.facts["hidden_start"], [0.05, 0.0, 0.0], [20.0, 0.0, 0.0]])
    res = sweep("chua", {}, x0=starts, outcome="classify", simulate_options={"t_span": (0.0, 40.0)})
    assert res.categories().tolist() == ["hidden attractor", "origin", "diverges"]


def test_watt_classifier_against_andronov_mayer():
    res = sweep("watt", {"A": [1.5, 0.3], "B": [1.1, 0.5]}, outcome="classify",
                simulate_options={"h": 1e-2, "t_span": (0.0, 120.0)})
    cats = res.categories()
    assert cats[0, 0] == "approaches the rest segment"  # AB = 1.65 > 1, the paper's values
    assert cats[1, 1] == "moves away"  # AB = 0.15: the linear part is unstable


def test_bad_points_are_recorded_failures_not_fatal():
    res = sweep("drill", {"gamma0": [0.3, 1.5]}, simulate_options={"h": 0.05, "t_span": (0.0, 2.0)})
    assert list(res.failures) == [(1,)] and "gamma0 must be < a/2" in res.failures[(1,)]
    assert np.all(np.isfinite(res.outcomes[0])) and np.all(np.isnan(res.outcomes[1]))


def fails_for_large_A(batch):
    """An outcome that raises for any chunk holding a member with A > 2 (module-level: picklable)."""
    if np.any(batch.params["A"] > 2):
        raise RuntimeError("broken outcome")
    return final_state(batch)


def test_a_crashing_chunk_is_retried_then_recorded():
    res = sweep("watt", {"A": [1.0, 3.0], "B": [1.1, 2.0]}, simulate_options=SHORT, outcome=fails_for_large_A,
                chunk_size=2)
    assert sorted(res.failures) == [(1, 0), (1, 1)]
    assert "chunk failed: RuntimeError: broken outcome (after 2 attempts)" in res.failures[(1, 0)]
    assert np.all(np.isnan(res.outcomes[1])) and np.all(np.isfinite(res.outcomes[0]))


@pytest.mark.parametrize("kwargs, match", [
    (dict(grid={"Z": [1.0]}), r"has no parameter 'Z' to sweep; its parameters: A, B"),
    (dict(grid={"x0": [1.0]}), r"initial states are the x0= argument"),
    (dict(grid={}), r"non-empty unless x0 is a \(K, n\) axis"),
    (dict(grid={"A": []}), r"grid\['A'\] is empty"),
    (dict(grid={"A": ["fast"]}), r"grid\['A'\] must be a real vector"),
    (dict(grid={"A": [1.0]}, simulate_options={"dt": 1}), r"unknown simulate_options 'dt'; .* h, theta"),
    (dict(grid={"A": [1.0]}, simulate_options={"h": -1}), r"h must be a positive"),
    (dict(grid={"A": [1.0]}, simulate_options={"theta": 7.0}), r"theta must be a number in \[0, 1\]"),
    (dict(grid={"A": [1.0]}, chunk_size=0), r"chunk_size must be a positive integer"),
    (dict(grid={"A": [1.0]}, x0=[[1.0, 2.0]]), r"x0 must have shape \(any, 3\)"),
    (dict(grid={"A": [1.0]}, outcome="nope"), r"outcome must be 'final_state', 'classify'"),
    (dict(grid={"A": [1.0]}, outcome=lambda b: b.x_final[:1, 0].repeat(2)), r"one row per member \(1\)"),
    (dict(grid={"A": [1.0]}, time_limit=5.0), r"time_limit needs client="),
])
def test_bad_input_is_refused_by_name(kwargs, match):
    kwargs.setdefault("simulate_options", SHORT)
    with pytest.raises(ns.ProblemError, match=match):
        sweep("watt", **kwargs)


def test_a_problem_without_classifier_says_so():
    with pytest.raises(ns.ProblemError, match="'two_masses' has no classifier"):
        sweep("two_masses", {"k1": [1.0]}, outcome="classify")


def test_store_is_written_resumed_and_read_by_xarray(tmp_path):
    xr = pytest.importorskip("xarray")
    import zarr

    store = tmp_path / "watt.zarr"
    first = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", store=store, chunk_size=2)
    assert first.n_computed == 6 and first.n_loaded == 0
    # a chunk lost (as if the process died before writing it): only it is computed again
    group = zarr.open_group(str(store), mode="r+")
    group["done"][2, :] = False
    group["outcome"][2, :] = -1
    again = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", store=store)
    assert again.n_loaded == 4 and again.n_computed == 2
    np.testing.assert_array_equal(again.outcomes, first.outcomes)
    loaded = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", store=store)
    assert loaded.n_loaded == 6 and loaded.n_computed == 0 and loaded.extras["steps"] == 0
    # the store is a labelled dataset for any zarr reader, the result one for xarray
    ds = xr.open_zarr(str(store), consolidated=False)
    np.testing.assert_array_equal(ds["A"].values, WATT["A"])
    np.testing.assert_array_equal(ds["outcome"].values, first.outcomes)
    assert ds.attrs["nonsmooth_sweep"]["problem"] == "watt"
    assert ds.attrs["nonsmooth_sweep"]["options"]["h"] == 0.01
    assert ds.attrs["nonsmooth_sweep"]["package_version"] == ns.__version__
    view = loaded.to_xarray()
    assert view["outcome"].dims == ("A", "B") and list(view.coords["B"].values) == WATT["B"]
    assert int(view["outcome"].sel(A=1.5, B=1.1)) == first.outcomes[1, 0]
    assert view["outcome"].attrs["flag_meanings"].split()[0] == "approaches_the_rest_segment"


def test_final_states_in_xarray_have_a_state_axis():
    pytest.importorskip("xarray")
    ds = sweep("watt", {"A": [1.5]}, x0=[[-0.5, 1.0, 1.2], [0.1, 0.2, 0.3]], simulate_options=SHORT).to_xarray()
    assert ds["outcome"].dims == ("A", "x0", "state")
    assert list(ds.coords["state"].values) == ["y1", "y2", "y3"]
    assert ds["initial_state"].values[1].tolist() == [0.1, 0.2, 0.3]


def test_a_store_of_another_sweep_is_refused(tmp_path):
    store = tmp_path / "s.zarr"
    sweep("watt", WATT, simulate_options=SHORT, store=store)
    for kwargs, match in [
        (dict(simulate_options={"h": 2e-2, "t_span": (0.0, 5.0)}), r"options: the store has .*'h': 0.01"),
        (dict(grid={"A": [0.5, 1.5, 2.6], "B": [1.1, 2.0]}), r"grid\['A'\]: the store's values differ"),
        (dict(outcome="classify"), r"outcome: the store has 'nonsmooth.sweep:final_state'"),
        (dict(chunk_size=1), r"chunk_size: the store's chunks are"),
        (dict(x0=[0.0, 0.0, 0.1]), r"x0_shared"),
    ]:
        args = {"grid": WATT, "simulate_options": SHORT, **kwargs}
        with pytest.raises(ns.ProblemError, match=match):
            sweep("watt", args.pop("grid"), store=store, **args)
    with pytest.raises(ns.ProblemError, match="problem: the store has 'watt'"):
        sweep("chua", {"alpha": [8.4562]}, simulate_options=SHORT, store=store)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("not a sweep")
    with pytest.raises(ns.ProblemError, match="is not a sweep store"):
        sweep("watt", WATT, simulate_options=SHORT, store=other)
    (tmp_path / "file.zarr").write_text("")
    with pytest.raises(ns.ProblemError, match="store must be a directory"):
        sweep("watt", WATT, simulate_options=SHORT, store=tmp_path / "file.zarr")


KILLED = {"A": np.linspace(0.5, 3.0, 8).tolist(), "B": np.linspace(0.5, 3.0, 8).tolist()}
#: ≈ 70 ms a point (2.4 million steps), ≈ 4.5 s for the 64: the kill after 8 points leaves most of them undone even
#: when the store's reads are slow or fail for a while (at 60 s a point, 18 ms, a clean clone's run once saw the
#: whole sweep written before the kill landed).
KILLED_OPTIONS = {"h": 1e-4, "t_span": (0.0, 240.0)}


def test_a_sweep_killed_midway_resumes_without_recomputing(tmp_path):
    import zarr

    store = tmp_path / "killed.zarr"
    script = textwrap.dedent(f"""
        import nonsmooth as ns
        ns.sweep("watt", {KILLED!r}, simulate_options={KILLED_OPTIONS!r}, store={str(store)!r}, chunk_size=2)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    total = 64
    done = 0
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                done = int(np.sum(zarr.open_group(str(store), mode="r")["done"][...]))
            except Exception:  # not created yet
                done = 0
            if done >= 8:
                break
            time.sleep(0.01)
        assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.stderr.read()!r}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    written = int(np.sum(zarr.open_group(str(store), mode="r")["done"][...]))
    assert 8 <= written < total
    resumed = sweep("watt", KILLED, simulate_options=KILLED_OPTIONS, store=store)
    assert resumed.n_loaded == written and resumed.n_computed == total - written
    whole = sweep("watt", KILLED, simulate_options=KILLED_OPTIONS, chunk_size=2)
    np.testing.assert_array_equal(resumed.outcomes, whole.outcomes)


def test_dask_local_cluster_on_loopback_gives_the_local_result(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", chunk_size=2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", chunk_size=2, client=client)
            assert len(client.scheduler_info()["workers"]) == 1
            assert client.run(os.getpid) and list(client.run(os.getpid).values())[0] != os.getpid()
        # a scheduler address: the sweep connects, and closes its own client
        stored = sweep("watt", WATT, simulate_options=SHORT, outcome="classify", chunk_size=2,
                       client=cluster.scheduler_address, store=tmp_path / "dask.zarr")
    assert remote.extras["client"].startswith("tcp://127.0.0.1")
    np.testing.assert_array_equal(remote.outcomes, local.outcomes)
    np.testing.assert_array_equal(stored.outcomes, local.outcomes)
    assert stored.n_computed == 6


def test_check_region_reclassifies_a_sample_with_a_finer_step_and_a_longer_run():
    from nonsmooth.figures import check_region

    report = check_region("drill_safe_load", sample=40, seed=1)
    assert report["points"] == 40 and sum(report["classes"].values()) == 40
    assert report["finer_h"] == 40  # h = 0.1 decides the drill's convergence as h = 0.02 does
    assert report["longer_t"] == 40 - sum(1 for d in report["disagree"] if d[3] == "longer t")


def hangs_on_chunks(batch):
    """An outcome that hangs (3 s) on any chunk of more than one member: the one-point probe passes."""
    if batch.size > 1:
        time.sleep(3.0)
    return final_state(batch)


def test_time_limit_cancels_hung_chunks_on_dask_and_records_them():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        t0 = time.monotonic()
        res = sweep("watt", WATT, simulate_options=SHORT, outcome=hangs_on_chunks, chunk_size=3, client=client,
                    time_limit=0.5)
        assert time.monotonic() - t0 < 2.5  # did not wait for the hung chunks
    assert len(res.failures) == 6 and all("time_limit = 0.5 s" in m for m in res.failures.values())
    assert np.all(np.isnan(res.outcomes))


def test_settling_members_stop_early_with_the_same_drill_classes():
    grid = {"c": np.linspace(0.3, 1.4, 6), "gamma1": np.linspace(0.2, 1.25, 6), "gamma0": [0.0], "tau": [0.0]}
    opts = {"h": 0.1, "t_span": (0.0, 100.0)}
    full = ns.sweep("drill", grid, x0=np.zeros(3), outcome="classify", simulate_options=opts, progress=False)
    early = ns.sweep("drill", grid, x0=np.zeros(3), outcome="classify", progress=False,
                     simulate_options={**opts, "settle_tol": 1e-10, "settle_from": 2.0})
    np.testing.assert_array_equal(early.categories(), full.categories())
    assert {"reaches the γ1 equilibrium", "stuck at s = c"} <= set(np.ravel(full.categories()))
    with pytest.raises(ns.ProblemError, match="settle_tol must be a positive"):
        ns.sweep("drill", grid, outcome="classify", simulate_options={**opts, "settle_tol": -1.0}, progress=False)
