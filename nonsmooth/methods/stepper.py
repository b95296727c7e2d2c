r"""Stepping by hand: one time step at a time, for co-simulation and control loops.

What Siconos users do with ``computeOneStep()`` / ``nextStep()``: a
:class:`Stepper` holds the state of a time-stepping run and advances it one
step of the θ-method of :mod:`nonsmooth.methods.timestepping` per call of
:meth:`Stepper.step`. It is the numpy loop's step — the same providers, the
same one-step solve, mode policy and residual check
(:mod:`nonsmooth.methods.stepping`) — so a run stepped by hand equals
``simulate(..., compiled=False)`` with the same steps, to rounding. Between
steps the caller may read everything of the step (``x``, ``lam``, ``y``,
``mode``, the one-step problem :attr:`Stepper.problem`) and change the
parameters (:attr:`Stepper.args`), e.g. a controller's output::

    stepper = Stepper(system, x0, h=1e-3)
    while stepper.t < 10.0:
        stepper.args = controller(stepper.t, stepper.y)
        stepper.step()
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_vector, positive, positive_int, unit_interval
from ..backends import get_backend
from ..errors import ProblemError, SolverError
from ..onestep import DEFAULT_TOL
from . import stepping
from .compiled import MODEL_ERROR, OK
from .timestepping import NEWTON_MODES, OUTCOMES, Grid, Recorder, StepTables


@dataclass(frozen=True)
class StepProblem:
    """The one-step problem of a step: find ``λ ∈ Φ(q + W λ)`` with the law's bounds ``lb ≤ λ ≤ ub``.

    For a nonlinear system it is the last Newton linearisation of the step.
    ``x = x_free + H λ`` maps its solution to the state.
    """

    W: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    x_free: np.ndarray
    H: np.ndarray


class _Recording:
    """The StepSolver, keeping the problem it was last given (and the provider's ``x_free``, ``H``)."""

    def __init__(self, solver: stepping.StepSolver):
        self.solver = solver
        self.last = None

    @property
    def name(self) -> str:
        return self.solver.name

    def solve(self, W, q, tables, r, lam, mode, first, key=None):
        self.last = (np.array(W, dtype=float), np.array(q, dtype=float), tables[0][r].copy(), tables[1][r].copy())
        return self.solver.solve(W, q, tables, r, lam, mode, first, key)


class _RecordingProvider:
    """A provider whose last ``(x_free, H)`` is kept (the step problem's map to the state).

    Everything else the step asks (``begin``, ``output``, ``once_holds``, ``defect_holds``, ``linear``) is
    the wrapped provider's: forwarded, so a question added to the step reaches it (``newton="once"`` on a
    Stepper once failed on a method this wrapper did not repeat).
    """

    def __init__(self, provider):
        self.provider = provider
        self.last = None

    def __getattr__(self, name):  # only for names not set here
        if name == "provider":  # not set yet (a copy being built): no recursion
            raise AttributeError(name)
        return getattr(self.provider, name)

    def linearise(self, *args):
        out = self.provider.linearise(*args)
        if out[0] == OK:
            self.last = (np.array(out[1], dtype=float), np.array(out[2], dtype=float))
        return out


class Stepper:
    """A time-stepping run advanced by hand, one step per :meth:`step`.

    Parameters
    ----------
    system : LinearSystem or NonlinearSystem
    x0 : (n,) initial state
    t0 : float
        Initial time.
    h : float
        Default step size (each :meth:`step` may take its own).
    theta, backend, backend_options, tol, scale, newton, newton_tol, max_newton
        As for :func:`~nonsmooth.methods.timestepping.simulate_timestepping` (numpy loop).

    Attributes
    ----------
    t, x : the current time and state
    lam, y, mode : the last step's multiplier, output ``y = g(t, x) + D λ`` and mode (NaN/zeros before the first)
    residual, iterations, newton_iterations, ambiguous : the last step's statistics
    n_steps : steps taken
    problem : :class:`StepProblem` of the last step (None before the first)
    """

    def __init__(self, system, x0, t0: float = 0.0, *, h: float, theta: float = 1.0, backend="auto",
                 backend_options: dict | None = None, tol: float = DEFAULT_TOL, scale: float = 1.0,
                 newton: str = "full", newton_tol: float = 1e-10, max_newton: int = 25):
        if not hasattr(system, "dimensions"):
            raise ProblemError(f"system must be a LinearSystem or NonlinearSystem, got {type(system).__name__}")
        self.x = as_vector(x0, "x0").copy()
        self.n, self.m = system.dimensions(self.x)
        try:
            self.t = float(t0)
        except (TypeError, ValueError):
            raise ProblemError(f"t0 must be a number, got {t0!r}") from None
        if not np.isfinite(self.t):
            raise ProblemError(f"t0 must be finite, got {t0!r}")
        self.h = positive(h, "h")
        self.theta = unit_interval(theta, "theta")
        if newton not in NEWTON_MODES:
            raise ProblemError(f"newton must be one of {NEWTON_MODES}, got {newton!r}")
        self.tol = positive(tol, "tol")
        self.scale = positive(scale, "scale")
        self.newton_tol = positive(newton_tol, "newton_tol")
        self.max_newton = 1 if (system.is_linear or newton == "once") else positive_int(max_newton, "max_newton")
        self._system = system
        sign = np.ascontiguousarray(system.law_arrays(self.m, self.t).sign, dtype=float)
        self._solver = _Recording(stepping.StepSolver(get_backend(backend, **(backend_options or {})), self.tol,
                                                      system.is_linear, sign, self.scale))
        self._providers: dict = {}
        self._counters = np.zeros(2, dtype=np.int64)
        self.lam = np.full(self.m, np.nan)
        self.mode = np.zeros(self.m, dtype=np.int8)
        self.y = np.atleast_1d(system.g_at(self.t, self.x)) if not system.is_linear else (
            system.C @ self.x + system.input_e(self.t))
        self.residual, self.iterations, self.newton_iterations, self.ambiguous = np.nan, 0, 0, False
        self.n_steps = 0
        self.problem: StepProblem | None = None

    @property
    def system(self):
        return self._system

    @property
    def args(self):
        """The system's parameters; assigning new ones takes effect from the next step (nothing recompiles)."""
        return self._system.args

    @args.setter
    def args(self, value) -> None:
        system = self._system.with_args(value)
        old = self._system.args
        if old is not None and (system.args is None or system.args.size != old.size):
            # the model's functions read p by index; checked once for the first args (dimensions), compiled
            # code would read past a shorter vector unchecked
            raise ProblemError(f"args must keep the length of the system's parameter vector ({old.size}), got "
                               f"{'None' if system.args is None else system.args.size}")
        self._system = system
        self._providers.clear()

    @property
    def backend(self) -> str:
        """The backend that solved the last step."""
        return self._solver.name

    def _provider(self, h: float):
        provider = self._providers.get(h)
        if provider is None:
            grid = Grid(self.t, self.t + h, h, 1)
            base = (stepping.LTIProvider(self._system, grid, self.theta) if self._system.is_linear
                    else stepping.NewtonProvider(self._system, self.m, self.theta))
            provider = self._providers[h] = _RecordingProvider(base)
            if len(self._providers) > 8:
                self._providers.pop(next(iter(self._providers)))
        return provider

    def step(self, h: float | None = None) -> "Stepper":
        """Advance one step of size ``h`` (default: the stepper's); returns the stepper.

        Raises
        ------
        SolverError
            The step failed (no solution, residual, Newton, NaN/inf); the state is left at the step's start.
        ProblemError
            A model function raised or returned a wrong shape.
        """
        h = self.h if h is None else positive(h, "h")
        if not self.t + h > self.t:  # below the resolution of t: the step would not advance time
            raise ProblemError(f"h = {h!r} does not advance t = {self.t!r} (below its floating-point resolution)")
        grid = Grid(self.t, self.t + h, h, 1)
        tables = StepTables(self._system, self.m, grid)
        rec = Recorder(np.array([1]), self.n, self.m)
        x, lam, mode = self.x.copy(), np.where(np.isnan(self.lam), 0.0, self.lam), self.mode.copy()
        provider = self._provider(h)
        code, _, msg = stepping.run(provider, self._solver, tables, grid, self.theta, self.newton_tol,
                                    self.max_newton, rec, x, lam, mode, self._counters)
        if code == MODEL_ERROR:
            raise msg
        if code != OK:
            status, what = OUTCOMES[code]
            raise SolverError(f"step {self.n_steps} (t = {grid.t1:.6g}): {what}" + (f" ({msg})" if msg else ""))
        W, q, lb, ub = self._solver.last
        x_free, H = provider.last
        self.problem = StepProblem(W, q, lb, ub, x_free, H)
        self.t, self.x, self.lam, self.mode = grid.t1, x, lam, mode
        self.y = rec.y[0].copy()
        self.residual, self.iterations = float(rec.residual[0]), int(rec.iterations[0])
        self.newton_iterations, self.ambiguous = int(rec.newton[0]), bool(rec.ambiguous[0])
        self.n_steps += 1
        return self

    def advance_to(self, t: float) -> "Stepper":
        """Steps of size ``h`` until ``t`` (the last one shortened to land on it)."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ProblemError(f"t must be a number, got {t!r}") from None
        if not t >= self.t:
            raise ProblemError(f"t must be at least the current time {self.t:.6g}, got {t!r}")
        if not (t - self.t) / self.h < Grid.MAX_STEPS:  # also t = inf: refused, as simulate refuses such a span
            raise ProblemError(f"advancing to t = {t!r} takes more than {Grid.MAX_STEPS:.3g} steps of h = {self.h!r}")
        while t - self.t > 1e-12 * max(1.0, abs(t)):
            self.step(min(self.h, t - self.t))
        return self
