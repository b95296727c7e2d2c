"""The problem registry: ready problems from the paper and the field's benchmarks.

Built-in problems live in the repository's top-level ``problems/`` folder, which
is installed as ``nonsmooth.problems`` (so no generic top-level ``problems``
package lands on users' import path). Each is a plain function with keyword
parameters defaulting to the published values, returning a :class:`Problem`.

Other packages add problems through the entry-point group ``nonsmooth.problems``::

    [project.entry-points."nonsmooth.problems"]
    my_oscillator = "mypkg.problems:my_oscillator"
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable

import numpy as np

from .errors import ProblemError

ENTRY_POINT_GROUP = "nonsmooth.problems"

#: Built-in problems: name -> "module:function" inside nonsmooth.problems.
BUILTIN: dict[str, str] = {
    "watt": "watt:watt",
    "drill": "drill:drill",
    "chua": "chua:chua",
    "optimal_control": "optimal_control:optimal_control",
    "stiction": "stiction:stiction",
    "relay_feedback": "relay_feedback:relay_feedback",
    "two_masses": "two_masses:two_masses",
}


@dataclass(frozen=True, eq=False)
class Problem:
    """A registered problem: a system with its initial data and what is known about it.

    Attributes
    ----------
    name : str
    system : LinearSystem, NonlinearSystem or FilippovSystem
    x0 : (n,) initial state
    t_span : (t0, t1)
    params : dict, the parameter values used (paper's names)
    description : str, one line
    reference : str, where the problem comes from
    equations : str, the equations as text (for ``nonsmooth show``)
    facts : dict, analytic facts (values or callables) that tests check
    settings : dict, the time-stepping options that reproduce the facts (``h``, ``theta``, ...);
        ``simulate(problem)`` uses them for the options the caller does not give
    expect : callable ``expect(result) -> str | None``, optional
        For a run from the problem's own ``x0`` over its own ``t_span``: ``None`` when the end of the
        run agrees with the facts, else a sentence saying what is wrong (the summary prints it)
    state_names : tuple of str, the states as the paper names them (plots, saved results)
    phase_name : str, what a ``mode == 0`` phase is: ``"sliding"`` along the switching surface, or
        ``"stuck"`` where ``y`` is a velocity or slip that friction holds at zero
    """

    name: str
    system: Any
    x0: np.ndarray
    t_span: tuple[float, float]
    params: dict[str, Any]
    description: str
    reference: str
    equations: str = ""
    facts: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    expect: Callable[[Any], str | None] | None = None
    state_names: tuple[str, ...] = ()
    phase_name: str = "sliding"


def _builtin_function(name: str) -> Callable[..., Problem]:
    module_name, func = BUILTIN[name].split(":")
    return getattr(importlib.import_module(f"nonsmooth.problems.{module_name}"), func)


def _plugin_entry_points() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTIN}


def list_problems() -> list[str]:
    """Names of every registered problem (built-in and from installed plugins)."""
    return [*BUILTIN, *sorted(_plugin_entry_points())]


def problem_function(name: str) -> Callable[..., Problem]:
    """The function that builds problem ``name``."""
    if not isinstance(name, str):
        raise ProblemError(f"problem name must be a str, got {type(name).__name__}")
    if name in BUILTIN:
        return _builtin_function(name)
    plugins = _plugin_entry_points()
    if name in plugins:
        return plugins[name].load()
    raise ProblemError(f"unknown problem {name!r}; registered problems: {', '.join(list_problems())}")


def problem_parameters(name: str) -> dict[str, Any]:
    """Parameter names of problem ``name`` with their defaults."""
    sig = inspect.signature(problem_function(name))
    return {p.name: p.default for p in sig.parameters.values() if p.kind is p.KEYWORD_ONLY or p.default is not p.empty}


def get_problem(name: str, **params) -> Problem:
    """Build problem ``name`` with ``params`` overriding its defaults.

    Raises ProblemError for an unknown name or parameter (listing what exists).

    Examples
    --------
    >>> import nonsmooth
    >>> p = nonsmooth.get_problem("watt", A=2.0)
    >>> p.params["A"], p.x0.tolist()
    (2.0, [-0.5, 1.0, 1.2])
    """
    func = problem_function(name)
    valid = problem_parameters(name)
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ProblemError(
            f"problem {name!r} has no parameter {', '.join(map(repr, unknown))}; its parameters: {', '.join(valid)}"
        )
    return func(**params)
