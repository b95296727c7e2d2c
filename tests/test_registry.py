"""The problem registry: names, parameters, errors, plugins, and the installed layout."""

import inspect
import subprocess
import sys

import numpy as np
import pytest

import nonsmooth
from nonsmooth import Problem, ProblemError, get_problem, list_problems, registry, simulate

BUILTINS = ["watt", "drill", "chua", "optimal_control", "stiction", "relay_feedback", "two_masses"]

#: Parameter names fixed by the paper (issue 4); every problem also takes x0 and t_span.
PAPER_PARAMETERS = {
    "watt": {"A": 1.5, "B": 1.1},
    "drill": {"a": None, "c": None, "M": None, "gamma0": None, "gamma1": None, "tau": None},
    "chua": {"alpha": 8.4562, "beta": 12.0732, "gamma": 0.0052, "m0": -0.1768, "m1": -1.1468},
    "relay_feedback": {"omega": 25.0, "xi": 0.05, "sigma": 1.0},
    "stiction": {"alpha": None},
}


def test_list_problems_has_the_builtins_in_order():
    names = list_problems()
    assert names[: len(BUILTINS)] == BUILTINS
    assert nonsmooth.list_problems is list_problems


@pytest.mark.parametrize("name", BUILTINS)
def test_problem_function_shape(name):
    func = registry.problem_function(name)
    assert func.__module__ == f"nonsmooth.problems.{name}"
    params = inspect.signature(func).parameters
    assert all(p.kind is p.KEYWORD_ONLY for p in params.values())
    assert params["x0"].default is None and params["t_span"].default is None
    for pname, default in PAPER_PARAMETERS.get(name, {}).items():
        assert pname in params
        if default is not None:
            assert params[pname].default == default
    doc = inspect.getdoc(func)
    assert doc and "math::" in doc and "Parameters" in doc


@pytest.mark.parametrize("name", BUILTINS)
def test_problem_fields(name):
    p = get_problem(name)
    assert isinstance(p, Problem) and p.name == name
    assert p.description and p.reference and p.equations
    assert p.x0.ndim == 1 and p.x0.dtype == float
    t0, t1 = p.t_span
    assert t0 < t1
    n, m = p.system.dimensions(p.x0)
    assert n == p.x0.size and m >= 1
    assert set(p.params) == set(registry.problem_parameters(name)) - {"x0", "t_span"}


@pytest.mark.parametrize("name", BUILTINS)
def test_every_problem_takes_x0_and_t_span(name):
    default = get_problem(name)
    x0 = default.x0 + 0.125
    p = get_problem(name, x0=x0, t_span=(0.5, 2.0))
    np.testing.assert_array_equal(p.x0, x0)
    assert p.t_span == (0.5, 2.0)
    with pytest.raises(ProblemError, match="x0"):
        get_problem(name, x0=np.zeros(default.x0.size + 1))
    with pytest.raises(ProblemError, match="t_span"):
        get_problem(name, t_span=(1.0, 0.0))


def test_parameters_override_defaults():
    p = get_problem("watt", A=2.0, B=0.4)
    assert p.params == {"A": 2.0, "B": 0.4}
    np.testing.assert_array_equal(p.system.A[:2, 0], [-2.0, -0.4])
    assert not p.facts["andronov_mayer"]  # AB = 0.8


def test_unknown_problem_lists_what_exists():
    with pytest.raises(ProblemError) as err:
        get_problem("wat")
    msg = str(err.value)
    assert "'wat'" in msg and all(name in msg for name in BUILTINS)
    with pytest.raises(ProblemError, match="str"):
        get_problem(3)


def test_unknown_parameter_lists_the_parameters():
    with pytest.raises(ProblemError) as err:
        get_problem("drill", gama1=0.5)
    msg = str(err.value)
    assert "'gama1'" in msg
    for pname in ("a", "c", "M", "gamma0", "gamma1", "tau", "x0", "t_span"):
        assert pname in msg


def test_bad_parameter_values_name_the_parameter():
    with pytest.raises(ProblemError, match="A"):
        get_problem("watt", A="fast")
    with pytest.raises(ProblemError, match="c"):
        get_problem("drill", c=-1.0)
    with pytest.raises(ProblemError, match="F1"):
        get_problem("two_masses", F1=-0.1)


def test_simulate_watt_with_defaults():
    res = simulate(get_problem("watt"), h=1e-3)
    assert res.success
    assert res.t[-1] == pytest.approx(30.0)
    assert res.x.shape == (30001, 3)


class FakeEntryPoint:
    def __init__(self, name, func):
        self.name, self._func = name, func

    def load(self):
        return self._func


def plugin_oscillator(*, k: float = 2.0, x0=None, t_span=None) -> Problem:
    """A plugin problem: x1' = x2, x2' = −k x1 − Sign(x2)."""
    return Problem(
        name="plugin_oscillator",
        system=nonsmooth.LinearSystem([[0.0, 1.0], [-k, 0.0]], [[0.0], [-1.0]], [[0.0, 1.0]], nonsmooth.Sign()),
        x0=np.array([2.0, 0.0] if x0 is None else x0, dtype=float),
        t_span=(0.0, 5.0) if t_span is None else tuple(t_span),
        params={"k": k},
        description="plugin",
        reference="test",
    )


def _fake_entry_points(*eps):
    def entry_points(group=None):
        assert group == registry.ENTRY_POINT_GROUP
        return list(eps)

    return entry_points


def test_plugin_problem_from_entry_points(monkeypatch):
    shadow = FakeEntryPoint("watt", lambda **kw: pytest.fail("a plugin must not shadow a built-in"))
    fake = _fake_entry_points(FakeEntryPoint("plugin_oscillator", plugin_oscillator), shadow)
    monkeypatch.setattr(registry, "entry_points", fake)
    assert list_problems() == BUILTINS + ["plugin_oscillator"]
    p = get_problem("plugin_oscillator", k=3.0)
    assert p.params == {"k": 3.0}
    assert registry.problem_parameters("plugin_oscillator") == {"k": 2.0, "x0": None, "t_span": None}
    with pytest.raises(ProblemError, match="k, x0, t_span"):
        get_problem("plugin_oscillator", q=1.0)
    assert get_problem("watt").name == "watt"
    res = simulate(p, t_span=(0.0, 10.0), h=1e-2)
    assert res.success and abs(res.x[-1, 1]) < 1e-12  # dry friction stops it


def test_no_top_level_problems_package_is_installed(tmp_path):
    """The folder problems/ installs as nonsmooth.problems only (no generic ``problems`` on users' path)."""
    import nonsmooth.problems

    assert nonsmooth.problems.__name__ == "nonsmooth.problems"
    code = (
        "import importlib.util, nonsmooth.problems.watt as w; "
        "print(importlib.util.find_spec('problems') is None, w.__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "nonsmooth.problems.watt"]
