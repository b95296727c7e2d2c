"""Batches: every member is what ``simulate`` gives for it alone; failures stay with their member."""

import numpy as np
import pytest

import nonsmooth as ns

numba_models = pytest.importorskip("numba_models")


def member_matches(batch, i, r, atol):
    """Member ``i`` of ``batch`` against ``simulate``'s result ``r`` for it alone: final state, summaries."""
    assert batch.success[i] and r.success
    np.testing.assert_allclose(batch.x_final[i], r.x[-1], rtol=0, atol=atol)
    np.testing.assert_allclose(batch.lam_final[i], r.lam[-1], rtol=0, atol=atol)
    np.testing.assert_allclose(batch.x_min[i], r.x[1:].min(axis=0), rtol=0, atol=atol)
    np.testing.assert_allclose(batch.x_max[i], r.x[1:].max(axis=0), rtol=0, atol=atol)
    switched = np.any(r.mode[2:] != r.mode[1:-1], axis=1)
    assert batch.n_switches[i] == int(switched.sum())
    interior = np.any(r.mode[1:] == ns.results.MODE_INTERIOR, axis=1)
    assert batch.sliding_fraction[i] == pytest.approx(interior.mean(), abs=1e-12)
    if interior.any():
        assert batch.first_arrival[i] == pytest.approx(r.t[1:][interior][0], abs=1e-12)
    else:
        assert np.isnan(batch.first_arrival[i])


def _members_match(batch, runs, atol):
    for i, r in enumerate(runs):
        member_matches(batch, i, r, atol)


@pytest.mark.parametrize("name", ["watt", "chua", "stiction"])
def test_lti_members_equal_simulate(name):
    p = ns.get_problem(name, t_span=(0.0, 5.0))
    rng = np.random.default_rng(1)
    x0 = p.x0 + 0.2 * rng.normal(size=(6, p.x0.size))
    if name == "stiction":
        x0[:, 1] = 0.0
    batch = ns.simulate_batch(p, x0=x0)
    runs = [ns.simulate(p, x0=row) for row in x0]
    _members_match(batch, runs, atol=1e-12)


def test_members_take_the_runs_scale():
    """``scale`` reaches the batch kernels: the Watt members' with ``scale = 1e8`` are ``simulate(scale=1e8)``'s.

    Those differ from the default's (5 modes of one run), so a kernel that dropped ``scale`` fails here.
    """
    p = ns.get_problem("watt", t_span=(0.0, 5.0))
    x0 = p.x0 + 0.1 * np.random.default_rng(2).normal(size=(3, p.x0.size))
    batch = ns.simulate_batch(p, x0=x0, scale=1e8)
    runs = [ns.simulate(p, x0=row, scale=1e8) for row in x0]
    _members_match(batch, runs, atol=1e-12)
    default = ns.simulate(p, x0=x0[0])
    assert not np.array_equal(default.mode, runs[0].mode)


def test_problem_parameters_and_their_own_start():
    g1 = np.array([0.2, 0.5, 0.8, 1.2])  # 1.2 > a/2: the drill sticks
    batch = ns.simulate_batch("drill", params={"gamma1": g1, "M": [5.0, 4.0, 6.0, 5.0]}, t_span=(0.0, 8.0))
    runs = [ns.simulate(ns.get_problem("drill", gamma1=g, M=M, t_span=(0.0, 8.0)))
            for g, M in zip(g1, [5.0, 4.0, 6.0, 5.0])]
    _members_match(batch, runs, atol=1e-10)
    assert batch.sliding_fraction[3] > 0.5 and batch.sliding_fraction[0] == 0.0
    starts = ns.simulate_batch("drill", params={"gamma0": [0.1, 0.5]}, t_span=(0.0, 0.5))
    np.testing.assert_allclose(starts.x_min[:, 0], [ns.get_problem("drill", gamma0=g).x0[0] for g in (0.1, 0.5)],
                               atol=1e-9)  # each member started at its own γ0 equilibrium


def test_system_args_as_an_array_and_t_eval():
    system = ns.NonlinearSystem(numba_models.f, [[0.0], [-1.0]], numba_models.g,
                                ns.Relay(numba_models.lb, numba_models.ub), args=[1.0, 0.1, 0.3])
    P = np.array([[1.0, 0.1, 0.3], [2.0, 0.0, 0.1], [0.5, 0.3, 0.6]])
    t_eval = np.linspace(0.0, 6.0, 13)
    batch = ns.simulate_batch(system, [1.0, 0.0], (0.0, 6.0), params=P, h=1e-2, t_eval=t_eval)
    runs = [ns.simulate(system.with_args(row), [1.0, 0.0], (0.0, 6.0), h=1e-2, t_eval=t_eval) for row in P]
    _members_match(batch, [ns.simulate(system.with_args(row), [1.0, 0.0], (0.0, 6.0), h=1e-2) for row in P], 1e-10)
    assert batch.x.shape == (3, 13, 2)
    for i, r in enumerate(runs):
        np.testing.assert_allclose(batch.x[i], r.x, rtol=0, atol=1e-10)


def test_a_failing_member_marks_only_itself():
    system = ns.NonlinearSystem(numba_models.f_cubic, [[-1.0]], numba_models.g_identity, ns.Sign(), args=[0.0])
    P = np.array([[-1.0], [5.0], [-0.5]])  # the middle member blows up
    batch = ns.simulate_batch(system, [2.0], (0.0, 2.0), params=P, h=1e-2)
    assert batch.success.tolist() == [True, False, True]
    assert batch.status[1] in (ns.RunStatus.NONFINITE, ns.RunStatus.NEWTON_FAILED)
    assert batch.message[1].startswith("step ") and batch.message[0] == ""
    bad = ns.simulate_batch("drill", params={"gamma0": [0.1, 5.0]}, t_span=(0.0, 1.0))  # 5 > a/2: no equilibrium
    assert bad.success.tolist() == [True, False] and "gamma0" in bad.message[1]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_member_whose_function_raises_or_returns_nan_is_named_and_the_others_run(workers):
    # an exception inside the batch kernel ended the whole batch with numba's bare exception, and a NaN
    # Jacobian was "singular": now each member's message names the function, step and time as simulate's does
    system = ns.NonlinearSystem(numba_models.f_faulty, [[0.0], [-1.0]], numba_models.g, ns.Sign(),
                                jac_f=numba_models.jac_f_faulty, args=[1.0, 0.1, 0.3, 4.0])
    kinds = [4.0, 0.0, 4.0, 1.0, 2.0, 3.0, 4.0]  # numba_models.f_faulty: 0 raises, 1 divides by zero, 2 and 3 NaN
    batch = ns.simulate_batch(system, [1.0, 0.0], (0.0, 1.0), h=0.01, params=[[1.0, 0.1, 0.3, k] for k in kinds],
                              workers=workers)
    expected = {1: ("model_error", "f(t, x, p) raised ValueError at t = 0.51: a fault after t = 0.5"),
                3: ("model_error", "f(t, x, p) raised ZeroDivisionError at t = 0.51"),
                4: ("nonfinite", "f(t, x, p) returned NaN or inf at t = 0.51"),
                5: ("nonfinite", "jac_f(t, x, p) returned NaN or inf at t = 0.51")}
    for i, (status, named) in expected.items():
        assert batch.status[i] == status and named in batch.message[i] and batch.message[i].startswith("step 50 ")
        assert batch.n_steps[i] == 50
    alone = ns.simulate(system, [1.0, 0.0], (0.0, 1.0), h=0.01)
    for i in (0, 2, 6):
        member_matches(batch, i, alone, 0.0)


def test_bad_input_is_refused_before_any_work():
    with pytest.raises(ns.ProblemError, match="x0 has 3 rows but params have N = 2"):
        ns.simulate_batch("drill", x0=np.zeros((3, 3)), params={"gamma1": [0.1, 0.2]})
    with pytest.raises(ns.ProblemError, match="no parameter 'gama1'.*gamma1"):
        ns.simulate_batch("drill", params={"gama1": [0.1]})
    watt = ns.get_problem("watt").system
    with pytest.raises(ns.ProblemError, match="params on a system need a system with args"):
        ns.simulate_batch(watt, np.zeros(3), (0, 1), params=[[1.0]], h=1e-2)
    with pytest.raises(ns.ProblemError, match="x0 must be finite; member 1"):
        ns.simulate_batch(watt, [[0, 0, 0], [np.nan, 0, 0]], (0, 1), h=1e-2)
    with pytest.raises(ns.ProblemError, match="same length N"):
        ns.simulate_batch("drill", params={"gamma1": [0.1, 0.2], "M": [1.0, 2.0, 3.0]})
    with pytest.raises(ns.ProblemError, match="h is required"):
        ns.simulate_batch(watt, np.zeros((2, 3)), (0, 1))
    for x0 in ([[0.0, 0.0, 0.0], [0.0, 1.0]], [[0.0, "a", 0.0]]):  # ragged, not numbers (found by fuzzing)
        with pytest.raises(ns.ProblemError, match=r"x0 must be an \(n,\) or \(N, n\) array of numbers"):
            ns.simulate_batch(watt, x0, (0, 1), h=1e-2)
    for params in ("gamma1", [("gamma1", [0.1])], object()):
        with pytest.raises(ns.ProblemError, match="params for a registered problem must be a dict"):
            ns.simulate_batch("drill", params=params)


def test_workers_limit_gives_the_same_members():
    p = ns.get_problem("watt", t_span=(0.0, 3.0))
    x0 = p.x0 + np.linspace(-0.5, 0.5, 8)[:, None]
    a = ns.simulate_batch(p, x0=x0, workers=1)
    b = ns.simulate_batch(p, x0=x0)
    np.testing.assert_array_equal(a.x_final, b.x_final)
    with pytest.raises(ns.ProblemError, match="workers"):
        ns.simulate_batch(p, x0=x0, workers=0)


def test_save_and_the_command_line(tmp_path, capsys):
    from nonsmooth import cli

    batch = ns.simulate_batch("drill", params={"gamma1": [0.2, 0.6], "M": 5.0}, t_span=(0.0, 2.0))
    data = np.load(batch.save(tmp_path / "b.npz"))
    np.testing.assert_array_equal(data["x_final"], batch.x_final)
    np.testing.assert_array_equal(data["param_gamma1"], [0.2, 0.6])
    assert data["status"].tolist() == ["success", "success"]
    out = tmp_path / "b.csv"
    code = cli.main(["batch", "drill", "-p", "gamma1=0.2:0.6:2", "-p", "M=5", "--t-end", "2", "--out", str(out)])
    assert code == 0 and "members     2  (2 succeeded" in capsys.readouterr().out
    rows = out.read_text().splitlines()
    assert rows[0].startswith("gamma1,M,success,status,x1_final") and len(rows) == 3
    assert float(rows[2].split(",")[4]) == pytest.approx(batch.x_final[1, 0], abs=1e-15)
    assert cli.main(["batch", "drill", "-p", "gamma1=0.2:0.6:2", "--out", str(out)]) == 1  # exists: no --force
    assert "--force" in capsys.readouterr().err


def test_members_with_kernel_tabulated_bounds_and_a_timed_input_over_several_chunks():
    # numba bounds are tabulated in the kernel chunk by chunk, the input e(t) over the whole run: past the
    # first chunk (4096 steps) the input's rows must follow the chunk (they did not: 0.24 off at t = 20)
    system = ns.LinearSystem(A=[[0.0, 1.0], [-1.0, -0.1]], B=[[0.0], [-1.0]], C=[[0.0, 1.0]],
                             law=ns.Relay(numba_models.lb_wavy, numba_models.ub_wavy),
                             e=lambda t, p: np.array([0.3 * np.cos(3.0 * t)]), args=[1.0])
    X0 = np.array([[1.0, 0.0], [0.5, 0.2]])
    batch = ns.simulate_batch(system, X0, (0.0, 10.0), h=1e-3)
    assert batch.success.all()
    for i in range(2):
        one = ns.simulate(system, X0[i], (0.0, 10.0), h=1e-3)
        np.testing.assert_allclose(batch.x_final[i], one.x[-1], atol=1e-12)


def test_settled_members_stop_early_where_simulate_says_they_rest():
    # the drill under a load it cannot carry sticks at s = c; under a light one it creeps to its equilibrium
    gamma1 = np.array([0.3, 1.3])
    full = ns.simulate_batch("drill", params={"gamma1": gamma1}, h=1e-2, t_span=(0.0, 60.0))
    early = ns.simulate_batch("drill", params={"gamma1": gamma1}, h=1e-2, t_span=(0.0, 60.0), settle_tol=1e-9,
                              settle_from=2.0)
    assert early.success.all() and np.all(np.isfinite(early.settled_at))
    assert np.all(early.n_steps < full.n_steps) and np.all(early.settled_at >= 2.0)
    for i in range(2):  # the stopped state is simulate's at that time, and already the full run's end
        one = ns.simulate(ns.get_problem("drill", gamma1=float(gamma1[i])), h=1e-2,
                          t_span=(0.0, float(early.settled_at[i])))
        np.testing.assert_allclose(early.x_final[i], one.x[-1], atol=1e-12)
        np.testing.assert_allclose(early.x_final[i], full.x_final[i], atol=1e-6)
    assert np.all(np.isnan(full.settled_at))
    with pytest.raises(ns.ProblemError, match="settle_tol stops members early, so it cannot be combined with t_eval"):
        ns.simulate_batch("drill", params={"gamma1": gamma1}, h=1e-2, settle_tol=1e-9, t_eval=[0.0, 1.0])
    with pytest.raises(ns.ProblemError, match="settle_from needs settle_tol"):
        ns.simulate_batch("drill", params={"gamma1": gamma1}, h=1e-2, settle_from=2.0)
    with pytest.raises(ns.ProblemError, match="settle_every must be a positive integer"):
        ns.simulate_batch("drill", params={"gamma1": gamma1}, h=1e-2, settle_tol=1e-9, settle_every=0)
