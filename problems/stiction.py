r"""Coulomb friction with stiction: static friction exceeding dynamic friction."""

from __future__ import annotations

import math

from nonsmooth.errors import ProblemError
from nonsmooth.laws import Stiction
from nonsmooth.registry import Problem
from nonsmooth.systems import LinearSystem

from ._common import PAPER, initial_state, positive, time_span

REFERENCE = (
    PAPER + ", §9.2 'Differential equations with discontinuous right-hand sides', system (syscontrol) "
    "with φ(0) = [−α, α]; Gelig, Leonov, Yakubovich (1978)"
)

EQUATIONS = """\
x1' = x2
x2' = −k x1 − φ(x2),   φ(σ) = sign σ (σ ≠ 0),  φ(0) = [−α, α],  α > 1"""


def stuck_set(*, alpha: float, k: float, concept: str = "gly") -> tuple[float, float]:
    """Interval of positions ``x1`` at which a body at rest (``x2 = 0``) stays at rest.

    The spring force ``k x1`` must be balanced by the friction at rest:
    ``|k x1| ≤ α`` for the GLY inclusion (static interval ``[−α, α]``),
    ``|k x1| ≤ 1`` for Filippov and Aizerman–Pyatnitskiy, which see only the
    dynamic values ``±1``.
    """
    if concept not in ("gly", "filippov"):
        raise ProblemError(f"concept must be 'gly' or 'filippov', got {concept!r}")
    bound = (alpha if concept == "gly" else 1.0) / k
    return (-bound, bound)


def filippov_rest_position(x1_0: float, *, k: float) -> float:
    """Where the Filippov solution started at rest at ``x1_0`` with ``1 < k x1_0 ≤ 3`` stops.

    It slips with ``x2 < 0`` (friction ``+1``): ``x2' = −k x1 + 1``, a half
    oscillation of period ``π/√k`` about ``x1 = 1/k`` that ends at rest at
    ``2/k − x1_0``, where ``|k x1| = |2 − k x1_0| ≤ 1`` holds it stuck.
    """
    if not 1.0 < k * x1_0 <= 3.0:
        raise ProblemError(f"filippov_rest_position needs 1 < k*x1_0 <= 3, got k*x1_0 = {k * x1_0:g}")
    return 2.0 / k - x1_0


def _expect_stuck(stuck):
    def expect(result) -> str | None:
        x1, x2 = result.x[-1]
        if x2 != 0.0 or not stuck[0] <= x1 <= stuck[1]:
            return f"the mass should end at rest inside the GLY stuck set {stuck}, it ends at x = ({x1:.4g}, {x2:.4g})"
        return None

    return expect


def stiction(*, alpha: float = 1.5, k: float = 1.0, x0=None, t_span=None) -> Problem:
    r"""Mass–spring on a surface with dry friction whose static value exceeds the dynamic one.

    An instance of the paper's ``x' = Ax + bφ(σ)``, ``σ = c*x``:

    .. math::

        \dot x_1 = x_2, \qquad \dot x_2 = -k x_1 - \varphi(x_2), \qquad
        \varphi(\sigma) = \begin{cases} \operatorname{sign}\sigma & \sigma \ne 0 \\
                                         [-\alpha, \alpha] & \sigma = 0 \end{cases}

    (unit mass, dynamic friction 1, static friction ``α > 1``), i.e.
    ``A = [[0, 1], [−k, 0]]``, ``b = (0, −1)ᵀ``, ``c = (0, 1)``, law
    ``Stiction(dynamic=(−1, 1), static=(−α, α))``.

    Filippov and Aizerman–Pyatnitskiy use only the values of ``φ`` off
    ``σ = 0``, so for them the law is ``Sign`` (``law.filippov()``) and a body at
    rest stays at rest iff ``|k x1| ≤ 1``; in the GLY inclusion it stays iff
    ``|k x1| ≤ α``. Started at rest with ``1 < |k x1| < α`` (default
    ``x0 = (1.25, 0)``) the GLY solution stays stuck forever while the
    Filippov/AP solution slips through half an oscillation to ``2/k − x1``
    (:func:`filippov_rest_position`; ``0.75`` by default, reached at
    ``t = π/√k``) and sticks there. The GLY step problem at rest is
    ambiguous (stuck and slipping both solve it); the engine's mode policy
    keeps the body stuck.

    Parameters
    ----------
    alpha : float
        Static friction over dynamic friction, ``> 1`` (default 1.5).
    k : float
        Spring constant over mass (default 1).
    x0 : (2,) array_like, optional
        Default ``(1.25/k, 0)``: at rest with ``k x1 = 1.25 ∈ (1, α)``.
    t_span : (t0, t1), optional
        Default ``(0, 10)``.

    Notes
    -----
    ``problem.facts``: ``stuck_set_gly``, ``stuck_set_filippov`` (intervals of
    ``x1``), ``filippov_rest_position`` (for the start, None when outside
    ``1 < k x1 ≤ 3`` or not at rest), ``slip_time`` (``π/√k``), and the
    callables ``stuck_set(alpha=, k=, concept=)``, ``rest_position(x1_0, k=)``.
    """
    alpha, k = positive(alpha, "alpha"), positive(k, "k")
    if alpha <= 1:
        raise ProblemError(f"alpha must be > 1 (static friction exceeding dynamic friction 1), got alpha = {alpha:g}")
    x0 = initial_state(x0, (1.25 / k, 0.0), 2)
    system = LinearSystem(
        A=[[0.0, 1.0], [-k, 0.0]],
        B=[[0.0], [-1.0]],
        C=[[0.0, 1.0]],
        law=Stiction(dynamic=(-1.0, 1.0), static=(-alpha, alpha)),
    )
    rest = filippov_rest_position(x0[0], k=k) if x0[1] == 0 and 1.0 < k * x0[0] <= 3.0 else None
    return Problem(
        name="stiction",
        state_names=("x1", "x2"),
        phase_name="stuck",
        system=system,
        x0=x0,
        t_span=time_span(t_span, (0.0, 10.0)),
        settings={"h": 1e-2},
        expect=_expect_stuck(stuck_set(alpha=alpha, k=k, concept="gly")),
        params={"alpha": alpha, "k": k},
        description="Mass-spring with stiction: GLY keeps it stuck where Filippov/AP let it slip",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "stuck_set_gly": stuck_set(alpha=alpha, k=k, concept="gly"),
            "stuck_set_filippov": stuck_set(alpha=alpha, k=k, concept="filippov"),
            "filippov_rest_position": rest,
            "slip_time": math.pi / math.sqrt(k),
            "stuck_set": stuck_set,
            "rest_position": filippov_rest_position,
        },
    )
