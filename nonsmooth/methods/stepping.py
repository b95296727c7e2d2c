r"""The numpy reference loop: the step core of :mod:`nonsmooth.methods.compiled`, one step at a time in Python.

It is how every one-step backend is exercised on a trajectory. The step is the
same — a provider forms ``(x_free, H, W, q)`` (:class:`LTIProvider`: affine,
constant ``W``; :class:`NewtonProvider`: the Newton linearisation at the
iterate), :class:`StepSolver` solves ``λ ∈ Φ(q + Wλ)`` with the chosen backend,
and ``x = x_free + H λ`` — and so are the residual, the mode policy and the
Newton test, which come from :mod:`nonsmooth.methods.kernels`; on the same
inputs both loops give the same trajectory (to rounding).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..backends import get_backend
from ..backends.enumeration import enumerate_solutions
from ..errors import ProblemError
from ..onestep import BoxVI
from ..systems import call_signature
from . import kernels
from .compiled import (
    EVENTS_PENDING,
    LINEARISATION,
    NEWTON,
    NO_SOLUTION,
    NONFINITE_EVENT,
    NONFINITE_MODEL,
    NONFINITE_STATE,
    OK,
    RESIDUAL,
    SINGULAR,
    StepOutcome,
)

#: Distinct prepared problems kept per run (a time-dependent law gives a new one per bound value).
PREPARED_CACHE_SIZE = 8


class StepSolver:
    """Solves ``λ ∈ Φ(q + Wλ)`` for one step with a backend, and applies the mode policy.

    Monotone laws go to the chosen backend (prepared once per distinct ``W`` and
    bounds when ``W`` is constant, at most :data:`PREPARED_CACHE_SIZE` kept);
    non-monotone laws (Stiction) are enumerated with
    :func:`~nonsmooth.backends.enumeration.enumerate_solutions` whatever backend
    was asked for (no other backend returns every solution); ``name`` then says ``"enum"``.

    ``scale`` (the run's magnitude of ``y`` and ``λ``, ``simulate(scale=)``): the backend is handed the step
    problem divided by it (``q``, the bounds; ``λ`` multiplied back), so its own tolerances, absolute below
    ``‖q‖∞ = 1`` as the one-step API's are, apply to a problem of size one; the modes and the residual use
    ``scale`` directly (:func:`~nonsmooth.methods.kernels.residual_from`).
    """

    def __init__(self, backend, tol: float, constant_W: bool, sign: np.ndarray, scale: float = 1.0):
        self.backend = get_backend(backend) if isinstance(backend, str) else backend
        self.scale = float(scale)
        self.tol = tol
        self.sign = sign
        self.constant_W = constant_W
        self._prepared: OrderedDict = OrderedDict()
        self.name = self.backend.name

    def _prepared_for(self, key, M, lb, ub):
        ck = (key, lb.tobytes(), ub.tobytes())
        prepared = self._prepared.get(ck)
        if prepared is None:
            prepared = self._prepared[ck] = self.backend.prepare(M, lb, ub, tol=self.tol)
            if len(self._prepared) > PREPARED_CACHE_SIZE:
                self._prepared.popitem(last=False)
            self.name = prepared.name
        else:
            self._prepared.move_to_end(ck)
        return prepared

    def solve(self, W, q, tables, r, lam, mode, first: bool, key=None):
        """Solve in place into ``lam``/``mode`` (bounds: row ``r`` of ``tables``).

        Returns ``(code, residual, iterations, ambiguous, message)``.
        """
        lb, ub, slb, sub = (b[r] for b in tables)
        sign, scale = self.sign, self.scale
        M = sign[:, None] * W
        qs = sign * q
        # the backend's problem, of size one: w/s = M (λ/s) + q/s, λ/s in [lb, ub]/s (dividing by 1 is exact)
        qn, lbn, ubn, slbn, subn = qs / scale, lb / scale, ub / scale, slb / scale, sub / scale
        if np.array_equal(slb, lb) and np.array_equal(sub, ub):
            if self.constant_W:
                res = self._prepared_for(key, M, lbn, ubn).solve(qn)
            else:
                res = self.backend.solve(BoxVI(M, qn, lbn, ubn), tol=self.tol)
                self.name = res.backend
            if not res.success:
                msg = f"{res.backend}: {res.status.value} {res.message}".strip()
                return NO_SOLUTION, res.residual, res.iterations, False, msg
            solutions, iterations = res.solutions or (res.z,), res.iterations
        else:
            solutions, iterations = enumerate_solutions(M, qn, lbn, ubn, slbn, subn), 0
            self.name = "enum"
            if not solutions:
                return NO_SOLUTION, np.inf, 0, False, "enum: no solution of the non-monotone step problem"
        Z = np.ascontiguousarray(np.array(solutions, dtype=float).reshape(len(solutions), -1)) * scale
        c = kernels.select(Z, Z.shape[0], M, qs, mode, lam, first, scale) if Z.shape[0] > 1 else 0
        lam[:] = Z[c]
        w = np.empty(qs.shape[0])  # w = M λ + q once, for the modes and the residual (as the compiled loop)
        kernels.affine(M, qs, lam, w)
        size = kernels.problem_size(qs, scale)
        kernels.modes_from(w, mode, kernels.ZERO_TOL * size)
        residual = kernels.residual_from(w, lam, *tables, r, size)
        if not residual <= self.tol:  # verified here, whatever produced the solution
            msg = f"{self.name}: residual {residual:.3g} > tol {self.tol:g}"
            return RESIDUAL, residual, iterations, Z.shape[0] > 1, msg
        return OK, residual, iterations, Z.shape[0] > 1, ""


@dataclass(frozen=True)
class LTIStep:
    """Matrices of one LTI step of size ``h``.

    ``x_free = P x + c0`` (``c0 = h S a`` for a constant ``a``), ``H = h S B``,
    ``W = C H + D``, ``Sh = h S`` (for time-dependent ``a``), ``S = (I − hθA)⁻¹``.
    """

    P: np.ndarray
    c0: np.ndarray
    Bh: np.ndarray
    W: np.ndarray
    Sh: np.ndarray

    @classmethod
    def build(cls, system, h: float, theta: float) -> "LTIStep":
        n, m = system.n, system.m
        A = system.A
        a = np.zeros(n) if callable(system.a) else system.a
        # one solve with (I − hθA) for every right-hand side (a single LAPACK call: they are costly here)
        rhs = np.hstack([np.eye(n) + h * (1.0 - theta) * A, h * a[:, None], h * system.B, h * np.eye(n)])
        sol = np.linalg.solve(np.eye(n) - h * theta * A, rhs)
        P, c0, Bh, Sh = sol[:, :n], sol[:, n], sol[:, n + 1:n + 1 + m], sol[:, n + 1 + m:]
        W = system.C @ Bh + system.D
        return cls(*(np.ascontiguousarray(v) for v in (P, c0, Bh, W, Sh)))


class LTIProvider:
    """The affine LTI step: ``x_free = P x_k + c_k``, ``q = C x_free + e(t_{k+1})``; ``W`` constant."""

    linear = True

    def __init__(self, system, grid, theta: float):
        self.system, self.theta = system, theta
        self.main = LTIStep.build(system, grid.h, theta)
        self.last = self.main if np.isclose(grid.h_last, grid.h, rtol=1e-12, atol=0) else LTIStep.build(
            system, grid.h_last, theta)
        self.n_steps = grid.n_steps

    def begin(self, tk, hk, x):
        return None

    def linearise(self, k, tk, tk1, hk, x, xi, lam, explicit, inputs):
        st = self.last if k == self.n_steps - 1 else self.main
        a_k, a_k1, e_k1 = inputs
        if a_k is None:
            x_free = st.P @ x + st.c0
        else:
            x_free = st.P @ x + st.Sh @ (self.theta * a_k1 + (1.0 - self.theta) * a_k)
        e = self.system.e if e_k1 is None else e_k1
        return OK, x_free, st.Bh, st.W, self.system.C @ x_free + e, ("last" if st is self.last else "main")

    def output(self, t, x, lam, inputs):
        e = self.system.e if inputs[2] is None else inputs[2]
        return self.system.C @ x + e + self.system.D @ lam


class NewtonProvider:
    """The Newton-linearised step of a nonlinear system at the iterate ``x^i`` (see compiled.newton_linearise)."""

    linear = False
    #: Which function returned NaN or inf, when :meth:`linearise` returned ``NONFINITE_MODEL``.
    fault = ""

    def __init__(self, system, m: int, theta: float):
        self.system, self.theta = system, theta
        self.D = system.D_matrix(m)
        self.constant_G = getattr(system, "_G_const", None) is not None

    def begin(self, tk, hk, x):
        return (1.0 - self.theta) * self.system.f_at(tk, x) if self.theta != 1.0 else 0.0

    def linearise(self, k, tk, tk1, hk, x, xi, lam, explicit, inputs):
        sysm = self.system
        n = x.size
        fx = sysm.f_at(tk1, xi)
        gv = sysm.g_at(tk1, xi)
        Gx = sysm.G_at(tk1, xi)
        m = self.D.shape[0]
        for name, value, shape in (("f", fx, (n,)), ("g", gv, (m,)), ("G", Gx, (n, m))):  # before anything uses them
            if value.shape != shape:
                raise ProblemError(f"{name} returned shape {value.shape} at t = {tk1:.6g} (step {k}), expected {shape}")
        Jf, gx = sysm.jac_f_at(tk1, xi), sysm.jac_g_at(tk1, xi)
        for name, value, shape in (("jac_f", Jf, (n, n)), ("jac_g", gx, (m, n))):
            if value.shape != shape:
                raise ProblemError(f"{name} returned shape {value.shape} at t = {tk1:.6g} (step {k}), expected {shape}")
        J = np.eye(n) - hk * self.theta * Jf
        if not self.constant_G:
            J -= hk * sysm.jac_G_at(tk1, xi, lam)
        r = xi - x - hk * (self.theta * fx + explicit)
        if not all(np.all(np.isfinite(v)) for v in (r, J, gv, gx)):
            named = [name for name, value in (("f", fx), ("g", gv), ("jac_f", Jf), ("jac_g", gx), ("G", Gx))
                     if not np.all(np.isfinite(value))]
            self.fault = (f"{named[0]}{call_signature(True, sysm.args)} returned NaN or inf at t = {tk1:.6g}"
                          if named else "")
            return NONFINITE_MODEL, None, None, None, None, None
        try:
            sol = np.linalg.solve(J, np.column_stack([r, hk * Gx]))
        except np.linalg.LinAlgError:
            return SINGULAR, None, None, None, None, None
        x_free, H = xi - sol[:, 0], sol[:, 1:]
        return OK, x_free, H, gx @ H + self.D, gv + gx @ (x_free - xi), None

    def _at_new(self, tk1, x, x_new, explicit):
        """``(f(t⁺, x⁺), G(t⁺, x⁺), explicit as an (n,) array)``: what the step equations need at ``x⁺``."""
        explicit = np.ascontiguousarray(np.broadcast_to(np.asarray(explicit, dtype=float), (x.size,)))
        return self.system.f_at(tk1, x_new), self.system.G_at(tk1, x_new), explicit

    def once_holds(self, tk1, hk, x, x_new, lam, explicit, newton_tol) -> bool:
        """:func:`~nonsmooth.methods.kernels.once_step_holds` at the step's end (``newton="once"``)."""
        fx, Gx, explicit = self._at_new(tk1, x, x_new, explicit)
        floor = newton_tol * (1.0 + float(np.max(np.abs(x_new))))
        return bool(kernels.once_step_holds(x, x_new, fx, Gx, lam, explicit, hk, self.theta, floor))

    def defect_holds(self, tk1, hk, x, x_new, lam, explicit, W, q, bound) -> bool:
        """Whether ``x_new`` solves the step already (compiled.newton_defect_holds): defect, output gap ≤ ``bound``."""
        n, m = x.size, q.shape[0]
        fx, Gx, explicit = self._at_new(tk1, x, x_new, explicit)
        if fx.shape != (n,) or Gx.shape != (n, m):  # not judged here: the next linearisation names the fault
            return False
        defect, _ = kernels.step_defect(x, x_new, fx, Gx, lam, explicit, hk, self.theta)
        if not defect <= bound:
            return False
        gv = self.system.g_at(tk1, x_new)
        if gv.shape != (m,):
            return False
        return bool(kernels.output_gap(gv + self.D @ lam, W, q, lam, np.ones(m)) <= bound)

    def output(self, t, x, lam, inputs):
        return self.system.g_at(t, x) + self.D @ lam


def run(provider, solver, tables, grid, theta, newton_tol, max_newton, rec, x, lam, mode, counters, *, events=None,
        k_end=None, deadline=None):
    """Steps ``0 ≤ k < k_end`` (default: all) of the numpy loop; returns ``(outcome, step, message)``.

    ``outcome`` is a :class:`~nonsmooth.methods.compiled.StepOutcome`.
    ``tables.chunks()`` streams the law bounds and the inputs (as for the compiled loop); ``x``, ``lam``,
    ``mode`` are updated in place; ``counters[1]`` says whether a mode is known. ``events``
    (``timestepping.StepEvents``) are checked after every step (code ``EVENTS_PENDING``: a terminal event
    ended the run after ``step`` steps); ``deadline`` is a ``time.perf_counter()`` value (code
    ``TIME_LIMIT``). A model function that raises or returns a wrong shape (ProblemError) gives code
    ``MODEL_ERROR`` with the exception as the message.
    """
    n_steps = grid.n_steps
    k_end = n_steps if k_end is None else k_end
    for k0, k1, bounds_rows, input_rows in tables.chunks():
        if k0 >= k_end:
            break
        rows = bounds_rows[0].shape[0]
        for k in range(k0, min(k1, k_end)):
            if deadline is not None and k % 64 == 0 and k > 0 and time.perf_counter() > deadline:
                return StepOutcome.TIME_LIMIT, k, ""
            try:
                code, msg = _step(provider, solver, grid, k, k0, rows, bounds_rows, input_rows, newton_tol,
                                  max_newton, rec, x, lam, mode, counters, events)
            except ProblemError as exc:
                return StepOutcome.MODEL_ERROR, k, exc
            if code != OK:
                return StepOutcome(code), (k + 1 if code == EVENTS_PENDING else k), msg
    return StepOutcome.OK, k_end, ""


def _step(provider, solver, grid, k, k0, rows, bounds_rows, input_rows, newton_tol, max_newton, rec, x, lam, mode,
          counters, events):
    """Step ``k`` of :func:`run`: the Newton loop of the step, the events, the record; ``(code, message)``."""
    tk = grid.time(k)
    tk1 = grid.time(k + 1)
    hk = tk1 - tk
    r = k - k0 if rows > 1 else 0
    inputs = input_rows(k - k0)
    explicit = provider.begin(tk, hk, x)
    xi, lam_i, mode_i = x.copy(), lam.copy(), mode.copy()
    total, converged, it = 0, False, 0
    while it < max_newton:
        it += 1
        with np.errstate(over="ignore", invalid="ignore"):
            code, x_free, H, W, q, key = provider.linearise(k, tk, tk1, hk, x, xi, lam_i, explicit, inputs)
        if code != OK:
            return code, provider.fault if code == NONFINITE_MODEL else ""
        if not (np.all(np.isfinite(x_free)) and np.all(np.isfinite(q))):
            return NONFINITE_STATE, ""
        first = counters[1] == 0
        code, residual, iters, amb, msg = solver.solve(W, q, bounds_rows, r, lam_i, mode_i, first, key)
        counters[1] = 1
        total += iters
        if code != OK:
            return code, msg
        x_new = x_free + H @ lam_i
        xmax = float(np.max(np.abs(x_new)))
        if not np.isfinite(xmax):
            return NONFINITE_STATE, ""
        dx = float(np.max(np.abs(x_new - xi)))
        xi = x_new
        if provider.linear or max_newton == 1 or dx <= newton_tol * (1.0 + xmax):
            converged = True
            break
        bound = kernels.DEFECT_FRACTION * newton_tol * (1.0 + xmax)  # full Newton: the step equations may hold
        if np.array_equal(mode_i, mode) and provider.defect_holds(tk1, hk, x, xi, lam_i, explicit, W, q, bound):
            converged = True  # already (in a step that keeps the previous mode: compiled.steps)
            break
    if not converged:
        return NEWTON, f"last |dx| = {dx:.3e}"
    if not provider.linear and max_newton == 1 and not provider.once_holds(tk1, hk, x, xi, lam_i, explicit,
                                                                             newton_tol):
        return LINEARISATION, ""
    happened = events.step(k, tk1, x, xi) if events is not None else 0
    if happened < 0:
        return NONFINITE_EVENT, ""
    x[:], lam[:], mode[:] = xi, lam_i, mode_i
    if rec.wants(k + 1):
        rec.store(x, lam, provider.output(tk1, x, lam, inputs), mode, residual, total, it, amb)
    return (EVENTS_PENDING if happened > 0 else OK), ""
