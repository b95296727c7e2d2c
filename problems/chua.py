r"""Chua's circuit with a discontinuous characteristic, and its hidden attractor."""

from __future__ import annotations

import numpy as np

from nonsmooth.laws import Sign
from nonsmooth.registry import Problem
from nonsmooth.systems import LinearSystem

from ._common import PAPER, initial_state, real, time_span

REFERENCE = (
    PAPER + ", §9.4.2 'Numerical modeling of Chua system', system (chua); "
    "Kuznetsov, Kuznetsova, Leonov, Vagaitsev (2013); start point: docs/problems_notes.md"
)

EQUATIONS = """\
x1' ∈ −α(m1 + 1) x1 + α x2 − α(m0 − m1) Sign(x1)
x2' = x1 − x2 + x3
x3' = −β x2 − γ x3"""

#: A point on the hidden attractor for the paper's parameters (found by harmonic
#: balance and continuation, then refined to the exact symmetric cycle of the
#: piecewise-linear Filippov flow; see docs/problems_notes.md).
HIDDEN_START = (3.51871106, 0.92050280, -5.69769185)

#: The classical start point of the smooth Chua system's hidden attractor with
#: these parameters; here it falls to the stable origin.
CLASSICAL_SMOOTH_START = (5.8914, 0.3670, -8.3941)


def equilibria(*, alpha: float, beta: float, gamma: float, m0: float, m1: float) -> np.ndarray:
    """The equilibria, rows ``(x1, x2, x3)``: the origin (``λ = 0``) and ``±E``.

    Off ``x1 = 0``: ``x2 = γ x1/(β + γ)``, ``x3 = −β x2/γ`` and
    ``x1 = ±(m0 − m1)/(γ/(β + γ) − m1 − 1)`` when that is positive.
    """
    rows = [np.zeros(3)]
    k = gamma / (beta + gamma) - m1 - 1.0
    if k != 0 and (m0 - m1) / k > 0:
        x1 = (m0 - m1) / k
        x2 = gamma * x1 / (beta + gamma)
        e = np.array([x1, x2, -beta * x2 / gamma])
        rows += [e, -e]
    return np.array(rows)


#: The box of the hidden attractor for the paper's parameters (per component ``(lo, hi)``).
ATTRACTOR_BOX = ((-3.8395, 3.8395), (-1.6035, 1.6035), (-7.2139, 7.2139))
#: What the codes of :func:`classify` mean.
CLASSES = ("origin", "hidden attractor", "diverges", "undecided", "failed")
#: Beyond this (max norm) a run is diverging: the attractor stays inside ``|x| ≤ 7.3``, the saddle-foci at 6.6.
DIVERGED = 100.0


def classify(batch, tol: float = 1e-2) -> np.ndarray:
    """Sweep outcome: where each start of a Chua batch goes (codes into :data:`CLASSES`), for the paper's parameters.

    Over the summary window (``summary_from`` on; a sweep's default is the last tenth of the run):
    0 — origin: within ``tol`` of it throughout; 1 — hidden attractor: inside the attractor's box
    (5 % margin) throughout, still oscillating (``x1`` spans more than 1); 2 — diverges: the final state
    beyond :data:`DIVERGED` or not finite; 3 — undecided: none of these by the end of the run;
    4 — the run failed otherwise.
    """
    box = 1.05 * np.array([hi for _, hi in ATTRACTOR_BOX])
    with np.errstate(invalid="ignore", over="ignore"):
        reach = np.maximum(np.abs(batch.x_max), np.abs(batch.x_min))
        finite = np.all(np.isfinite(batch.x_final), axis=1)
        diverged = ~finite | (np.max(np.abs(np.where(finite[:, None], batch.x_final, 0.0)), axis=1) > DIVERGED)
        diverged |= np.array([str(st) == "nonfinite" for st in batch.status])
        origin = batch.success & np.all(reach <= tol, axis=1)
        hidden = batch.success & np.all(reach <= box, axis=1) & (batch.x_max[:, 0] - batch.x_min[:, 0] > 1.0)
    codes = np.where(diverged, 2, np.where(origin, 0, np.where(hidden, 1, np.where(batch.success, 3, 4))))
    return codes.astype(np.int8)


classify.labels = CLASSES


def expect_hidden_attractor(result) -> str | None:
    """A run from the hidden start should stay on the attractor: away from the origin, inside its box."""
    tail = result.x[result.t >= result.t[0] + 0.8 * (result.t[-1] - result.t[0])]
    spread = float(np.max(np.ptp(tail, axis=0)))
    if spread < 0.1:
        where = "at the origin" if np.max(np.abs(tail[-1])) < 0.1 else f"at {np.round(tail[-1], 4)}"
        return (f"the run settled {where} instead of staying on the hidden attractor "
                "(θ = 1 damps it away: use theta=0.5 and h <= 1e-3, the problem's settings)")
    return None


def chua(
    *,
    alpha: float = 8.4562,
    beta: float = 12.0732,
    gamma: float = 0.0052,
    m0: float = -0.1768,
    m1: float = -1.1468,
    x0=None,
    t_span=None,
) -> Problem:
    r"""Chua's system with the discontinuous characteristic ``m1 x1 + (m0 − m1) Sign(x1)``.

    .. math::

        \dot x_1 \in -\alpha(m_1 + 1) x_1 + \alpha x_2 - \alpha(m_0 - m_1)\operatorname{Sign}(x_1), \quad
        \dot x_2 = x_1 - x_2 + x_3, \quad
        \dot x_3 = -\beta x_2 - \gamma x_3

    Lur'e form: ``x' = P x + q λ``, ``σ = x1``, ``λ ∈ Sign(σ)``, with
    ``P = [[−α(m1 + 1), α, 0], [1, −1, 1], [0, −β, −γ]]`` and
    ``q = (−α(m0 − m1), 0, 0)ᵀ``. On ``x1 = 0`` Filippov sliding needs
    ``|x2| ≤ m0 − m1``.

    For the paper's parameters the equilibria are the origin, which is stable
    (every start near it slides into it), and two saddle-foci
    ``±(6.5883, 0.0028, −6.5855)`` whose one-dimensional unstable manifolds go
    to the origin and to infinity. The attractor is *hidden*: its basin does
    not meet small neighbourhoods of the equilibria. The default start lies on
    it: a symmetric cycle of period ≈ 2.44897 crossing ``x1 = 0`` transversally
    at ``±(0, 1.20877, 4.67636)`` (Floquet multipliers ≈ 0.571, 0.037), inside
    the box ``|x1| ≤ 3.8395, |x2| ≤ 1.6035, |x3| ≤ 7.2139``. The start point
    classical for the *smooth* Chua system with these parameters,
    ``(5.8914, 0.3670, −8.3941)``, falls to the origin here.

    The cycle passes close to the sliding boundary ``|x2| = 0.97``: implicit
    Euler (θ = 1) keeps it only for ``h ≲ 5e-4`` (with ``h = 1e-3`` its
    numerical dissipation pushes the crossing into the sliding set and the
    solution slides to the origin); θ = 1/2 keeps it up to ``h ≈ 5e-3``.

    Parameters
    ----------
    alpha, beta, gamma, m0, m1 : float
        The paper's values 8.4562, 12.0732, 0.0052, −0.1768, −1.1468.
    x0 : (3,) array_like, optional
        Default :data:`HIDDEN_START` (on the hidden attractor for the default
        parameters; for other parameters it is just a start point).
    t_span : (t0, t1), optional
        Default ``(0, 100)``.

    Notes
    -----
    ``problem.facts``: ``equilibria`` (3×3), ``attractor_box`` (per component
    ``(lo, hi)``), ``cycle_period``, ``cycle_crossing``, ``hidden_start``,
    ``classical_smooth_start``, ``sliding_bound`` (``m0 − m1``), ``classify`` (the sweep
    outcome :func:`classify`: origin / hidden attractor / diverges). The facts
    about the attractor hold for the default parameters only.
    """
    alpha, beta, gamma = real(alpha, "alpha"), real(beta, "beta"), real(gamma, "gamma")
    m0, m1 = real(m0, "m0"), real(m1, "m1")
    system = LinearSystem(
        A=[[-alpha * (m1 + 1.0), alpha, 0.0], [1.0, -1.0, 1.0], [0.0, -beta, -gamma]],
        B=[[-alpha * (m0 - m1)], [0.0], [0.0]],
        C=[[1.0, 0.0, 0.0]],
        law=Sign(),
    )
    return Problem(
        name="chua",
        state_names=("x1", "x2", "x3"),
        system=system,
        x0=initial_state(x0, HIDDEN_START, 3),
        t_span=time_span(t_span, (0.0, 100.0)),
        settings={"h": 1e-3, "theta": 0.5},
        expect=expect_hidden_attractor if x0 is None else None,
        params={"alpha": alpha, "beta": beta, "gamma": gamma, "m0": m0, "m1": m1},
        description="Chua's circuit with a discontinuous characteristic: a hidden attractor beside a stable origin",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "equilibria": equilibria(alpha=alpha, beta=beta, gamma=gamma, m0=m0, m1=m1),
            "attractor_box": ATTRACTOR_BOX,
            "cycle_period": 2.448967,
            "cycle_crossing": (0.0, 1.20876858, 4.67636334),
            "hidden_start": HIDDEN_START,
            "classical_smooth_start": CLASSICAL_SMOOTH_START,
            "sliding_bound": m0 - m1,
            "classify": classify,
        },
    )
