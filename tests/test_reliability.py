"""Property tests (issue 14): no silent wrong answers on random passive systems, only documented errors on junk.

* Random passive LTI systems with relay laws, ``ẋ = Ax + Bλ``, ``y = Cx``, ``λ ∈ Relay(lb, ub)``
  (``lb ≤ 0 ≤ ub``), built from the passivity construction ``PA + AᵀP = −Q ⪯ 0``,
  ``C = −BᵀP`` for a random SPD ``P``: then ``V = ½ xᵀPx`` has ``V̇ = −½xᵀQx − yᵀλ ≤ 0``, and
  the implicit Euler step inherits it exactly:
  ``V_{k+1} − V_k ≤ h x_{k+1}ᵀP(Ax_{k+1} + Bλ_{k+1}) ≤ 0``.
  Every step is checked **from the saved x, λ, y and the system matrices alone** (not from the
  backend's residual or status): the scheme's equation, ``y = Cx``, ``λ`` on the law's graph
  at that ``y``, and the storage not increasing.
* Random malformed inputs to the public functions raise only :mod:`nonsmooth.errors` exceptions.

Kept fast: few examples, ``deadline=None``, the default compiled loop (its kernels come from
numba's cache after the first run on a machine) and short runs.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import nonsmooth
from nonsmooth.errors import NonsmoothError
from nonsmooth.laws import Complementarity, Relay, Sign, Stack, Stiction
from nonsmooth.systems import LinearSystem

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def passive_system(seed: int, n: int, m: int):
    """``(system, P, lb, ub)``: a random passive LTI relay system with its storage matrix ``P``."""
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((n, n))
    P = G @ G.T / n + 0.2 * np.eye(n)
    R = rng.standard_normal((n, n))
    S = rng.standard_normal((n, n))
    # P A = −(R Rᵀ)/n − 0.05 I + (S − Sᵀ)/2: the symmetric part of PA is negative definite
    A = np.linalg.solve(P, -(R @ R.T) / n - 0.05 * np.eye(n) + 0.5 * (S - S.T))
    B = rng.standard_normal((n, m))
    C = -B.T @ P
    lb = -rng.uniform(0.2, 2.0, m)
    ub = rng.uniform(0.2, 2.0, m)
    system = LinearSystem(A=A, B=B, C=C, law=Relay(tuple(lb), tuple(ub)) if m > 1 else Relay(lb[0], ub[0]))
    return system, A, B, C, P, lb, ub


def law_distance(lam, y, lb, ub):
    """Per component: the distance of ``(y, λ)`` to the relay graph (``λ = ub`` for ``y > 0``, ...)."""
    upper = np.abs(lam - ub) + np.maximum(0.0, -y)
    lower = np.abs(lam - lb) + np.maximum(0.0, y)
    inside = np.abs(y) + np.maximum(0.0, lb - lam) + np.maximum(0.0, lam - ub)
    return np.minimum(np.minimum(upper, lower), inside)


def check_run(res, A, B, C, P, lb, ub, h):
    x, lam, y = res.x, res.lam, res.y
    assert res.success, res.message
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(lam)) and np.all(np.isfinite(y))
    scale = 1.0 + np.max(np.abs(x), axis=1)
    # the scheme: x_{k+1} = x_k + h (A x_{k+1} + B λ_{k+1}), checked on the saved steps (h constant here)
    step = x[1:] - x[:-1] - h * (x[1:] @ A.T + lam[1:] @ B.T)
    assert np.max(np.abs(step) / scale[1:, None]) < 1e-8
    # y = C x (no feedthrough), recomputed
    assert np.max(np.abs(y[1:] - x[1:] @ C.T) / scale[1:, None]) < 1e-8
    # λ on the law's graph at the recomputed y
    y_rec = x[1:] @ C.T
    dist = law_distance(lam[1:], y_rec, lb, ub)
    assert np.max(dist / (1.0 + np.abs(y_rec) + np.abs(lam[1:]))) < 1e-7, dist.max()
    # the storage does not increase (passivity of the step)
    V = 0.5 * np.einsum("ki,ij,kj->k", x, P, x)
    assert np.all(np.diff(V) <= 1e-9 * (1.0 + V[:-1])), np.diff(V).max()


@FAST
@given(seed=st.integers(0, 2 ** 31), n=st.integers(1, 4), m=st.integers(1, 3),
       h=st.floats(0.01, 0.5), x_scale=st.floats(0.1, 10.0))
def test_passive_relay_systems_compiled_loop(seed, n, m, h, x_scale):
    m = min(m, n)
    system, A, B, C, P, lb, ub = passive_system(seed, n, m)
    x0 = x_scale * np.random.default_rng(seed + 1).standard_normal(n)
    res = nonsmooth.simulate(system, x0, (0.0, 40 * h), h=h)
    check_run(res, A, B, C, P, lb, ub, h)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31), n=st.integers(2, 4), h=st.floats(0.02, 0.3),
       backend=st.sampled_from(["lemke", "enum", "newton", "daqp"]))
def test_passive_relay_systems_numpy_loop(seed, n, h, backend):
    m = 2
    system, A, B, C, P, lb, ub = passive_system(seed, n, m)
    x0 = 3.0 * np.random.default_rng(seed + 1).standard_normal(n)
    res = nonsmooth.simulate(system, x0, (0.0, 15 * h), h=h, backend=backend, compiled=False)
    check_run(res, A, B, C, P, lb, ub, h)


# -- malformed inputs: only the documented exceptions ------------------------------------------------------------

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True),
                     st.text(max_size=4), st.just(object()), st.just(1j))
_vectors = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 3), st.text(max_size=2)),
                    max_size=4)
_junk = st.one_of(_scalars, _vectors, st.lists(_vectors, max_size=4), st.dictionaries(st.text(max_size=2), _scalars,
                                                                                     max_size=2))
_arrays = st.one_of(_junk, st.builds(lambda r, c, v: np.full((r, c), v), st.integers(0, 3), st.integers(0, 3),
                                     st.floats(allow_nan=True, allow_infinity=True)))


def documented_only(fn, *args, **kwargs):
    """Call ``fn``; a nonsmooth exception is fine, anything else fails the test."""
    try:
        return fn(*args, **kwargs)
    except NonsmoothError:
        return None


@FAST
@given(M=_arrays, q=_arrays, lb=_arrays, ub=_arrays, backend=st.sampled_from(["auto", "lemke", "enum", "closed_form"]),
       tol=_scalars)
def test_solve_functions_raise_only_documented_errors(M, q, lb, ub, backend, tol):
    documented_only(nonsmooth.solve_lcp, M, q, backend=backend)
    documented_only(nonsmooth.solve_relay, M, q, lb, ub, backend=backend)
    documented_only(nonsmooth.solve_relay, [[2.0]], [1.0], -1.0, 1.0, backend=backend, tol=tol)
    documented_only(nonsmooth.solve_relay, [[2.0]], [1.0], -1.0, 1.0, backend=backend, time_limit=tol)


@FAST
@given(lb=_junk, ub=_junk, dyn=_junk, sta=_junk, parts=st.lists(_junk, max_size=3))
def test_laws_raise_only_documented_errors(lb, ub, dyn, sta, parts):
    for law in (documented_only(Relay, lb, ub), documented_only(Stiction, dyn, sta), documented_only(Stack, parts),
                documented_only(Stack, [Sign(), Complementarity(), *parts])):
        if law is not None:
            documented_only(law.arrays, 2)
            documented_only(law.arrays, 3, 0.5)


@FAST
@given(A=_arrays, B=_arrays, C=_arrays, D=_arrays, e=_arrays, law=st.sampled_from([Sign(), Complementarity(), None, 3]))
def test_linear_system_raises_only_documented_errors(A, B, C, D, e, law):
    documented_only(LinearSystem, A=A, B=B, C=C, law=law)
    documented_only(LinearSystem, A=A, B=B, C=C, D=D, e=e, law=Sign())
    documented_only(LinearSystem, A=[[-1.0]], B=[[-1.0]], C=[[1.0]], D=D, e=e, law=Sign())


_SYSTEM = LinearSystem(A=[[-1.0, 0.0], [0.0, -2.0]], B=[[-1.0], [0.5]], C=[[1.0, 0.0]], law=Sign())


@FAST
@given(x0=_arrays, t_span=st.one_of(_junk, st.tuples(_scalars, _scalars)), h=_scalars, theta=_scalars,
       save_every=_scalars, backend=st.one_of(_scalars, st.sampled_from(["auto", "lemke", "nope"])))
def test_simulate_raises_only_documented_errors(x0, t_span, h, theta, save_every, backend):
    documented_only(nonsmooth.simulate, _SYSTEM, x0, t_span, h=0.1)
    documented_only(nonsmooth.simulate, _SYSTEM, [1.0, 0.0], t_span, h=0.1)
    documented_only(nonsmooth.simulate, _SYSTEM, [1.0, 0.0], (0.0, 0.5), h=h, theta=theta)
    documented_only(nonsmooth.simulate, _SYSTEM, [1.0, 0.0], (0.0, 0.5), h=0.1, save_every=save_every)
    documented_only(nonsmooth.simulate, _SYSTEM, [1.0, 0.0], (0.0, 0.5), h=0.1, backend=backend)


def test_the_storage_check_can_fail():
    """The storage property is not vacuous: an active (non-passive) system violates it."""
    system = LinearSystem(A=[[0.5]], B=[[-1.0]], C=[[1.0]], law=Relay(-0.1, 0.1))
    res = nonsmooth.simulate(system, [1.0], (0.0, 1.0), h=0.1)
    with pytest.raises(AssertionError):
        check_run(res, np.array([[0.5]]), np.array([[-1.0]]), np.array([[1.0]]), np.eye(1), np.array([-0.1]),
                  np.array([0.1]), 0.1)
