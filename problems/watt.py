r"""Watt governor with dry friction (Vyshnegradsky's problem; Andronov–Mayer 1947)."""

from __future__ import annotations

import numpy as np

from nonsmooth.laws import Sign
from nonsmooth.registry import Problem
from nonsmooth.systems import LinearSystem

from ._common import PAPER, initial_state, real, time_span

REFERENCE = (
    PAPER + ", §9.4.1 'Difficulties of numerical modeling of discontinuous systems', eqs. (watt), (watt1); "
    "Andronov & Mayer (1947)"
)

EQUATIONS = """\
y1' ∈ −A y1 + y2 − Sign(y1)
y2' = −B y1 + y3
y3' = −y1"""


def andronov_mayer(A: float, B: float) -> bool:
    """Andronov–Mayer condition ``A > 0, B > 0, AB > 1``: the rest segment is globally stable."""
    return bool(A > 0 and B > 0 and A * B > 1)


def on_rest_segment(y, tol: float = 0.0) -> bool:
    """Whether ``y`` lies on the rest segment ``{y1 = 0, y3 = 0, |y2| ≤ 1}`` (to ``tol``)."""
    y1, y2, y3 = np.asarray(y, dtype=float)
    return bool(abs(y1) <= tol and abs(y3) <= tol and abs(y2) <= 1.0 + tol)


def distance_to_rest_segment(y) -> float:
    """Euclidean distance from ``y`` to the rest segment."""
    y1, y2, y3 = np.asarray(y, dtype=float)
    return float(np.hypot(np.hypot(y1, y3), max(0.0, abs(y2) - 1.0)))


#: What the codes of :func:`classify` mean.
CLASSES = ("approaches the rest segment", "moves away", "undecided", "failed")


def classify(batch, factor: float = 0.1, away: float = 4.0) -> np.ndarray:
    """Sweep outcome: whether each member of a Watt batch goes to the rest segment (codes into :data:`CLASSES`).

    With ``d`` the distance to the segment (:func:`distance_to_rest_segment`): 0 — at the end ``d`` is at most
    ``factor`` times its value at the start (or below 1e-6); 1 — it is at least ``away`` times its value at the
    start (for ``AB < 1`` the oscillation grows exponentially), or the run blew up; 2 — in between by the end
    of the run (the approach is geometric, one sliding phase after another, slows down near ``AB = 1`` and
    need not be monotone: at ``AB = 1.04`` the distance exceeds its start's at ``t = 60``); 3 — the run failed
    otherwise.
    """
    def distance(y):
        return np.hypot(np.hypot(y[:, 0], y[:, 2]), np.maximum(0.0, np.abs(y[:, 1]) - 1.0))

    with np.errstate(invalid="ignore", over="ignore"):
        d0, d1 = distance(batch.extras["x0"]), distance(batch.x_final)
        blew_up = ~np.isfinite(d1) | np.array([str(st) == "nonfinite" for st in batch.status])
        near = batch.success & ((d1 <= factor * d0) | (d1 <= 1e-6))
        away = blew_up | (batch.success & (d1 >= away * d0) & ~near)
    codes = np.where(near, 0, np.where(away, 1, np.where(batch.success, 2, 3)))
    return codes.astype(np.int8)


classify.labels = CLASSES


def sliding_field(y) -> np.ndarray:
    """Vector field while sliding on ``y1 = 0`` (needs ``|y2| ≤ 1``): ``(0, y3, 0)``, with ``λ = y2``."""
    y = np.asarray(y, dtype=float)
    return np.array([0.0, y[2], 0.0])


def expect_approach(result) -> str | None:
    """The run should end sliding on ``y1 = 0`` and closer to the rest segment than it started."""
    start, end = distance_to_rest_segment(result.x[0]), distance_to_rest_segment(result.x[-1])
    if abs(result.x[-1, 0]) > 1e-9 or not end < 0.5 * start:
        return (f"the Watt governor should approach the rest segment {{y1 = 0, y3 = 0, |y2| <= 1}} (Andronov–Mayer); "
                f"its distance went from {start:.3g} to {end:.3g}, ending at y1 = {result.x[-1, 0]:.3g}")
    return None


def watt(*, A: float = 1.5, B: float = 1.1, x0=None, t_span=None) -> Problem:
    r"""Watt governor with dry friction.

    .. math::

        \dot y_1 \in -A y_1 + y_2 - \operatorname{Sign}(y_1), \qquad
        \dot y_2 = -B y_1 + y_3, \qquad \dot y_3 = -y_1

    In Lur'e form ``y' = 𝔄 y + b λ``, output ``σ = y_1``, ``λ ∈ Sign(σ)``, with
    ``𝔄 = [[−A, 1, 0], [−B, 0, 1], [−1, 0, 0]]`` and ``b = (−1, 0, 0)ᵀ``.

    Every point of the *rest segment* ``{y1 = 0, y3 = 0, |y2| ≤ 1}`` is an
    equilibrium (``λ = y2``). On the sliding surface ``y1 = 0`` with
    ``|y2| ≤ 1`` the motion is ``y2' = y3``, ``y3' = 0`` (``λ = y2``): sliding
    lasts until ``|y2|`` reaches 1. Andronov and Mayer proved the segment
    globally stable for ``A > 0, B > 0, AB > 1`` (here 1.65). With the ordinary
    ``sign`` (``sign 0 = 0``) an ODE solver shows oscillations that are not
    there; the inclusion's solution reaches the segment through a sequence of
    sliding phases whose ``|y3|`` roughly halves from one to the next.

    Parameters
    ----------
    A, B : float
        The paper's values 1.5 and 1.1.
    x0 : (3,) array_like, optional
        Default ``(−0.5, 1, 1.2)`` (the paper's).
    t_span : (t0, t1), optional
        Default ``(0, 30)``.

    Notes
    -----
    ``problem.facts``: ``andronov_mayer``: bool; ``on_rest_segment(y, tol)``,
    ``distance_to_rest_segment(y)``, ``sliding_field(y)``: callables;
    ``rest_segment``: its description; ``classify``: the sweep outcome :func:`classify`.
    """
    A, B = real(A, "A"), real(B, "B")
    system = LinearSystem(
        A=[[-A, 1.0, 0.0], [-B, 0.0, 1.0], [-1.0, 0.0, 0.0]],
        B=[[-1.0], [0.0], [0.0]],
        C=[[1.0, 0.0, 0.0]],
        law=Sign(),
    )
    return Problem(
        name="watt",
        state_names=("y1", "y2", "y3"),
        system=system,
        x0=initial_state(x0, (-0.5, 1.0, 1.2), 3),
        t_span=time_span(t_span, (0.0, 30.0)),
        settings={"h": 1e-3},
        expect=expect_approach if andronov_mayer(A, B) else None,
        params={"A": A, "B": B},
        description="Watt governor with dry friction: sliding phases onto a globally stable rest segment",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "andronov_mayer": andronov_mayer(A, B),
            "rest_segment": "{y1 = 0, y3 = 0, |y2| <= 1}",
            "on_rest_segment": on_rest_segment,
            "distance_to_rest_segment": distance_to_rest_segment,
            "sliding_field": sliding_field,
            "classify": classify,
        },
    )
