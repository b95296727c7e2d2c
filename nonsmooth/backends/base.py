"""The contract every one-step backend fulfils.

A backend is one module holding one subclass of :class:`Backend`. The subclass
declares what it accepts (:class:`Capabilities`), its typed options (a frozen
dataclass ``Options``) and implements two private methods:

``_prepare(problem) -> state``
    Work that depends only on ``M, lb, ub`` (factorizations, solver setup). Called
    once per :meth:`Backend.prepare`; the default keeps nothing.
``_solve(state, problem, z0) -> RawSolution``
    Solve for the current ``q`` (``problem.q``), optionally warm-started from
    ``z0``. Returns the backend's own point and its own verdict.

Everything else is done here, once for all backends: option checking, capability
checks, timing, wrapping foreign exceptions, recomputing ``w`` and the natural
residual, and the final status (a backend that claims success with a large
residual is reported ``inaccurate``; a failing backend is never trusted).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import BackendNotAvailable, BackendRejected, ProblemError
from ..onestep import DEFAULT_TOL, BoxVI, OneStepResult, Status


@dataclass(frozen=True)
class Capabilities:
    """What a backend accepts.

    Attributes
    ----------
    lcp : accepts ``lb = 0, ub = ∞``.
    box : accepts general (finite or infinite) bounds.
    symmetric_psd_only : only symmetric positive semidefinite ``M`` (QP solvers).
    monotone_only : only ``M + Mᵀ ⪰ 0`` (splitting methods, AVI solvers).
    max_size : largest ``m`` accepted (``None``: no limit).
    min_size : smallest ``m`` accepted.
    all_solutions : returns every solution in ``OneStepResult.solutions``.
    """

    lcp: bool = True
    box: bool = True
    symmetric_psd_only: bool = False
    monotone_only: bool = False
    max_size: int | None = None
    min_size: int = 1
    all_solutions: bool = False

    def describe(self) -> str:
        kinds = [k for k, ok in (("lcp", self.lcp), ("box", self.box)) if ok]
        text = "+".join(kinds)
        if self.symmetric_psd_only:
            text += ", symmetric PSD only"
        elif self.monotone_only:
            text += ", monotone only"
        else:
            text += ", non-monotone"
        if self.max_size is not None or self.min_size > 1:
            text += f", m in [{self.min_size}, {self.max_size if self.max_size is not None else '∞'}]"
        if self.all_solutions:
            text += ", all solutions"
        return text


@dataclass(frozen=True)
class NoOptions:
    """A backend without options."""


@dataclass
class RawSolution:
    """What ``_solve`` returns: the backend's point and verdict, before verification.

    ``status`` is the backend's claim: ``Status.SOLVED`` (it believes ``z``
    solves the problem), or a failure status. ``z`` may be ``None`` on failure.
    """

    z: np.ndarray | None
    status: Status = Status.SOLVED
    iterations: int = 0
    message: str = ""
    solutions: tuple = ()
    extras: dict[str, Any] = field(default_factory=dict)


class Backend:
    """Base class of one-step backends (see the module docstring for the contract)."""

    #: Registry name, e.g. ``"lemke"``.
    name: ClassVar[str] = ""
    #: One-line description for ``nonsmooth backends``.
    summary: ClassVar[str] = ""
    #: Importable modules this backend needs (checked without importing them).
    requires: ClassVar[tuple[str, ...]] = ()
    #: What to tell a user who lacks ``requires``.
    install_hint: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = Capabilities()
    Options: ClassVar[type] = NoOptions

    def __init__(self, **options: Any) -> None:
        self.ensure_available()
        self.options = self._make_options(options)

    # -- public bookkeeping ---------------------------------------------------------

    @classmethod
    def is_available(cls) -> bool:
        """Whether every module in ``requires`` can be imported (nothing is imported)."""
        return all(importlib.util.find_spec(mod) is not None for mod in cls.requires)

    @classmethod
    def ensure_available(cls) -> None:
        if not cls.is_available():
            missing = [m for m in cls.requires if importlib.util.find_spec(m) is None]
            hint = cls.install_hint or f"pip install {' '.join(missing)}"
            raise BackendNotAvailable(
                f"backend {cls.name!r} needs {', '.join(repr(m) for m in missing)}, which is not installed; "
                f"install it with: {hint}"
            )

    @classmethod
    def _make_options(cls, options: dict[str, Any]):
        names = [f.name for f in dataclasses.fields(cls.Options)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            valid = ", ".join(names) if names else "none"
            raise ProblemError(f"backend {cls.name!r} has no option {', '.join(map(repr, unknown))}; "
                               f"valid options: {valid}")
        try:
            return cls.Options(**options)
        except (TypeError, ValueError) as exc:
            raise ProblemError(f"invalid options for backend {cls.name!r}: {exc}") from None

    def rejection(self, problem: BoxVI) -> str | None:
        """Why this backend cannot take ``problem`` (``None`` if it can)."""
        cap = self.capabilities
        m = problem.size
        if m < cap.min_size or (cap.max_size is not None and m > cap.max_size):
            return f"size m = {m} outside [{cap.min_size}, {cap.max_size if cap.max_size is not None else '∞'}]"
        if problem.is_lcp and not cap.lcp:
            return "it does not solve LCPs"
        if not problem.is_lcp and not cap.box:
            return "it does not solve box VIs with general bounds"
        if cap.symmetric_psd_only and not (problem.is_symmetric and problem.is_psd):
            return "it only solves symmetric positive semidefinite problems (convex QPs)"
        if cap.monotone_only and not problem.is_psd:
            return "it only solves monotone problems (M + Mᵀ positive semidefinite)"
        return None

    def check(self, problem: BoxVI) -> None:
        """Raise :class:`BackendRejected` naming alternatives if ``problem`` is not accepted."""
        reason = self.rejection(problem)
        if reason is None:
            return
        from . import backends_accepting

        others = [n for n in backends_accepting(problem) if n != self.name]
        raise BackendRejected(
            f"backend {self.name!r} cannot solve this problem: {reason}. "
            f"Backends that can: {', '.join(others) if others else 'none installed'}"
        )

    def prepare(self, M, lb, ub, *, tol: float = DEFAULT_TOL, warm_start: bool = True) -> "Prepared":
        """Set up for repeated solves with fixed ``M, lb, ub`` and changing ``q``."""
        problem = BoxVI.from_arrays(M, np.zeros(np.shape(M)[0] if np.ndim(M) == 2 else 1), lb, ub)
        return Prepared(self, problem, tol=tol, warm_start=warm_start)

    def solve(self, problem: BoxVI, *, tol: float = DEFAULT_TOL, z0=None) -> OneStepResult:
        """Solve one problem (prepare and solve once)."""
        prepared = Prepared(self, problem, tol=tol, warm_start=False)
        return prepared.solve(problem.q, z0=z0)

    # -- the contract ----------------------------------------------------------------

    def _prepare(self, problem: BoxVI) -> Any:
        """Setup depending on ``M, lb, ub`` only. Default: nothing."""
        return None

    def _solve(self, state: Any, problem: BoxVI, z0: np.ndarray | None) -> RawSolution:  # pragma: no cover
        raise NotImplementedError


class Prepared:
    """A backend set up for fixed ``M, lb, ub``; :meth:`solve` takes a new ``q``.

    With ``warm_start`` the previous solution is passed to the backend as a
    starting point (backends that cannot use it ignore it).
    """

    def __init__(self, backend: Backend, problem: BoxVI, *, tol: float, warm_start: bool) -> None:
        backend.check(problem)
        self.backend = backend
        c = np.ascontiguousarray
        self.problem = problem = BoxVI(c(problem.M, dtype=float), c(problem.q, dtype=float), c(problem.lb, dtype=float),
                                       c(problem.ub, dtype=float))
        self.tol = float(tol)
        self.warm_start = warm_start
        self._last_z: np.ndarray | None = None
        #: Merged into every result's ``extras`` (e.g. why ``auto`` picked this backend).
        self.notes: dict[str, Any] = {}
        t0 = time.perf_counter()
        try:
            self.state = backend._prepare(problem)
        except Exception as exc:  # a foreign setup error: report it with the backend's name
            raise BackendRejected(f"backend {backend.name!r} failed to set up the problem: {exc}") from exc
        self.setup_time = time.perf_counter() - t0

    @property
    def name(self) -> str:
        return self.backend.name

    def solve(self, q, z0=None) -> OneStepResult:
        """Solve for ``q``; the result's status and residual are computed here."""
        p = self.problem
        q = np.ascontiguousarray(q, dtype=float)
        if q.shape != p.q.shape:
            raise ProblemError(f"q must have length {p.size}, got shape {q.shape}")
        problem = p.with_q(q)
        if z0 is None and self.warm_start:
            z0 = self._last_z
        t0 = time.perf_counter()
        try:
            raw = self.backend._solve(self.state, problem, z0)
        except Exception as exc:  # never let a backend's own exception type escape
            raw = RawSolution(None, Status.FAILED, message=f"{type(exc).__name__}: {exc}")
        elapsed = time.perf_counter() - t0
        return self._verify(raw, problem, elapsed)

    def _verify(self, raw: RawSolution, problem: BoxVI, elapsed: float) -> OneStepResult:
        m = problem.q.shape[0]
        z = raw.z
        if z is not None:
            if not (type(z) is np.ndarray and z.dtype == np.float64 and z.ndim == 1 and z.flags.c_contiguous):
                z = np.ascontiguousarray(z, dtype=float).reshape(-1)
            if z.shape[0] != m:
                z, raw.status, raw.message = (None, Status.FAILED,
                                              raw.message or f"backend returned {z.shape[0]} values for m = {m}")
        if z is None:
            z, w, residual = np.full(m, np.nan), np.full(m, np.nan), float("inf")
        else:
            w = np.empty(m)
            residual = _residual(problem.M, problem.q, problem.lb, problem.ub, z, w)
            if residual == float("inf"):
                raw.status, raw.message = Status.FAILED, raw.message or "backend returned a non-finite point"
        if residual <= self.tol:
            status = Status.SOLVED  # verified, whatever the backend claimed
            self._last_z = z
        elif raw.status is Status.SOLVED:
            status = Status.INACCURATE
        else:
            status = raw.status
        solutions = raw.solutions if raw.solutions else ((z,) if status is Status.SOLVED else ())
        return OneStepResult._build(
            z=z, w=w, status=status, residual=residual, iterations=int(raw.iterations),
            backend=self.backend.name, solve_time=elapsed, message=raw.message,
            solutions=tuple(solutions), extras={**self.notes, **raw.extras} if self.notes else raw.extras,
        )


def _residual(M, q, lb, ub, z, w) -> float:
    """:func:`~nonsmooth.onestep.natural_residual` of ``z``, filling ``w = Mz + q`` (one compiled pass)."""
    from ._verify import verify

    return float(verify(M, q, lb, ub, z, w))
