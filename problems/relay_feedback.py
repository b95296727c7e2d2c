r"""Piiroinen–Kuznetsov's relay feedback system (their eq. 32), a benchmark with sliding periodic motion."""

from __future__ import annotations

import numpy as np

from nonsmooth.laws import Sign
from nonsmooth.registry import Problem
from nonsmooth.systems import LinearSystem

from ._common import initial_state, positive, real, time_span

#: Amplitudes of the periodic orbit for the default parameters (per state: min, max).
ORBIT_BOX = ((-0.01258, 0.01258), (-1.1848, 1.1848), (-2.7004, 2.7004))

REFERENCE = (
    "Piiroinen & Kuznetsov, 'An event-driven method to simulate Filippov systems with accurate computing "
    "of sliding motions', ACM TOMS 34(3) (2008), eq. (32); di Bernardo, Johansson, Vasca (2001)"
)

EQUATIONS = """\
x' = A x − b sgn(x1)
A = [[−(2ξω+1), 1, 0], [−(2ξω+ω²), 0, 1], [−ω², 0, 0]],   b = (1, −2σ, 1)"""


def sliding_region(x, tol: float = 0.0) -> bool:
    """Whether ``x`` is in the sliding set ``{x1 = 0, |x2| ≤ 1}`` (``x1' = x2 − λ``, ``λ ∈ [−1, 1]``)."""
    x = np.asarray(x, dtype=float)
    return bool(abs(x[0]) <= tol and abs(x[1]) <= 1.0 + tol)


def sliding_field(x, *, sigma: float) -> np.ndarray:
    """The sliding motion on ``x1 = 0`` (``λ = x2``): ``(0, x3 + 2σ x2, −x2)``."""
    x = np.asarray(x, dtype=float)
    return np.array([0.0, x[2] + 2.0 * sigma * x[1], -x[1]])


def _expect_orbit(box):
    def expect(result) -> str | None:
        tail = result.x[result.t >= result.t[0] + 0.5 * (result.t[-1] - result.t[0])]
        amplitude = np.max(np.abs(tail), axis=0)
        if not np.all(np.abs(amplitude / np.array(box)[:, 1] - 1.0) < 0.1):
            return (f"the run should settle on the periodic orbit with amplitudes {np.array(box)[:, 1]}, "
                    f"it has {np.round(amplitude, 5)} over its second half")
        return None

    return expect


def relay_feedback(
    *, omega: float = 25.0, xi: float = 0.05, sigma: float = 1.0, x0=None, t_span=None
) -> Problem:
    r"""Third-order relay feedback system ``x' = Ax − b sgn(x1)``.

    .. math::

        A = \begin{pmatrix} -(2\xi\omega + 1) & 1 & 0 \\
                            -(2\xi\omega + \omega^2) & 0 & 1 \\
                            -\omega^2 & 0 & 0 \end{pmatrix},
        \qquad b = \begin{pmatrix} 1 \\ -2\sigma \\ 1 \end{pmatrix},
        \qquad \dot x = A x - b\,\lambda, \quad \lambda \in \operatorname{Sign}(x_1)

    On ``x1 = 0`` the relay slides while ``|x2| ≤ 1`` (``λ = x2``) with
    ``x2' = x3 + 2σ x2``, ``x3' = −x2`` (:func:`sliding_field`), unstable for
    ``σ > 0``. The origin is the only equilibrium (a pseudo-equilibrium on the
    sliding set). The system is symmetric under ``x → −x``.

    For the default parameters the solution from ``x0`` settles on a stable
    symmetric periodic orbit with sliding: per half period a sequence of short
    sliding episodes and one long one (≈ 1.242 time units), period
    ≈ 5.962 and ``|x1| ≤ 0.0126``, ``|x2| ≤ 1.185``, ``|x3| ≤ 2.70`` (measured
    with implicit Euler at ``h = 1e-5``; ``h = 1e-3`` gives the period within 0.2%).

    Parameters
    ----------
    omega, xi, sigma : float
        ω = 25, ξ = 0.05, σ = 1 (Piiroinen–Kuznetsov's values).
    x0 : (3,) array_like, optional
        Default ``(0, −0.001, −0.02)``.
    t_span : (t0, t1), optional
        Default ``(0, 20)``.

    Notes
    -----
    ``problem.facts``: ``equilibrium`` (origin), ``period`` (≈ 5.962, measured),
    ``long_sliding_time`` (≈ 1.242, measured), ``orbit_box`` (measured), and the
    callables ``sliding_region(x, tol)``, ``sliding_field(x, sigma=)``.
    """
    omega, xi, sigma = positive(omega, "omega"), real(xi, "xi"), real(sigma, "sigma")
    A = [
        [-(2 * xi * omega + 1.0), 1.0, 0.0],
        [-(2 * xi * omega + omega**2), 0.0, 1.0],
        [-(omega**2), 0.0, 0.0],
    ]
    b = np.array([1.0, -2.0 * sigma, 1.0])
    system = LinearSystem(A=A, B=-b.reshape(3, 1), C=[[1.0, 0.0, 0.0]], law=Sign())
    return Problem(
        name="relay_feedback",
        state_names=("x1", "x2", "x3"),
        system=system,
        x0=initial_state(x0, (0.0, -0.001, -0.02), 3),
        t_span=time_span(t_span, (0.0, 20.0)),
        settings={"h": 1e-3},
        expect=_expect_orbit(ORBIT_BOX) if (omega, xi, sigma) == (25.0, 0.05, 1.0) else None,
        params={"omega": omega, "xi": xi, "sigma": sigma},
        description="Relay feedback system: a stable periodic orbit with sliding segments",
        reference=REFERENCE,
        equations=EQUATIONS,
        facts={
            "equilibrium": np.zeros(3),
            "period": 5.9618,
            "long_sliding_time": 1.242,
            "orbit_box": ORBIT_BOX,
            "sliding_region": sliding_region,
            "sliding_field": sliding_field,
        },
    )
