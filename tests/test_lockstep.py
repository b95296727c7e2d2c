"""The lockstep batch kernel: every member is what ``simulate`` gives for it alone, bit for bit the per-member kernel.

Blocks of members step together (:mod:`nonsmooth.methods.lockstep`); these tests run Watt batches whose
size is not a multiple of the block, with members differing by ``x0`` (one shared set of step matrices)
and by parameters (per-member matrices, some members diverging, some taking the non-monotone solve).
"""

import numpy as np
import pytest
from test_batch import member_matches

import nonsmooth as ns
from nonsmooth.methods import batch as batch_module
from nonsmooth.methods import lockstep

N = 37  # not a multiple of any block size tried: the last block is partial
T_SPAN = (0.0, 4.0005)  # the last step is shorter: its own step matrices
T_EVAL = np.linspace(0.0, 4.0005, 9)


@pytest.fixture
def kernels_used(monkeypatch):
    """The (n, shared, lanes) of every lockstep kernel simulate_batch asks for."""
    used = []
    build = lockstep.kernel

    def spy(n, shared, lanes=None):
        used.append((n, shared, lockstep.BLOCK if lanes is None else lanes))
        return build(n, shared, lanes)

    monkeypatch.setattr(lockstep, "kernel", spy)
    return used


def per_member_path(monkeypatch, **kwargs):
    """``simulate_batch`` through the per-member kernel (compiled.run_batch), for comparison."""
    monkeypatch.setattr(batch_module, "USE_LOCKSTEP", False)
    try:
        return ns.simulate_batch(**kwargs)
    finally:
        monkeypatch.setattr(batch_module, "USE_LOCKSTEP", True)


def assert_same_batches(a, b):
    """Two batch results equal bit for bit (NaN where the other has NaN)."""
    for name in ("x_final", "lam_final", "mode_final", "success", "n_steps", "x_min", "x_max", "n_switches",
                 "sliding_fraction", "first_arrival", "settled_at"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert [str(s) for s in a.status] == [str(s) for s in b.status]
    assert list(a.message) == list(b.message)
    if a.x is not None:
        np.testing.assert_array_equal(a.x, b.x)


def assert_member_is_simulate(batch, i, run, atol=1e-12):
    """Member ``i`` of ``batch`` (run with t_eval) against ``simulate`` of it alone, full and at t_eval."""
    full, at_eval = run
    member_matches(batch, i, full, atol)
    np.testing.assert_array_equal(batch.mode_final[i], full.mode[-1])
    np.testing.assert_allclose(batch.x[i], at_eval.x, rtol=0, atol=atol)


def simulate_alone(problem, x0):
    return (ns.simulate(problem, x0=x0, t_span=T_SPAN, h=1e-3),
            ns.simulate(problem, x0=x0, t_span=T_SPAN, h=1e-3, t_eval=T_EVAL))


@pytest.mark.parametrize("lanes, records", [(None, "stack"), (5, "stack"), (None, "heap")])
def test_members_differing_by_x0_equal_simulate(monkeypatch, kernels_used, lanes, records):
    """Also with the block's records on the heap (the kernel for records too large for its stack frame)."""
    if lanes is not None:
        monkeypatch.setattr(lockstep, "BLOCK", lanes)
    if records == "heap":
        monkeypatch.setattr(lockstep, "STACK_LANES_MAX_BYTES", 0)
    p = ns.get_problem("watt")
    x0 = p.x0 + 0.4 * np.random.default_rng(7).normal(size=(N, 3))
    kwargs = dict(system_or_problem="watt", x0=x0, t_span=T_SPAN, h=1e-3, t_eval=T_EVAL)
    batch = ns.simulate_batch(**kwargs)
    assert kernels_used == [(3, True, lockstep.BLOCK)]  # one set of step matrices for every member
    assert batch.success.all() and batch.x.shape == (N, T_EVAL.size, 3)
    assert np.all(batch.n_switches > 0) and np.count_nonzero(batch.sliding_fraction) > N // 2  # summaries to fold
    for i in range(N):
        assert_member_is_simulate(batch, i, simulate_alone(p, x0[i]))
    assert_same_batches(batch, per_member_path(monkeypatch, **kwargs))


def test_members_with_their_own_parameters_and_failures(monkeypatch, kernels_used):
    # per-member step matrices; A = -1500 / -999 / -1000 diverge (at different steps), A = -999 has a negative
    # M = W (the solve's branch points and mode policy, not the projection); the others succeed
    A = np.linspace(0.8, 3.0, N)
    A[[3, 9, 10, 20]] = [-1500.0, -999.0, -1000.0, -999.0]
    B = np.linspace(1.5, 0.9, N)
    x0 = ns.get_problem("watt").x0 + 0.3 * np.random.default_rng(11).normal(size=(N, 3))
    kwargs = dict(system_or_problem="watt", x0=x0, params={"A": A, "B": B}, t_span=T_SPAN, h=1e-3, t_eval=T_EVAL)
    batch = ns.simulate_batch(**kwargs)
    assert kernels_used == [(3, False, lockstep.BLOCK)]
    failed = np.flatnonzero(~batch.success)
    assert failed.tolist() == [3, 9, 10, 20]
    assert {str(s) for s in batch.status[failed]} == {"nonfinite"}
    assert len(set(batch.n_steps[failed].tolist())) > 1  # they leave their blocks at different steps
    assert_same_batches(batch, per_member_path(monkeypatch, **kwargs))  # incl. each failure's step and message
    for i in range(N):
        p = ns.get_problem("watt", A=float(A[i]), B=float(B[i]))
        if i in failed:
            one = ns.simulate(p, x0=x0[i], t_span=T_SPAN, h=1e-3, throw=False)
            assert str(one.status) == "nonfinite" and one.message == batch.message[i]  # the same step
        else:
            assert_member_is_simulate(batch, i, simulate_alone(p, x0[i]))


def test_a_member_whose_update_overflows_stops_there_alone(monkeypatch, kernels_used):
    # x2' = 1e308 λ: the update x_free + h S B z overflows while the step problem (q = x1) stays finite,
    # after one or three steps depending on x0; the members at rest (x1 = 0: λ = 0) or slowing down go on
    system = ns.LinearSystem(A=[[0.0, 0.0], [0.0, 0.0]], B=[[-1.0], [1e308]], C=[[1.0, 0.0]], law=ns.Sign())
    x0 = np.array([[0.0, 0.0], [2.5, 0.0], [2.5, -1.5e308], [4.5, -1.7e308], [0.0, 1.7e308], [-3.5, 0.0], [0.5, 0.0]])
    kwargs = dict(system_or_problem=system, x0=x0, t_span=(0.0, 5.0), h=1.0)
    batch = ns.simulate_batch(**kwargs)
    assert kernels_used == [(2, True, lockstep.BLOCK)]
    assert batch.success.tolist() == [True, False, True, False, True, False, True]
    assert batch.n_steps.tolist() == [5, 1, 5, 3, 5, 1, 5]
    assert_same_batches(batch, per_member_path(monkeypatch, **kwargs))
    for i, row in enumerate(x0):
        one = ns.simulate(system, row, (0.0, 5.0), h=1.0, throw=False)
        assert one.message == batch.message[i]
        if one.success:
            np.testing.assert_array_equal(batch.x_final[i], one.x[-1])


def test_settled_members_stop_where_the_per_member_kernel_stops_them(monkeypatch, kernels_used):
    p = ns.get_problem("watt", A=3.0, B=3.0)  # reaches its rest segment within a few seconds
    x0 = p.x0 + 0.5 * np.random.default_rng(5).normal(size=(N, 3))
    x0[[4, 17]] = [[0.0, 0.5, 0.0], [0.0, -0.9, 0.0]]  # on the rest segment from the start
    kwargs = dict(system_or_problem=p, x0=x0, t_span=(0.0, 30.0), h=1e-3, settle_tol=1e-9, settle_from=2.1,
                  settle_every=200)
    batch = ns.simulate_batch(**kwargs)
    assert kernels_used == [(3, True, lockstep.BLOCK)]
    settled = np.isfinite(batch.settled_at)
    assert 2 < settled.sum() < N and batch.success.all()  # some stop, at different times; some run to the end
    assert len(set(batch.settled_at[settled].tolist())) > 2
    # at rest throughout: the first segment starting at t >= 2.1 is [2.2, 2.4]
    np.testing.assert_allclose(batch.settled_at[[4, 17]], 2.4, rtol=0, atol=1e-12)
    assert_same_batches(batch, per_member_path(monkeypatch, **kwargs))
    i = int(np.flatnonzero(settled)[0])  # the stopped state is simulate's at that time
    one = ns.simulate(p, x0=x0[i], t_span=(0.0, float(batch.settled_at[i])), h=1e-3)
    np.testing.assert_allclose(batch.x_final[i], one.x[-1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("t_span, summary_from", [((0.0, 1e-3), None), ((0.0, 1.5e-3), None), ((0.0, 3.0), 1.7)])
@pytest.mark.parametrize("own_parameters", [False, True])
def test_one_and_two_step_runs_and_a_late_summary(monkeypatch, kernels_used, t_span, summary_from, own_parameters):
    # one step (the last), two steps (the last one shorter: its own matrices from the first step's end on),
    # and summaries over t >= 1.7 only
    x0 = ns.get_problem("watt").x0 + np.linspace(-0.6, 0.6, 7)[:, None]
    params = {"A": np.linspace(1.2, 2.0, 7)} if own_parameters else None
    kwargs = dict(system_or_problem="watt", x0=x0, params=params, t_span=t_span, h=1e-3, summary_from=summary_from)
    batch = ns.simulate_batch(**kwargs)
    assert kernels_used == [(3, not own_parameters, lockstep.BLOCK)]
    assert batch.success.all()
    assert_same_batches(batch, per_member_path(monkeypatch, **kwargs))
    problem = ns.get_problem("watt", **({} if params is None else {"A": float(params["A"][2])}))
    one = ns.simulate(problem, x0=x0[2], t_span=t_span, h=1e-3)
    np.testing.assert_allclose(batch.x_final[2], one.x[-1], rtol=0, atol=1e-12)


def test_only_lti_scalar_batches_with_constant_tables_are_eligible():
    m, n, K = 1, 3, 10
    const = ns.methods.compiled.Tables(*(np.zeros((1, 1, m)),) * 4, np.zeros((1, 0, n)), np.zeros((1, 0, m)))
    assert lockstep.eligible("lti_scalar", False, const)
    assert not lockstep.eligible("lti", False, const)
    assert not lockstep.eligible("nonlinear", False, const)
    assert not lockstep.eligible("lti_scalar", True, const)  # numba bounds tabulated in the kernel
    assert not lockstep.eligible("lti_scalar", False, const, has_events=True)
    timed_bounds = const._replace(lb=np.zeros((1, K, m)))
    assert not lockstep.eligible("lti_scalar", False, timed_bounds)
    timed_inputs = const._replace(a=np.zeros((1, K + 1, n)), e=np.zeros((1, K, m)))
    assert not lockstep.eligible("lti_scalar", False, timed_inputs)
