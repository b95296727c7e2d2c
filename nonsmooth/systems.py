"""Lur'e-type differential inclusions.

::

    x' = f(t, x) + G(t, x) λ,     y = g(t, x) + D λ,     λ ∈ Φ(y)

:class:`LinearSystem` is the case ``f = Ax + a(t)``, ``G = B``, ``g = Cx + e(t)``
(the fast path of the engine: ``W`` stays constant even with time-dependent
inputs); :class:`NonlinearSystem` takes callables, with optional Jacobians
(central finite differences otherwise).

**Parameters as data** (scipy's ``solve_ivp(args=)``, diffrax's ``args``): with
``args=p`` every callable of the system — ``f``, ``g``, ``G``, the Jacobians,
``a``, ``e`` and time-dependent law bounds — is called with ``p`` last,
``f(t, x, p)``, ``lb(t, p)``; without ``args``, ``f(t, x)``. The same compiled
functions then serve every parameter value (:meth:`with_args`).

Every system offers the same evaluation interface to the methods:
``f_at(t, x)``, ``G_at``, ``g_at``, ``jac_f_at``, ``jac_g_at``, ``jac_G_at``,
``D_matrix(m)`` and ``law_arrays(m, t)``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ._validate import as_matrix, as_vector
from .errors import ProblemError
from .laws import Law, LawArrays, as_law


def as_args(args) -> np.ndarray | None:
    """``args`` as a 1-D float parameter vector (``None`` stays ``None``)."""
    if args is None:
        return None
    return as_vector(np.atleast_1d(np.asarray(args, dtype=float)) if np.ndim(args) == 0 else args, "args")


def _floats(value, name: str) -> np.ndarray:
    """``value`` as a float array (any shape), or ProblemError naming ``name`` (ragged lists, text, ...)."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{name} must be a real matrix, got {type(value).__name__}: {exc}") from None


def call(fn: Callable, t, x, args):
    """``fn(t, x, args)``, or ``fn(t, x)`` when ``args`` is None."""
    return fn(t, x) if args is None else fn(t, x, args)


def _input(value, size: int, name: str):
    """A constant input vector, or a callable of ``t`` (``(t, p)`` with args) kept as is."""
    if value is None:
        return np.zeros(size)
    if callable(value):
        return value
    return as_vector(value, name, size=size)


def is_numba_function(fn) -> bool:
    """Whether ``fn`` is a numba function (a ``CPUDispatcher``), without importing numba for other callables."""
    if type(fn).__module__.split(".")[0] != "numba":
        return False
    from numba.core.registry import CPUDispatcher

    return isinstance(fn, CPUDispatcher)


def call_signature(with_x: bool, args) -> str:
    """How a system's callable is called: ``"(t, x, p)"``, ``"(t, x)"``, ``"(t, p)"`` or ``"(t)"``."""
    return "(" + ", ".join(["t"] + ["x"] * with_x + ["p"] * (args is not None)) + ")"


def check_indices(fn, name: str, t, x=None, args=None) -> None:
    """For a numba function: its Python source run once as ``fn(t[, x][, p])``; an ``IndexError`` is refused.

    Compiled code does not check indices: a model that reads ``p[k]`` past the end of ``args`` (or ``x[i]``
    past the states) reads whatever memory follows and returns numbers — a silent wrong answer. Its Python
    source (``fn.py_func``) raises where it reads outside, so the mistake is named (``name`` and the call's
    signature, the arguments' lengths, ``t``) before any step. Only the function's own indexing is checked
    (numba functions it calls run compiled), and a source that does not run as Python (numba-only
    constructs) is left to the compiled call, which has succeeded already.
    """
    if not is_numba_function(fn):
        return
    named = ([("x", x)] if x is not None else []) + ([("p", args)] if args is not None else [])
    try:
        fn.py_func(t, *(value for _, value in named))
    except IndexError as exc:
        sizes = ", ".join(f"{label} of length {np.size(value)}" for label, value in named)
        hint = "; is args the parameter vector it expects?" if args is not None else ""
        raise ProblemError(f"{name}{call_signature(x is not None, args)} reads outside its arguments at "
                           f"t = {float(t):.6g} ({sizes}): IndexError: {exc}. Compiled code does not check "
                           f"indices and would read other memory{hint}") from None
    except Exception:  # numba-only constructs need not run as Python; the compiled call has run
        return


#: Systems whose numba functions passed :func:`check_indices`, with the numbers of states checked.
_READS_CHECKED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _check_reads(system, n: int, calls) -> None:
    """:func:`check_indices` at ``t = 0`` for each ``(name, fn, x)`` of ``calls()``, once per system and ``n``."""
    done = _READS_CHECKED.get(system)
    if done is not None and n in done:
        return
    for name, fn, x in calls():
        check_indices(fn, name, 0.0, x, system.args)
    _READS_CHECKED.setdefault(system, set()).add(n)


@dataclass(frozen=True, eq=False)
class LinearSystem:
    """``x' = A x + a(t) + B λ``,  ``y = C x + e(t) + D λ``,  ``λ ∈ law(y)``.

    Parameters
    ----------
    A : (n, n), B : (n, m), C : (m, n)
    law : Law or list of Law
    D : (m, m), optional (zero)
    a : (n,) or callable ``a(t) -> (n,)``, optional (zero)
        A source or load; time-dependent inputs keep the constant one-step matrix ``W``.
    e : (m,) or callable ``e(t) -> (m,)``, optional (zero)
    args : (k,) array_like, optional
        Parameters passed last to the callables ``a``, ``e`` and the law's bounds.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    law: Law
    D: np.ndarray | None = None
    a: Any = None
    e: Any = None
    args: Any = None

    def __post_init__(self):
        A = as_matrix(self.A, "A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise ProblemError(f"A must be square, got shape {A.shape}")
        B = _floats(self.B, "B")
        if B.ndim == 1:
            B = B.reshape(n, 1) if B.size == n else B
        B = as_matrix(B, "B", shape=(n, None))
        m = B.shape[1]
        C = _floats(self.C, "C")
        if C.ndim == 1:
            C = C.reshape(1, -1) if m == 1 else C
        C = as_matrix(C, "C", shape=(m, n))
        D = np.zeros((m, m)) if self.D is None else as_matrix(np.atleast_2d(_floats(self.D, "D")), "D", shape=(m, m))
        a = _input(self.a, n, "a")
        e = _input(self.e, m, "e")
        law = as_law(self.law)
        law._check_size(m)
        for name, val in (("A", A), ("B", B), ("C", C), ("D", D), ("a", a), ("e", e), ("law", law),
                          ("args", as_args(self.args))):
            object.__setattr__(self, name, val)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    is_linear = True

    @property
    def has_timed_inputs(self) -> bool:
        """Whether ``a`` or ``e`` is a function of time."""
        return callable(self.a) or callable(self.e)

    def input_a(self, t) -> np.ndarray:
        """``a(t)``."""
        return self._input(self.a, t, "a", self.n)

    def input_e(self, t) -> np.ndarray:
        """``e(t)``."""
        return self._input(self.e, t, "e", self.m)

    def input_table(self, name: str, times: np.ndarray) -> np.ndarray:
        """``a`` or ``e`` (``name``) at each of ``times``: a ``(len(times), size)`` array, checked once.

        A callable input is called once per time (with ``args`` when the system has them) and the rows
        are stacked; a faulty row is then named as :meth:`input_a` / :meth:`input_e` name it.
        """
        value, size = (self.a, self.n) if name == "a" else (self.e, self.m)
        if not callable(value):
            return np.tile(value, (times.size, 1))
        if is_numba_function(value):  # evaluated in compiled code: a Python call per time costs ≈ 1 µs
            from numba.core.errors import TypingError

            from .methods.compiled import input_tabulator

            rows = np.empty((times.size, size))
            times = np.ascontiguousarray(times, dtype=float)
            p = np.empty(0) if self.args is None else self.args
            try:
                bad = input_tabulator(value, self.args is not None)(times, p, rows)
            except TypingError as exc:
                sig = call_signature(False, self.args)
                detail = " ".join(line.strip() for line in str(exc).splitlines()[1:4] if line.strip())
                raise ProblemError(f"the numba function {name}{sig} must take {sig} and return a number, an array "
                                   f"or a tuple of numbers; compiling its table failed: {detail}") from None
            if bad < 0:
                return rows
            self._input(value, float(times[bad]), name, size)  # raises, naming the time
        ts = times.tolist()
        try:
            rows = np.array([value(t) for t in ts] if self.args is None else [value(t, self.args) for t in ts],
                            dtype=float)
        except (TypeError, ValueError):  # rows of different shapes, or not numbers: named below
            rows = None
        if rows is not None and rows.size == times.size * size and rows.shape[:1] == (times.size,):
            return rows.reshape(times.size, size)
        # rows of mixed shapes ((m,) at one t, (1, m) at another) or a faulty one: row by row, as input_e
        # reads them; the first faulty row raises, naming its time
        return np.array([self._input(value, t, name, size) for t in ts]).reshape(times.size, size)

    def _input(self, value, t, name, size):
        if not callable(value):
            return value
        got = value(t) if self.args is None else value(t, self.args)
        try:
            out = np.asarray(got, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ProblemError(f"{name}(t) must return numbers, got {got!r} at t = {t}") from None
        if out.shape != (size,):
            raise ProblemError(f"{name}(t) must return shape ({size},), got {out.shape} at t = {t}")
        return out

    # The evaluation interface shared with NonlinearSystem and FilippovSystem (used by every method).
    def dimensions(self, x0: np.ndarray) -> tuple[int, int]:
        """(n, m), checking that ``x0`` has length n."""
        if x0.shape != (self.n,):
            raise ProblemError(f"x0 must have length n = {self.n}, got shape {x0.shape}")
        if self.law.is_time_dependent or self.has_timed_inputs:  # numba functions among them read in bounds
            _check_reads(self, self.n, self._numba_calls)
        return self.n, self.m

    def _numba_calls(self) -> list:
        """``(name, fn, None)`` of the law's callable bounds and the callable inputs (:func:`_check_reads`)."""
        inputs = [(name, fn) for name, fn in (("a", self.a), ("e", self.e)) if callable(fn)]
        return [(name, fn, None) for name, fn in self.law.bound_functions() + tuple(inputs)]

    def f_at(self, t, x):
        return self.A @ x + self.input_a(t)

    def G_at(self, t, x):
        return self.B

    def g_at(self, t, x):
        return self.C @ x + self.input_e(t)

    def law_arrays(self, m: int, t: float = 0.0) -> LawArrays:
        """The law's normal form at ``t`` (callable bounds get ``args``)."""
        return self.law.arrays(m, t, self.args)

    def D_matrix(self, m: int) -> np.ndarray:
        return self.D

    def jac_f_at(self, t, x):
        return self.A

    def jac_g_at(self, t, x):
        return self.C

    def jac_G_at(self, t, x, lam):
        """``∂(G(t,x)λ)/∂x`` (zero for constant ``B``)."""
        return np.zeros((self.n, self.n))

    def with_law(self, law: Law) -> "LinearSystem":
        return replace(self, law=law)

    def with_args(self, args) -> "LinearSystem":
        """The same system with other parameters (nothing is recompiled)."""
        return replace(self, args=args)


def fd_jacobian(fun: Callable, t: float, x: np.ndarray, *args) -> np.ndarray:
    """Central finite-difference Jacobian ``∂fun(t, x, *args)/∂x``, step ``6e-6·max(1, |x_j|)``.

    Written so that numba can compile it too (the compiled nonlinear loop uses it).
    """
    f0 = np.asarray(fun(t, x, *args))
    out = np.empty((f0.shape[0], x.shape[0]))
    for j in range(x.shape[0]):
        step = 6e-6 * max(1.0, abs(x[j]))
        xp = x.copy()
        xm = x.copy()
        xp[j] += step
        xm[j] -= step
        out[:, j] = (np.asarray(fun(t, xp, *args)) - np.asarray(fun(t, xm, *args))) / (2.0 * step)
    return out


def _fd_jacobian(fun: Callable, t: float, x: np.ndarray) -> np.ndarray:
    return fd_jacobian(lambda tt, xx: np.atleast_1d(np.asarray(fun(tt, xx), dtype=float)), t,
                       np.asarray(x, dtype=float))


@dataclass(frozen=True, eq=False)
class NonlinearSystem:
    """``x' = f(t, x) + G(t, x) λ``,  ``y = g(t, x) + D λ``,  ``λ ∈ law(y)``.

    Parameters
    ----------
    f : callable ``f(t, x) -> (n,)`` (``f(t, x, p)`` with ``args``)
    G : callable ``G(t, x) -> (n, m)`` or a constant (n, m) array
    g : callable ``g(t, x) -> (m,)``
    law : Law or list of Law
    D : (m, m) array, optional
    jac_f, jac_g : callables ``(t, x) -> (n, n)``, ``(m, n)``, optional
        Finite differences when omitted.
    name : str, optional
    args : (k,) array_like, optional
        Parameters ``p`` passed last to every callable (``f(t, x, p)``, ``lb(t, p)``).

    Notes
    -----
    When ``f``, ``g`` (and the given Jacobians and ``G``) are numba functions
    (``@numba.njit`` at module level, as in the registered problems), the
    time-stepping runs them inside its compiled loop, compiled once per machine;
    plain Python functions run the numpy loop.
    """

    f: Callable
    G: Callable | np.ndarray
    g: Callable
    law: Law
    D: np.ndarray | None = None
    jac_f: Callable | None = None
    jac_g: Callable | None = None
    name: str = ""
    args: Any = None
    _G_const: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        for nm in ("f", "g"):
            if not callable(getattr(self, nm)):
                raise ProblemError(f"{nm} must be a callable (t, x) -> array")
        for nm in ("jac_f", "jac_g"):
            if getattr(self, nm) is not None and not callable(getattr(self, nm)):
                raise ProblemError(f"{nm} must be a callable (t, x) -> array, or None")
        object.__setattr__(self, "args", as_args(self.args))
        if not callable(self.G):
            object.__setattr__(self, "_G_const", as_matrix(np.atleast_2d(_floats(self.G, "G")), "G"))
        object.__setattr__(self, "law", as_law(self.law))
        if self.D is not None:
            object.__setattr__(self, "D", as_matrix(np.atleast_2d(_floats(self.D, "D")), "D"))

    is_linear = False

    def dimensions(self, x0: np.ndarray) -> tuple[int, int]:
        """(n, m), checking that f, G, g return consistent shapes at ``x0``."""
        n = x0.size
        fx = np.asarray(self._call("f", self.f, 0.0, x0), dtype=float)
        if fx.shape != (n,):
            raise ProblemError(f"f{call_signature(True, self.args)} must return shape ({n},) for x of length {n}, "
                               f"got {fx.shape}")
        gx = np.atleast_1d(np.asarray(self._call("g", self.g, 0.0, x0), dtype=float))
        m = gx.size
        Gx = self.G_at(0.0, x0)
        if Gx.shape != (n, m):
            raise ProblemError(f"G(t, x) must have shape ({n}, {m}) (n states, m = len(g(t, x))), got {Gx.shape}")
        if self.D is not None and self.D.shape != (m, m):
            raise ProblemError(f"D must have shape ({m}, {m}), got {self.D.shape}")
        self.law._check_size(m)
        _check_reads(self, n, lambda: self._numba_calls(x0))  # numba functions read in bounds
        return n, m

    def _numba_calls(self, x0) -> list:
        """``(name, fn, x)`` of the model's callables (at ``x0``) and the law's callable bounds (``_check_reads``)."""
        model = [(name, fn, x0) for name, fn in
                 (("f", self.f), ("g", self.g), ("G", self.G), ("jac_f", self.jac_f), ("jac_g", self.jac_g))
                 if callable(fn)]
        return model + [(name, fn, None) for name, fn in self.law.bound_functions()]

    def _call(self, name: str, fn: Callable, t, x):
        """``fn(t, x[, p])``; an exception inside it names the function and the time."""
        try:
            return call(fn, t, x, self.args)
        except ProblemError:
            raise
        except Exception as exc:
            raise ProblemError(f"{name}{call_signature(True, self.args)} raised {type(exc).__name__} at "
                               f"t = {float(t):.6g}: {exc}") from exc

    def f_at(self, t, x) -> np.ndarray:
        return np.asarray(self._call("f", self.f, t, x), dtype=float)

    def g_at(self, t, x) -> np.ndarray:
        return np.atleast_1d(np.asarray(self._call("g", self.g, t, x), dtype=float))

    def G_at(self, t, x) -> np.ndarray:
        if self._G_const is not None:
            return self._G_const
        Gx = np.asarray(self._call("G", self.G, t, x), dtype=float)
        return Gx.reshape(Gx.shape[0], -1) if Gx.ndim == 1 else Gx

    def D_matrix(self, m: int) -> np.ndarray:
        return np.zeros((m, m)) if self.D is None else self.D

    def law_arrays(self, m: int, t: float = 0.0) -> LawArrays:
        """The law's normal form at ``t`` (callable bounds get ``args``)."""
        return self.law.arrays(m, t, self.args)

    def jac_f_at(self, t, x) -> np.ndarray:
        if self.jac_f is not None:
            return np.asarray(self._call("jac_f", self.jac_f, t, x), float)
        return _fd_jacobian(self.f_at, t, x)

    def jac_g_at(self, t, x) -> np.ndarray:
        if self.jac_g is not None:
            return np.atleast_2d(np.asarray(self._call("jac_g", self.jac_g, t, x), float))
        return _fd_jacobian(self.g_at, t, x)

    def jac_G_at(self, t, x, lam) -> np.ndarray:
        """``∂(G(t,x)λ)/∂x`` by finite differences (zero for a constant ``G``)."""
        if self._G_const is not None:
            return np.zeros((x.size, x.size))
        return _fd_jacobian(lambda tt, xx: self.G_at(tt, xx) @ lam, t, x)

    def with_law(self, law: Law) -> "NonlinearSystem":
        return replace(self, G=self.G if self._G_const is None else self._G_const, law=law)

    def with_args(self, args) -> "NonlinearSystem":
        """The same system with other parameters (nothing is recompiled)."""
        return replace(self, G=self.G if self._G_const is None else self._G_const, args=args)
