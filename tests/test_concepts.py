"""The three solution concepts on the same systems (paper, section 9.2)."""

import numpy as np
import pytest

import nonsmooth as ns

from test_timestepping import WATT_X0, spring_with_stiction, watt


def test_aizerman_pyatnitskiy_solutions_approach_the_filippov_one_as_eps_decreases():
    ref = ns.simulate(watt(), WATT_X0, (0.0, 6.0), h=1e-5, t_eval=[6.0])
    errors = []
    for eps in (1e-1, 1e-2, 1e-3):
        ap = ns.simulate(watt(), WATT_X0, (0.0, 6.0), method="regularized", eps=eps, rtol=1e-9, atol=1e-11,
                         t_eval=[6.0])
        assert ap.success and ap.method == "regularized"
        errors.append(np.max(np.abs(ap.x[-1] - ref.x[-1])))
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 5e-3


def test_gly_differs_from_filippov_and_ap_with_stiction():
    """Filippov and AP see only y ≠ 0: they cannot tell stiction from Coulomb; GLY can."""
    system = spring_with_stiction(alpha=1.5)
    x0 = [1.3, 0.0]
    gly = ns.simulate(system, x0, (0.0, 5.0), h=1e-3)
    filippov = ns.simulate(system.with_law(system.law.filippov()), x0, (0.0, 5.0), h=1e-3)
    ap = ns.simulate(system, x0, (0.0, 5.0), method="regularized", eps=1e-4, rtol=1e-8, atol=1e-10,
                     t_eval=np.linspace(0, 5, 11))
    assert np.all(gly.x[:, 0] == 1.3)
    np.testing.assert_allclose(ap.x[-1], filippov.x[-1], atol=2e-2)
    assert abs(filippov.x[-1, 0] - 1.3) > 0.1


def test_regularized_requires_its_tolerances():
    with pytest.raises(ns.ProblemError, match="needs 'eps'"):
        ns.simulate(watt(), WATT_X0, (0.0, 1.0), method="regularized", rtol=1e-6, atol=1e-8)
    with pytest.raises(ns.ProblemError, match="solver must be one of"):
        ns.simulate(watt(), WATT_X0, (0.0, 1.0), method="regularized", eps=0.1, rtol=1e-6, atol=1e-8, solver="RK45")
