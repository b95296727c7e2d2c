"""nonsmooth: differential inclusions by time-stepping.

Simulate ``x' = f(t, x) + G(t, x) λ, y = g(t, x) + D λ, λ ∈ Φ(y)`` where ``Φ`` is
set-valued (relays, dry friction with stiction, complementarity) by an implicit
θ-method in which every step is one small complementarity problem, solved by an
interchangeable backend.
"""

from . import backends
from .errors import BackendNotAvailable, BackendRejected, NonsmoothError, ProblemError, SolverError
from .filippov import FilippovSystem
from .laws import Complementarity, Law, Relay, Sign, Stack, Stiction
from .methods import simulate
from .onestep import BoxVI, OneStepResult, Status, natural_residual
from .registry import Problem, get_problem, list_problems
from .results import Event, RunStatus, SimulationResult
from .solve import solve_lcp, solve_relay
from .sweep import SweepResult, sweep
from .systems import LinearSystem, NonlinearSystem

__version__ = "0.1.0"


def __getattr__(name):
    """``simulate_batch`` and ``BatchResult`` load on first use: they import numba, ``import nonsmooth`` does not.

    ``load`` (read a saved result, :func:`nonsmooth.results.load`) is looked up here too.
    """
    if name in ("simulate_batch", "BatchResult"):
        from .methods import batch

        return getattr(batch, name)
    if name in ("Stepper", "StepProblem"):  # stepping by hand (:mod:`nonsmooth.methods.stepper`)
        from .methods import stepper

        return getattr(stepper, name)
    if name == "load":
        from .results import load

        return load
    raise AttributeError(f"module 'nonsmooth' has no attribute {name!r}")


__all__ = [
    "BackendNotAvailable", "BackendRejected", "BatchResult", "BoxVI", "Complementarity", "Event", "FilippovSystem",
    "Law",
    "LinearSystem", "load",
    "NonlinearSystem", "NonsmoothError", "OneStepResult", "Problem", "ProblemError", "Relay", "RunStatus",
    "SimulationResult",
    "Sign", "SolverError", "Stack", "Status", "StepProblem", "Stepper", "Stiction", "backends", "get_problem",
    "list_problems",
    "natural_residual", "simulate", "simulate_batch", "solve_lcp", "solve_relay", "sweep", "SweepResult",
]
