r"""User events with :func:`scipy.integrate.solve_ivp`'s contract, shared by every method.

An event is a function ``g(t, x)`` — ``g(t, x, p)`` for a system with ``args`` —
returning a float; it *occurs* where ``g`` changes sign along the solution.
Two attributes, read as solve_ivp reads them:

* ``terminal``: ``False`` (default), ``True`` (stop the run at the first
  occurrence) or an int ``k ≥ 1`` (stop at the ``k``-th);
* ``direction``: ``> 0`` only upward crossings (``g`` from negative to
  positive), ``< 0`` only downward ones, ``0`` (default) both.

The crossing rule between two consecutive values ``g₀ = g(t_a)``, ``g₁ = g(t_b)``
(:func:`crossed`) is solve_ivp's: upward when ``g₀ ≤ 0 ≤ g₁``, downward when
``g₀ ≥ 0 ≥ g₁``. Each method then locates the time in ``[t_a, t_b]`` on its own
continuous extension (:func:`locate`: Brent's method on ``s ↦ g(t(s), x(t(s)))``).
For the time-stepping that extension is the linear interpolant of the step,
so an event time is within ``O(h)`` of the exact one (the scheme's own error);
the event-driven method locates on its arcs' dense output, to its tolerances.

:class:`EventLog` keeps the occurrences (``t_events``, ``x_events``: one array per
event function, as solve_ivp returns them) and counts terminal events down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import ProblemError
from .systems import check_indices


@dataclass(frozen=True)
class EventSpec:
    """One event function with its normalised attributes.

    ``terminal`` is the number of occurrences after which the run stops (0: never).
    """

    fn: Callable
    terminal: int
    direction: float
    name: str


def _name(fn, i: int) -> str:
    return f"events[{i}] ({getattr(fn, '__name__', type(fn).__name__)})"


def normalise_events(events) -> tuple[EventSpec, ...]:
    """``events`` (None, one callable or a sequence of callables) as :class:`EventSpec` s, validated by name."""
    if events is None:
        return ()
    if callable(events):
        events = [events]
    try:
        items = list(events)
    except TypeError:
        raise ProblemError(f"events must be a callable or a sequence of callables, "
                           f"got {type(events).__name__}") from None
    specs = []
    for i, fn in enumerate(items):
        name = _name(fn, i)
        if not callable(fn):
            raise ProblemError(f"events[{i}] must be callable (g(t, x) returning a float), got {type(fn).__name__}")
        terminal = getattr(fn, "terminal", False)
        if isinstance(terminal, (bool, np.bool_)):
            count = int(bool(terminal))
        elif isinstance(terminal, (int, np.integer)) and terminal >= 1:
            count = int(terminal)
        else:
            raise ProblemError(f"{name}.terminal must be a bool or an int >= 1 (stop at that occurrence), "
                               f"got {terminal!r}")
        direction = getattr(fn, "direction", 0.0)
        try:
            direction = float(direction)
        except (TypeError, ValueError):
            raise ProblemError(f"{name}.direction must be a number (> 0 up, < 0 down, 0 both), "
                               f"got {direction!r}") from None
        if not math.isfinite(direction):
            raise ProblemError(f"{name}.direction must be finite, got {direction}")
        specs.append(EventSpec(fn, count, direction, name))
    return tuple(specs)


def crossed(g0: float, g1: float, direction: float) -> bool:
    """Whether an event with values ``g0`` then ``g1`` occurred in between (solve_ivp's rule)."""
    up = g0 <= 0.0 and g1 >= 0.0
    down = g0 >= 0.0 and g1 <= 0.0
    if direction > 0.0:
        return up
    if direction < 0.0:
        return down
    return up or down


def value_of(spec: EventSpec, t: float, x: np.ndarray, args=None, where: str = "") -> float:
    """``g(t, x[, p])`` as a float, NaN and inf passed on.

    An exception or a non-number is a ProblemError naming the event, the time and ``where`` (e.g. the step).
    """
    try:
        value = spec.fn(t, x) if args is None else spec.fn(t, x, args)
    except Exception as exc:
        raise ProblemError(f"{spec.name} raised at t = {t:.6g}{where}: {type(exc).__name__}: {exc}") from exc
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ProblemError(f"{spec.name} must return a float, got {type(value).__name__} at t = {t:.6g}") from None


def evaluate(spec: EventSpec, t: float, x: np.ndarray, args=None) -> float:
    """``g(t, x[, p])`` at a run's start as a finite float; a clear error naming the event otherwise.

    A numba event function is also run once as Python (:func:`~nonsmooth.systems.check_indices`): compiled,
    an index past ``x`` or ``p`` would read other memory instead of failing.
    """
    value = value_of(spec, t, x, args)
    if not math.isfinite(value):
        raise ProblemError(f"{spec.name} returned {value} at t = {t:.6g} (an event function must be finite)")
    check_indices(spec.fn, f"the event function {spec.name}: g", t, x, args)
    return value


def locate(spec: EventSpec, ta: float, tb: float, ga: float, gb: float, state: Callable[[float], np.ndarray],
           args=None, *, xtol: float = 0.0) -> float:
    """The time in ``[ta, tb]`` where ``g(t, state(t))`` vanishes, given its end values ``ga``, ``gb``.

    ``state`` is the method's continuous extension on the interval. An end value
    that is exactly zero is the root; otherwise Brent's method to ``xtol``
    (default: 4 ulp of ``tb``).
    """
    if ga == 0.0:
        return ta
    if gb == 0.0 or tb <= ta:
        return tb
    from scipy.optimize import brentq

    if xtol <= 0.0:
        xtol = 4.0 * np.spacing(max(abs(ta), abs(tb), 1.0))

    def g(t):
        # the given end values at the ends: the extension there may differ by rounding (a state projected
        # onto a surface at the start of an arc), and the bracket must keep the signs that detected it
        if t == ta:
            return ga
        if t == tb:
            return gb
        return evaluate(spec, t, state(t), args)

    return float(brentq(g, ta, tb, xtol=xtol, rtol=4 * np.finfo(float).eps))


class EventLog:
    """Occurrences of the events of one run, with the terminal count-down."""

    def __init__(self, specs: tuple[EventSpec, ...], n: int):
        self.specs = specs
        self.n = n
        self._t: list[list[float]] = [[] for _ in specs]
        self._x: list[list[np.ndarray]] = [[] for _ in specs]
        self.left = [s.terminal for s in specs]
        self.stopped_by: int | None = None  #: index of the terminal event that ended the run

    def __bool__(self) -> bool:
        return bool(self.specs)

    def record(self, i: int, t: float, x: np.ndarray) -> bool:
        """Log event ``i`` at ``(t, x)``; True when it is terminal and its count is reached (the run stops).

        An occurrence at exactly the time of the previous one of the same event is
        the same occurrence (a zero of ``g`` at a step end, seen by the steps on both
        sides of it): it is logged and counted once.
        """
        if self._t[i] and self._t[i][-1] == float(t):
            return False
        self._t[i].append(float(t))
        self._x[i].append(np.array(x, dtype=float, copy=True))
        if self.left[i] > 0:
            self.left[i] -= 1
            if self.left[i] == 0:
                self.stopped_by = i
                return True
        return False

    def t_events(self) -> tuple[np.ndarray, ...]:
        return tuple(np.asarray(t, dtype=float) for t in self._t)

    def x_events(self) -> tuple[np.ndarray, ...]:
        return tuple(np.asarray(x, dtype=float).reshape(len(x), self.n) for x in self._x)

    def check(self, ta: float, tb: float, g_a: list[float], state: Callable[[float], np.ndarray], args=None,
              substeps: int = 1) -> tuple[float | None, list[float]]:
        """Find, locate and log the events of the interval ``(ta, tb]`` of a continuous extension ``state``.

        ``g_a`` are the event values at ``ta`` (those at the end of the previous
        interval). The interval is checked on ``substeps`` equal parts, so that a
        function crossing zero and back within it is still seen when a part
        separates the crossings. Occurrences are logged in time order; the time of
        the terminal one that stops the run is returned (``None`` if none), with
        the event values at ``tb`` (to pass as ``g_a`` of the next interval).
        """
        grid = np.linspace(ta, tb, substeps + 1) if substeps > 1 else (ta, tb)
        hits, g0 = [], list(g_a)
        for a, b in zip(grid[:-1], grid[1:]):
            xb = state(b)
            g1 = [evaluate(spec, float(b), xb, args) for spec in self.specs]
            for i, spec in enumerate(self.specs):
                if crossed(g0[i], g1[i], spec.direction):
                    hits.append((locate(spec, float(a), float(b), g0[i], g1[i], state, args), i))
            g0 = g1
        for t, i in sorted(hits):
            if self.record(i, t, state(t)):
                return t, g0
        return None, g0

    def stop_message(self) -> str:
        """What the result's message says when a terminal event ended the run."""
        i = self.stopped_by
        spec = self.specs[i]
        t = self._t[i][-1]
        which = f"occurrence {spec.terminal} of " if spec.terminal > 1 else ""
        return f"stopped at t = {t:.9g} by {which}terminal event {spec.name}"
