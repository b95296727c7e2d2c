r"""Time-optimal bang-bang synthesis where Filippov's definition fails (Boltyansky's example)."""

from __future__ import annotations

import math

import numba
import numpy as np

from nonsmooth.errors import ProblemError
from nonsmooth.laws import Sign
from nonsmooth.registry import Problem
from nonsmooth.systems import NonlinearSystem

from ._common import PAPER, initial_state, time_span

REFERENCE = (
    PAPER + ", §9.2 'Differential equations with discontinuous right-hand sides', system (syscontrol1); "
    "Boltyansky (1969)"
)

EQUATIONS = """\
x1' = x2 u1,  x2' = u2,  σ = x1 − x2²/2
u1 = −Sign(σ),  u2 = Sign(σ)   (first quadrant)
Lur'e form: x' = G(x) λ,  G(x) = (−x2, 1)ᵀ,  λ ∈ Sign(σ)"""


def switching_function(x) -> float:
    """``σ = x1 − x2²/2``; the optimal switching curve is ``σ = 0``."""
    x = np.asarray(x, dtype=float)
    return float(x[0] - 0.5 * x[1] ** 2)


def filippov_sliding_field(x) -> np.ndarray:
    """Filippov's field on ``σ = 0``: ``f+ = (x2, −1)`` and ``f− = (−x2, 1)`` are opposite, so ``f0 = 0``."""
    return np.zeros(2)


def optimal_velocity(x) -> np.ndarray:
    """Velocity ``(−x2, −1)`` of the optimal trajectory along ``x1 = x2²/2`` (``u1 = u2 = −1``)."""
    x = np.asarray(x, dtype=float)
    return np.array([-x[1], -1.0])


def filippov_rest_point(x0) -> np.ndarray:
    """Where the Filippov (and GLY, time-stepping) solution from ``x0`` stops on ``σ = 0``.

    ``x1 + x2²/2`` is invariant for every ``λ`` (its derivative is
    ``−x2λ + x2λ = 0``), so the solution with ``x2 > 0`` moves along the
    parabola ``x1 + x2²/2 = C`` (``C = x1₀ + x2₀²/2``) until it meets the
    switching curve at ``x2 = √C``. There every point is a Filippov
    equilibrium (the curve attracts for ``x2 > 0``), so the solution rests at
    ``(C/2, √C)``.
    """
    x1, x2 = np.asarray(x0, dtype=float)
    C = x1 + 0.5 * x2**2
    if x2 <= 0 or C <= 0:
        raise ProblemError(f"filippov_rest_point needs x2 > 0 and x1 + x2**2/2 > 0, got x0 = {x0!r}")
    return np.array([0.5 * C, math.sqrt(C)])


def optimal_time(x) -> float:
    """Time of the optimal trajectory from a point ``(x2²/2, x2)``, ``x2 ≥ 0``, of the curve to the origin: ``x2``."""
    return float(np.asarray(x, dtype=float)[1])


# -- the dynamics in Lur'e form, module-level numba functions (the compiled loop runs them) -------------


@numba.njit(cache=True)
def f(t, x):
    """``x' = G(x) λ`` only: no drift (tuples: the compiled loop allocates nothing)."""
    return (0.0, 0.0)


@numba.njit(cache=True)
def jac_f(t, x):
    """``∂f/∂x = 0``."""
    return ((0.0, 0.0), (0.0, 0.0))


@numba.njit(cache=True)
def G(t, x):
    """``(−x2, 1)ᵀ``: ``x1' = −x2 λ``, ``x2' = λ`` with ``λ = −u``."""
    return ((-x[1],), (1.0,))


@numba.njit(cache=True)
def g(t, x):
    """The switching function ``σ = x1 − x2²/2``."""
    return (x[0] - 0.5 * x[1] ** 2,)


@numba.njit(cache=True)
def jac_g(t, x):
    """``∂σ/∂x = (1, −x2)``."""
    return ((1.0, -x[1]),)


def _expect_rest(rest):
    def expect(result) -> str | None:
        if np.max(np.abs(result.x[-1] - rest)) > 1e-2:
            return f"the Filippov solution should rest on the switching curve at {rest}, it ends at {result.x[-1]}"
        return None

    return expect


def optimal_control(*, x0=None, t_span=None) -> Problem:
    r"""Time-optimal synthesis ``x1' = x2 u1``, ``x2' = u2``, ``|u1|, |u2| ≤ 1``, in the first quadrant.

    .. math::

        u_1 = \begin{cases} 1 & x_1 < x_2^2/2 \\ -1 & x_1 \ge x_2^2/2 \end{cases},\qquad
        u_2 = \begin{cases} -1 & x_1 \le x_2^2/2 \\ 1 & x_1 > x_2^2/2 \end{cases}

    With ``σ = x1 − x2²/2``, off the curve ``u1 = −sign σ``, ``u2 = sign σ``,
    so ``x' = G(x)λ`` with ``G(x) = (−x2, 1)ᵀ``, ``λ ∈ Sign(σ)`` (``f = 0``).
    The curve ``σ = 0`` is optimal: along it the optimal control
    ``u1 = u2 = −1`` moves with velocity ``(−x2, −1)`` and reaches the origin
    in time ``x2``. But the one-sided limits there, ``f+ = (x2, −1)`` (from
    ``σ < 0``) and ``f− = (−x2, 1)``, are opposite: Filippov's sliding field
    is ``0``, every point of the curve (``x2 > 0``, where it attracts) is an
    equilibrium, and the optimal trajectory is not a Filippov solution. The
    set-valued ``Sign`` here is the Filippov/GLY inclusion, so the simulated
    solution stops on the curve (:func:`filippov_rest_point`) instead of
    going to the origin.

    Parameters
    ----------
    x0 : (2,) array_like, optional
        Default ``(2, 1)`` (``σ = 1.5``): the solution reaches the curve at
        ``t = √2.5 − 1 ≈ 0.581`` and rests at ``(1.25, √2.5)``; the optimal
        trajectory from there would reach the origin at ``t ≈ 2.162``.
    t_span : (t0, t1), optional
        Default ``(0, 3)``.

    Notes
    -----
    ``problem.facts``: ``filippov_rest_point`` (for the start), and the
    callables ``switching_function``, ``filippov_sliding_field``,
    ``optimal_velocity``, ``optimal_time``, ``rest_point(x0)``.
    """
    x0 = initial_state(x0, (2.0, 1.0), 2)
    system = NonlinearSystem(f=f, G=G, g=g, law=Sign(), jac_f=jac_f, jac_g=jac_g, name="optimal_control")
    try:
        rest = filippov_rest_point(x0)
    except ProblemError:
        rest = None
    return Problem(
        name="optimal_control",
        state_names=("x1", "x2"),
        system=system,
        x0=x0,
        t_span=time_span(t_span, (0.0, 3.0)),
        settings={"h": 1e-3},
        expect=_expect_rest(rest) if rest is not None else None,
        params={},
        description="Bang-bang time-optimal synthesis: Filippov's sliding field is zero on the optimal curve",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "filippov_rest_point": rest,
            "rest_point": filippov_rest_point,
            "switching_function": switching_function,
            "filippov_sliding_field": filippov_sliding_field,
            "optimal_velocity": optimal_velocity,
            "optimal_time": optimal_time,
        },
    )
