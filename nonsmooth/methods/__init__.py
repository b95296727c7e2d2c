"""``simulate()``: the one entry point; the method is an argument."""

from __future__ import annotations

import importlib
import inspect
from typing import Any

import numpy as np

from .._validate import as_vector, check_t_span
from ..errors import ProblemError

METHODS = ("timestepping", "event", "regularized")


def _unpack(system_or_problem, x0, t_span):
    """``(system, x0, t_span, problem)``; ``problem`` is None for a bare system."""
    from ..registry import Problem

    if isinstance(system_or_problem, Problem):
        p = system_or_problem
        return p.system, (p.x0 if x0 is None else x0), (p.t_span if t_span is None else t_span), p
    if x0 is None or t_span is None:
        raise ProblemError("simulate(system, x0, t_span, ...) needs x0 and t_span (or pass a registered Problem)")
    return system_or_problem, x0, t_span, None


def _own_start(problem, x0, t_span) -> bool:
    return np.array_equal(np.asarray(x0, dtype=float), problem.x0) and tuple(t_span) == tuple(problem.t_span)


def simulate(system, x0=None, t_span=None, *, method: str = "timestepping", **options: Any):
    """Simulate a differential inclusion.

    Parameters
    ----------
    system : LinearSystem, NonlinearSystem, FilippovSystem or Problem
        A registered :class:`~nonsmooth.Problem` supplies ``x0`` and ``t_span``
        (which may still be overridden) and, for the time-stepping, its
        recommended ``settings`` (``h``, ``theta``) for the options not given.
        A run from its own start that ends where its facts say it should not
        (:attr:`~nonsmooth.Problem.expect`) says so in ``extras["expectation"]``
        and in the summary.
    x0 : (n,) array_like
    t_span : (t0, t1)
    method : {"timestepping", "event", "regularized"}
        ``timestepping``: implicit θ-method, one one-step problem per step
        (options ``h``, ``theta``, ``backend``, ...; see
        :func:`nonsmooth.methods.timestepping.simulate_timestepping`).
        ``event``: event-driven Filippov/GLY reference (``rtol``, ``atol`` required).
        ``regularized``: Aizerman–Pyatnitskiy, the law replaced by ``law.regularized(eps)``
        and a stiff scipy integrator (``eps``, ``rtol``, ``atol`` required).

    Returns
    -------
    SimulationResult
    """
    system, x0, t_span, problem = _unpack(system, x0, t_span)
    x0 = as_vector(x0, "x0")
    t_span = check_t_span(t_span)
    if method not in METHODS:
        raise ProblemError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    module = importlib.import_module(f".{_MODULES[method]}", __package__)
    target = getattr(module, f"simulate_{_MODULES[method]}")
    if problem is not None and method == "timestepping":
        options = {**problem.settings, **options}  # the problem's recommended settings, the caller's win
    _check_options(method, target, options)
    result = target(system, x0, t_span, **options)
    if problem is not None:
        result.extras["problem"] = {"name": problem.name, "params": dict(problem.params)}
        if problem.expect is not None and result.success and _own_start(problem, x0, t_span):
            note = problem.expect(result)
            if note:
                result.extras["expectation"] = note
    return result


_MODULES = {"timestepping": "timestepping", "event": "event", "regularized": "regularized"}


def _check_options(method: str, target, options: dict) -> None:
    """Misspelt or missing options are errors naming the valid ones (not TypeErrors from deep inside)."""
    params = inspect.signature(target).parameters
    valid = [p for p, v in params.items() if v.kind is v.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ProblemError(f"method {method!r} has no option {', '.join(map(repr, unknown))}; "
                           f"its options: {', '.join(valid)}")
    missing = [p for p in valid if params[p].default is params[p].empty and p not in options]
    if missing:
        raise ProblemError(f"method {method!r} needs {', '.join(map(repr, missing))} (no default on purpose)")
