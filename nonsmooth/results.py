"""Results of simulations: fixed fields, arrays time-first.

``res.x[k]`` is the state at ``res.t[k]``, so ``plt.plot(res.t, res.x)`` plots
every component. Per-step statistics are arrays aligned with the saved grid.
"""

from __future__ import annotations

import enum
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ProblemError

#: Mode codes per component (``SimulationResult.mode``).
MODE_LOWER = -1  #: λ at its lower bound (relay: y < 0 side; complementarity: λ = 0)
MODE_INTERIOR = 0  #: y = 0 with λ inside its set (sliding, stuck, contact)
MODE_UPPER = 1  #: λ at its upper bound (relay: y > 0 side)


class RunStatus(str, enum.Enum):
    """How a simulation ended: one enum for every method (a ``str``, so ``status == "success"`` works).

    Decided where it happens (the step loop, the event runner, the integrator),
    never parsed back from a message; :attr:`SimulationResult.message` says
    where and why.
    """

    SUCCESS = "success"  #: reached t1
    STEP_FAILED = "step_failed"  #: a step's one-step problem has no solution, or its residual exceeds tol
    NEWTON_FAILED = "newton_failed"  #: Newton did not converge, or its matrix was singular
    NONFINITE = "nonfinite"  #: the state, the multiplier or a model function became NaN/inf
    MODEL_ERROR = "model_error"  #: a model function raised or returned the wrong shape
    ZENO = "zeno"  #: events accumulate (event-driven)
    DEGENERATE = "degenerate"  #: both fields tangent to the surface (event-driven)
    REPELLING = "repelling"  #: a repelling switching surface: the Filippov solution is not unique (event-driven)
    INTEGRATION_FAILED = "integration_failed"  #: the smooth integrator failed (event-driven, regularized)
    TERMINATED = "terminated"  #: a terminal user event stopped the run (a success; the message names the event)
    TIME_LIMIT = "time_limit"  #: the wall-clock limit (``time_limit=``) was reached; the result is the partial run
    MAX_STEPS = "max_steps"  #: the step cap (``max_steps=``) was reached before t1; the result is the partial run

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Event:
    """A switching event found by the event-driven reference."""

    t: float
    x: np.ndarray
    kind: str  #: "crossing", "sliding_onset", "sliding_exit", "stick", "slip", ...
    component: int = 0


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of a differential inclusion.

    Attributes
    ----------
    t : (N,) saved times
    x : (N, n) states
    lam : (N, m) multipliers (``λ_k`` is the one of the step that ended at ``t_k``; at ``t_0``, where no step
        has been taken, ``lam[0]`` and ``mode[0]`` repeat those of the next saved step)
    y : (N, m) outputs ``y = g(t, x) + D λ``
    mode : (N, m) int8, :data:`MODE_LOWER` / :data:`MODE_INTERIOR` / :data:`MODE_UPPER`
    residual : (N,) natural residual of each saved step's one-step problem
    iterations : (N,) backend iterations (pivots, sweeps, ...)
    newton_iterations : (N,) Newton iterations of each step (1 for linear systems)
    ambiguous : (N,) bool, the step's problem had several solutions and the mode policy chose
    success : bool
    status : RunStatus  (a str: "success", "step_failed", "newton_failed", "nonfinite", "zeno", ...)
    message : str
    method : str
    backend : str  (the backend that solved the steps; for ``auto``, the one picked)
    n_steps : int  (steps taken, saved or not)
    wall_time : float (seconds)
    events : tuple of Event (switching events found by the event-driven method)
    t_events : tuple of (k_i,) arrays, the times of each user event function (``events=``), as solve_ivp
    x_events : tuple of (k_i, n) arrays, the states there
    meta : dict, what is needed to rerun it (method, options, problem and parameters, x0, t_span, version, names)
    extras : dict (method-specific: compile time, dense output, ...)
    """

    t: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    y: np.ndarray
    mode: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    newton_iterations: np.ndarray
    ambiguous: np.ndarray
    success: bool
    status: str
    message: str
    method: str
    backend: str
    n_steps: int
    wall_time: float
    events: tuple = ()
    extras: dict[str, Any] = field(default_factory=dict)
    t_events: tuple = ()
    x_events: tuple = ()
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def max_residual(self) -> float:
        r = self.residual[np.isfinite(self.residual)]
        return float(r.max()) if r.size else float("nan")

    def _loop_line(self) -> list[str]:
        loop = self.extras.get("loop")
        if loop == "compiled":
            return ["loop        compiled (numba; compiled=False runs the numpy loop with any backend)"]
        if loop == "numpy":
            reason = self.extras.get("loop_reason", "")
            return [f"loop        numpy ({reason})" if reason else "loop        numpy"]
        return []

    def summary(self) -> str:
        """A few lines for humans (used by the command line)."""
        lines = [
            f"method      {self.method}  (backend {self.backend})",
            f"status      {self.status}{': ' + self.message if self.message else ''}",
            f"steps       {self.n_steps}  (saved {self.t.size})",
            *self._loop_line(),
            f"max residual {self.max_residual:.2e}",
            f"wall time   {self.wall_time:.3f} s"
            + (f"  (of which {self.extras['compile_time']:.3f} s numba compile / cache load)"
               if self.extras.get("compile_time") else ""),
            f"final t     {self.t[-1]:.6g}",
            f"final x     {np.array2string(self.x[-1], precision=6)}",
        ]
        if self.extras.get("expectation"):
            lines.append(f"WARNING     {self.extras['expectation']}")
        return "\n".join(lines)


def write_result(res, path: str) -> str:
    """Write a SimulationResult to ``.npz`` (all arrays) or ``.csv`` (t, x, λ, y, mode, residual)."""
    path = os.fspath(path)
    directory = os.path.dirname(path)
    if directory:
        os.makedirs(directory, exist_ok=True)
    if path.endswith(".npz"):
        np.savez_compressed(path, t=res.t, x=res.x, lam=res.lam, y=res.y, mode=res.mode, residual=res.residual,
                            iterations=res.iterations, newton_iterations=res.newton_iterations,
                            ambiguous=res.ambiguous, status=res.status, method=res.method, backend=res.backend)
    elif path.endswith(".csv"):
        n, m = res.x.shape[1], res.lam.shape[1]
        names = (["t"] + [f"x{i + 1}" for i in range(n)] + [f"lam{j + 1}" for j in range(m)]
                 + [f"y{j + 1}" for j in range(m)] + [f"mode{j + 1}" for j in range(m)] + ["residual"])
        data = np.column_stack([res.t, res.x, res.lam, res.y, res.mode.astype(float), res.residual])
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    else:
        raise ProblemError(f"the output path must end in .npz or .csv, got {path!r}")
    return path
