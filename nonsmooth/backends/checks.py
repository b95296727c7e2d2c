"""The backend contract as a reusable check (the idea of scikit-learn's ``check_estimator``).

:func:`check_backend` runs a small battery on one backend and raises
``AssertionError`` with a precise message at the first failure:

1. options are typed: a misspelt option is a :class:`~nonsmooth.errors.ProblemError`;
2. capabilities are honoured: every battery problem the declared
   :class:`~nonsmooth.backends.base.Capabilities` exclude, or that
   ``rejection()`` refuses, raises :class:`~nonsmooth.errors.BackendRejected`
   naming the backends that can solve it; every other one is attempted;
3. accepted problems with a unique solution are solved (residual ≤ ``tol``,
   ``z`` equal to the known solution), without modifying the caller's arrays;
4. a prepared backend solving a sequence of ``q`` gives what fresh solves give;
5. an infeasible LCP is never reported as solved;
6. ``time_limit=`` is accepted (seconds per solve, honoured by every backend) and a
   non-positive one is a ProblemError naming it.

Use it on a new backend in its own test::

    from nonsmooth.backends.checks import check_backend
    def test_contract():
        check_backend("my_backend")
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import BackendRejected, ProblemError
from ..onestep import DEFAULT_TOL, BoxVI, Status
from .base import Backend

INF = np.inf


@dataclass(frozen=True)
class _Probe:
    name: str
    problem: BoxVI
    z: np.ndarray | None  # the unique solution, or None for an infeasible problem


def _probe(name, M, z, w, lb, ub) -> _Probe:
    """A problem built from its solution: ``q = w − M z``."""
    M, z = np.array(M, dtype=float), np.array(z, dtype=float)
    return _Probe(name, BoxVI.from_arrays(M, np.array(w, dtype=float) - M @ z, lb, ub), z)


def battery() -> list[_Probe]:
    """The problems of the check: every kind a capability can exclude, each with a unique solution."""
    rng = np.random.default_rng(7)
    A = rng.standard_normal((13, 13))
    spd13 = A @ A.T / 13 + np.eye(13)
    z13 = np.where(np.arange(13) % 2 == 0, rng.uniform(0.5, 1.5, 13), 0.0)
    w13 = np.where(z13 > 0, 0.0, rng.uniform(0.5, 1.5, 13))
    return [
        _probe("lcp_1x1", [[2.0]], [0.5], [0.0], 0.0, INF),
        _probe("lcp_spd", [[2, 1], [1, 2]], [4 / 3, 7 / 3], [0, 0], 0.0, INF),
        _probe("lcp_spd_active", [[4, 1, 0], [1, 3, 1], [0, 1, 2]], [1, 0, 0.5], [0, 2, 0], 0.0, INF),
        _probe("box_spd", [[4, 1, 0], [1, 3, 1], [0, 1, 2]], [1, -0.5, 0.25], [-1, 0, 0], -1.0, 1.0),
        _probe("box_spd_one_sided", [[2, 1], [1, 2]], [1, 0], [-1, 1], [-INF, 0], [1, INF]),
        _probe("lcp_nonsymmetric_pd", [[2, 1], [-1, 2]], [0, 0.5], [0.5, 0], 0.0, INF),
        _probe("box_nonsymmetric_pd", [[2, 1], [-1, 2]], [1, 0.25], [-1.5, 0], -1.0, 1.0),
        _probe("lcp_p_matrix_indefinite", [[1, 4], [0, 1]], [0, 1], [3, 0], 0.0, INF),
        _probe("lcp_spd_m13", spd13, z13, w13, 0.0, INF),
    ]


def infeasible_battery() -> list[_Probe]:
    """Infeasible LCPs (``w`` cannot be made nonnegative), symmetric PSD so that every kind of backend may take one."""
    return [
        _Probe("lcp_infeasible_1x1", BoxVI.lcp([[0.0]], [-1.0]), None),
        _Probe("lcp_infeasible_psd", BoxVI.lcp([[1.0, -1.0], [-1.0, 1.0]], [-1.0, -1.0]), None),
    ]


def _declared_reason(backend, problem: BoxVI) -> str | None:
    """Why the declared capabilities exclude ``problem``: the base rule, not a subclass override."""
    return Backend.rejection(backend, problem)


def _fail(backend, what: str) -> AssertionError:
    return AssertionError(f"backend {backend.name!r}: {what}")


def _expect_rejected(backend, probe: _Probe, why: str) -> None:
    try:
        backend.solve(probe.problem)
    except BackendRejected as exc:
        if "Backends that can" not in str(exc):
            raise _fail(backend, f"rejected {probe.name} ({why}) without naming alternatives: {exc}") from None
        return
    raise _fail(backend, f"accepted {probe.name} although {why}; it must raise BackendRejected")


def _check_options(backend) -> None:
    try:
        type(backend)(no_such_option=1)
    except ProblemError as exc:
        if "no_such_option" not in str(exc):
            raise _fail(backend, f"the error for a misspelt option does not name it: {exc}") from None
        return
    except Exception as exc:
        raise _fail(backend, f"a misspelt option raised {type(exc).__name__}, not ProblemError: {exc}") from None
    raise _fail(backend, "a misspelt option (no_such_option=1) was accepted silently")


def _check_solves(backend, tol: float) -> list[_Probe]:
    accepted = []
    for probe in battery():
        declared = _declared_reason(backend, probe.problem)
        reason = backend.rejection(probe.problem)
        if declared is not None or reason is not None:
            _expect_rejected(backend, probe, declared or reason)
            continue
        accepted.append(probe)
        p = probe.problem
        before = [a.copy() for a in (p.M, p.q, p.lb, p.ub)]
        try:
            result = backend.solve(p, tol=tol)
        except BackendRejected as exc:
            raise _fail(backend, f"rejection() accepts {probe.name} but solve raised BackendRejected: {exc}") from None
        if any(not np.array_equal(a, b) for a, b in zip(before, (p.M, p.q, p.lb, p.ub))):
            raise _fail(backend, f"solving {probe.name} modified the caller's M, q, lb or ub")
        if not result.success or result.residual > tol:
            raise _fail(backend, f"did not solve {probe.name}: status {result.status.value}, residual "
                                 f"{result.residual:.3g} (tol {tol:g}), message {result.message!r}")
        if not np.allclose(result.z, probe.z, rtol=1e-6, atol=1e-6):
            raise _fail(backend, f"{probe.name}: z = {result.z} but the unique solution is {probe.z}")
    return accepted


def _check_prepared(backend, accepted: list[_Probe], tol: float) -> None:
    rng = np.random.default_rng(3)
    for probe in accepted[:3]:
        p = probe.problem
        prepared = backend.prepare(p.M, p.lb, p.ub, tol=tol)
        for k in range(4):
            q = p.q + (rng.standard_normal(p.size) if k else 0.0)
            warm = prepared.solve(q)
            fresh = backend.solve(BoxVI(p.M, q, p.lb, p.ub), tol=tol)
            if warm.success != fresh.success:
                raise _fail(backend, f"{probe.name}, q #{k}: prepared solve {warm.status.value} but fresh solve "
                                     f"{fresh.status.value}")
            if fresh.success and not np.allclose(warm.z, fresh.z, rtol=1e-6, atol=1e-6):
                raise _fail(backend, f"{probe.name}, q #{k}: prepared z = {warm.z} differs from fresh z = {fresh.z}")


def _check_infeasible(backend, tol: float) -> None:
    for probe in infeasible_battery():
        if _declared_reason(backend, probe.problem) is not None or backend.rejection(probe.problem) is not None:
            continue
        result = backend.solve(probe.problem, tol=tol)
        if result.success or result.status is Status.SOLVED:
            raise _fail(backend, f"reported the infeasible {probe.name} as solved (z = {result.z})")


def _check_time_limit(backend, tol: float) -> None:
    try:
        limited = type(backend)(time_limit=30.0)
    except ProblemError as exc:
        raise _fail(backend, f"time_limit=30.0 was refused: {exc}") from None
    probe = battery()[0]
    if backend.rejection(probe.problem) is None:
        result = limited.solve(probe.problem, tol=tol)
        if not result.success:
            raise _fail(backend, f"with time_limit=30 did not solve {probe.name}: {result.status.value} "
                                 f"{result.message}")
    try:
        type(backend)(time_limit=-1.0)
    except ProblemError as exc:
        if "time_limit" not in str(exc):
            raise _fail(backend, f"the error for time_limit=-1 does not name it: {exc}") from None
        return
    raise _fail(backend, "time_limit=-1 was accepted")


def check_backend(backend, *, tol: float = DEFAULT_TOL) -> None:
    """Run the contract battery on ``backend`` (a registry name or an instance).

    Raises
    ------
    AssertionError
        At the first broken rule, naming the backend, the problem and what went wrong.
    BackendNotAvailable
        ``backend`` is a name whose package is not installed.
    """
    from . import get_backend

    instance = get_backend(backend) if isinstance(backend, str) else backend
    _check_options(instance)
    accepted = _check_solves(instance, tol)
    if not accepted:
        raise _fail(instance, "accepted none of the battery's problems")
    _check_prepared(instance, accepted, tol)
    _check_infeasible(instance, tol)
    _check_time_limit(instance, tol)
