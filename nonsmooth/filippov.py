"""The plain Filippov form: two vector fields and a switching function.

::

    x' = F1(t, x)   if H(t, x) > 0,        x' = F2(t, x)   if H(t, x) < 0,

with Filippov's convex hull ``x' ∈ co{F1, F2}`` on ``H = 0``. This is the form of
problems not written as a Lur'e system (the optimal-control example of the paper).

It is the Lur'e system with one relay in ``[0, 1]``::

    x' = F2 + (F1 − F2) λ,     y = H,     λ ∈ Relay(0, 1)(y),

(``λ = 1`` gives ``F1`` for ``H > 0``, ``λ = 0`` gives ``F2`` for ``H < 0``), and
:class:`FilippovSystem` exposes exactly that through the callable interface of
:class:`~nonsmooth.NonlinearSystem` (``f``, ``G_at``, ``g``, ``jac_g_at``, ...), so
the event-driven reference, the regularized solver and the time-stepping engine
all accept it. On sliding, the equivalent control is Filippov's weight
``λ = H_x F2 / (H_x F2 − H_x F1)``, and the sliding field ``λ F1 + (1 − λ) F2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import ProblemError
from .laws import Relay
from .systems import _fd_jacobian


@dataclass(frozen=True, eq=False)
class FilippovSystem:
    """``x' = F1(t, x)`` where ``H(t, x) > 0``, ``x' = F2(t, x)`` where ``H(t, x) < 0``.

    Parameters
    ----------
    F1, F2 : callable ``(t, x) -> (n,)``
        The vector fields on the sides ``H > 0`` and ``H < 0``.
    H : callable ``(t, x) -> float``
        Switching function; the switching surface is ``H = 0``.
    dH : callable ``(t, x) -> (n,)``, optional
        Gradient of ``H`` with respect to ``x`` (central finite differences otherwise).
    name : str, optional

    Notes
    -----
    As a Lur'e system: ``f = F2``, ``G = (F1 − F2)`` as an ``(n, 1)`` column,
    ``g = (H,)``, ``law = Relay(0, 1)``, ``D = 0``.
    """

    F1: Callable
    F2: Callable
    H: Callable
    dH: Callable | None = None
    name: str = ""

    def __post_init__(self):
        for nm in ("F1", "F2", "H"):
            if not callable(getattr(self, nm)):
                raise ProblemError(f"{nm} must be a callable (t, x) -> array")
        if self.dH is not None and not callable(self.dH):
            raise ProblemError("dH must be a callable (t, x) -> (n,) gradient of H, or None")

    is_linear = False

    #: λ = 1 selects F1 (H > 0), λ = 0 selects F2 (H < 0).
    law = Relay(0.0, 1.0)

    def dimensions(self, x0: np.ndarray) -> tuple[int, int]:
        """(n, 1), checking the shapes returned at ``x0``."""
        n = x0.size
        for nm in ("F1", "F2"):
            v = np.asarray(getattr(self, nm)(0.0, x0), dtype=float)
            if v.shape != (n,):
                raise ProblemError(f"{nm}(t, x) must return shape ({n},) for x of length {n}, got {v.shape}")
        h = np.asarray(self.H(0.0, x0), dtype=float)
        if h.size != 1:
            raise ProblemError(f"H(t, x) must return a scalar, got shape {h.shape}")
        if self.dH is not None:
            d = np.asarray(self.dH(0.0, x0), dtype=float).reshape(-1)
            if d.shape != (n,):
                raise ProblemError(f"dH(t, x) must return shape ({n},), got {d.shape}")
        return n, 1

    args = None

    # The evaluation interface of NonlinearSystem.
    def f_at(self, t, x):
        return np.asarray(self.F2(t, x), dtype=float)

    def G_at(self, t, x):
        return (np.asarray(self.F1(t, x), dtype=float) - np.asarray(self.F2(t, x), dtype=float)).reshape(-1, 1)

    def g_at(self, t, x):
        return np.atleast_1d(np.asarray(self.H(t, x), dtype=float)).reshape(1)

    def D_matrix(self, m: int) -> np.ndarray:
        return np.zeros((m, m))

    def law_arrays(self, m: int, t: float = 0.0):
        return self.law.arrays(m, t)

    def jac_f_at(self, t, x):
        return _fd_jacobian(self.f_at, t, x)

    def jac_g_at(self, t, x):
        if self.dH is not None:
            return np.asarray(self.dH(t, x), dtype=float).reshape(1, -1)
        return _fd_jacobian(self.g_at, t, x)

    def jac_G_at(self, t, x, lam):
        """``∂((F1 − F2) λ)/∂x`` by finite differences."""
        return _fd_jacobian(lambda tt, xx: self.G_at(tt, xx) @ np.atleast_1d(lam), t, x)

    def with_law(self, law):
        """Itself for ``Relay(0, 1)`` (e.g. ``law.filippov()``); any other law is an error."""
        if law == self.law:
            return self
        raise ProblemError("a FilippovSystem's law is fixed (Relay(0, 1) selecting F1 or F2); "
                           "write the problem as a NonlinearSystem to change the set-valued law")
