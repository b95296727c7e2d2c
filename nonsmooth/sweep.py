"""Parameter sweeps over a registered problem, from a laptop to a Dask cluster.

A sweep runs ``simulate(get_problem(name, **point), **simulate_options)`` for
every point of a Cartesian grid of parameter values and reduces each run to an
outcome with a user function ``outcome(problem, result)`` (default: the final
state). Points are independent, so they run serially, in local processes, or as
tasks on a Dask cluster (``client=`` a ``distributed.Client``) with no change to
the code. ``outcome`` must be picklable (a module-level function) for the
parallel executors.

Example: the drill's safe-load region of the paper, computed numerically::

    res = nonsmooth.sweep("drill", {"gamma1": np.linspace(0.1, 1.5, 15), "M": [1, 5, 10]},
                          simulate_options={"h": 1e-2}, outcome=converged_to_equilibrium)
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .errors import ProblemError

EXECUTORS = ("serial", "processes", "dask")


@dataclass(frozen=True)
class SweepResult:
    """Outcomes of a sweep on a grid: ``outcomes[i, j, ...]`` is the point ``(values[0][i], values[1][j], ...)``.

    ``outcomes`` is a float array when every outcome is a number, else an object array.
    ``failures`` maps grid indices of runs that raised to their error message.
    """

    problem: str
    names: tuple[str, ...]
    values: tuple[np.ndarray, ...]
    outcomes: np.ndarray
    failures: dict[tuple[int, ...], str]
    executor: str
    wall_time: float
    extras: dict[str, Any] = field(default_factory=dict)


def final_state(problem, result):
    """Default outcome: the state at the end of the run."""
    return result.x[-1]


def run_point(problem_name: str, params: dict, simulate_options: dict, outcome: Callable):
    """One sweep point (module-level so that processes and Dask workers can unpickle it)."""
    from .methods import simulate
    from .registry import get_problem

    problem = get_problem(problem_name, **params)
    try:
        return True, outcome(problem, simulate(problem, **simulate_options))
    except Exception as exc:  # a failing point is recorded, not fatal to the sweep
        return False, f"{type(exc).__name__}: {exc}"


def sweep(problem: str, grid: dict[str, Any], *, simulate_options: dict | None = None,
          outcome: Callable = final_state, executor: str | None = None, client=None,
          max_workers: int | None = None) -> SweepResult:
    """Run a problem over the Cartesian product of parameter values.

    Parameters
    ----------
    problem : str
        A registered problem name.
    grid : dict
        Parameter name → sequence of values (names as in :func:`nonsmooth.get_problem`).
    simulate_options : dict
        Passed to :func:`nonsmooth.simulate` (e.g. ``{"h": 1e-3}``).
    outcome : callable ``(problem, result) -> value``
    executor : {"serial", "processes", "dask"}, optional
        Default: ``"dask"`` when ``client`` is given, else ``"serial"``.
    client : distributed.Client, optional
    max_workers : int, optional
        For ``"processes"``.
    """
    from .registry import problem_parameters

    if not isinstance(grid, dict) or not grid:
        raise ProblemError("grid must be a non-empty dict of parameter name -> sequence of values")
    valid = problem_parameters(problem)
    unknown = sorted(set(grid) - set(valid))
    if unknown:
        raise ProblemError(f"problem {problem!r} has no parameter {', '.join(map(repr, unknown))}; "
                           f"its parameters: {', '.join(valid)}")
    executor = executor or ("dask" if client is not None else "serial")
    if executor not in EXECUTORS:
        raise ProblemError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if executor == "dask" and client is None:
        raise ProblemError("executor='dask' needs client= a distributed.Client (e.g. Client(LocalCluster()))")
    names = tuple(grid)
    values = tuple(np.asarray(list(grid[n])) for n in names)
    if any(v.size == 0 for v in values):
        raise ProblemError("every grid axis needs at least one value")
    shape = tuple(v.size for v in values)
    indices = list(itertools.product(*(range(s) for s in shape)))
    points = [{n: values[a][i].item() for a, (n, i) in enumerate(zip(names, idx))} for idx in indices]
    opts = dict(simulate_options or {})

    wall = time.perf_counter()
    if executor == "serial":
        results = [run_point(problem, p, opts, outcome) for p in points]
    elif executor == "processes":
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=max_workers) as pool:
            results = list(pool.map(run_point, [problem] * len(points), points, [opts] * len(points),
                                    [outcome] * len(points)))
    else:
        futures = client.map(run_point, [problem] * len(points), points, [opts] * len(points),
                             [outcome] * len(points), pure=False)
        results = client.gather(futures)
    wall = time.perf_counter() - wall

    failures = {idx: val for idx, (ok, val) in zip(indices, results) if not ok}
    vals = [val if ok else None for ok, val in results]
    numeric = all(ok and np.ndim(v) == 0 and isinstance(v, (int, float, np.number, bool, np.bool_))
                  for (ok, _), v in zip(results, vals))
    outcomes = np.empty(shape, dtype=float if numeric else object)
    for idx, v in zip(indices, vals):
        outcomes[idx] = v
    return SweepResult(problem, names, values, outcomes, failures, executor, wall)


# -- built-in outcomes (module-level, so picklable for the parallel executors) ---------------------------


def outcome_status(problem, result) -> str:
    """Sweep outcome: the run's status (``success``, ``step_failed``, ...)."""
    return result.status


def outcome_final_mode(problem, result) -> str:
    """Sweep outcome: where the first law component ends: ``lower``, ``sliding/stuck`` or ``upper``."""
    return {-1: "lower", 0: "sliding/stuck", 1: "upper"}[int(result.mode[-1, 0])]


def outcome_settled(problem, result) -> str:
    """Sweep outcome: ``settled`` if the state moved less than 1e-5 (relative) over the last tenth, else ``moving``."""
    tail = result.x[result.t >= result.t[0] + 0.9 * (result.t[-1] - result.t[0])]
    spread = np.max(np.abs(tail - tail[-1])) if tail.size else np.inf
    return "settled" if spread <= 1e-5 * (1.0 + np.max(np.abs(tail[-1]))) else "moving"


def outcome_regime(problem, result) -> str:
    """Sweep outcome: settled or moving, and the final mode (e.g. ``settled, sliding/stuck``)."""
    return f"{outcome_settled(problem, result)}, {outcome_final_mode(problem, result)}"


OUTCOMES = {"regime": outcome_regime, "settled": outcome_settled, "mode": outcome_final_mode, "status": outcome_status}
