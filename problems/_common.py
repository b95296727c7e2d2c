"""Small helpers shared by the problem modules: argument checks that name the parameter."""

from __future__ import annotations

import numpy as np

from nonsmooth._validate import as_vector, check_t_span, positive
from nonsmooth.errors import ProblemError

__all__ = ["PAPER", "initial_state", "time_span", "positive", "nonnegative", "real"]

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
