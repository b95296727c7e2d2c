"""Set-valued laws ``λ ∈ Φ(y)``, componentwise.

Each law is a small immutable object. A law may be *scalar* (``size is None``:
it applies to however many components the system has) or *sized* (per-component
bounds, or a :class:`Stack` of one law per component).

The engine works on the law's normal form (:class:`LawArrays`): per component a
sign ``s``, bounds ``[lb, ub]`` and a static interval ``[lb_s, ub_s] ⊇ [lb, ub]``,
meaning

* ``s = −1`` (relay type): ``λ = ub`` if ``y > 0``, ``λ = lb`` if ``y < 0``,
  ``λ ∈ [lb_s, ub_s]`` if ``y = 0``. With ``[lb_s, ub_s] = [lb, ub]`` this is
  ``y ∈ N_[lb,ub](λ)``, a maximal monotone law.
* ``s = +1`` (complementarity type): ``−y ∈ N_[lb,ub](λ)``; with ``[0, ∞)`` it is
  ``0 ≤ y ⊥ λ ≥ 0``.

Bounds may be callables of time ``t`` (returning a float), for loads that
change during a simulation (the drill's load jump); :meth:`Law.at` evaluates them.
A system with parameters (``args=p``) calls them as ``bound(t, p)``, like its
other functions; numba-compiled bounds stay inside the compiled step loop.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Sequence, Union

import numpy as np

from .errors import ProblemError

Bound = Union[float, Callable[[float], float]]


@dataclass(frozen=True)
class LawArrays:
    """Normal form of a law with ``m`` components (see the module docstring)."""

    sign: np.ndarray  # (m,) of ±1.0
    lb: np.ndarray
    ub: np.ndarray
    static_lb: np.ndarray
    static_ub: np.ndarray

    @property
    def size(self) -> int:
        return self.sign.shape[0]

    def copy(self) -> "LawArrays":
        """The same normal form in new arrays (and :attr:`monotone` when it is known: the same values)."""
        out = LawArrays(*(np.array(getattr(self, f)) for f in ("sign", "lb", "ub", "static_lb", "static_ub")))
        if "monotone" in self.__dict__:
            out.__dict__["monotone"] = self.__dict__["monotone"]
        return out

    @cached_property
    def monotone(self) -> bool:
        """Whether no component has a static interval larger than its dynamic one."""
        return bool((self.static_lb == self.lb).all() and (self.static_ub == self.ub).all())


@functools.lru_cache(maxsize=256)
def _constant_arrays(law: "Law", m: int) -> LawArrays:
    """The normal form of a law without time-dependent bounds, built once per ``(law, m)``, read-only.

    Never handed out: :meth:`Law.arrays` returns copies.
    """
    out = law._arrays(m, 0.0, None)
    for name in ("sign", "lb", "ub", "static_lb", "static_ub"):
        getattr(out, name).flags.writeable = False
    out.monotone  # noqa: B018 - computed once here, carried by the copies handed out
    return out


def _bound(value: Bound, name: str) -> Bound:
    if callable(value):
        return value
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ProblemError(f"{name} must be a number, an array of numbers or a callable of t, got {value!r}") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ProblemError(f"{name} must be a number or a 1-D sequence of numbers (one per component), got {value!r}")
    if np.any(np.isnan(arr)):
        raise ProblemError(f"{name} must not be NaN")
    return float(arr) if arr.ndim == 0 else tuple(arr.tolist())


def _eval(value: Bound, t: float, args=None) -> np.ndarray:
    """A bound at ``t``: a callable is called as ``value(t)``, or ``value(t, args)`` when the system has ``args``."""
    if callable(value):
        value = value(t) if args is None else value(t, args)
    return np.atleast_1d(np.asarray(value, dtype=float))


def _size_of(*values: Bound) -> int | None:
    sizes = {len(v) for v in values if isinstance(v, tuple)}
    if len(sizes) > 1:
        raise ProblemError(f"per-component bounds must have equal lengths, got lengths {sorted(sizes)}")
    return sizes.pop() if sizes else None


class Law:
    """Base class of set-valued laws."""

    #: Number of components, or ``None`` for a scalar law that broadcasts.
    size: int | None = None

    @property
    def is_time_dependent(self) -> bool:
        return False

    @property
    def is_complementarity(self) -> bool:
        """Whether every component is ``0 ≤ y ⊥ λ ≥ 0`` at every time, by the law's kind (not by its values)."""
        return False

    def at(self, t: float, args=None) -> "Law":
        """The law with time-dependent bounds evaluated at ``t`` (callables get ``args`` when given)."""
        return self

    def bound_functions(self) -> tuple[tuple[str, Callable], ...]:
        """The law's callable bounds as ``(name, function)`` pairs (none for a law without time-dependent bounds)."""
        return ()

    def arrays(self, m: int, t: float = 0.0, args=None) -> LawArrays:
        """Normal form for ``m`` components at time ``t`` (callable bounds get ``args`` when given).

        A law without time-dependent bounds has one normal form per ``m``: it is validated and built
        once (that was a sixth of a short run's fixed cost) and each call returns a copy, the caller's
        to keep or change. (Not read-only views of one: numba types a read-only array apart, so every
        compiled loop they reached would be compiled a second time.)
        """
        if self.is_time_dependent:
            return self._arrays(m, t, args)
        try:
            return _constant_arrays(self, m).copy()
        except TypeError:  # an unhashable law (a user's subclass): built every time
            return self._arrays(m, t, args)

    def _arrays(self, m: int, t: float, args) -> LawArrays:
        """:meth:`arrays`, built (what a subclass defines)."""
        raise NotImplementedError

    def arrays_on(self, m: int, times: np.ndarray, args=None) -> LawArrays:
        """Normal form on a time grid: bounds as ``(len(times), m)`` arrays (sign stays ``(m,)``)."""
        rows = [self.arrays(m, float(t), args) for t in times]
        stack = lambda f: np.array([getattr(r, f) for r in rows], dtype=float)  # noqa: E731
        return LawArrays(rows[0].sign, stack("lb"), stack("ub"), stack("static_lb"), stack("static_ub"))

    def filippov(self) -> "Law":
        """Filippov's law: the convex hull of the one-sided limits at ``y = 0``."""
        return self

    def regularized(self, eps: float) -> Callable[[np.ndarray], np.ndarray]:
        """A single-valued Lipschitz ``φ_ε(y)`` tending to the law's graph off ``y = 0`` as ``ε → 0``."""
        raise NotImplementedError

    def _check_size(self, m: int) -> None:
        if self.size is not None and self.size != m:
            raise ProblemError(f"the law has {self.size} components but the system has m = {m} set-valued components")


def _check_eps(eps) -> float:
    try:
        eps = float(eps)
    except (TypeError, ValueError):
        raise ProblemError(f"eps must be a positive number, got {eps!r}") from None
    if not eps > 0 or not np.isfinite(eps):
        raise ProblemError(f"eps must be a positive finite number, got {eps!r}")
    return eps


@dataclass(frozen=True)
class Relay(Law):
    """Relay with bounds ``lb ≤ ub``: ``y ∈ N_[lb,ub](λ)``.

    ::

        λ = ub           if y > 0
        λ ∈ [lb, ub]     if y = 0
        λ = lb           if y < 0

    Unequal bounds give asymmetric laws such as the drill's locking friction.
    Bounds are scalars, per-component sequences, or callables of ``t``.
    """

    lb: Bound = -1.0
    ub: Bound = 1.0

    def __post_init__(self):
        object.__setattr__(self, "lb", _bound(self.lb, "lb"))
        object.__setattr__(self, "ub", _bound(self.ub, "ub"))
        if not self.is_time_dependent:
            lb, ub = _eval(self.lb, 0.0), _eval(self.ub, 0.0)
            if lb.shape != ub.shape and lb.size > 1 and ub.size > 1:
                raise ProblemError(f"lb and ub must have the same length, got {lb.size} and {ub.size}")
            if np.any(lb > ub):
                raise ProblemError(f"Relay needs lb <= ub, got lb = {self.lb}, ub = {self.ub}")

    @property
    def size(self) -> int | None:  # type: ignore[override]
        return _size_of(self.lb, self.ub)

    @property
    def is_time_dependent(self) -> bool:
        return callable(self.lb) or callable(self.ub)

    def bound_functions(self) -> tuple[tuple[str, Callable], ...]:
        return tuple((name, fn) for name, fn in (("lb", self.lb), ("ub", self.ub)) if callable(fn))

    def at(self, t: float, args=None) -> "Relay":
        if not self.is_time_dependent:
            return self
        return type(self)(*(self._scalar_or_tuple(_eval(b, t, args)) for b in (self.lb, self.ub)))

    @staticmethod
    def _scalar_or_tuple(arr: np.ndarray):
        return float(arr[0]) if arr.size == 1 else tuple(arr.tolist())

    def _arrays(self, m: int, t: float, args) -> LawArrays:
        self._check_size(m)
        lb = np.broadcast_to(_eval(self.lb, t, args), (m,)).astype(float)
        ub = np.broadcast_to(_eval(self.ub, t, args), (m,)).astype(float)
        if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
            raise ProblemError(f"Relay bounds at t = {t} are NaN: lb = {lb}, ub = {ub}")
        if np.any(lb > ub):
            raise ProblemError(f"Relay bounds at t = {t} violate lb <= ub: lb = {lb}, ub = {ub}")
        return LawArrays(-np.ones(m), lb, ub, lb.copy(), ub.copy())

    def arrays_on(self, m: int, times: np.ndarray, args=None) -> LawArrays:
        self._check_size(m)
        times = np.asarray(times, dtype=float)

        def table(bound):
            if callable(bound):
                calls = (bound(t) for t in times.tolist()) if args is None else (bound(t, args) for t in times.tolist())
                vals = np.asarray(list(calls), dtype=float)
                vals = vals.reshape(times.size, -1)
            else:
                vals = np.broadcast_to(np.asarray(bound, dtype=float), (m,))
            return np.ascontiguousarray(np.broadcast_to(vals, (times.size, m)), dtype=float)

        lb, ub = table(self.lb), table(self.ub)
        if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
            k = int(np.argmax(np.any(np.isnan(lb) | np.isnan(ub), axis=1)))
            raise ProblemError(f"Relay bounds at t = {times[k]} are NaN: lb = {lb[k]}, ub = {ub[k]}")
        if np.any(lb > ub):
            k = int(np.argmax(np.any(lb > ub, axis=1)))
            raise ProblemError(f"Relay bounds at t = {times[k]} violate lb <= ub: lb = {lb[k]}, ub = {ub[k]}")
        return LawArrays(-np.ones(m), lb, ub, lb.copy(), ub.copy())

    def regularized(self, eps: float) -> Callable[[np.ndarray], np.ndarray]:
        """``lb + (ub − lb)(1 + sat_ε(y))/2`` with ``sat_ε(y) = (|y/ε + 1| − |y/ε − 1|)/2``.

        For ``Sign`` this is ``sat_ε`` itself, the paper's Aizerman–Pyatnitskiy
        regularization. Bounds must be finite.
        """
        eps = _check_eps(eps)
        law = self

        def phi(y, t: float = 0.0, args=None):
            y = np.asarray(y, dtype=float)
            lb, ub = _eval(law.lb, t, args), _eval(law.ub, t, args)
            if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
                raise ProblemError("regularized() needs finite Relay bounds")
            return lb + (ub - lb) * (1.0 + sat(y / eps)) / 2.0

        return phi


def sat(u):
    """Saturation ``(|u + 1| − |u − 1|)/2 = clip(u, −1, 1)``."""
    return np.clip(u, -1.0, 1.0)


def Sign() -> Relay:
    """``Sign(y)``: ``+1`` for ``y > 0``, ``[−1, 1]`` at ``0``, ``−1`` for ``y < 0`` (Relay(−1, 1))."""
    return Relay(-1.0, 1.0)


@dataclass(frozen=True)
class Complementarity(Law):
    """Complementarity ``0 ≤ y ⊥ λ ≥ 0`` (unilateral contact, ideal diode)."""

    @property
    def is_complementarity(self) -> bool:
        return True

    def _arrays(self, m: int, t: float, args) -> LawArrays:
        zero, inf = np.zeros(m), np.full(m, np.inf)
        return LawArrays(np.ones(m), zero, inf, zero.copy(), inf.copy())

    def regularized(self, eps: float) -> Callable[[np.ndarray], np.ndarray]:
        """Penalty ``λ = max(0, −y)/ε``: tends to the complementarity law as ``ε → 0``."""
        eps = _check_eps(eps)
        return lambda y, t=0.0, args=None: np.maximum(0.0, -np.asarray(y, dtype=float)) / eps


@dataclass(frozen=True)
class Stiction(Law):
    """Dry friction whose static interval exceeds its dynamic values (Gelig–Leonov–Yakubovich).

    ::

        λ = ub_d              if y > 0
        λ ∈ [lb_s, ub_s]      if y = 0          (lb_s ≤ lb_d ≤ ub_d ≤ ub_s)
        λ = lb_d              if y < 0

    The graph is not monotone: a one-step problem may have several solutions
    (the engine chooses by its mode policy and records the ambiguity). Filippov
    and Aizerman–Pyatnitskiy see only ``y ≠ 0`` and so reduce it to
    ``Relay(lb_d, ub_d)``.

    The time-stepping enumerates every step's ``3^m`` index sets
    (:func:`~nonsmooth.backends.enumeration.enumerate_solutions`), so ``m ≤ 12``
    components: a larger one-step problem is refused with a ProblemError naming
    the cap, not left to run for seconds per step.
    """

    dynamic: tuple[float, float] = (-1.0, 1.0)
    static: tuple[float, float] = (-1.0, 1.0)

    def __post_init__(self):
        for name in ("dynamic", "static"):
            val = getattr(self, name)
            try:
                lo, hi = (float(v) for v in val)
            except (TypeError, ValueError):
                raise ProblemError(f"Stiction {name} must be a pair (lb, ub) of numbers, got {val!r}") from None
            object.__setattr__(self, name, (lo, hi))
        (lb_d, ub_d), (lb_s, ub_s) = self.dynamic, self.static
        if not (lb_s <= lb_d <= ub_d <= ub_s) or not np.all(np.isfinite([lb_d, ub_d, lb_s, ub_s])):
            raise ProblemError(
                f"Stiction needs finite lb_s <= lb_d <= ub_d <= ub_s, got dynamic={self.dynamic}, static={self.static}"
            )

    def _arrays(self, m: int, t: float, args) -> LawArrays:
        (lb_d, ub_d), (lb_s, ub_s) = self.dynamic, self.static
        f = lambda v: np.full(m, v)  # noqa: E731
        return LawArrays(-np.ones(m), f(lb_d), f(ub_d), f(lb_s), f(ub_s))

    def filippov(self) -> Relay:
        return Relay(*self.dynamic)

    def regularized(self, eps: float):
        return self.filippov().regularized(eps)


@dataclass(frozen=True)
class Stack(Law):
    """One law per component: ``Stack([Sign(), Complementarity()])``."""

    laws: tuple[Law, ...] = ()

    def __post_init__(self):
        laws = tuple(self.laws)
        if not laws or not all(isinstance(law, Law) for law in laws):
            raise ProblemError("Stack needs a non-empty sequence of laws")
        object.__setattr__(self, "laws", laws)

    @property
    def size(self) -> int:  # type: ignore[override]
        return sum(law.size or 1 for law in self.laws)

    @property
    def is_time_dependent(self) -> bool:
        return any(law.is_time_dependent for law in self.laws)

    @property
    def is_complementarity(self) -> bool:
        return all(law.is_complementarity for law in self.laws)

    def at(self, t: float, args=None) -> "Stack":
        return Stack(tuple(law.at(t, args) for law in self.laws)) if self.is_time_dependent else self

    def bound_functions(self) -> tuple[tuple[str, Callable], ...]:
        return tuple(pair for law in self.laws for pair in law.bound_functions())

    def _arrays(self, m: int, t: float, args) -> LawArrays:
        self._check_size(m)
        parts = [law.arrays(law.size or 1, t, args) for law in self.laws]
        fields = ("sign", "lb", "ub", "static_lb", "static_ub")
        return LawArrays(*(np.concatenate([getattr(p, f) for p in parts]) for f in fields))

    def filippov(self) -> "Stack":
        return Stack(tuple(law.filippov() for law in self.laws))

    def regularized(self, eps: float):
        phis = [law.regularized(eps) for law in self.laws]
        sizes = [law.size or 1 for law in self.laws]
        splits = np.cumsum(sizes)[:-1]

        def phi(y, t: float = 0.0, args=None):
            return np.concatenate([p(part, t, args) for p, part in zip(phis, np.split(np.asarray(y, float), splits))])

        return phi


def as_law(law: Law | Sequence[Law]) -> Law:
    """Accept a law or a sequence of laws (stacked)."""
    if isinstance(law, Law):
        return law
    if isinstance(law, (list, tuple)):
        return Stack(tuple(law))
    raise ProblemError(f"law must be a Law (Relay, Sign(), Complementarity(), Stiction, Stack) or a list of them, "
                       f"got {law!r}")
