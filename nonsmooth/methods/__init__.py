"""``simulate()``: the one entry point; the method is an argument."""

from __future__ import annotations

import copy
import functools
import importlib
import inspect
from typing import Any

import numpy as np

from .._validate import as_vector, check_t_span
from ..errors import ProblemError
from ..events import normalise_events
from ..registry import Problem
from ..results import RunStatus, _NotPlain, _plain

METHODS = ("timestepping", "event", "regularized")


def _unpack(system_or_problem, x0, t_span):
    """``(system, x0, t_span, problem)``; ``problem`` is None for a bare system."""
    if isinstance(system_or_problem, Problem):
        p = system_or_problem
        return p.system, (p.x0 if x0 is None else x0), (p.t_span if t_span is None else t_span), p
    if x0 is None or t_span is None:
        raise ProblemError("simulate(system, x0, t_span, ...) needs x0 and t_span (or pass a registered Problem)")
    return system_or_problem, x0, t_span, None


def check_t_eval(t_eval, t_span) -> np.ndarray | None:
    """``t_eval`` as a sorted 1-D array inside ``t_span`` (``None`` stays ``None``), or ProblemError naming it."""
    if t_eval is None:
        return None
    t0, t1 = t_span
    times = as_vector(t_eval, "t_eval")
    if times.size == 0 or np.any(np.diff(times) < 0) or times[0] < t0 or times[-1] > t1:
        raise ProblemError(f"t_eval must be sorted and inside t_span = ({t0}, {t1}), non-empty; got "
                           f"{times.size} times" + (f" in [{times.min()}, {times.max()}]" if times.size else ""))
    return times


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

    events : callable or sequence of callables, optional
        User events with :func:`scipy.integrate.solve_ivp`'s contract (``g(t, x)``,
        ``g(t, x, p)`` for a system with ``args``; attributes ``terminal`` and
        ``direction``): see :mod:`nonsmooth.events`. Their times and states are in
        ``result.t_events`` and ``result.x_events``.
    t_eval : array_like, optional
        Output times (sorted, inside ``t_span``), the same option for every method.

    Returns
    -------
    SimulationResult
        With ``meta`` filled by :func:`run_metadata` (enough to rerun it).
    """
    system, x0, t_span, problem = _unpack(system, x0, t_span)
    x0 = as_vector(x0, "x0")
    t_span = check_t_span(t_span)
    if method not in METHODS:
        raise ProblemError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    target = _entry_point(method)
    if problem is not None and method == "timestepping":
        options = {**problem.settings, **options}  # the problem's recommended settings, the caller's win
    _check_options(method, target, options)
    result = target(system, x0, t_span, **options)
    result.meta.update(run_metadata(method, target, options, system, x0, t_span, problem, result))
    if problem is not None:
        result.extras["problem"] = {"name": problem.name, "params": dict(problem.params)}
        # the facts are about the end of the problem's own run: not a run a terminal event stopped early
        if problem.expect is not None and result.status == RunStatus.SUCCESS and _own_start(problem, x0, t_span):
            note = problem.expect(result)
            if note:
                result.extras["expectation"] = note
    return result


_MODULES = {"timestepping": "timestepping", "event": "event", "regularized": "regularized"}


@functools.lru_cache(maxsize=None)
def _entry_point(method: str):
    """``simulate_<method>`` of the method's module, imported on first use (scipy's integrators load with it)."""
    module = importlib.import_module(f".{_MODULES[method]}", __package__)
    return getattr(module, f"simulate_{_MODULES[method]}")


@functools.lru_cache(maxsize=None)
def _version() -> str:
    from .. import __version__  # the package's, defined after it imports this module

    return __version__


@functools.lru_cache(maxsize=None)
def _parameters(target):
    """``inspect.signature(target).parameters`` of a method's entry point (read once: it costs ~0.1 ms)."""
    return inspect.signature(target).parameters


@functools.lru_cache(maxsize=None)
def _option_names(target) -> tuple[tuple[str, ...], frozenset, tuple[str, ...]]:
    """A method's keyword options: in order, as a set, and those without a default."""
    params = _parameters(target)
    valid = tuple(p for p, v in params.items() if v.kind is v.KEYWORD_ONLY)
    return valid, frozenset(valid), tuple(p for p in valid if params[p].default is params[p].empty)


def _check_options(method: str, target, options: dict) -> None:
    """Misspelt or missing options are errors naming the valid ones (not TypeErrors from deep inside)."""
    valid, known, required = _option_names(target)
    if not known.issuperset(options):
        unknown = sorted(set(options) - known)
        raise ProblemError(f"method {method!r} has no option {', '.join(map(repr, unknown))}; "
                           f"its options: {', '.join(valid)}")
    missing = [p for p in required if p not in options]
    if missing:
        raise ProblemError(f"method {method!r} needs {', '.join(map(repr, missing))} (no default on purpose)")


def _option_value(value):
    """An option in JSON types; a backend object by its name, another object by its ``repr``."""
    try:
        return _plain(value)
    except _NotPlain:
        name = getattr(value, "name", None)
        return name if isinstance(name, str) and name else repr(value)


_SKIP = object()


@functools.lru_cache(maxsize=None)
def _recorded_defaults(target) -> tuple:
    """``(name, default, what meta records for it)`` of each keyword option but ``events`` (converted once).

    What is recorded is ``_SKIP`` for an option without a default or with the default ``None``.
    """
    out = []
    for name, par in _parameters(target).items():
        if par.kind is not par.KEYWORD_ONLY or name == "events":
            continue
        default = par.default
        out.append((name, default, _SKIP if default is par.empty or default is None else _option_value(default)))
    return tuple(out)


#: Deprecated option names recorded under their current name (a rerun from ``meta`` uses the current one).
_ALIASES = {"save_at": "t_eval"}


def run_metadata(method: str, target, options: dict, system, x0, t_span, problem, result) -> dict:
    """What :attr:`SimulationResult.meta` records (plain JSON types, so that it saves exactly).

    Keys: ``nonsmooth_version``; ``method``; ``options`` (every option of the method
    as used: the caller's, the problem's settings, and the defaults, except ``None``
    defaults and ``events``); ``problem`` (``{"name", "params"}`` for a registered
    problem, else ``None``); ``system`` (its class name); ``x0``; ``t_span``; ``args``
    (the system's parameter vector or ``None``); ``state_names`` (the problem's, else
    ``x1 … xn``); ``output_names`` (``y1 … ym``); ``events`` (the event functions'
    names: callables are not saved, pass them again to rerun).

    A registered problem reruns with ``simulate(get_problem(meta["problem"]["name"],
    **meta["problem"]["params"]), meta["x0"], meta["t_span"], method=meta["method"],
    **meta["options"])``.
    """
    used = {}
    for name, default, recorded in _recorded_defaults(target):
        if name in options:
            value = options[name]
            if value is None and default is None:
                continue
            recorded = _option_value(value)
        elif recorded is _SKIP:
            continue
        elif isinstance(recorded, (list, dict)):
            recorded = copy.deepcopy(recorded)  # each result's meta is its own
        current = _ALIASES.get(name)
        used[current if current is not None and current not in options else name] = recorded
    n, m = result.x.shape[1], result.lam.shape[1]
    names = tuple(getattr(problem, "state_names", ()) or ()) if problem is not None else ()
    outputs = tuple(getattr(problem, "output_names", ()) or ()) if problem is not None else ()
    args = getattr(system, "args", None)
    return {
        "nonsmooth_version": _version(),
        "method": method,
        "options": used,
        "problem": None if problem is None else {"name": problem.name,
                                                 "params": {k: _option_value(v) for k, v in problem.params.items()}},
        "system": type(system).__name__,
        "x0": [float(v) for v in np.asarray(x0, dtype=float)],
        "t_span": [float(t_span[0]), float(t_span[1])],
        "args": None if args is None else _option_value(args),
        "state_names": list(names) if len(names) == n else [f"x{i + 1}" for i in range(n)],
        "output_names": list(outputs) if len(outputs) == m else [f"y{j + 1}" for j in range(m)],
        "events": [spec.name for spec in normalise_events(options.get("events"))],
    }
