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

**Uniqueness and the mode policy** (:func:`~nonsmooth.onestep.uniqueness_check`,
decided once per prepared ``M`` and bounds): a P-matrix problem has one solution
and the backend's answer is it (``unique=True``). Any other problem small enough is
enumerated at every solve (:func:`~nonsmooth.backends.enumeration.enumerate_solutions`):
every solution goes to ``solutions`` in canonical order, ``z`` is the mode policy's
pick (:func:`nonsmooth.methods.kernels.select`, against the previous solve of the
same prepared problem, or the warm start), ``unique`` says whether there were
several — the same for every backend. A backend whose capabilities exclude such a
problem is not called: the enumeration alone decides (the result's ``backend`` is
``"enum"``). Larger non-P problems are undecided (``unique=None``).

**Time limit.** Every backend takes ``time_limit=`` (seconds per solve; ``None``: no
limit). Backends that iterate in Python stop at it (``Status.TIME_LIMIT``); native
solvers with their own limit get it passed (osqp, daqp); native solvers that cannot
stop themselves (``isolate = True``: qpsolvers, proxsuite) run in a worker process
that is killed at the limit (:mod:`nonsmooth.backends._isolated`).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._validate import positive
from ..errors import BackendNotAvailable, BackendRejected, ProblemError
from ..onestep import DEFAULT_TOL, BoxVI, OneStepResult, Status, canonical_order, uniqueness_check

#: Branch tolerance of the uniqueness enumeration (:func:`~nonsmooth.backends.enumeration.enumerate_solutions`).
ENUMERATION_TOL = 1e-10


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
    #: Native code that can neither stop at a time limit nor be interrupted: with ``time_limit``
    #: set, ``_prepare``/``_solve`` run in a worker process killed at the limit.
    isolate: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        self.ensure_available()
        native = "time_limit" in {f.name for f in dataclasses.fields(self.Options)}
        limit = options.get("time_limit") if native else options.pop("time_limit", None)
        self.options = self._make_options(options)
        if native:  # the solver's own option (0: none), validated by its Options
            limit = float(getattr(self.options, "time_limit") or 0.0) or None
        elif limit is not None:
            limit = positive(limit, "time_limit")
        #: Seconds allowed per solve (``None``: no limit).
        self.time_limit: float | None = limit
        self._deadline: float | None = None

    def time_is_up(self) -> bool:
        """Whether the current solve passed its ``time_limit`` (for backends that iterate in Python)."""
        return self._deadline is not None and time.perf_counter() > self._deadline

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
    starting point (backends that cannot use it ignore it). ``uniqueness`` is how
    uniqueness is decided for this ``M`` and these bounds (see the module docstring).
    """

    def __init__(self, backend: Backend, problem: BoxVI, *, tol: float, warm_start: bool) -> None:
        c = np.ascontiguousarray
        problem = BoxVI(c(problem.M, dtype=float), c(problem.q, dtype=float), c(problem.lb, dtype=float),
                        c(problem.ub, dtype=float))
        #: ``"p_matrix"``, ``"enumerate"`` or ``"undecided"`` (:func:`~nonsmooth.onestep.uniqueness_check`).
        self.uniqueness = uniqueness_check(problem)
        #: The backend cannot take this problem but the enumeration decides it alone.
        rejected = backend.rejection(problem) is not None
        self.by_enumeration = rejected and self.uniqueness == "enumerate"
        if rejected and not self.by_enumeration:
            backend.check(problem)  # raises, naming the backends that can
        self.backend = backend
        self.problem = problem
        self.tol = positive(tol, "tol")
        self.warm_start = warm_start
        self._last_z: np.ndarray | None = None
        self._last_mode: np.ndarray | None = None
        self._remote = None
        #: Merged into every result's ``extras`` (e.g. why ``auto`` picked this backend).
        self.notes: dict[str, Any] = {}
        if self.uniqueness != "p_matrix":
            self.notes["uniqueness"] = self.uniqueness
        t0 = time.perf_counter()
        try:
            if self.by_enumeration:
                self.state = None
            elif backend.isolate and backend.time_limit is not None and _isolation_supported():
                from ._isolated import RemotePrepared

                self.state = None
                self._remote = RemotePrepared(backend, problem, backend.time_limit)
            else:
                self.state = backend._prepare(problem)
        except Exception as exc:  # a foreign setup error (or a set-up past the time limit): with the backend's name
            what = ("did not set up the problem within time_limit = "
                    f"{backend.time_limit:g} s" if type(exc).__name__ == "TimeLimitReached" else
                    f"failed to set up the problem: {exc}")
            raise BackendRejected(f"backend {backend.name!r} {what}") from exc
        self.setup_time = time.perf_counter() - t0
        self._plain = self.uniqueness != "enumerate" and self._remote is None and backend.time_limit is None

    @property
    def name(self) -> str:
        return "enum" if self.by_enumeration else self.backend.name

    def solve(self, q, z0=None) -> OneStepResult:
        """Solve for ``q``; the result's status and residual are computed here."""
        p = self.problem
        q = np.ascontiguousarray(q, dtype=float)
        if q.shape != p.q.shape:
            raise ProblemError(f"q must have length {p.size}, got shape {q.shape}")
        problem = p.with_q(q)
        given_z0 = z0
        if z0 is None and self.warm_start:
            z0 = self._last_z
        t0 = time.perf_counter()
        if self._plain:  # the common case, kept lean: a P-matrix problem, in-process, no time limit
            try:
                raw = self.backend._solve(self.state, problem, z0)
            except Exception as exc:  # never let a backend's own exception type escape
                raw = RawSolution(None, Status.FAILED, message=f"{type(exc).__name__}: {exc}")
            return self._verify(raw, problem, time.perf_counter() - t0)
        raw = None if self.by_enumeration else self._call(problem, z0, t0)
        if self.uniqueness == "enumerate":
            return self._decide(raw, problem, given_z0, t0)
        return self._verify(raw, problem, time.perf_counter() - t0)

    def _call(self, problem: BoxVI, z0, t0: float) -> RawSolution:
        """The backend's own answer (never an exception), within its time limit."""
        backend = self.backend
        limit = backend.time_limit
        try:
            if self._remote is not None:
                z, status, iterations, message, solutions, extras = self._remote.solve(problem.q, z0)
                return RawSolution(z, status, iterations, message, solutions, extras)
            backend._deadline = None if limit is None else t0 + limit
            raw = backend._solve(self.state, problem, z0)
        except Exception as exc:  # never let a backend's own exception type escape
            if type(exc).__name__ == "TimeLimitReached":
                return RawSolution(None, Status.TIME_LIMIT, message=f"no answer within time_limit = {limit:g} s "
                                                                    f"(the solver's worker process was stopped)")
            return RawSolution(None, Status.FAILED, message=f"{type(exc).__name__}: {exc}")
        finally:
            backend._deadline = None
        if limit is not None and raw.status is not Status.SOLVED and time.perf_counter() - t0 > limit:
            raw.status = Status.TIME_LIMIT
            raw.message = f"stopped at time_limit = {limit:g} s" + (f" ({raw.message})" if raw.message else "")
        return raw

    def _decide(self, raw: RawSolution | None, problem: BoxVI, given_z0, t0: float) -> OneStepResult:
        """A problem that may have several solutions: every solution, and the mode policy's pick."""
        from .enumeration import enumerate_solutions

        M, q = problem.M, problem.q
        sols = enumerate_solutions(M, q, problem.lb, problem.ub, tol=ENUMERATION_TOL)
        if raw is not None and raw.z is not None:  # a verified backend answer the enumeration missed (rounding)
            zb = np.ascontiguousarray(raw.z, dtype=float).reshape(-1)
            if zb.shape[0] == problem.size and _residual(M, q, problem.lb, problem.ub, zb, np.empty(problem.size)) \
                    <= self.tol and not any(np.abs(zb - s).max() <= 1e-9 * (1.0 + np.abs(s).max()) for s in sols):
                sols.append(zb)
        if not sols:
            if raw is None:
                raw = RawSolution(None, Status.INFEASIBLE, message="no complementary index set gives a solution")
            return self._verify(raw, problem, time.perf_counter() - t0, unique=None)
        Z = np.ascontiguousarray(canonical_order(sols))
        pick = 0
        if Z.shape[0] > 1:
            from ..methods import kernels

            m = problem.size
            if given_z0 is None and self.warm_start and self._last_z is not None:
                prev_z, prev_mode, first = self._last_z, self._last_mode, False
            elif given_z0 is not None:
                prev_z = np.ascontiguousarray(given_z0, dtype=float).reshape(m)
                prev_mode = np.empty(m, dtype=np.int8)
                kernels.modes_of(M, q, prev_z, prev_mode, 1.0)
                first = False
            else:
                prev_z, prev_mode, first = np.zeros(m), np.zeros(m, dtype=np.int8), True
            pick = int(kernels.select(Z, Z.shape[0], M, q, prev_mode, prev_z, first, 1.0))
        note = "" if raw is None or raw.status is Status.SOLVED else f"{self.backend.name}: {raw.status.value} " \
                                                                      f"{raw.message}".strip()
        decided = RawSolution(
            Z[pick].copy(), Status.SOLVED, iterations=raw.iterations if raw is not None else Z.shape[0],
            message=note, solutions=tuple(Z), extras=dict(raw.extras) if raw is not None else {})
        result = self._verify(decided, problem, time.perf_counter() - t0, unique=Z.shape[0] == 1)
        if result.success:
            from ..methods import kernels

            mode = np.empty(problem.size, dtype=np.int8)
            kernels.modes_of(M, q, result.z, mode, 1.0)
            self._last_mode = mode
        return result

    def _verify(self, raw: RawSolution | None, problem: BoxVI, elapsed: float, unique: bool | None = True
                ) -> OneStepResult:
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
        if self.uniqueness == "undecided" or status is not Status.SOLVED:
            unique = None
        return OneStepResult._build(
            z=z, w=w, status=status, residual=residual, iterations=int(raw.iterations),
            backend=self.name, solve_time=elapsed, message=raw.message,
            solutions=tuple(solutions), extras={**self.notes, **raw.extras} if self.notes else raw.extras,
            unique=unique,
        )


def _isolation_supported() -> bool:
    from ._isolated import SUPPORTED

    return SUPPORTED


def _residual(M, q, lb, ub, z, w) -> float:
    """:func:`~nonsmooth.onestep.natural_residual` of ``z``, filling ``w = Mz + q`` (one compiled pass)."""
    from ._verify import verify

    return float(verify(M, q, lb, ub, z, w))
