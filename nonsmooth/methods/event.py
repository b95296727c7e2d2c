"""Event-driven reference: Filippov and GLY solutions with one switching surface.

The method of Piiroinen & Kuznetsov (ACM TOMS 34(3), 2008), written for the Lur'e
form with one scalar set-valued law (``m = 1``, ``D = 0``)::

    x' = f(t, x) + G(t, x) λ,     y = g(t, x),     λ ∈ Φ(y),

where Φ is a relay with dynamic bounds ``[lb, ub]`` (``λ = ub`` for ``y > 0``,
``λ = lb`` for ``y < 0``) and a static interval ``[lb_s, ub_s] ⊇ [lb, ub]`` at ``y = 0``
(equal to ``[lb, ub]`` for a relay, larger for :class:`~nonsmooth.Stiction`).
A :class:`~nonsmooth.filippov.FilippovSystem` is this form with ``f = F2``,
``G = F1 − F2``, ``λ ∈ Relay(0, 1)``.

Along the solution ``y' = a + b λ`` with ``a = g_t + ∇g·f`` and ``b = ∇g·G``. The
solution is a sequence of *arcs*, each integrated by a high-order scipy
integrator (DOP853 by default) with event location on its dense output:

* ``mode +1`` (``y > 0``): ``x' = F1 = f + G ub``; ends when ``y`` falls to 0;
* ``mode −1`` (``y < 0``): ``x' = F2 = f + G lb``; ends when ``y`` rises to 0;
* ``mode 0`` (sliding, or sticking for a static interval): the equivalent control
  ``λ_eq = −a / b`` holds ``y' = 0`` (for a FilippovSystem it is Filippov's weight:
  the field ``λ_eq F1 + (1 − λ_eq) F2``), plus the drift correction
  ``−r y ∇g / |∇g|²`` (so that ``y' = −r y``: the surface attracts at rate ``r``).
  It ends when ``λ_eq`` leaves the static interval, i.e. when ``a + b ub_s`` rises to 0
  or ``a + b lb_s`` falls to 0 (for a relay: ``∇g·F1`` or ``∇g·F2`` reaches 0).

On reaching ``y = 0`` (and at the start when ``y(t0) = 0``) the next mode follows
from ``a``, ``b`` and ``λ_eq`` (``b < 0`` is the attracting orientation):

* ``b < 0`` and ``lb_s ≤ λ_eq ≤ ub_s``: slide / stick (for a relay this is Filippov's
  ``∇g·F1 < 0 < ∇g·F2``; for stiction, the holding force is in the static interval);
* ``λ_eq`` above the set (``b < 0``) or below it (``b > 0``): both fields push up,
  mode +1; the mirror case gives mode −1 (a crossing, or a grazing when the
  arc returns to its own side);
* ``b > 0`` and ``lb < λ_eq < ub``: a **repelling** sliding surface, where
  Filippov solutions are not unique; the simulation stops with status
  ``"repelling"`` (documented choice: no side is picked silently);
* boundary cases (``λ_eq`` at a bound: tangencies) are decided by the rate of
  ``λ_eq`` along the sliding field, or by ``y''`` along the candidate field.

Exit from sliding is to the side of the bound that ``λ_eq`` crossed (mode +1 at
``ub_s``, mode −1 at ``lb_s``); with stiction the arc then uses the dynamic value
(slip). Events are recorded as ``"crossing"``, ``"sliding_onset"``,
``"sliding_exit"`` (stick and slip, for a static interval) and ``"grazing"``.

Time dependence: ``f``, ``G``, ``g`` and the law bounds may depend on ``t``. Bounds
that jump (a load step at an unknown ``t = τ``) are found automatically: after
each integrator step the bounds at both ends are compared, a change is bisected
to machine precision, and when it does not shrink it is a jump; the step is
redone up to ``τ`` with the bounds frozen at their left value, and the mode is
re-decided with the new bounds (a stuck body may slip). Jumps of ``f`` or ``g`` in
``t`` are not detected: pass their times as ``breakpoints``.

Zeno behaviour (events accumulating) stops the run with status ``"zeno"``: when
``zeno_count`` consecutive events are closer than ``zeno_interval``, or more than
``max_events`` events occur.

Not supported (a clear :class:`~nonsmooth.ProblemError`): more than one set-valued
component (``m > 1``: intersections of switching surfaces), ``D ≠ 0``,
complementarity laws, infinite bounds. Event location checks every integrator
step on ``SUBSTEPS`` sub-intervals and, for ``y``, also the extremum inside a
sub-interval, so an arc that dips through the surface and back within one step
is caught; a dip shorter than that can still be missed (as with any event
location on dense output).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._validate import as_vector, positive
from ..errors import ProblemError, SolverError
from ..events import EventLog, evaluate, normalise_events
from ..results import MODE_INTERIOR, MODE_LOWER, MODE_UPPER, Event, RunStatus, SimulationResult

#: scipy integrators usable for the arcs (``solve_ivp`` names).
INTEGRATORS = ("DOP853", "Radau", "RK45", "BDF", "LSODA")

#: Without ``t_eval`` the saved points are never farther apart than ``(t1 − t0) / DEFAULT_POINTS``.
DEFAULT_POINTS = 1000

_EPS = np.finfo(float).eps


class _Stop(Exception):
    """Internal: the simulation cannot continue (status, message)."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def _guarded(name: str, fn, t, *rest, size: int | None = None) -> np.ndarray:
    """``fn(t, *rest)`` as a float array, or a ProblemError naming ``name`` and the time.

    An exception inside ``fn``, or (with ``size``) an array of another size, is a
    :class:`~nonsmooth.ProblemError` (the run stops; ``throw=False`` keeps its partial result).
    """
    try:
        out = np.asarray(fn(t, *rest), dtype=float)
    except ProblemError:
        raise
    except Exception as exc:
        raise ProblemError(f"{name} raised {type(exc).__name__} at t = {float(t):.6g}: {exc}") from exc
    if size is not None and out.size != size:
        raise ProblemError(f"{name} returned shape {out.shape} at t = {float(t):.6g}, expected {size} values "
                           "(as at the start)")
    return out


class _Model:
    """The system as one switching function ``y = g(t, x)`` and a field affine in ``λ``.

    Every evaluation goes through :func:`_guarded`: a user function that raises or changes shape mid-run is a
    ProblemError naming it and the time.
    """

    def __init__(self, system, n: int, t0: float = 0.0):
        self.system = system
        self.n = n
        self.law = system.law
        self.time_dependent = bool(getattr(self.law, "is_time_dependent", False))
        # g_t by central differences unless g is known not to depend on t.
        self.has_g_t = not getattr(system, "is_linear", False)
        from ..filippov import FilippovSystem

        self.sides = (system.F1, system.F2) if isinstance(system, FilippovSystem) else None
        self.names = (dict(f="F2(t, x)", G="F1(t, x) − F2(t, x)", g="H(t, x)", jac_g="dH(t, x)")
                      if self.sides is not None else
                      dict(f="f(t, x)", G="G(t, x)", g="g(t, x)", jac_g="jac_g(t, x)"))
        first = self._eval_bounds(t0)  # a law the method cannot run is refused here, not mid-run
        self._const = None if self.time_dependent else first

    def _eval_bounds(self, t: float) -> tuple[float, float, float, float]:
        try:
            arr = self.system.law_arrays(1, t)
        except ProblemError:
            raise
        except Exception as exc:
            raise ProblemError(f"the law's bounds raised {type(exc).__name__} at t = {float(t):.6g}: {exc}") from exc
        if arr.sign[0] > 0:
            raise ProblemError(
                "the event-driven reference supports relay-type laws (Relay, Sign, Stiction); "
                "a complementarity law is not supported: use method='timestepping'"
            )
        vals = (float(arr.lb[0]), float(arr.ub[0]), float(arr.static_lb[0]), float(arr.static_ub[0]))
        if not np.all(np.isfinite(vals)):
            raise ProblemError(f"the event-driven reference needs finite law bounds, got {vals} at t = {t}")
        return vals

    def bounds(self, t: float) -> tuple[float, float, float, float]:
        """``(lb, ub, lb_s, ub_s)`` at time ``t``."""
        return self._const if self._const is not None else self._eval_bounds(t)

    def y(self, t, x) -> float:
        return float(_guarded(self.names["g"], self.system.g_at, t, x, size=1).reshape(-1)[0])

    def grad(self, t, x) -> np.ndarray:
        return _guarded(self.names["jac_g"], self.system.jac_g_at, t, x, size=self.n).reshape(-1)

    def f(self, t, x) -> np.ndarray:
        return _guarded(self.names["f"], self.system.f_at, t, x, size=self.n).reshape(-1)

    def G(self, t, x) -> np.ndarray:
        return _guarded(self.names["G"], self.system.G_at, t, x, size=self.n).reshape(-1)

    def parts(self, t, x):
        """``f, G (as a vector), ∇g, a = g_t + ∇g·f, b = ∇g·G``."""
        f, G = self.f(t, x), self.G(t, x)
        dg = self.grad(t, x)
        a, b = float(dg @ f), float(dg @ G)
        if self.has_g_t:
            d = 6e-6 * max(1.0, abs(t))
            a += (self.y(t + d, x) - self.y(t - d, x)) / (2.0 * d)
        return f, G, dg, a, b

    def lam_eq(self, t, x) -> float:
        _, _, _, a, b = self.parts(t, x)
        return -a / b if b != 0.0 else (-np.sign(a) * np.inf if a else np.nan)

    def lam(self, mode: int, t, x) -> float:
        """The multiplier of ``mode`` at ``(t, x)``."""
        lb, ub, _, _ = self.bounds(t)
        if mode == MODE_UPPER:
            return ub
        if mode == MODE_LOWER:
            return lb
        return self.lam_eq(t, x)

    def field(self, mode: int, t, x, drift: float) -> np.ndarray:
        if mode != MODE_INTERIOR:
            if self.sides is not None:
                side = 0 if mode == MODE_UPPER else 1
                return _guarded(f"F{side + 1}(t, x)", self.sides[side], t, x, size=self.n).reshape(-1)
            lb, ub, _, _ = self.bounds(t)
            return self.f(t, x) + self.G(t, x) * (ub if mode == MODE_UPPER else lb)
        f, G, dg, a, b = self.parts(t, x)
        out = f + G * (-a / b)
        if drift:
            out = out - (drift * self.y(t, x) / float(dg @ dg)) * dg
        return out

    def ydot(self, t, x, lam: float) -> float:
        _, _, _, a, b = self.parts(t, x)
        return a + b * lam

    def project(self, t, x):
        """``x`` moved onto ``g(t, x) = 0`` (a few Newton steps along ``∇g``)."""
        for _ in range(3):
            r = self.y(t, x)
            if r == 0.0:
                break
            dg = self.grad(t, x)
            x = x - (r / float(dg @ dg)) * dg
        return x


@dataclass(frozen=True)
class Arc:
    """One arc of the solution: ``mode`` on ``[t_start, t_end]`` (law frozen at ``law_time_max``)."""

    t_start: float
    t_end: float
    mode: int
    law_time_max: float | None = None


class EventSolution:
    """Dense output of an event-driven simulation, right-continuous at events.

    ``sol(t)`` gives the state (``(n,)`` for a scalar ``t``, ``(k, n)`` for ``k``
    times: time-first), ``sol.lam(t)`` the multiplier and ``sol.mode(t)`` the mode,
    on ``[sol.t_min, sol.t_max]``. On each arc it is the integrator's dense output of
    its steps; on sliding (sticking) arcs that output is projected onto ``y = 0``, so
    the state is on the surface exactly (to rounding), not only to the tolerance.
    This is the ``extras["dense"]`` behind :meth:`SimulationResult.sol`.
    """

    def __init__(self, model: _Model, seg_start, seg_interp, arcs):
        self._model = model
        self._seg_start = np.asarray(seg_start, dtype=float)
        self._seg_interp = list(seg_interp)
        self.arcs = tuple(arcs)
        self._arc_start = np.array([a.t_start for a in self.arcs])
        self.t_min = self.arcs[0].t_start if self.arcs else np.nan
        self.t_max = self.arcs[-1].t_end if self.arcs else np.nan

    def _times(self, t):
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.size and (tt.min() < self.t_min - 1e-12 * max(1.0, abs(self.t_min)) or
                        tt.max() > self.t_max + 1e-12 * max(1.0, abs(self.t_max))):
            raise ProblemError(f"times must lie in [{self.t_min}, {self.t_max}], got [{tt.min()}, {tt.max()}]")
        return tt

    def __call__(self, t):
        tt = self._times(t)
        idx = np.clip(np.searchsorted(self._seg_start, tt, side="right") - 1, 0, len(self._seg_interp) - 1)
        out = np.empty((tt.size, self._seg_interp[0](self._seg_start[0]).size))
        for i in np.unique(idx):
            sel = idx == i
            out[sel] = np.asarray(self._seg_interp[i](tt[sel])).T
        arcs = self._arc_index(tt)
        for k in np.flatnonzero([self.arcs[i].mode == MODE_INTERIOR for i in arcs]):
            clamp = self.arcs[arcs[k]].law_time_max
            out[k] = self._model.project(tt[k] if clamp is None else min(tt[k], clamp), out[k])
        return out[0] if np.ndim(t) == 0 else out

    def _arc_index(self, tt):
        return np.clip(np.searchsorted(self._arc_start, tt, side="right") - 1, 0, len(self.arcs) - 1)

    def mode(self, t):
        tt = self._times(t)
        out = np.array([self.arcs[i].mode for i in self._arc_index(tt)], dtype=np.int8)
        return out[0] if np.ndim(t) == 0 else out

    def lam(self, t):
        tt = self._times(t)
        xs = self(tt)
        out = np.empty(tt.size)
        for k, (ti, i) in enumerate(zip(tt, self._arc_index(tt))):
            arc = self.arcs[i]
            tl = ti if arc.law_time_max is None else min(ti, arc.law_time_max)
            out[k] = self._model.lam(arc.mode, tl, xs[k])
        return out[0] if np.ndim(t) == 0 else out


class _Runner:
    """One event-driven simulation (the state of the loop over arcs)."""

    #: Sub-intervals of every integrator step on which the event functions are checked.
    SUBSTEPS = 4

    def __init__(self, model, t_span, rtol, atol, integrator, max_step, drift, breakpoints,
                 max_events, zeno_interval, zeno_count, log, spacing):
        import scipy.integrate as si

        self.model = model
        self.t0, self.t1 = t_span
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.integrator = integrator
        self.solver_class = getattr(si, integrator)
        self.drift = drift
        self.breakpoints = breakpoints
        self.max_events, self.zeno_interval, self.zeno_count = max_events, zeno_interval, zeno_count
        self.points: list[tuple[float, np.ndarray, int, float | None]] = []
        self.seg_start: list[float] = []
        self.seg_interp: list = []
        self.arcs: list[Arc] = []
        self.events: list[Event] = []
        self.jumps: list[float] = []
        self.n_steps = 0
        self.nfev = 0
        #: the end of the last completed integrator step: (time, steps taken by then); a failure rolls back to it
        self.done: tuple[float, int] = (self.t0, 0)
        self._short = 0
        self.log = log  #: the user events (an EventLog)
        self.args = getattr(model.system, "args", None)
        self.g_user: list[float] = []  #: the user event values at the current end of the solution
        self.spacing = spacing  #: largest gap between saved points (None: step ends and events only)

    # -- one arc -------------------------------------------------------------------
    def _solver(self, mode, t_a, x_a, t_end, clamp):
        tl = (lambda t: t) if clamp is None else (lambda t: min(t, clamp))
        model, drift = self.model, self.drift
        fun = lambda t, x: model.field(mode, tl(t), x, drift)  # noqa: E731
        opts = dict(rtol=self.rtol, atol=self.atol, max_step=self.max_step)
        return tl, self.solver_class(fun, t_a, x_a, t_end, **opts)

    def _event_functions(self, mode):
        m = self.model
        if mode != MODE_INTERIOR:
            ydot = lambda t, x: m.ydot(t, x, m.lam(mode, t, x))  # noqa: E731
            return [(m.y, ydot, -1 if mode == MODE_UPPER else +1, "hit")]

        def upper(t, x):
            _, _, _, a, b = m.parts(t, x)
            return a + b * m.bounds(t)[3]

        def lower(t, x):
            _, _, _, a, b = m.parts(t, x)
            return a + b * m.bounds(t)[2]

        return [(upper, self._rate_of(upper), +1, "exit_upper"), (lower, self._rate_of(lower), -1, "exit_lower")]

    def _rate_of(self, e):
        """``d/dt e(t, x(t))`` along the sliding field (forward difference)."""
        m = self.model

        def rate(t, x):
            F = m.field(MODE_INTERIOR, t, x, self.drift)
            eps = self._eps_time(t, x, F)
            return (e(t + eps, x + eps * F) - e(t, x)) / eps

        return rate

    @staticmethod
    def _values(evs, t, x):
        return [(e(t, x), None if edot is None else edot(t, x)) for e, edot, _, _ in evs]

    @staticmethod
    def _root(e, edot, direction, tl, dense, t_old, t_new, v_old, v_new):
        """First time in ``(t_old, t_new]`` where ``e`` crosses 0 in ``direction``, or None.

        With the derivative ``edot``, a crossing and return inside one step (the
        arc dips through the surface between two step ends) is found too: when
        ``direction·e`` increases at ``t_old`` and decreases at ``t_new``, its
        maximum inside the step is located and tested.
        """
        from scipy.optimize import brentq

        kw = dict(xtol=2 * _EPS * max(1.0, abs(t_new)), rtol=4 * _EPS)
        fun = lambda s: direction * e(tl(s), dense(s))  # noqa: E731
        (e0, d0), (e1, d1) = v_old, v_new
        if direction * e0 < 0.0 <= direction * e1:
            return brentq(fun, t_old, t_new, **kw)
        if edot is not None and direction * e0 < 0.0 and direction * e1 < 0.0 and direction * d0 > 0.0 > direction * d1:
            tm = brentq(lambda s: edot(tl(s), dense(s)), t_old, t_new, **kw)
            if fun(tm) >= 0.0:
                return brentq(fun, t_old, tm, **kw)
        return None

    def _find_jump(self, tl, ta, tb):
        """A jump of the law bounds in ``(ta, tb]`` as a bracket ``(lo, hi)`` of machine width, or None."""
        B = lambda t: np.array(self.model.bounds(tl(t)))  # noqa: E731
        lo, hi, Blo, Bhi = ta, tb, B(ta), B(tb)
        if np.array_equal(Blo, Bhi):
            return None
        while hi - lo > 4 * _EPS * max(1.0, abs(hi)):
            mid = 0.5 * (lo + hi)
            Bm = B(mid)
            if np.max(np.abs(Bm - Blo)) >= np.max(np.abs(Bhi - Bm)):
                hi, Bhi = mid, Bm
            else:
                lo, Blo = mid, Bm
        if np.max(np.abs(Bhi - Blo)) > 1e-9 * (1.0 + np.max(np.abs(Blo))):
            return lo, hi
        return None

    def arc(self, mode, t_a, x_a, t_end, clamp):
        """Integrate ``mode`` from ``(t_a, x_a)`` to its first event or ``t_end``.

        Returns ``(t, x, reason, clamp)`` with reason ``"end"`` or the event's tag.
        """
        tl, solver = self._solver(mode, t_a, x_a, t_end, clamp)
        evs = self._event_functions(mode)
        e_old = self._values(evs, tl(t_a), x_a)
        self.points.append((t_a, x_a.copy(), mode, clamp))
        arc_start, jump_end = t_a, None
        kept = (len(self.points), len(self.seg_start))  # what the last completed step left
        self.done = (t_a, self.n_steps)
        try:
            while True:
                if solver.status == "finished":
                    t, x, reason = t_end, solver.y.copy(), "end"
                    break
                t_old, x_old = solver.t, solver.y.copy()
                msg = solver.step()
                self.n_steps += 1
                if solver.status == "failed":
                    raise _Stop("integration_failed", f"{self.integrator} failed at t = {t_old:.12g}: {msg}")
                t_new, x_new = solver.t, solver.y.copy()
                if self.model.time_dependent:
                    jump = self._find_jump(tl, t_old, t_new)
                    if jump is not None:  # redo the step up to the jump, the law frozen at its left value
                        self.nfev += solver.nfev
                        clamp = jump[0] if clamp is None else min(clamp, jump[0])
                        t_end = jump_end = float(jump[1])
                        clamp = float(clamp)
                        tl, solver = self._solver(mode, t_old, x_old, t_end, clamp)
                        continue
                dense = solver.dense_output()
                e_new = self._values(evs, tl(t_new), x_new)
                # the step's sub-intervals, so that an event function crossing 0 and back
                # inside one long step is still seen
                s_grid = np.linspace(t_old, t_new, self.SUBSTEPS + 1)
                vals = [e_old] + [self._values(evs, tl(si), dense(si)) for si in s_grid[1:-1]] + [e_new]
                hits = []
                for j in range(self.SUBSTEPS):
                    for k, (e, edot, direction, tag) in enumerate(evs):
                        root = self._root(e, edot, direction, tl, dense, s_grid[j], s_grid[j + 1], vals[j][k],
                                          vals[j + 1][k])
                        if root is not None:
                            hits.append((root, k, tag))
                    if hits:
                        break
                state = self._state(mode, dense, tl)
                t_stop = min(hits)[0] if hits else t_new
                if self.log:
                    t_user, self.g_user = self.log.check(t_old, t_stop, self.g_user, state, self.args,
                                                         self.SUBSTEPS)
                    if t_user is not None:  # a terminal user event ends the run here
                        hits = [(t_user, -1, "terminal")]
                self._segment(t_old, dense)
                if hits:
                    root, _, reason = min(hits)
                    t, x = root, state(root)
                    self._sample(t_old, t, state, mode, clamp)
                    self.points.append((t, x.copy(), mode, clamp))
                    break
                self._sample(t_old, t_new, state, mode, clamp)
                self.points.append((t_new, x_new if mode != MODE_INTERIOR else state(t_new), mode, clamp))
                e_old = e_new
                kept, self.done = (len(self.points), len(self.seg_start)), (t_new, self.n_steps)
        except Exception:
            self._roll_back(kept, arc_start, mode, clamp)
            raise
        finally:
            self.nfev += solver.nfev
        if reason == "end" and jump_end is not None:
            self.jumps.append(jump_end)
        self.arcs.append(Arc(arc_start, t, mode, clamp))
        self.done = (t, self.n_steps)
        return t, x, reason, clamp

    def _roll_back(self, kept, arc_start, mode, clamp):
        """Keep the arc that stopped inside a step (integrator failure, model error) up to its last completed step.

        The partial result is then the solution up to there: its points and its dense output.
        """
        n_points, n_seg = kept
        del self.points[n_points:]
        del self.seg_start[n_seg:], self.seg_interp[n_seg:]
        t_done = self.done[0]
        if t_done > arc_start:  # at least one step of this arc completed (else only its start point is kept)
            self.arcs.append(Arc(arc_start, t_done, mode, clamp))

    def _segment(self, t_lo, interp):
        self.seg_start.append(t_lo)
        self.seg_interp.append(interp)

    def _state(self, mode, dense, tl):
        """The arc's continuous extension on one step: its dense output, on ``y = 0`` when sliding."""
        if mode != MODE_INTERIOR:
            return dense
        return lambda s: self.model.project(tl(s), dense(s))

    def _sample(self, ta, tb, state, mode, clamp):
        """Points inside ``(ta, tb)`` at most ``spacing`` apart (the default output)."""
        if self.spacing is None or tb - ta <= self.spacing:
            return
        k = int(np.ceil((tb - ta) / self.spacing))
        for s in np.linspace(ta, tb, k + 1)[1:-1]:
            self.points.append((float(s), np.asarray(state(s), dtype=float), mode, clamp))

    # -- decisions on the surface ------------------------------------------------
    def _eps_time(self, t, x, F):
        scale = max(1.0, float(np.max(np.abs(x))))
        speed = float(np.max(np.abs(F)))
        eps = 1e-7 * scale / speed if speed > 0 else np.inf
        return min(eps, 1e-6 * (self.t1 - self.t0))

    def _second(self, t, x, mode):
        """``y''`` along the field of ``mode`` (forward difference)."""
        m = self.model
        F = m.field(mode, t, x, 0.0)
        eps = self._eps_time(t, x, F)
        lam = lambda tt, xx: m.lam(mode, tt, xx)  # noqa: E731
        return (m.ydot(t + eps, x + eps * F, lam(t + eps, x + eps * F)) - m.ydot(t, x, lam(t, x))) / eps

    def _lam_rate(self, t, x):
        """Rate of ``λ_eq`` along the sliding field."""
        m = self.model
        F = m.field(MODE_INTERIOR, t, x, 0.0)
        eps = self._eps_time(t, x, F)
        return (m.lam_eq(t + eps, x + eps * F) - m.lam_eq(t, x)) / eps

    def classify(self, t, x):
        """The mode that continues the solution from ``(t, x)`` on the surface ``y = 0``."""
        m = self.model
        _, _, _, a, b = m.parts(t, x)
        lb, ub, lbs, ubs = m.bounds(t)
        lam_scale = max(abs(lbs), abs(ubs), ubs - lbs, 1e-300)
        if abs(b) * lam_scale <= 1e-12 * (abs(a) + abs(b) * lam_scale) or b == 0.0:  # λ does not act on y'
            if a > 0:
                return MODE_UPPER
            if a < 0:
                return MODE_LOWER
            up, down = self._second(t, x, MODE_UPPER), self._second(t, x, MODE_LOWER)
            if up > 0:
                return MODE_UPPER
            if down < 0:
                return MODE_LOWER
            raise _Stop("degenerate", f"at t = {t:.12g} both fields are tangent to the surface with ∇g·G = 0; "
                                      "the continuation is not decided to second order")
        lam = -a / b
        dl = 1e-8 * lam_scale
        if b < 0:  # attracting orientation
            if lam > ubs + dl:
                return MODE_UPPER
            if lam < lbs - dl:
                return MODE_LOWER
            if lbs + dl <= lam <= ubs - dl:
                return MODE_INTERIOR
            rate = self._lam_rate(t, x)
            if lam > ubs - dl:
                return MODE_UPPER if rate > 0 else MODE_INTERIOR
            return MODE_LOWER if rate < 0 else MODE_INTERIOR
        # b > 0: y' = b (λ − λ_eq) grows with λ, the surface repels where both sides are reachable
        if lam > ub + dl:
            return MODE_LOWER
        if lam < lb - dl:
            return MODE_UPPER
        if lb + dl < lam < ub - dl:
            raise _Stop("repelling", f"at t = {t:.12g} the switching surface is repelling (∇g·F1 > 0 > ∇g·F2, "
                                     f"λ_eq = {lam:.6g} in ({lb:.6g}, {ub:.6g})): Filippov solutions are not "
                                     "unique there; start off the surface to choose a side")
        if lam >= ub - dl:
            return MODE_UPPER if self._second(t, x, MODE_UPPER) > 0 else MODE_LOWER
        return MODE_LOWER if self._second(t, x, MODE_LOWER) < 0 else MODE_UPPER

    def project(self, t, x):
        """``x`` moved onto ``g(t, x) = 0``."""
        return self.model.project(t, x)

    def record_event(self, t, x, kind):
        ev = self.events
        if ev and t - ev[-1].t < self.zeno_interval:
            self._short += 1
        else:
            self._short = 0
        ev.append(Event(float(t), np.array(x, dtype=float), kind, 0))
        if self._short >= self.zeno_count:
            raise _Stop("zeno", f"{self._short + 1} consecutive events closer than {self.zeno_interval:.3g} "
                                f"before t = {t:.12g}: events accumulate (Zeno behaviour)")
        if len(ev) > self.max_events:
            raise _Stop("zeno", f"more than max_events = {self.max_events} events before t = {t:.12g}")

    # -- the loop over arcs ----------------------------------------------------------
    def run(self, x0):
        m = self.model
        t, x = self.t0, x0.copy()
        y0, dg0 = m.y(t, x), m.grad(t, x)
        if abs(y0) <= 64 * _EPS * (1.0 + float(np.abs(dg0) @ np.abs(x))):
            mode = self.classify(t, x)
            if mode == MODE_INTERIOR:
                x = self.project(t, x)
        else:
            mode = MODE_UPPER if y0 > 0 else MODE_LOWER
        self.g_user = [evaluate(spec, t, x, self.args) for spec in self.log.specs]
        while True:
            nxt = next((b for b in self.breakpoints if b > t), self.t1)
            clamp = None if nxt == self.t1 else float(np.nextafter(nxt, -np.inf))
            t, x, reason, clamp = self.arc(mode, t, x, nxt, clamp)
            tl = t if clamp is None else min(t, clamp)
            kind = None
            if reason == "terminal":
                return
            if reason == "end":
                if t >= self.t1:
                    return
                if mode == MODE_INTERIOR:  # a breakpoint or a law jump: re-decide with the new law
                    new = self.classify(t, x)
                    kind = "sliding_exit" if new != MODE_INTERIOR else None
                else:
                    new = mode
            elif reason == "hit":
                new = self.classify(tl, x)
                kind = {MODE_INTERIOR: "sliding_onset", -mode: "crossing", mode: "grazing"}[new]
            else:
                new, kind = (MODE_UPPER if reason == "exit_upper" else MODE_LOWER), "sliding_exit"
            if new == MODE_INTERIOR and mode != MODE_INTERIOR:
                x = self.project(tl, x)
            if kind is not None:
                self.record_event(t, x, kind)
            mode = new


def simulate_event(
    system,
    x0: np.ndarray,
    t_span: tuple[float, float],
    *,
    rtol: float | None = None,
    atol=None,
    t_eval=None,
    integrator: str = "DOP853",
    max_step: float = np.inf,
    drift_rate: float = 1.0,
    breakpoints=(),
    max_events: int = 100_000,
    zeno_interval: float | None = None,
    zeno_count: int = 20,
    events=None,
    throw: bool = True,
) -> SimulationResult:
    """Event-driven Filippov / GLY reference solution (see the module docstring).

    Parameters
    ----------
    system : LinearSystem, NonlinearSystem or FilippovSystem
        With one set-valued component (``m = 1``), ``D = 0``, and a relay-type law
        (Relay, Sign, Stiction; bounds may be callables of ``t``).
    x0 : (n,) initial state
    t_span : (t0, t1)
    rtol, atol : float (atol may be an (n,) array)
        Tolerances of the arc integrator; required (no silent defaults).
    t_eval : array_like, optional
        Times at which to sample the dense output (sorted, inside ``t_span``).
        Default: every integrator step end, every event time twice (end of one
        arc, start of the next, so that ``λ`` and ``mode`` jump there), and the
        dense output sampled inside the steps so that no two points are farther
        apart than ``(t1 − t0) / DEFAULT_POINTS`` (1000): at least 1000 points, a
        smooth curve when plotted. ``res.sol(t)`` gives the state at any other time.
    integrator : {"DOP853", "Radau", "RK45", "BDF", "LSODA"}
        scipy integrator of the arcs.
    max_step : float
        Largest integrator step.
    drift_rate : float ≥ 0
        ``r`` of the drift correction ``−r y ∇g / |∇g|²`` on sliding arcs (per unit time).
    breakpoints : sequence of float
        Times where ``f``, ``G`` or ``g`` jump in ``t``: arcs restart there (law jumps
        are found without them).
    max_events, zeno_interval, zeno_count
        Zeno detection: stop after ``max_events`` events, or when ``zeno_count``
        consecutive events are closer than ``zeno_interval``
        (default ``1e-9 (t1 − t0)``).
    events : callable or sequence of callables, optional
        User events, solve_ivp's contract (:mod:`nonsmooth.events`). Their signs are
        checked on every accepted integrator step of every arc (on ``SUBSTEPS``
        parts of it), so no sign change between two steps is missed; each is
        located by Brent's method on the arc's dense output (to a few ulp of ``t``:
        the time is as accurate as the dense output, i.e. the tolerances). A
        terminal event ends the run at its time with status ``"terminated"``
        (a success) and a message naming it.
    throw : bool
        Raise :class:`~nonsmooth.SolverError` when the run stops early (Zeno,
        repelling surface, degenerate tangency, integrator failure), and the model's
        own :class:`~nonsmooth.ProblemError` when one of its functions (``f``, ``G``,
        ``g``, ``jac_g``, a law bound, a user event) raises or changes shape mid-run
        (default). ``False`` returns the partial result instead: ``success=False``,
        the status (``"model_error"`` for the model's exception, the message naming
        the function, the integrator step and the time) and the solution up to the
        last completed integrator step (saved points, ``t_eval`` times and dense
        output all end there).

    Returns
    -------
    SimulationResult
        ``method="event"``; ``events`` lists the switching events, ``t_events`` and
        ``x_events`` the user events; ``extras["dense"]`` is an
        :class:`EventSolution` (``sol(t)``, ``sol.lam(t)``, ``sol.mode(t)``; what
        ``res.sol(t)`` evaluates);
        ``extras["arcs"]`` the arcs, ``extras["breakpoints"]`` the law jumps found.
        ``residual`` is how far ``y`` violates its mode (``max(0, −y)`` for mode +1,
        ``max(0, y)`` for mode −1, ``|y|`` on sliding arcs); ``iterations`` and
        ``newton_iterations`` are zero.
    """
    wall = time.perf_counter()
    if rtol is None or atol is None:
        raise ProblemError("simulate(..., method='event') needs rtol and atol (e.g. rtol=1e-10, atol=1e-12): "
                           "the reference's accuracy is the caller's choice, there is no default")
    rtol = positive(rtol, "rtol")
    if rtol < 100 * _EPS:
        raise ProblemError(f"rtol must be at least 100·eps ≈ {100 * _EPS:.1e} (scipy's limit), got {rtol}")
    if integrator not in INTEGRATORS:
        raise ProblemError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {integrator!r}")
    for name in ("f_at", "G_at", "g_at", "jac_g_at", "law", "dimensions"):
        if not hasattr(system, name):
            raise ProblemError("system must be a LinearSystem, NonlinearSystem or FilippovSystem, "
                               f"got {type(system).__name__}")
    x0 = as_vector(x0, "x0")
    n, m = system.dimensions(x0)
    if m != 1:
        raise ProblemError("the event-driven reference handles one set-valued component (m = 1), "
                           f"this system has m = {m}")
    D = np.asarray(system.D_matrix(1), dtype=float) if hasattr(system, "D_matrix") else np.zeros((1, 1))
    if np.any(D != 0):
        raise ProblemError("the event-driven reference needs D = 0 (y = g(t, x) independent of λ)")
    try:
        atol_arr = np.asarray(atol, dtype=float)
    except (TypeError, ValueError):  # not numbers, or ragged
        raise ProblemError(f"atol must be a positive number or an (n,) array of them, got {atol!r}") from None
    if atol_arr.ndim == 0:
        atol = positive(atol, "atol")
    else:
        atol = as_vector(atol, "atol", size=n)
        if np.any(atol <= 0):
            raise ProblemError("atol must be positive")
    try:
        unbounded = float(max_step) == np.inf
    except (TypeError, ValueError):
        raise ProblemError(f"max_step must be a positive number (or inf), got {max_step!r}") from None
    max_step = np.inf if unbounded else positive(max_step, "max_step")
    try:
        drift_rate = float(drift_rate)
    except (TypeError, ValueError):
        raise ProblemError(f"drift_rate must be a number >= 0, got {drift_rate!r}") from None
    if not (np.isfinite(drift_rate) and drift_rate >= 0):
        raise ProblemError(f"drift_rate must be a finite number >= 0, got {drift_rate}")
    from . import check_t_eval, check_t_span

    t0, t1 = check_t_span(t_span)
    bps = sorted(float(b) for b in as_vector(breakpoints, "breakpoints") if t0 < b < t1) if len(breakpoints) else []
    if not (isinstance(max_events, (int, np.integer)) and max_events > 0):
        raise ProblemError(f"max_events must be a positive integer, got {max_events!r}")
    if not (isinstance(zeno_count, (int, np.integer)) and zeno_count > 0):
        raise ProblemError(f"zeno_count must be a positive integer, got {zeno_count!r}")
    zeno_interval = 1e-9 * (t1 - t0) if zeno_interval is None else positive(zeno_interval, "zeno_interval")
    t_eval = check_t_eval(t_eval, (t0, t1))

    log = EventLog(normalise_events(events), n)
    model = _Model(system, n, t0)
    runner = _Runner(model, (t0, t1), rtol, atol, integrator, max_step, drift_rate, bps,
                     int(max_events), zeno_interval, int(zeno_count), log,
                     None if t_eval is not None else (t1 - t0) / DEFAULT_POINTS)
    status, message = RunStatus.SUCCESS, ""
    try:
        runner.run(x0)
    except _Stop as stop:
        status, message = RunStatus(stop.status), stop.message
    except ProblemError as exc:  # a model, law-bound or event function raised (or returned NaN) during the run
        if throw:
            raise
        t_done, k_done = runner.done
        status = RunStatus.MODEL_ERROR
        message = f"after integrator step {k_done} (t = {t_done:.12g}, where the result ends): {exc}"
    if log.stopped_by is not None:
        status, message = RunStatus.TERMINATED, log.stop_message()
    wall = time.perf_counter() - wall
    if status not in (RunStatus.SUCCESS, RunStatus.TERMINATED) and throw:
        raise SolverError(f"event-driven simulation stopped ({status}): {message} "
                          "(pass throw=False for the partial result)")
    if not runner.points:  # stopped deciding the first mode at t0: the result is the initial point
        y0 = model.y(t0, x0)
        runner.points.append((t0, x0.copy(), MODE_UPPER if y0 > 0 else MODE_LOWER if y0 < 0 else MODE_INTERIOR, None))
    return _result(model, runner, x0, t_eval, status, message, wall)


def _result(model, runner, x0, t_eval, status, message, wall) -> SimulationResult:
    sol = EventSolution(model, runner.seg_start, runner.seg_interp, runner.arcs) if runner.arcs else None
    if t_eval is not None and sol is None:  # stopped before the first step: the requested times at t0 only
        t0, x_start, mode0, _ = runner.points[0]
        t = t_eval[t_eval <= t0]
        x = np.repeat(x_start[None, :], t.size, axis=0)
        mode = np.full(t.size, mode0, dtype=np.int8)
        tls = list(t)
        lam = np.array([model.lam(mode0, tl, x_start) for tl in tls])
    elif t_eval is not None:
        t = t_eval[t_eval <= sol.t_max]
        x = sol(t) if t.size else np.empty((0, x0.size))
        mode = sol.mode(t) if t.size else np.empty(0, dtype=np.int8)
        lam = sol.lam(t) if t.size else np.empty(0)
        tls = [min(ti, runner.arcs[i].law_time_max) if runner.arcs[i].law_time_max is not None else ti
               for ti, i in zip(t, sol._arc_index(t))] if t.size else []
    else:
        pts = runner.points
        t = np.array([p[0] for p in pts])
        x = np.array([p[1] for p in pts]).reshape(len(pts), x0.size)
        mode = np.array([p[2] for p in pts], dtype=np.int8)
        tls = [p[0] if p[3] is None else min(p[0], p[3]) for p in pts]
        lam = np.array([model.lam(p[2], tl, p[1]) for p, tl in zip(pts, tls)])
    y = np.array([model.y(tl, xi) for tl, xi in zip(tls, x)])
    residual = np.where(mode == MODE_UPPER, np.maximum(0.0, -y),
                        np.where(mode == MODE_LOWER, np.maximum(0.0, y), np.abs(y)))
    N = len(t)
    extras = {
        "dense": sol, "arcs": tuple(runner.arcs), "breakpoints": tuple(runner.jumps), "nfev": runner.nfev,
        "integrator": runner.integrator, "rtol": runner.rtol, "atol": runner.atol, "drift_rate": runner.drift,
    }
    return SimulationResult(
        t=np.asarray(t, dtype=float), x=x, lam=lam.reshape(N, 1), y=y.reshape(N, 1), mode=mode.reshape(N, 1),
        residual=residual, iterations=np.zeros(N, dtype=int), newton_iterations=np.zeros(N, dtype=int),
        ambiguous=np.zeros(N, dtype=bool), success=status in (RunStatus.SUCCESS, RunStatus.TERMINATED),
        status=status, message=message, method="event", backend="", n_steps=runner.n_steps, wall_time=wall,
        events=tuple(runner.events), extras=extras, t_events=runner.log.t_events(), x_events=runner.log.x_events(),
    )
