"""``solve_relay`` and ``solve_lcp``: one one-step problem, solved by a named backend.

Above :mod:`nonsmooth.onestep` (the problem types, which the backends import)
and :mod:`nonsmooth.backends`, so that neither imports the other lazily.
"""

from __future__ import annotations

from .backends import get_backend
from .onestep import DEFAULT_TOL, BoxVI, OneStepResult


def _backend(backend, time_limit, options):
    if time_limit is not None:
        options = {**options, "time_limit": time_limit}
    return get_backend(backend, **options)


def solve_relay(M, q, lb, ub, backend: str = "auto", *, tol: float = DEFAULT_TOL, time_limit: float | None = None,
                **options) -> OneStepResult:
    """Solve the box VI ``w = Mz + q, −w ∈ N_[lb,ub](z)``.

    Parameters
    ----------
    M, q, lb, ub : array_like
        Problem data (bounds may be infinite; scalars broadcast).
    backend : str
        A name from :func:`nonsmooth.backends.available` or ``"auto"``.
    tol : float
        Acceptance threshold on the scaled natural residual.
    time_limit : float, optional
        Seconds allowed for the solve (every backend; native solvers that cannot stop
        themselves run in a worker process killed at the limit). Past it the result's
        status is ``Status.TIME_LIMIT`` (no answer), never a hang.
    **options
        Options of the chosen backend (a misspelt option is an error).

    Examples
    --------
    >>> import nonsmooth
    >>> r = nonsmooth.solve_relay([[2.0]], [-1.0], -1.0, 1.0)
    >>> r.success, float(r.z[0])
    (True, 0.5)
    """
    problem = BoxVI.from_arrays(M, q, lb, ub)
    return _backend(backend, time_limit, options).solve(problem, tol=tol)


def solve_lcp(M, q, backend: str = "auto", *, tol: float = DEFAULT_TOL, time_limit: float | None = None,
              **options) -> OneStepResult:
    """Solve the LCP ``z ≥ 0, w = Mz + q ≥ 0, zᵀw = 0`` (``tol``, ``time_limit``, options: as :func:`solve_relay`).

    Examples
    --------
    >>> import nonsmooth
    >>> r = nonsmooth.solve_lcp([[0, -1, 2], [2, 0, -2], [-1, 1, 0]], [-3, 6, -1], backend="lemke")
    >>> r.z.round(12).tolist()
    [0.0, 1.0, 3.0]
    """
    return _backend(backend, time_limit, options).solve(BoxVI.lcp(M, q), tol=tol)
