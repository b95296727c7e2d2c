"""The registered problems: each simulates with its defaults and shows its known facts."""

import math

import numpy as np
import pytest

import nonsmooth
from nonsmooth import get_problem, list_problems, simulate
from nonsmooth.errors import ProblemError

#: Coarse steps that still resolve each problem's checks (keeps the suite fast).
STEP = {
    "watt": dict(h=1e-2),
    "drill": dict(h=5e-2),
    "chua": dict(h=2e-3, theta=0.5),
    "optimal_control": dict(h=1e-2),
    "stiction": dict(h=1e-2),
    "relay_feedback": dict(h=1e-3),
    "two_masses": dict(h=1e-2),
}


def test_every_builtin_has_a_step_here():
    assert set(STEP) <= set(list_problems())
    assert set(nonsmooth.registry.BUILTIN) == set(STEP)


@pytest.mark.parametrize("name", sorted(STEP))
def test_simulates_with_defaults(name):
    p = get_problem(name)
    res = simulate(p, **STEP[name])
    assert res.success, res.message
    assert res.t[0] == p.t_span[0] and res.t[-1] == pytest.approx(p.t_span[1])
    assert res.x.shape == (res.t.size, p.x0.size)
    assert np.all(np.isfinite(res.x))
    assert res.max_residual < 1e-8
    np.testing.assert_array_equal(res.x[0], p.x0)


def _sliding_steps(res, component=0):
    """Saved steps (not t0) on which the component was in the interior mode."""
    interior = res.mode[:, component] == nonsmooth.results.MODE_INTERIOR
    interior[0] = False
    return interior


def _phase_starts(mask, min_length=1):
    """Indices where runs of True of at least ``min_length`` begin."""
    starts, k = [], 0
    while k < mask.size:
        if mask[k]:
            j = k
            while j < mask.size and mask[j]:
                j += 1
            if j - k >= min_length:
                starts.append(k)
            k = j
        else:
            k += 1
    return np.array(starts, dtype=int)


# ---------------------------------------------------------------------------- drill


def test_drill_defaults_satisfy_the_theorem():
    p = get_problem("drill")
    cond = p.facts["theorem_conditions"]
    assert len(cond) == 3 and all(cond.values()) and p.facts["theorem_holds"]
    a, c, M, g0, g1 = (p.params[k] for k in ("a", "c", "M", "gamma0", "gamma1"))
    assert 0 < g0 < g1 < min(a / 2, 2 * c * c)
    assert 3 * (M * M + 2 * M) * g1**2 - 8 * c * c * g1 + 3 * a * c * c >= 0
    # each condition is reported on its own
    bad = get_problem("drill", gamma1=1.2).facts["theorem_conditions"]
    assert bad["gamma0 < a/2"] and not bad["gamma1 < min(a/2, 2c^2)"]
    assert not get_problem("drill", M=0.01, a=2.0, c=1.0, gamma1=0.8).facts["theorem_conditions"][
        "3(M^2+2M)gamma1^2 - 8c^2 gamma1 + 3ac^2 >= 0"
    ]
    assert p.facts["corollary_conditions"] == {"gamma1 < min(a/2, 2c^2)": True}


@pytest.mark.parametrize("gamma", [0.0, 0.3, 0.8, 0.999])
def test_drill_equilibrium_formula_is_an_equilibrium(gamma):
    p = get_problem("drill")
    a, c = p.params["a"], p.params["c"]
    eq = p.facts["equilibrium"](gamma, a, c)
    s, y, x = eq
    assert s < c
    # s' = a y + γ = 0 (λ = −γ on s < c), y' = 0, x' = 0
    np.testing.assert_allclose([a * y + gamma, -c * y - s - x * s, -c * x + y * s], 0.0, atol=1e-12)
    if gamma > 0:  # s0 is the smallest root of acs/(c² + s²) = γ
        assert a * c * s / (c * c + s * s) == pytest.approx(gamma)


def test_drill_equilibrium_needs_a_small_load():
    with pytest.raises(ProblemError, match="a/2"):
        get_problem("drill").facts["equilibrium"](1.2, 2.0, 1.0)
    with pytest.raises(ProblemError, match="gamma0"):
        get_problem("drill", gamma0=1.5)


def test_drill_tends_to_the_gamma1_equilibrium():
    p = get_problem("drill")
    res = simulate(p, **STEP["drill"])
    before = res.t < p.params["tau"]
    np.testing.assert_allclose(res.x[before], np.broadcast_to(p.x0, res.x[before].shape), atol=1e-9)
    target = p.facts["equilibrium_after"]
    np.testing.assert_allclose(target, [0.5, -0.4, -0.2], atol=1e-12)
    assert np.max(np.abs(res.x[0] - target)) > 0.1
    np.testing.assert_allclose(res.x[-1], target, atol=1e-6)
    # the drill keeps turning (s < c) all the way
    assert np.all(res.x[:, 0] < p.params["c"]) and np.all(res.mode[1:, 0] == nonsmooth.results.MODE_LOWER)


def test_drill_sticks_in_the_sliding_region_above_a_half():
    p = get_problem("drill", gamma1=1.2)
    a, c, M, g1 = (p.params[k] for k in ("a", "c", "M", "gamma1"))
    assert g1 > a / 2 and p.facts["equilibrium_after"] is None
    stuck = p.facts["sliding_equilibrium"]
    np.testing.assert_allclose(stuck, [c, -0.5, -0.5])
    res = simulate(p, **STEP["drill"])
    final = res.x[-1]
    assert final[0] == pytest.approx(c, abs=1e-12)  # exactly stuck: ω = c − s = 0
    assert res.mode[-1, 0] == nonsmooth.results.MODE_INTERIOR
    assert p.facts["in_sliding_region"](final, gamma=g1, a=a, c=c, M=M)
    np.testing.assert_allclose(final, stuck, atol=1e-5)
    # λ = a y on the sliding region (s' = 0), inside [−γ1, Mγ1]
    assert res.lam[-1, 0] == pytest.approx(a * final[1], abs=1e-6)
    assert p.facts["extended_nonlinearity"](final, gamma=g1, a=a, c=c, M=M) == pytest.approx(-a * final[1])
    # and the drill never turns backwards (s > c)
    assert np.all(res.x[:, 0] <= c + 1e-12)


def test_drill_extended_nonlinearity_cases():
    f = get_problem("drill").facts["extended_nonlinearity"]
    kw = dict(gamma=0.8, a=2.0, c=1.0, M=5.0)
    assert f([0.5, 0.0, 0.0], **kw) == 0.8
    assert f([1.5, 0.0, 0.0], **kw) == -4.0
    assert f([1.0, -1.0, 0.0], **kw) == 0.8  # y < −γ/a: leaves Δ downwards
    assert f([1.0, 3.0, 0.0], **kw) == -4.0  # y > Mγ/a
    assert f([1.0, 0.3, 0.0], **kw) == pytest.approx(-0.6)


# ---------------------------------------------------------------------------- watt


def test_watt_andronov_mayer():
    assert get_problem("watt").facts["andronov_mayer"]
    assert not get_problem("watt", A=0.5).facts["andronov_mayer"]  # AB = 0.55 < 1
    assert not get_problem("watt", B=-1.0).facts["andronov_mayer"]


def test_watt_approaches_the_rest_segment_with_exact_sliding():
    p = get_problem("watt", t_span=(0.0, 200.0))
    res = simulate(p, h=1e-2)
    sliding = _sliding_steps(res)
    assert sliding.sum() > 1000
    # exact sliding: y1 == 0 to rounding on every sliding step, and λ = y2 (the
    # discrete y1' = 0) on those that follow a sliding step
    assert np.max(np.abs(res.x[sliding, 0])) < 1e-12
    inside = sliding & np.roll(sliding, 1)
    np.testing.assert_allclose(res.lam[inside, 0], res.x[inside, 1], atol=1e-9)
    assert np.all(np.abs(res.x[inside, 1]) <= 1 + 1e-9)
    # sliding phases: |y3| (constant while sliding) shrinks from one phase to the next
    starts = _phase_starts(sliding, min_length=20)
    assert starts.size >= 5
    y3 = np.abs(res.x[starts, 2])
    assert np.all(np.diff(y3) < 0)
    dist = p.facts["distance_to_rest_segment"]
    assert dist(res.x[-1]) < 0.05 * dist(p.x0)
    assert p.facts["on_rest_segment"](res.x[-1], tol=0.05)


# ---------------------------------------------------------------------------- chua


def test_chua_equilibria_are_stationary():
    p = get_problem("chua")
    s = p.system
    eq = p.facts["equilibria"]
    assert eq.shape == (3, 3)
    np.testing.assert_array_equal(eq[0], 0.0)
    for e in eq[1:]:
        np.testing.assert_allclose(s.A @ e + s.B[:, 0] * np.sign(e[0]), 0.0, atol=1e-10)
    np.testing.assert_allclose(eq[1], [6.5883, 0.0028, -6.5855], atol=1e-3)


def _upward_crossings(x1):
    return int(np.sum((x1[:-1] < 0) & (x1[1:] >= 0)))


def test_chua_start_stays_on_a_bounded_oscillation():
    p = get_problem("chua", t_span=(0.0, 1000.0))
    res = simulate(p, h=2e-3, theta=0.5, save_every=5)
    tail = res.x[res.t > 500.0]
    box = np.array(p.facts["attractor_box"])
    # neither decays to the origin nor diverges: it fills the attractor's box
    np.testing.assert_allclose(np.max(np.abs(tail), axis=0), box[:, 1], rtol=0.02)
    assert np.min(np.linalg.norm(tail, axis=1)) > 0.5
    # and keeps oscillating with the cycle's period
    period = p.facts["cycle_period"]
    assert _upward_crossings(tail[:, 0]) == pytest.approx(500.0 / period, abs=2)


def test_chua_start_survives_implicit_euler_with_small_steps():
    res = simulate(get_problem("chua", t_span=(0.0, 100.0)), h=2.5e-4, save_every=20)
    tail = res.x[res.t > 50.0]
    assert np.max(np.abs(tail[:, 0])) > 3.5


def test_chua_classical_smooth_start_falls_to_the_origin():
    p = get_problem("chua")
    res = simulate(p, x0=p.facts["classical_smooth_start"], h=2e-3, theta=0.5)
    assert np.max(np.abs(res.x[-1])) < 1e-8


def test_chua_attractor_is_hidden():
    """Starts on small spheres around each equilibrium go to the origin or diverge, never to the attractor."""
    p = get_problem("chua")
    rng = np.random.default_rng(7)
    outcomes = set()
    for e in p.facts["equilibria"]:
        for radius in (1e-3, 0.3):
            for _ in range(6):
                d = rng.normal(size=3)
                res = simulate(p, x0=e + radius * d / np.linalg.norm(d), t_span=(0.0, 60.0), h=2e-3, theta=0.5,
                               save_every=100, throw=False)
                norm = np.linalg.norm(res.x[-1])
                kind = "origin" if norm < 1e-6 else "diverged" if (not res.success or norm > 1e6) else "other"
                assert kind != "other", (e, radius, res.x[-1])
                outcomes.add((tuple(e), kind))
    # the origin attracts its neighbourhood; each saddle-focus sends its unstable manifold both ways
    assert (tuple(p.facts["equilibria"][0]), "origin") in outcomes
    for e in p.facts["equilibria"][1:]:
        assert {(tuple(e), "origin"), (tuple(e), "diverged")} <= outcomes


# ---------------------------------------------------------------------------- optimal control


def test_optimal_control_stops_where_filippov_says():
    p = get_problem("optimal_control")
    res = simulate(p, **STEP["optimal_control"])
    rest = p.facts["filippov_rest_point"]
    np.testing.assert_allclose(rest, [1.25, math.sqrt(2.5)])
    np.testing.assert_allclose(res.x[-1], rest, atol=5 * STEP["optimal_control"]["h"])
    # once on the curve it is an equilibrium (λ = 0), while the optimal trajectory would move on
    on_curve = _sliding_steps(res)
    k = int(np.argmax(on_curve))
    assert res.t[k] == pytest.approx(math.sqrt(2.5) - 1, abs=0.02)
    assert np.all(on_curve[k:])
    np.testing.assert_allclose(res.x[k:], np.broadcast_to(res.x[k], res.x[k:].shape), atol=1e-12)
    np.testing.assert_allclose(res.lam[k + 1 :, 0], 0.0, atol=1e-12)
    np.testing.assert_array_equal(p.facts["filippov_sliding_field"](rest), 0.0)
    np.testing.assert_allclose(p.facts["optimal_velocity"](rest), [-math.sqrt(2.5), -1.0])
    assert p.facts["optimal_time"](rest) == pytest.approx(math.sqrt(2.5))


# ---------------------------------------------------------------------------- stiction


def test_stiction_gly_stays_stuck_where_filippov_moves():
    p = get_problem("stiction")
    alpha, k = p.params["alpha"], p.params["k"]
    x1 = p.x0[0]
    lo_g, hi_g = p.facts["stuck_set_gly"]
    lo_f, hi_f = p.facts["stuck_set_filippov"]
    assert lo_g <= x1 <= hi_g and not lo_f <= x1 <= hi_f
    assert (hi_g, hi_f) == (alpha / k, 1 / k)
    h = STEP["stiction"]["h"]
    gly = simulate(p, h=h)
    np.testing.assert_array_equal(gly.x, np.broadcast_to(p.x0, gly.x.shape))
    assert np.all(gly.mode[1:, 0] == nonsmooth.results.MODE_INTERIOR)
    np.testing.assert_allclose(gly.lam[1:, 0], -k * x1)  # static friction balances the spring
    fil = simulate(p.system.with_law(p.system.law.filippov()), p.x0, p.t_span, h=h)
    assert np.max(np.abs(fil.x[:, 0] - x1)) > 0.4
    np.testing.assert_allclose(fil.x[-1], [p.facts["filippov_rest_position"], 0.0], atol=5 * h)
    moving = ~_sliding_steps(fil)
    moving[0] = False
    assert fil.t[np.flatnonzero(moving)[-1]] == pytest.approx(p.facts["slip_time"], abs=5 * h)


def test_stiction_needs_alpha_above_one():
    with pytest.raises(ProblemError, match="alpha"):
        get_problem("stiction", alpha=0.9)


# ---------------------------------------------------------------------------- relay feedback


def test_relay_feedback_sliding_periodic_orbit():
    p = get_problem("relay_feedback", t_span=(0.0, 40.0))
    res = simulate(p, h=1e-3)
    sliding = _sliding_steps(res)
    assert np.max(np.abs(res.x[sliding, 0])) < 1e-12
    assert all(p.facts["sliding_region"](x, tol=1e-9) for x in res.x[sliding])
    h = 1e-3
    long_starts = _phase_starts(sliding, min_length=int(0.5 / h))
    assert long_starts.size >= 8
    half_periods = np.diff(res.t[long_starts])[-4:]
    assert 2 * np.mean(half_periods) == pytest.approx(p.facts["period"], rel=5e-3)
    tail = res.x[res.t > 20.0]
    np.testing.assert_allclose(np.max(np.abs(tail), axis=0), np.array(p.facts["orbit_box"])[:, 1], rtol=0.03)


# ---------------------------------------------------------------------------- two masses


def test_two_masses_energy_decays_and_both_stick():
    p = get_problem("two_masses")
    assert p.system.m == 2
    res = simulate(p, **STEP["two_masses"])
    energy = np.array([p.facts["energy"](x) for x in res.x])
    assert energy[0] == pytest.approx(p.facts["initial_energy"])
    assert np.all(np.diff(energy) <= 1e-12)
    assert energy[-1] < 0.05 * energy[0]
    assert p.facts["in_stuck_set"](res.x[-1])
    assert not p.facts["in_stuck_set"](p.x0)
    np.testing.assert_array_equal(res.mode[-1], nonsmooth.results.MODE_INTERIOR)
    # the masses stick and slip on their own: some steps have exactly one stuck
    one_stuck = np.sum(res.mode[1:] == nonsmooth.results.MODE_INTERIOR, axis=1) == 1
    assert one_stuck.sum() > 10


@pytest.mark.parametrize("name", sorted(STEP))
def test_the_registered_settings_reproduce_the_facts(name):
    """``simulate(get_problem(name))`` with no options: the problem's own settings, and its facts hold."""
    p = get_problem(name)
    res = simulate(p)
    assert res.success, res.message
    assert res.extras["problem"]["name"] == name
    for option, value in p.settings.items():
        assert res.extras[option] == value
    assert "expectation" not in res.extras, res.extras.get("expectation")
    assert "WARNING" not in res.summary()


def test_a_run_that_contradicts_the_facts_says_so():
    p = get_problem("chua")
    res = simulate(p, theta=1.0, h=1e-2)  # the hidden attractor is damped away (the first-hour run)
    assert "hidden attractor" in res.extras["expectation"]
    assert "WARNING" in res.summary() and "theta=0.5" in res.summary()
    moved = simulate(p, x0=[0.1, 0.0, 0.0], theta=1.0, h=1e-2)  # another start: no claim is made
    assert "expectation" not in moved.extras
