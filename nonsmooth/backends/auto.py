"""``backend="auto"``: pick a concrete backend from the problem's structure.

Policy (documented, deterministic for a given installation):

1. ``m = 1`` → ``closed_form`` (exact, ≈1 µs);
2. otherwise → ``lemke`` (complementary pivoting, compiled with numba): it solves
   every P-matrix LCP, symmetric or not, monotone or not, and box VIs through
   the ``2m`` reduction, to machine precision.

The choice is recorded: the result's ``backend`` is the picked name and
``extras["auto"]`` says why.
"""

from __future__ import annotations

from ..onestep import DEFAULT_TOL, BoxVI, OneStepResult
from .base import Backend, Capabilities, Prepared


def choose(problem: BoxVI) -> tuple[str, str]:
    """(backend name, reason) for ``problem``."""
    if problem.size == 1:
        return "closed_form", "m = 1: exact formula"
    return "lemke", f"m = {problem.size}: complementary pivoting (handles any P-matrix, monotone or not)"


class AutoBackend(Backend):
    """Chooses a backend per problem (see :func:`choose`)."""

    name = "auto"
    summary = "closed_form for m = 1, lemke otherwise; records the pick"
    capabilities = Capabilities()

    def prepare(self, M, lb, ub, *, tol: float = DEFAULT_TOL, warm_start: bool = True) -> Prepared:
        import numpy as np

        probe = BoxVI.from_arrays(M, np.zeros(np.shape(M)[0]), lb, ub)
        prepared = self._delegate(probe).prepare(M, lb, ub, tol=tol, warm_start=warm_start)
        prepared.notes["auto"] = choose(probe)[1]
        return prepared

    def solve(self, problem: BoxVI, *, tol: float = DEFAULT_TOL, z0=None) -> OneStepResult:
        name, reason = choose(problem)
        result = self._backend(name).solve(problem, tol=tol, z0=z0)
        result.extras.setdefault("auto", reason)
        return result

    def _delegate(self, problem: BoxVI) -> Backend:
        return self._backend(choose(problem)[0])

    def _backend(self, name: str) -> Backend:
        """The picked backend, built once per name (the Newton loop asks every iteration)."""
        cache = self.__dict__.setdefault("_instances", {})
        if name not in cache:
            from . import get_backend

            cache[name] = get_backend(name, **({} if self.time_limit is None else {"time_limit": self.time_limit}))
        return cache[name]
