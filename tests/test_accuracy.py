"""Accuracy of the time-stepping against the event-driven reference.

For the registered problems (with the parameters below, chosen so that each run
has switching, sliding or sticking in it):

* the global error ``max_k ‖x_k − x(t_k)‖∞`` over the grid and ``‖x_N − x(t1)‖∞``
  for ``h = 2^-k``; the order fitted by ``scipy.stats.linregress`` of log error on
  log h is at least 0.9 for θ = 1 and reported for θ = 1/2;
* the switching / sliding onset / exit times of the time-stepping (the first step
  whose mode changes to the reference's new mode) are within ``C h`` of the
  reference's event times, with ``C`` independent of h;
* on sliding (stuck) steps the time-stepping's multiplier is within ``C h`` of the
  reference's equivalent control ``λ_eq``.

The reference is the event-driven method at ``rtol = 1e-12`` (its own error,
about 1e-11, is measured in ``test_event.py``). The full sweep of step sizes is
marked slow; the unmarked tests use two or three step sizes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pytest
from scipy.stats import linregress

import nonsmooth as ns
from nonsmooth.results import MODE_INTERIOR

REF_TOL = dict(rtol=1e-12, atol=1e-13)


@dataclass(frozen=True)
class Case:
    params: dict = field(default_factory=dict)
    t_span: tuple = (0.0, 10.0)
    ks: tuple = ()  #: the slow sweep, h = 2^-k
    fast_ks: tuple = ()  #: the unmarked subset
    event_ks: tuple = ()  #: step sizes at which event times are compared
    event_C: float = 10.0  #: event times within event_C · h
    lam_C: float | None = None  #: λ within lam_C · h on sliding steps (None: no sliding in the run)
    options: dict = field(default_factory=dict)  #: time-stepping options
    slow_options: dict = field(default_factory=dict)  #: extra options for the slow sweep


CASES = {
    # crossing, sliding onset, exit (to y1 < 0), onset on the rest segment
    "watt": Case(t_span=(0.0, 12.0), ks=tuple(range(6, 15)), fast_ks=(7, 9), event_ks=(8, 10, 12), event_C=10.0,
                 lam_C=6.0),
    # the load jump at τ = 1 to γ1 = 1.2 > a/2 gets the drill stuck (sliding on s = c)
    "drill": Case(params=dict(gamma1=1.2), t_span=(0.0, 10.0), ks=tuple(range(5, 13)), fast_ks=(5, 7),
                  event_ks=(6, 8, 10), event_C=3.0, lam_C=0.5, slow_options=dict(compiled=True)),
    # the hidden attractor: transversal crossings only, on a finite horizon
    "chua": Case(t_span=(0.0, 5.0), ks=tuple(range(9, 16)), fast_ks=(11, 13), event_ks=(10, 12, 14), event_C=40.0),
    # released at k x1 = 2 > α = 1.5: slips half an oscillation, then sticks (GLY)
    "stiction": Case(params=dict(x0=(2.0, 0.0)), t_span=(0.0, 10.0), ks=tuple(range(5, 14)), fast_ks=(6, 8),
                     event_ks=(6, 8, 10), event_C=2.0, lam_C=2.0),
    # sliding from t0, then alternating exits and onsets (short episodes need h ≤ 2^-10)
    "relay_feedback": Case(t_span=(0.0, 5.0), ks=tuple(range(8, 15)), fast_ks=(10, 12), event_ks=(10, 12, 14),
                           event_C=10.0, lam_C=4.0),
}


def problem(name: str):
    try:
        return _problem(name)
    except (ImportError, AttributeError) as exc:  # the problem module is not there (yet)
        pytest.skip(f"problem {name!r} not available: {exc}")


@lru_cache(maxsize=None)
def _problem(name: str):
    # one system object per problem, so that compiled loops specialised to it are reused
    return ns.get_problem(name, **CASES[name].params)


@lru_cache(maxsize=None)
def reference(name: str):
    res = ns.simulate(problem(name), t_span=CASES[name].t_span, method="event", **REF_TOL)
    assert res.success
    return res


@lru_cache(maxsize=None)
def stepping(name: str, k: int, theta: float, slow: bool = False):
    case = CASES[name]
    options = {**case.options, **(case.slow_options if slow else {})}
    return ns.simulate(problem(name), t_span=case.t_span, h=2.0 ** -k, theta=theta, **options)


def errors(name: str, k: int, theta: float, slow: bool = False) -> tuple[float, float]:
    """(error at t1, max error over the grid) of the time-stepping with h = 2^-k."""
    res = stepping(name, k, theta, slow)
    err = np.max(np.abs(res.x - reference(name).extras["dense"](res.t)), axis=1)
    return float(err[-1]), float(err.max())


def fitted_orders(name: str, ks, theta: float) -> tuple[float, float, list]:
    hs = [2.0 ** -k for k in ks]
    errs = [errors(name, k, theta, slow=True) for k in ks]
    slope_end = linregress(np.log(hs), np.log([e[0] for e in errs])).slope
    slope_max = linregress(np.log(hs), np.log([e[1] for e in errs])).slope
    return float(slope_end), float(slope_max), errs


def event_deviations(name: str, k: int, slow: bool = False) -> np.ndarray:
    """For each reference event, ``|t_switch − t_event| / h`` (t_switch: first step whose mode becomes the new one)."""
    ref, res, h = reference(name), stepping(name, k, 1.0, slow), 2.0 ** -k
    dense = ref.extras["dense"]
    mode = res.mode[:, 0]
    idx = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    out = []
    for ev in ref.events:
        new = dense.mode(ev.t)
        cand = res.t[idx[mode[idx] == new]]
        out.append(np.min(np.abs(cand - ev.t)) / h if cand.size else np.inf)
    return np.array(out)


def sliding_multiplier_error(name: str, k: int, slow: bool = False) -> tuple[float, int]:
    """``max |λ_k − λ_eq(t_k)| / h`` over steps where both slide, away (2.5 h) from switches of either."""
    ref, res, h = reference(name), stepping(name, k, 1.0, slow), 2.0 ** -k
    dense = ref.extras["dense"]
    mode = res.mode[:, 0]
    switches = np.r_[[ev.t for ev in ref.events], res.t[np.flatnonzero(mode[1:] != mode[:-1]) + 1]]
    if switches.size:
        near = np.min(np.abs(res.t[:, None] - switches[None, :]), axis=1) <= 2.5 * h
    else:
        near = np.zeros(res.t.size, bool)
    on = (mode == MODE_INTERIOR) & (dense.mode(res.t) == MODE_INTERIOR) & ~near
    return float(np.max(np.abs(res.lam[on, 0] - dense.lam(res.t[on]))) / h), int(on.sum())


def report(line: str, capsys) -> None:
    with capsys.disabled():
        print(f"\n  [accuracy] {line}", end="")


NAMES = list(CASES)
SLIDING = [n for n in NAMES if CASES[n].lam_C is not None]


# -- fast subset -------------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_error_decreases_at_first_order(name):
    k1, k2 = CASES[name].fast_ks
    (end1, max1), (end2, max2) = errors(name, k1, 1.0), errors(name, k2, 1.0)
    assert np.log2(max1 / max2) / (k2 - k1) >= 0.9
    assert np.log2(end1 / end2) / (k2 - k1) >= 0.8


@pytest.mark.parametrize("name", NAMES)
def test_switching_times_within_a_few_steps(name):
    k = CASES[name].fast_ks[-1]
    dev = event_deviations(name, k)
    assert dev.size and np.max(dev) <= CASES[name].event_C, dev


@pytest.mark.parametrize("name", SLIDING)
def test_sliding_multiplier_is_the_equivalent_control(name):
    err, count = sliding_multiplier_error(name, CASES[name].fast_ks[-1])
    assert count > 50 and err <= CASES[name].lam_C


# -- the full sweep (slow) -------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_fitted_order_implicit_euler(name, capsys):
    ks = CASES[name].ks
    end, mx, errs = fitted_orders(name, ks, 1.0)
    report(f"{name:15s} θ = 1    order {end:.3f} (t1), {mx:.3f} (max); h = 2^-{ks[0]}..2^-{ks[-1]}, "
           f"max error {errs[0][1]:.1e} .. {errs[-1][1]:.1e}", capsys)
    assert end >= 0.9 and mx >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_fitted_order_theta_half_is_reported(name, capsys):
    ks = CASES[name].ks
    end, mx, errs = fitted_orders(name, ks, 0.5)
    report(f"{name:15s} θ = 1/2  order {end:.3f} (t1), {mx:.3f} (max); h = 2^-{ks[0]}..2^-{ks[-1]}, "
           f"max error {errs[0][1]:.1e} .. {errs[-1][1]:.1e}", capsys)
    assert errs[-1][1] < errs[0][1]  # it converges; the order is reported, not asserted


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_switching_times_are_order_h(name, capsys):
    ks = CASES[name].event_ks
    devs = [np.max(event_deviations(name, k, slow=True)) for k in ks]
    report(f"{name:15s} max |t_switch − t_event| / h = " + ", ".join(f"{d:.2f} (h = 2^-{k})" for d, k in zip(devs, ks)),
           capsys)
    assert max(devs) <= CASES[name].event_C
    assert devs[-1] <= 1.5 * max(devs[:-1]) + 1.0  # the deviation shrinks with h, not slower


@pytest.mark.slow
@pytest.mark.parametrize("name", SLIDING)
def test_sliding_multiplier_is_order_h(name, capsys):
    ks = CASES[name].event_ks
    errs = [sliding_multiplier_error(name, k, slow=True)[0] for k in ks]
    report(f"{name:15s} max |λ − λ_eq| / h on sliding = "
           + ", ".join(f"{e:.2f} (h = 2^-{k})" for e, k in zip(errs, ks)),
           capsys)
    assert max(errs) <= CASES[name].lam_C
