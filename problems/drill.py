r"""Drilling system driven by an induction motor, with asymmetric "locking" friction.

Leonov–Kiseleva's simplified model: a rigid drill on the rotor of an induction
motor, the bedrock's resistance a Coulomb-type torque that allows rotation in
one direction only, and a sudden load jump ``γ0 → γ1`` when the drill meets the
rock.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from nonsmooth.errors import ProblemError
from nonsmooth.laws import Relay
from nonsmooth.registry import Problem
from nonsmooth.systems import NonlinearSystem

from ._common import PAPER, initial_state, member_params, nonnegative, positive, real, time_span

REFERENCE = (
    PAPER + ", §9.3 'Analytical methods of investigation of discontinuous systems: an example of mathematical "
    "model of drilling system with locking friction' (system (sys), theorem 9.1, corollaries 9.1-9.2); "
    "Leonov & Kiseleva, Doklady Physics (2012)"
)

EQUATIONS = """\
s' ∈ a y + M̃f(s),   M̃f(s) = γ (s < c), [−γM, γ] (s = c), −γM (s > c)
y' = −c y − s − x s
x' = −c x + y s
γ = γ0 for t < τ, γ1 for t ≥ τ
Lur'e form: s' = a y − λ,  λ ∈ Relay(−γ(t), M γ(t))(s − c)"""


# -- the dynamics: module-level numba functions of (t, u, p), p = (a, c, M, gamma0, gamma1, tau) --------
# One compiled step loop serves every parameter value (parameters are data, nothing recompiles).

A_, C_, M_, GAMMA0, GAMMA1, TAU = range(6)


@numba.njit(cache=True)
def f(t, u, p):
    """``(a y, −c y − s − x s, −c x + y s)`` for the state ``u = (s, y, x)``.

    The model functions return tuples: inside the compiled loop they allocate nothing.
    """
    s, y, x = u[0], u[1], u[2]
    return (p[A_] * y, -p[C_] * y - s - x * s, -p[C_] * x + y * s)


@numba.njit(cache=True)
def jac_f(t, u, p):
    """``∂f/∂u``."""
    s, y, x = u[0], u[1], u[2]
    return ((0.0, p[A_], 0.0),
            (-1.0 - x, -p[C_], -s),
            (y, s, -p[C_]))


@numba.njit(cache=True)
def g(t, u, p):
    """The output ``σ = s − c``."""
    return (u[0] - p[C_],)


@numba.njit(cache=True)
def jac_g(t, u, p):
    """``∂σ/∂u = (1, 0, 0)``."""
    return ((1.0, 0.0, 0.0),)


@numba.njit(cache=True)
def load(t, p):
    """``γ(t) = γ0`` before ``τ``, ``γ1`` from ``τ`` on."""
    return p[GAMMA0] if t < p[TAU] else p[GAMMA1]


@numba.njit(cache=True)
def friction_lb(t, p):
    """The Relay's lower bound ``−γ(t)``."""
    return -load(t, p)


@numba.njit(cache=True)
def friction_ub(t, p):
    """The Relay's upper bound ``M γ(t)``."""
    return p[M_] * load(t, p)


def equilibrium(gamma: float, a: float, c: float) -> np.ndarray:
    """The equilibrium ``(s, y, x)`` with ``s < c`` for a load ``0 ≤ γ < a/2`` (at ``γ = a/2``, ``s = c``).

    ``s0 = c(a − √(a² − 4γ²))/(2γ)`` (the smallest root of ``acs/(c² + s²) = γ``),
    ``y0 = −γ/a``, ``x0 = −γ s0/(ac)``; the origin for ``γ = 0``.
    """
    gamma, a, c = float(gamma), float(a), float(c)
    if gamma < 0 or gamma > a / 2:
        raise ProblemError(
            f"the drill has an equilibrium with s < c only for 0 <= gamma <= a/2 = {a / 2:g}, got gamma = {gamma:g}; "
            "above a/2 it sticks at the sliding equilibrium (see sliding_equilibrium)"
        )
    if gamma == 0:
        return np.zeros(3)
    s0 = c * (a - math.sqrt(max(0.0, a * a - 4 * gamma * gamma))) / (2 * gamma)
    return np.array([s0, -gamma / a, -gamma * s0 / (a * c)])


def sliding_equilibrium(gamma: float, a: float, c: float, M: float) -> np.ndarray:
    """The stuck equilibrium ``(s, y, x) = (c, −1/2, −1/2)``: drill at rest (ω = 0).

    On ``s = c`` the sliding motion is ``y' = −c(y + x + 1)``, ``x' = c(y − x)``,
    a stable focus at ``y = x = −1/2`` (``λ = −a/2``). It is an equilibrium of
    the inclusion iff it lies in the sliding region ``Δ``, i.e. iff
    ``−γ/a ≤ −1/2``: ``γ ≥ a/2``.
    """
    point = np.array([float(c), -0.5, -0.5])
    if not in_sliding_region(point, gamma=gamma, a=a, c=c, M=M):
        raise ProblemError(
            f"(c, -1/2, -1/2) is a stuck equilibrium only for gamma >= a/2 = {float(a) / 2:g}, got gamma = {gamma:g}"
        )
    return point


def in_sliding_region(state, *, gamma: float, a: float, c: float, M: float, tol: float = 1e-9) -> bool:
    """Whether ``(s, y, x)`` is in ``Δ = {s = c, −γ/a ≤ y ≤ Mγ/a}`` (``|s − c| ≤ tol``)."""
    s, y, _ = np.asarray(state, dtype=float)
    return bool(abs(s - c) <= tol and -gamma / a - tol <= y <= M * gamma / a + tol)


def theorem_conditions(*, a: float, c: float, M: float, gamma0: float, gamma1: float) -> dict[str, bool]:
    """The three conditions of the paper's theorem, each reported.

    If all hold, the solution started at the ``γ0`` equilibrium tends, after the
    load jump to ``γ1``, to the ``γ1`` equilibrium (the paper also assumes
    ``0 < γ0 < γ1``).
    """
    return {
        "gamma0 < a/2": gamma0 < a / 2,
        "gamma1 < min(a/2, 2c^2)": gamma1 < min(a / 2, 2 * c * c),
        "3(M^2+2M)gamma1^2 - 8c^2 gamma1 + 3ac^2 >= 0":
            3 * (M * M + 2 * M) * gamma1**2 - 8 * c * c * gamma1 + 3 * a * c * c >= 0,
    }


def corollary_conditions(*, a: float, c: float, gamma1: float) -> dict[str, bool]:
    """The corollary for ``γ0 = 0`` (idle start at the origin), for ``M`` large enough that condition 3 holds.

    ``γ1 < min(a/2, 2c²)`` then suffices for convergence to the ``γ1`` equilibrium.
    """
    return {"gamma1 < min(a/2, 2c^2)": gamma1 < min(a / 2, 2 * c * c)}


def extended_nonlinearity(state, *, gamma: float, a: float, c: float, M: float) -> float:
    """The extended nonlinearity ``M̃f0`` of the paper's second corollary (``s' = a y + M̃f0``).

    ``γ`` if ``s < c`` or (``s = c``, ``y < −γ/a``); ``−γM`` if ``s > c`` or
    (``s = c``, ``y > Mγ/a``); ``−a y`` on ``Δ`` (then ``s' = 0``).
    """
    s, y, _ = np.asarray(state, dtype=float)
    if s < c or (s == c and y < -gamma / a):
        return float(gamma)
    if s > c or y > M * gamma / a:
        return float(-gamma * M)
    return float(-a * y)


def equilibria(gamma, a, c) -> np.ndarray:
    """:func:`equilibrium` for arrays of loads and parameters: rows ``(s, y, x)``, NaN where ``γ ≥ a/2``."""
    gamma, a, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (gamma, a, c)))
    ok = (gamma >= 0) & (gamma < a / 2)
    g = np.where(ok & (gamma > 0), gamma, 1.0)
    s0 = np.where(gamma > 0, c * (a - np.sqrt(np.maximum(0.0, a * a - 4 * g * g))) / (2 * g), 0.0)
    out = np.stack([s0, -gamma / a, -gamma * s0 / (a * c)], axis=-1)
    return np.where(ok[..., None], out, np.nan)


#: What the codes of :func:`classify` mean.
CLASSES = ("reaches the γ1 equilibrium", "stuck at s = c", "still moving", "failed")


def classify(batch, tol: float = 1e-3) -> np.ndarray:
    """Sweep outcome: where each member of a drill batch ends (codes into :data:`CLASSES`).

    0 — within ``tol`` (max norm) of its ``γ1`` equilibrium at the end of the run (the paper's theorem
    and corollary: the load is safe); 1 — stuck: on ``s = c`` at the last step with ``s`` constant (to
    ``tol``) over the summary window (``summary_from`` on), or stopped there as settled
    (``settle_tol``); 2 — neither by the end of the run (still moving: convergence slows down as
    ``γ1 → a/2``); 3 — the run failed.
    """
    p = member_params(batch, "drill")
    target = equilibria(p["gamma1"], p["a"], p["c"])
    settled = np.zeros(batch.size, bool) if batch.settled_at is None else np.isfinite(batch.settled_at)
    with np.errstate(invalid="ignore"):
        reached = np.max(np.abs(batch.x_final - target), axis=1) <= tol
        at_rest = settled | (batch.x_max[:, 0] - batch.x_min[:, 0] <= tol)
        stuck = (batch.mode_final[:, 0] == 0) & at_rest
    return np.where(~batch.success, 3, np.where(reached, 0, np.where(stuck, 1, 2))).astype(np.int8)


classify.labels = CLASSES


def _expect_end(target, stuck: bool):
    def expect(result) -> str | None:
        if np.max(np.abs(result.x[-1] - target)) > 1e-4:
            what = "stuck at the sliding equilibrium" if stuck else "at the gamma1 equilibrium (the paper's theorem)"
            return f"the drill should end {what} {np.round(target, 6)}, it ends at {np.round(result.x[-1], 6)}"
        return None

    return expect


def drill(
    *,
    a: float = 2.0,
    c: float = 1.0,
    M: float = 5.0,
    gamma0: float = 0.3,
    gamma1: float = 0.8,
    tau: float = 1.0,
    x0=None,
    t_span=None,
) -> Problem:
    r"""Induction-motor drill with locking friction and a load jump ``γ0 → γ1`` at ``t = τ``.

    .. math::

        \dot s \in a y + \widetilde M_f(s), \quad
        \dot y = -c y - s - x s, \quad
        \dot x = -c x + y s, \qquad
        \widetilde M_f(s) = \begin{cases} \gamma & s < c \\ [-\gamma M, \gamma] & s = c \\ -\gamma M & s > c \end{cases}

    ``s`` is the rotor slip (the drill's angular velocity is ``ω = c − s``; ``s = c``
    is a stuck drill), ``x, y`` the rotor currents; ``a = β(SB)²/(IL)``,
    ``c = R/L``, ``γ = T0/I``. In Lur'e form, state ``(s, y, x)``, output
    ``σ = s − c`` and ``s' = a y − λ`` with ``λ ∈ Relay(−γ(t), Mγ(t))(σ)``:
    ``λ = −γ`` for ``s < c``, ``λ = Mγ`` for ``s > c`` and
    ``λ ∈ [−γ, Mγ]`` at ``s = c``, i.e. ``−λ = M̃f(s)``. The load is the
    time-dependent bound ``γ(t) = γ0`` (``t < τ``), ``γ1`` (``t ≥ τ``).

    The default start is the ``γ0`` equilibrium (:func:`equilibrium`); for
    ``0 ≤ γ1 < a/2`` the paper's theorem gives convergence to the ``γ1``
    equilibrium under :func:`theorem_conditions`. For ``γ1 > a/2`` no
    equilibrium with ``s < c`` exists and the drill gets stuck inside the
    sliding region ``Δ = {s = c, −γ1/a ≤ y ≤ Mγ1/a}`` at
    :func:`sliding_equilibrium` ``(c, −1/2, −1/2)``.

    Parameters
    ----------
    a, c, M : float
        Defaults ``a = 2, c = 1, M = 5``. The paper gives no numbers; these
        satisfy its theorem with the default loads: ``γ0 = 0.3 < a/2 = 1``,
        ``γ1 = 0.8 < min(a/2, 2c²) = 1`` and
        ``3(M² + 2M)γ1² − 8c²γ1 + 3ac² = 67.2 − 6.4 + 6 > 0``.
    gamma0, gamma1 : float
        Loads before and after the jump (defaults 0.3 and 0.8); ``0 ≤ γ0 < a/2``.
    tau : float
        Time of the load jump (default 1).
    x0 : (3,) array_like, optional
        Default: the ``γ0`` equilibrium.
    t_span : (t0, t1), optional
        Default ``(0, 30)``: by ``t = 30`` the default solution is within
        ``1e-8`` of the ``γ1`` equilibrium ``(0.5, −0.4, −0.2)``.

    Notes
    -----
    ``problem.facts``: ``equilibrium_before``, ``equilibrium_after`` (None for
    ``γ1 ≥ a/2``), ``sliding_equilibrium`` (None for ``γ1 < a/2``),
    ``theorem_conditions`` (dict of the three conditions), ``theorem_holds``,
    ``corollary_conditions`` (the ``γ0 = 0`` case), and the callables
    ``equilibrium(gamma, a, c)``, ``in_sliding_region(state, gamma=, a=, c=, M=)``,
    ``extended_nonlinearity(state, gamma=, a=, c=, M=)``; ``classify``, the sweep outcome
    :func:`classify` (``nonsmooth.sweep(..., outcome="classify")``).
    """
    a, c, M = positive(a, "a"), positive(c, "c"), positive(M, "M")
    gamma0, gamma1 = nonnegative(gamma0, "gamma0"), nonnegative(gamma1, "gamma1")
    tau = real(tau, "tau")
    if gamma0 >= a / 2:
        raise ProblemError(
            f"gamma0 must be < a/2 = {a / 2:g} (the drill starts at the gamma0 equilibrium), got gamma0 = {gamma0:g}"
        )

    system = NonlinearSystem(
        f=f,
        G=np.array([[-1.0], [0.0], [0.0]]),
        g=g,
        law=Relay(friction_lb, friction_ub),
        jac_f=jac_f,
        jac_g=jac_g,
        name="drill",
        args=np.array([a, c, M, gamma0, gamma1, tau]),
    )
    conditions = theorem_conditions(a=a, c=c, M=M, gamma0=gamma0, gamma1=gamma1)
    if gamma1 >= a / 2:
        target = sliding_equilibrium(gamma1, a, c, M)
    else:
        target = equilibrium(gamma1, a, c) if all(conditions.values()) else None
    return Problem(
        name="drill",
        state_names=("s", "y", "x"),
        phase_name="stuck",
        system=system,
        x0=initial_state(x0, equilibrium(gamma0, a, c), 3),
        t_span=time_span(t_span, (0.0, 30.0)),
        settings={"h": 1e-3},
        expect=_expect_end(target, gamma1 >= a / 2) if target is not None else None,
        params={"a": a, "c": c, "M": M, "gamma0": gamma0, "gamma1": gamma1, "tau": tau},
        description="Induction-motor drill with locking friction and a sudden load change",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "equilibrium_before": equilibrium(gamma0, a, c),
            "equilibrium_after": equilibrium(gamma1, a, c) if gamma1 < a / 2 else None,
            "sliding_equilibrium": sliding_equilibrium(gamma1, a, c, M) if gamma1 >= a / 2 else None,
            "sliding_region": "{s = c, -gamma1/a <= y <= M gamma1/a} = "
                              f"{{s = {c:g}, {-gamma1 / a:g} <= y <= {M * gamma1 / a:g}}}",
            "theorem_conditions": conditions,
            "theorem_holds": all(conditions.values()),
            "corollary_conditions": corollary_conditions(a=a, c=c, gamma1=gamma1),
            "equilibrium": equilibrium,
            "in_sliding_region": in_sliding_region,
            "extended_nonlinearity": extended_nonlinearity,
            "classify": classify,
        },
    )
