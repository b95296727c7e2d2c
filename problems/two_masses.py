r"""Two masses coupled by springs, each with Coulomb friction: a problem with m = 2 set-valued components."""

from __future__ import annotations

from functools import partial

import numpy as np

from nonsmooth.laws import Relay
from nonsmooth.registry import Problem
from nonsmooth.systems import LinearSystem

from ._common import initial_state, nonnegative, positive, time_span

REFERENCE = "Standard two-degree-of-freedom Coulomb friction oscillator (e.g. Acary & Brogliato 2008, ch. 1)"

EQUATIONS = """\
x1' = v1,  m1 v1' = −k1 x1 − k2 (x1 − x2) − λ1,  λ1 ∈ F1 Sign(v1)
x2' = v2,  m2 v2' = −k2 (x2 − x1) − λ2,          λ2 ∈ F2 Sign(v2)"""


def energy(x, *, m1: float, m2: float, k1: float, k2: float) -> float:
    """``E = (m1 v1² + m2 v2²)/2 + k1 x1²/2 + k2 (x2 − x1)²/2``; ``E' = −F1|v1| − F2|v2| ≤ 0``."""
    x1, x2, v1, v2 = np.asarray(x, dtype=float)
    return float(0.5 * (m1 * v1**2 + m2 * v2**2 + k1 * x1**2 + k2 * (x2 - x1) ** 2))


def in_stuck_set(x, *, k1: float, k2: float, F1: float, F2: float, tol: float = 1e-9) -> bool:
    """Whether ``x`` is a rest state: ``v = 0``, ``|k1 x1 + k2 (x1 − x2)| ≤ F1``, ``|k2 (x2 − x1)| ≤ F2``.

    These are all the equilibria: each spring force must be held by that mass's
    friction interval.
    """
    x1, x2, v1, v2 = np.asarray(x, dtype=float)
    return bool(
        abs(v1) <= tol
        and abs(v2) <= tol
        and abs(k1 * x1 + k2 * (x1 - x2)) <= F1 + tol
        and abs(k2 * (x2 - x1)) <= F2 + tol
    )


def _expect_stuck(stuck):
    def expect(result) -> str | None:
        if not stuck(result.x[-1]):
            return f"both masses should end stuck (at rest, springs held by friction), they end at {result.x[-1]}"
        return None

    return expect


def two_masses(
    *,
    m1: float = 1.0,
    m2: float = 1.0,
    k1: float = 1.0,
    k2: float = 1.0,
    F1: float = 0.2,
    F2: float = 0.1,
    x0=None,
    t_span=None,
) -> Problem:
    r"""Wall – spring ``k1`` – mass ``m1`` – spring ``k2`` – mass ``m2``, each mass with Coulomb friction.

    .. math::

        m_1 \dot v_1 \in -k_1 x_1 - k_2 (x_1 - x_2) - F_1 \operatorname{Sign}(v_1), \qquad
        m_2 \dot v_2 \in -k_2 (x_2 - x_1) - F_2 \operatorname{Sign}(v_2)

    with ``x_i' = v_i``. Lur'e form: state ``(x1, x2, v1, v2)``, outputs
    ``y = (v1, v2)``, ``λ = (λ1, λ2)`` with ``λ_i ∈ Relay(−F_i, F_i)(v_i)``,
    ``B = [[0, 0], [0, 0], [−1/m1, 0], [0, −1/m2]]``: two set-valued components,
    each mass sticking and slipping on its own.

    Known facts: the energy ``E`` (:func:`energy`) decays,
    ``E' = −F1|v1| − F2|v2| ≤ 0`` (implicit Euler keeps the discrete energy
    non-increasing too); the solution comes to rest in finite time in the
    stuck set ``{v = 0, |k1 x1 + k2(x1 − x2)| ≤ F1, |k2(x2 − x1)| ≤ F2}``
    (:func:`in_stuck_set`), a parallelogram of equilibria, not a single point;
    and ``E`` at rest is at least 0 and at most ``E(x0)``.

    Parameters
    ----------
    m1, m2, k1, k2 : float
        Masses and spring constants (default 1).
    F1, F2 : float
        Friction forces (default 0.2 and 0.1: unequal, so the masses stick at
        different times; small enough for several stick–slip episodes).
    x0 : (4,) array_like, optional
        Default ``(1, −0.5, 0, 0)``: both at rest, outside the stuck set.
    t_span : (t0, t1), optional
        Default ``(0, 30)`` (the default solution is at rest from t ≈ 15).

    Notes
    -----
    ``problem.facts``: ``energy(x)``, ``in_stuck_set(x, tol=)`` (parameters
    bound), ``stuck_set`` (text), ``initial_energy``.
    """
    m1, m2, k1, k2 = positive(m1, "m1"), positive(m2, "m2"), positive(k1, "k1"), positive(k2, "k2")
    F1, F2 = nonnegative(F1, "F1"), nonnegative(F2, "F2")
    system = LinearSystem(
        A=[
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-(k1 + k2) / m1, k2 / m1, 0.0, 0.0],
            [k2 / m2, -k2 / m2, 0.0, 0.0],
        ],
        B=[[0.0, 0.0], [0.0, 0.0], [-1.0 / m1, 0.0], [0.0, -1.0 / m2]],
        C=[[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
        law=Relay((-F1, -F2), (F1, F2)),
    )
    x0 = initial_state(x0, (1.0, -0.5, 0.0, 0.0), 4)
    energy_of = partial(energy, m1=m1, m2=m2, k1=k1, k2=k2)
    return Problem(
        name="two_masses",
        state_names=("x1", "x2", "v1", "v2"),
        phase_name="stuck",
        system=system,
        x0=x0,
        t_span=time_span(t_span, (0.0, 30.0)),
        settings={"h": 1e-2},
        expect=_expect_stuck(partial(in_stuck_set, k1=k1, k2=k2, F1=F1, F2=F2)),
        params={"m1": m1, "m2": m2, "k1": k1, "k2": k2, "F1": F1, "F2": F2},
        description="Two spring-coupled masses with Coulomb friction each (m = 2 set-valued components)",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "energy": energy_of,
            "initial_energy": energy_of(x0),
            "in_stuck_set": partial(in_stuck_set, k1=k1, k2=k2, F1=F1, F2=F2),
            "stuck_set": f"{{v = 0, |{k1:g} x1 + {k2:g}(x1 - x2)| <= {F1:g}, |{k2:g}(x2 - x1)| <= {F2:g}}}",
        },
    )
