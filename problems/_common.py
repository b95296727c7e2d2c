"""Small helpers shared by the problem modules: argument checks that name the parameter."""

from __future__ import annotations

import numpy as np

from nonsmooth._validate import as_vector, check_t_span, positive
from nonsmooth.errors import ProblemError

__all__ = ["PAPER", "initial_state", "member_params", "time_span", "positive", "nonnegative", "real"]

#: The paper every problem cites (as in the README): its sections are §9.1–§9.4 of the chapter.
PAPER = ("Kiseleva, Kuznetsov, Leonov, 'Theory of Differential Inclusions and Its Application in Mechanics', "
         "chapter 9 (Springer, 2018)")


def initial_state(x0, default, n: int) -> np.ndarray:
    """``x0`` as a length-``n`` float vector, ``default`` when ``x0`` is None."""
    return as_vector(default if x0 is None else x0, "x0", size=n)


def time_span(t_span, default) -> tuple[float, float]:
    """``t_span`` checked as ``(t0, t1)`` with ``t0 < t1``, ``default`` when None."""
    return check_t_span(default if t_span is None else t_span)


def real(value, name: str) -> float:
    """``value`` as a finite float, or ProblemError naming ``name``."""
    try:
        val = float(value)
    except (TypeError, ValueError):
        raise ProblemError(f"{name} must be a real number, got {value!r}") from None
    if not np.isfinite(val):
        raise ProblemError(f"{name} must be finite, got {value!r}")
    return val


def nonnegative(value, name: str) -> float:
    """``value`` as a finite float ``>= 0``, or ProblemError naming ``name``."""
    val = real(value, name)
    if val < 0:
        raise ProblemError(f"{name} must be >= 0, got {value!r}")
    return val


def member_params(batch, name: str) -> dict[str, np.ndarray]:
    """Every numeric parameter of problem ``name`` for each member of ``batch``, as ``(N,)`` arrays.

    The batch's varied parameters (``batch.params``) and, for the others, the problem's defaults: what a
    classifier needs to know each member's equilibria.
    """
    from nonsmooth.registry import problem_parameters

    N = batch.size
    out = {k: np.full(N, float(v)) for k, v in problem_parameters(name).items()
           if isinstance(v, (int, float)) and not isinstance(v, bool)}
    for k, v in batch.params.items():
        out[k] = np.broadcast_to(np.asarray(v, dtype=float), (N,))
    return out
