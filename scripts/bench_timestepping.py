#!/usr/bin/env python
r"""Time-stepping benchmark: nonsmooth against Siconos 4.4, side by side in one run.

Every problem is run with the default options of ``nonsmooth.simulate`` (the
compiled loop, its built-in one-step solve) and the same scheme, step and
initial state in Siconos (``TimeStepping`` + ``EulerMoreauOSI(θ)`` + the
one-step problem of the law):

* **Watt governor** (LTI, m = 1, ``Sign``): ``ns.get_problem("watt")``,
  h = 1e-4, T = 30 (300 000 steps), θ = 1, every step saved and
  ``save_every=100``. Siconos: ``FirstOrderLinearTIDS`` + ``FirstOrderLinearTIR``
  + ``RelayNSL`` + ``Relay`` (``scripts/_siconos_watt.py``).
* **Drill** (nonlinear, m = 1, asymmetric relay with a load jump):
  ``ns.get_problem("drill")`` (module-level numba functions, so compiled by
  default), h = 1e-3 and 1e-4, T = 20, θ = 1; also the numpy loop
  (``compiled=False``) at h = 1e-3, whose trajectory must equal the compiled
  one. Siconos: Python callbacks (``scripts/_siconos_drill.py``).
* **Diode bridge** (LTI complementarity, m = 4): Siconos' own example
  ``examples/electronics/DiodeBridge`` (LC oscillator 10 mH / 1 µF, 10 V,
  1 kΩ load through four ideal diodes), ``LinearSystem(A, B, C,
  law=Complementarity(), D=D)``, θ = 0.5 as in the example, h = 1e-6
  (the example's, 5 000 steps) and 1e-7 (50 000 steps), T = 5 ms.
  Siconos: ``FirstOrderLinearTIDS`` + ``FirstOrderLinearTIR`` +
  ``ComplementarityConditionNSL`` + ``LCP`` (``scripts/_siconos_diode_bridge.py``).
* **Rectifier with a sinusoidal source** (LTI complementarity, m = 4,
  time-dependent input): Siconos' example ``DiodeBridgePowSup`` (source
  10 cos(10⁴ t) V, bridge with 0.21 V diode thresholds, 300 nF filter, 1 kΩ
  load); ours ``LinearSystem(..., e=lambda t: ...)``; θ = 0.5, h = 1e-6,
  T = 5 ms (the example's) and 50 ms. Siconos: ``FirstOrderLinearR`` with the
  example's C plugin for ``e(t)``, and ``FirstOrderLinearTIR`` with ``e``
  rewritten from the Python loop (``scripts/_siconos_rectifier.py``).
* **Compile / cache**: each compiled loop (``lti_scalar``, ``lti`` for the
  bridge's and the two masses' dimensions, ``nonlinear``) compiled in a
  fresh process with ``NUMBA_CACHE_DIR`` set to an empty temporary directory
  (the first process on a machine), then a second process with the same, now
  warm, cache — including the whole wall time of
  ``python -c "import nonsmooth as ns; ns.simulate(ns.get_problem('drill', c=0.7), h=1e-3)"``.

Siconos is importable only from the system interpreter (``--siconos-python``,
default ``/usr/bin/python3``); its halves run as subprocesses that print JSON,
and are skipped (with a message) when it is absent. Every timing is repeated
``--repeats`` rounds, interleaved ours/Siconos round by round so both see the same
machine load. A timed sample of either side spans at least ``--window`` seconds
of wall clock (default 0.02): each of Siconos' step loops does (its shortest
here, the bridge's 5 000 steps, takes ≈ 25 ms), and a shorter call of ours is
repeated back to back within the window, the sample being the window's time per
call (``Bench``). A lone 0.3 ms call timed right after Siconos' subprocess
measures the machine's caches and wake-up more than the engine — 2–3× slower
than the same call back to back — while Siconos' 25 ms loop hardly sees them;
windows of equal length give both sides the same share. Each side takes two
samples a round; the first call of ours after the other side's subprocess is
also kept alone (the "first call" ratio of the goals' table, the measurement of
the earlier runs). The tables give the best and the median, and the ratios use
the best (the least disturbed run on a shared machine). Our times are taken around
the whole ``simulate()`` call (validation, one-step matrices, tables, the
loop, the result); Siconos' around its step loop only (model construction
excluded), which favours Siconos, and so does running them with one BLAS thread
(``--siconos-blas-threads 1``, the default: with Debian's OpenBLAS default of
one thread per core, Siconos' LCP steps wait for a second thread that a
shared 2-core machine does not schedule, and its wall-clock rate halves).
Changes to the sources of ``nonsmooth/`` or ``problems/`` during the run
(another engineer at work) are detected and reported: they invalidate numba's
cache and the numbers then mix versions.

Accuracy: ours and Siconos at sampled steps (the same scheme and h, so they
should agree to solver tolerance and rounding), ours compiled against ours numpy
at every step, and (Watt) both against a fine reference (ours at h/100).

Usage::

    .venv/bin/python scripts/bench_timestepping.py [--quick] [--out FILE.md] [--repeats N] [--window S]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

WATT = dict(h=1e-4, T=30.0)
DRILL = dict(hs=(1e-3, 1e-4), T=20.0, h_numpy=1e-3)
BRIDGE = dict(L=1e-2, Cap=1e-6, R=1e3, V0=10.0, theta=0.5, configs=((1e-6, 5e-3), (1e-7, 5e-3)))
RECTIFIER = dict(R=1e3, Cf=300e-9, threshold=0.21, omega=1e4, amplitude=10.0, theta=0.5,
                 configs=((1e-6, 5e-3), (1e-6, 5e-2)))

#: Goals of the issue (ratio of steps/s to Siconos, wall clock, best of repeats).
GOALS = {"watt": 200.0, "drill": 100.0, "bridge": 50.0}
TOL_SICONOS, TOL_NUMPY = 1e-8, 1e-10
TARGET_WARM, TARGET_COLD = 2.0, 10.0


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short horizons (a smoke run, not the numbers to quote)")
    p.add_argument("--repeats", type=int, default=3, help="timings per configuration (default 3)")
    p.add_argument("--out", type=Path, help="also write the markdown report here")
    p.add_argument("--siconos-python", default="/usr/bin/python3", help="interpreter that can import siconos")
    p.add_argument("--no-siconos", action="store_true", help="skip the Siconos halves")
    p.add_argument("--cold-compile", choices=("auto", "yes", "no"), default="auto",
                   help="measure cold numba compiles in subprocesses with empty caches (auto: not with --quick)")
    p.add_argument("--blas-threads", type=int, default=None,
                   help="set OPENBLAS/OMP/MKL_NUM_THREADS for our process before numpy loads (default: leave as is)")
    p.add_argument("--siconos-blas-threads", type=int, default=1,
                   help="OPENBLAS/OMP/MKL_NUM_THREADS of the Siconos subprocesses (default 1: on a shared 2-core "
                        "machine a second BLAS thread makes Siconos' LCP steps wait, halving its wall-clock rate; "
                        "0: leave as is)")
    p.add_argument("--window", type=float, default=Bench.WINDOW,
                   help=f"least wall-clock seconds of one timed sample (default {Bench.WINDOW:g}): shorter calls of "
                        "ours are repeated back to back within it; 0: every call its own sample")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    if not (args.window >= 0 and math.isfinite(args.window)):
        p.error("--window must be a finite number of seconds >= 0")
    return args


# --------------------------------------------------------------------------------------
# Problems (ours)


def bridge_matrices(L, Cap, R):
    """Siconos' DiodeBridge example: x = (v_L, i_L), λ = (−v_DR1, −v_DF2, i_DF1, i_DR2)."""
    A = [[0.0, -1.0 / Cap], [1.0 / L, 0.0]]
    B = [[0.0, 0.0, -1.0 / Cap, 1.0 / Cap], [0.0, 0.0, 0.0, 0.0]]
    C = [[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]
    D = [[1.0 / R, 1.0 / R, -1.0, 0.0], [1.0 / R, 1.0 / R, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    return A, B, C, D


def bridge_system(ns, p):
    A, B, C, D = bridge_matrices(p["L"], p["Cap"], p["R"])
    return ns.LinearSystem(A, B, C, law=ns.Complementarity(), D=D)


def rectifier_system(ns, np, p, jit=None):
    """Siconos' DiodeBridgePowSup example: x = v_C, the source V cos(ω t) in e(t).

    ``jit``: ``numba.njit`` to give the source as a numba function (tabulated in compiled code), else Python.
    """
    R, Cf, thr, omega, amp = p["R"], p["Cf"], p["threshold"], p["omega"], p["amplitude"]
    D = np.zeros((4, 4))
    D[0, 1], D[1, 0], D[1, 2], D[1, 3], D[2, 1], D[3, 1] = -1.0, 1.0, 1.0, -1.0, -1.0, 1.0
    z0 = D @ (-thr * np.array([0.0, 1.0, 0.0, 0.0])) + thr * np.array([1.0, 0.0, 1.0, 1.0])
    e0, e1, e2, e3 = (float(v) for v in z0)
    cos = math.cos

    def source(t):
        v = amp * cos(omega * t)
        return np.array([e0, e1, e2 - v, e3 + v])

    return ns.LinearSystem([[-1.0 / (R * Cf)]], [[1.0 / Cf, 0.0, 1.0 / Cf, 0.0]], [[1.0], [0.0], [1.0], [0.0]],
                           law=ns.Complementarity(), D=D, e=source if jit is None else jit(source))


# --------------------------------------------------------------------------------------
# Siconos subprocesses


def siconos_available(python: str) -> tuple[bool, str]:
    try:
        out = subprocess.run([python, "-c", "import siconos, siconos.kernel; print(getattr(siconos, 'version', '?'))"],
                             capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{python}: {exc}"
    if out.returncode != 0:
        return False, (out.stderr.strip().splitlines() or ["import failed"])[-1]
    return True, out.stdout.strip()


BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Environment of the Siconos subprocesses (set by main from --siconos-blas-threads).
SICONOS_ENV: dict = dict(os.environ)


def run_siconos(python: str, script: str, options: dict, sample_steps, timeout: float = 3600) -> dict:
    cmd = [python, str(HERE / script)]
    for key, value in options.items():
        cmd.append(f"--{key}")
        cmd.extend(str(v) for v in (value if isinstance(value, (list, tuple)) else [value]))
    cmd.append("--sample-steps")
    cmd.extend(str(k) for k in sample_steps)
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=SICONOS_ENV)
    if out.returncode != 0:
        raise RuntimeError(f"{script} failed (exit {out.returncode}): {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------------------
# Timing helpers


class Timings:
    """Wall and CPU times per run of one configuration, a sample per :class:`Bench` window."""

    def __init__(self, label: str):
        self.label, self.steps, self.walls, self.cpus, self.note = label, None, [], [], ""
        self.first_walls: list[float] = []  # the first run of each round alone (right after the other side)
        self.calls: list[int] = []  # runs per sample

    def add(self, wall_cpu: tuple[float, float], steps: int, calls: int = 1, first: float | None = None):
        """A sample: ``wall_cpu`` per run over ``calls`` runs; ``first``: the round's first run alone [s]."""
        self.walls.append(wall_cpu[0])
        self.cpus.append(wall_cpu[1])
        self.calls.append(calls)
        if first is not None:
            self.first_walls.append(first)
        self.steps = steps

    @property
    def ok(self):
        return bool(self.walls)

    @property
    def best(self):
        return min(self.walls) if self.walls else math.nan

    @property
    def median(self):
        return statistics.median(self.walls) if self.walls else math.nan

    @property
    def rate(self):
        return self.steps / self.best if self.walls else math.nan

    @property
    def cpu_rate(self):
        return self.steps / min(self.cpus) if self.cpus else math.nan

    @property
    def first_rate(self):
        """Steps/s of the best first run of a round, timed alone (the measurement of the runs before 2026-12-24)."""
        return self.steps / min(self.first_walls) if self.first_walls else math.nan


def timed(fn):
    """((wall, CPU) seconds, result) of ``fn()``; CPU time is this process's, all threads."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return (time.perf_counter() - t0, time.process_time() - c0), out


def windowed(fn, window: float):
    """``fn()`` back to back until ``window`` seconds have passed (once if it alone lasts that long).

    Returns ``((wall, CPU) per call, calls, the first call's wall time, the last result)``.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    first = elapsed = time.perf_counter() - t0
    calls = 1
    while elapsed < window:
        out = fn()
        calls += 1
        elapsed = time.perf_counter() - t0
    return (elapsed / calls, (time.process_time() - c0) / calls), calls, first, out


def sample_steps_for(K: int, n: int = 20, extra=()) -> list[int]:
    return sorted({max(1, round(K * (i + 1) / n)) for i in range(n)} | {K} | set(extra))


class Bench:
    """Interleaved rounds: every ours configuration, then every Siconos one, ``R`` times.

    In each round each side takes :attr:`SAMPLES` samples back to back — ours that many windows of
    ``simulate()`` calls, Siconos that many model builds and step loops in its one process. A sample spans at
    least ``window`` seconds (:attr:`WINDOW` by default): a call of ours shorter than that is repeated back to
    back and the sample is the window's time per call, its first call included; every Siconos loop of this
    benchmark is that long by itself. One run of a 0.3 ms call of ours (the diode bridge's 5 000 steps) right
    after Siconos' subprocess took 0.8–1.2 ms, the second 0.4–0.75 ms and the mean of a 25 ms window
    0.33–0.54 ms (2026-12-24), and a single run right after a 60 ms ``time.sleep`` is as slow: the machine's
    caches and wake-up, which Siconos' 25 ms loop spreads over its whole length. The first run of ours in each
    round is also kept alone (:attr:`Timings.first_rate`), the one-run-per-round measurement of the earlier
    reports.
    """

    SAMPLES = 2
    WINDOW = 0.02

    def __init__(self, R: int, siconos_python: str | None, say, window: float = WINDOW):
        self.R, self.python, self.say, self.window = R, siconos_python, say, window

    def run(self, ours: dict, siconos: dict):
        """``ours``: key → (label, thunk); ``siconos``: key → (label, script, options, sample_steps)."""
        rows = {key: Timings(label) for key, (label, _) in ours.items()}
        rows.update({key: Timings(label) for key, (label, *_rest) in siconos.items()})
        results, runs, failed = {}, {}, {}
        for _ in range(self.R):
            for key, (_, thunk) in ours.items():
                for i in range(self.SAMPLES):
                    per_call, calls, first, res = windowed(thunk, self.window)
                    rows[key].add(per_call, res.n_steps, calls, first if i == 0 else None)
                results[key] = res
            for key, (_, script, options, steps) in siconos.items():
                if key in failed or self.python is None:
                    continue
                try:
                    out = run_siconos(self.python, script, options | {"repeats": self.SAMPLES}, steps)
                except (RuntimeError, subprocess.TimeoutExpired, ValueError) as exc:
                    failed[key] = str(exc)
                    self.say(f"(Siconos {key} failed: {exc})")
                    continue
                for i, wall_cpu in enumerate(zip(out["walls"], out["cpus"])):
                    rows[key].add(wall_cpu, out["steps"], first=wall_cpu[0] if i == 0 else None)
                runs.setdefault(key, out)
        return rows, results, runs


# --------------------------------------------------------------------------------------
# Compile / cache subprocesses

_PROBE = """\
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import nonsmooth as ns
t1 = time.perf_counter()
{build}
t2 = time.perf_counter()
r = {call}
t3 = time.perf_counter()
print(json.dumps(dict(import_s=t1 - t0, simulate_s=t3 - t2, compile_time=r.extras.get("compile_time"),
                      loop=r.extras["loop"], backend=r.backend, steps=r.n_steps)))
"""

_BRIDGE_BUILD = ("s = ns.LinearSystem([[0, -1e6], [100, 0]], [[0, 0, -1e6, 1e6], [0, 0, 0, 0]], "
                 "[[0, 0], [0, 0], [-1, 0], [1, 0]], law=ns.Complementarity(), "
                 "D=[[1e-3, 1e-3, -1, 0], [1e-3, 1e-3, 0, -1], [1, 0, 0, 0], [0, 1, 0, 0]])")
_RECT_BUILD = ("import math\n"
               "s = ns.LinearSystem([[-1 / 3e-4]], [[1 / 3e-7, 0, 1 / 3e-7, 0]], [[1], [0], [1], [0]], "
               "law=ns.Complementarity(), D=[[0, -1, 0, 0], [1, 0, 1, -1], [0, -1, 0, 0], [0, 1, 0, 0]], "
               "e=lambda t: np.array([0.42, 0, 0.42 - 10 * math.cos(1e4 * t), 10 * math.cos(1e4 * t)]))")

#: loop → the processes run one after the other on one cache directory, empty before the first:
#: (what, build, call).
_WATT_RUN = ("Watt", "", "ns.simulate(ns.get_problem('watt'), h=1e-3)")
_BRIDGE_RUN = ("diode bridge", _BRIDGE_BUILD, "ns.simulate(s, [10.0, 0.0], (0, 5e-3), h=1e-6, theta=0.5)")
_DRILL_RUN = ("drill c = 1", "", "ns.simulate(ns.get_problem('drill'), h=1e-3)")
#: Two relays: the m > 1 loop compiled for (n, m) = (4, 2), with bounds other than a complementarity's.
_TWO_MASSES_RUN = ("two masses", "", "ns.simulate(ns.get_problem('two_masses'), h=1e-3)")
COMPILE_PLAN = {
    "lti_scalar (Watt, m = 1)": [_WATT_RUN, _WATT_RUN],
    "lti (diode bridge, n = 2, m = 4)": [_BRIDGE_RUN, _BRIDGE_RUN,
                                        ("rectifier, e(t) (its own loop, n = 1: the entries cached)", _RECT_BUILD,
                                         "ns.simulate(s, [0.0], (0, 5e-3), h=1e-6, theta=0.5)")],
    "lti (two masses, n = 4, m = 2)": [_TWO_MASSES_RUN, _TWO_MASSES_RUN],
    "nonlinear (drill)": [_DRILL_RUN, _DRILL_RUN,
                          ("drill c = 0.7 (new parameters)", "",
                           "ns.simulate(ns.get_problem('drill', c=0.7), h=1e-3)")],
}
DRILL_COMMAND = "import nonsmooth as ns; ns.simulate(ns.get_problem('drill', c=0.7), h=1e-3)"


def _process(python: str, code: str, cache: str, timeout: float = 900) -> tuple[float, dict | None]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.perf_counter()
    out = subprocess.run([python, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip()[-2000:])
    lines = out.stdout.strip().splitlines()
    return wall, (json.loads(lines[-1]) if lines else None)


def compile_cache_times(python: str, R: int) -> tuple[list[tuple], list[float]]:
    """Per loop: the first process with an empty cache (cold), then second processes with the same cache.

    Returns ``(rows, drill_command_walls)``; a row is ``(loop, what, process no., whole wall, probe dict)``.
    """
    rows, drill_walls = [], []
    for loop, plan in COMPILE_PLAN.items():
        with tempfile.TemporaryDirectory(prefix="nonsmooth-numba-") as cache:
            for i, (what, build, call) in enumerate(plan, start=1):
                wall, probe = _process(python, _PROBE.format(build=build, call=call), cache)
                rows.append((loop, what, i, wall, probe))
            if loop.startswith("nonlinear"):
                for _ in range(R):
                    drill_walls.append(_process(python, DRILL_COMMAND, cache)[0])
    return rows, drill_walls


# --------------------------------------------------------------------------------------
# Report


def git_state() -> tuple[str, str]:
    """(short HEAD, the engine files that differ from it: the numbers belong to the working tree)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT,
                              timeout=30).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "nonsmooth", "problems"], capture_output=True,
                               text=True, cwd=ROOT, timeout=30).stdout.split("\n")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown", "unknown (no git)"
    changed = [line[3:] for line in dirty if line.strip()]
    return head or "?", (f"uncommitted changes in {', '.join(changed)}" if changed else "clean")


def source_digests() -> dict[str, str]:
    """Path → hash of every source of nonsmooth/ and problems/ (to notice a change during the run)."""
    import hashlib

    paths = sorted([*(ROOT / "nonsmooth").rglob("*.py"), *(ROOT / "problems").rglob("*.py")])
    return {str(p.relative_to(ROOT)): hashlib.sha256(p.read_bytes()).hexdigest()[:12] for p in paths}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def fmt_rate(r):
    if not math.isfinite(r):
        return "—"
    return f"{r:,.0f}" if r < 1e4 else f"{r:.3g}".replace("e+0", "e").replace("e+", "e")


def fmt_s(s):
    return "—" if not math.isfinite(s) else f"{s:.4g}"


def fmt_ratio(r):
    return "—" if not math.isfinite(r) else f"{r:.3g}"


def fmt_err(e):
    return "—" if e is None or not math.isfinite(e) else f"{e:.2e}"


def ratio(a: Timings, b: Timings | None, cpu: bool = False) -> float:
    if b is None or not (a.ok and b.ok):
        return math.nan
    return a.cpu_rate / b.cpu_rate if cpu else a.rate / b.rate


def table(rows: list[Timings], reference: Timings | None) -> list[str]:
    out = ["| configuration | steps | runs/sample | best [s] | median [s] | steps/s (best) | ns/step | × Siconos "
           "| CPU steps/s (best) | × Siconos (CPU) |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for t in rows:
        if not t.ok:
            continue
        out.append(f"| {t.label}{(' — ' + t.note) if t.note else ''} | {t.steps or 0:,} | "
                   f"{min(t.calls)}–{max(t.calls)} | {fmt_s(t.best)} | "
                   f"{fmt_s(t.median)} | {fmt_rate(t.rate)} | {1e9 / t.rate:,.0f} | {fmt_ratio(ratio(t, reference))} | "
                   f"{fmt_rate(t.cpu_rate)} | {fmt_ratio(ratio(t, reference, cpu=True))} |")
    return out


def sampled(run: dict, steps, lam_slice=None):
    """(x, λ) of a Siconos run at ``steps`` as arrays (λ 2-D)."""
    import numpy as np

    x = np.array([run["samples"][str(k)][0] for k in steps], dtype=float)
    lam = np.array([np.atleast_1d(run["samples"][str(k)][1]) for k in steps], dtype=float)
    return x, lam


def max_diff(a, b) -> float:
    import numpy as np

    return float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))))


def main(argv=None):  # noqa: C901 - one linear report
    args = parse_args(argv)
    if args.siconos_blas_threads:
        SICONOS_ENV.update({var: str(args.siconos_blas_threads) for var in BLAS_VARS})
    if args.blas_threads is not None:  # must happen before numpy is imported
        for var in BLAS_VARS:
            os.environ[var] = str(args.blas_threads)
    sys.path.insert(0, str(ROOT))
    import numba
    import numpy as np

    import nonsmooth as ns

    R = args.repeats
    quick = args.quick
    w = dict(WATT, T=3.0 if quick else WATT["T"])
    d = dict(DRILL, T=2.0 if quick else DRILL["T"])
    rect_configs = RECTIFIER["configs"][:1] if quick else RECTIFIER["configs"]
    cold = args.cold_compile == "yes" or (args.cold_compile == "auto" and not quick)
    lines: list[str] = []
    say = lambda s="": (lines.append(s), print(s, flush=True))  # noqa: E731
    summary: list[tuple] = []  # (problem, config, ours Timings, Siconos Timings, goal)
    accuracy: list[tuple] = []  # (problem, comparison, x diff, λ diff, tolerance[, judged on x only])

    have_siconos, sic_info = (False, "--no-siconos") if args.no_siconos else siconos_available(args.siconos_python)
    bench = Bench(R, args.siconos_python if have_siconos else None, say, args.window)
    head, dirty = git_state()
    digests = source_digests()
    load_start = uptime()
    t_run = time.perf_counter()
    say(f"# Time-stepping benchmark: nonsmooth vs Siconos{' (quick run)' if quick else ''}")
    say()
    say(f"- date: {time.strftime('%Y-%m-%d %H:%M %Z')}, host: {os.uname().nodename}, {os.cpu_count()} CPUs")
    say(f"- `git rev-parse --short HEAD`: {head}; nonsmooth/ and problems/ in the work tree: {dirty}")
    say(f"- `uptime` at start: {load_start}")
    blas = (args.blas_threads if args.blas_threads is not None
            else f"default (OPENBLAS_NUM_THREADS {os.environ.get('OPENBLAS_NUM_THREADS', 'unset')})")
    say(f"- ours: nonsmooth {ns.__version__} (numpy {np.__version__}, numba {numba.__version__}), python "
        f"{sys.version.split()[0]}; BLAS threads: {blas}")
    sic_line = (f"Debian python3-siconos 4.4 (siconos.version = {sic_info}), via {args.siconos_python}"
                if have_siconos else f"not found, skipped ({sic_info})")
    say(f"- Siconos: {sic_line}; BLAS threads: "
        f"{args.siconos_blas_threads if args.siconos_blas_threads else 'default'}")
    say(f"- repeats: {R} rounds, interleaved ours/Siconos round by round, each side {Bench.SAMPLES} samples back to "
        f"back in a round, each sample at least {args.window * 1e3:g} ms of wall clock (ours: `simulate()` calls "
        "repeated back to back within the window, the sample their time per call; Siconos: a model build and loop "
        "in one process, every loop that long by itself); ratios from the best sample (wall clock), medians shown; "
        "the goals' table also gives the ratio of the best first runs of the rounds timed alone (ours right after "
        "Siconos' subprocess: the measurement before 2026-12-24); CPU columns: process CPU time (less sensitive to "
        "other users of the machine). Ours: the whole `simulate()` call; Siconos: its step loop only.")
    say()

    # ================= Watt
    watt = ns.get_problem("watt")
    h, T = w["h"], w["T"]
    K = round(T / h)
    (wall_first, _), first = timed(lambda: ns.simulate(watt, t_span=(0.0, 0.01), h=h))
    compile_in_process = first.extras.get("compile_time", math.nan)
    overhead = min(timed(lambda: ns.simulate(watt, t_span=(0.0, 10 * h), h=h))[0][0] for _ in range(max(5, R)))
    steps = sample_steps_for(K, 30)
    T_np = 0.3 if quick else 1.0
    wp = watt.params
    rows, res, runs = bench.run(
        {"c1": ("ours, default (compiled), every step saved", lambda: ns.simulate(watt, t_span=(0.0, T), h=h)),
         "c100": ("ours, default (compiled), save_every=100",
                  lambda: ns.simulate(watt, t_span=(0.0, T), h=h, save_every=100)),
         "np": (f"ours, numpy loop `compiled=False` (T = {T_np:g})",
                lambda: ns.simulate(watt, t_span=(0.0, T_np), h=h, compiled=False))},
        {"sic": ("Siconos, TimeStepping + EulerMoreauOSI + Relay", "_siconos_watt.py",
                 {"A": wp["A"], "B": wp["B"], "x0": list(watt.x0), "h": h, "T": T}, steps)})
    full = res["c1"]
    assert full.success and full.n_steps == K, (full.status, full.n_steps, K)
    sic = rows["sic"] if rows["sic"].ok else None
    if "sic" in runs:
        rows["sic"].note = f"solver {runs['sic']['solver']}, Python step loop"
    rows["np"].note = f"backend {res['np'].backend}"
    say(f"## Watt governor (LTI, m = 1; h = {h:g}, T = {T:g}: {K:,} steps, θ = 1)")
    say()
    for line in table(list(rows.values()), sic):
        say(line)
    say()
    say(f"- compiled loop in this process: `extras['compile_time']` (numba cache load or compile) "
        f"{compile_in_process:.3f} s, first call {wall_first:.3f} s; fixed cost of one `simulate()` call "
        f"(10 steps, best of {max(5, R)}): {overhead * 1e3:.2f} ms")
    summary += [("Watt", "every step saved", rows["c1"], sic, GOALS["watt"]),
                ("Watt", "save_every=100", rows["c100"], sic, None)]
    idx = np.array(steps)
    h_ref = h / (10 if quick else 100)
    t_samples = idx * h
    wall_ref, ref = timed(lambda: ns.simulate(watt, t_span=(0.0, T), h=h_ref, t_eval=t_samples))
    compiled_short = ns.simulate(watt, t_span=(0.0, T_np), h=h)
    say()
    say(f"Accuracy at {len(steps)} sampled steps (max over samples and components):")
    say()
    say("| comparison | max abs difference in x | max abs difference in λ |")
    say("|---|---:|---:|")
    if "sic" in runs:
        sx, sl = sampled(runs["sic"], steps)
        ex, el = max_diff(full.x[idx], sx), max_diff(full.lam[idx], sl)
        say(f"| ours vs Siconos (same h) | {fmt_err(ex)} | {fmt_err(el)} |")
        say(f"| Siconos vs fine reference (ours, h = {h_ref:g}) | {fmt_err(max_diff(sx, ref.x))} | — |")
        accuracy.append(("Watt", "ours vs Siconos, 30 sampled steps", ex, el, TOL_SICONOS))
    say(f"| ours vs fine reference (ours, h = {h_ref:g}, {ref.n_steps:,} steps, {wall_ref[0]:.1f} s) | "
        f"{fmt_err(max_diff(full.x[idx], ref.x))} | — |")
    ex, el = max_diff(compiled_short.x, res["np"].x), max_diff(compiled_short.lam, res["np"].lam)
    say(f"| ours compiled vs numpy loop (T = {T_np:g}, every step) | {fmt_err(ex)} | {fmt_err(el)} |")
    accuracy.append(("Watt", f"compiled vs numpy, every step to T = {T_np:g}", ex, el, TOL_NUMPY))
    say()
    say(f"Final state ours: {np.array2string(full.x[-1], precision=10)}" +
        (f"; Siconos: {np.array2string(np.array(runs['sic']['x_final']), precision=10)}" if "sic" in runs else ""))

    # ================= Drill
    drill = ns.get_problem("drill")
    dp = drill.params
    (wall_first_d, _), first_d = timed(lambda: ns.simulate(drill, t_span=(0.0, 0.01), h=1e-3))
    say()
    say(f"## Drill (nonlinear, m = 1; γ {dp['gamma0']:g} → {dp['gamma1']:g} at τ = {dp['tau']:g}; T = {d['T']:g}, "
        "θ = 1, Newton `full`)")
    say()
    say(f"- `ns.get_problem('drill')`: numba functions of (t, u, p), so `simulate` runs the compiled loop by default "
        f"({first_d.extras['loop']}, backend {first_d.backend}); compile time in this process "
        f"{first_d.extras.get('compile_time', math.nan):.3f} s (first call {wall_first_d:.3f} s)")
    numpy_drill = {}
    for hd in d["hs"]:
        Kd = round(d["T"] / hd)
        d_steps = sample_steps_for(Kd, 20, extra=(round(dp["tau"] / hd), round(dp["tau"] / hd) + 1))
        ours = {"c": ("ours, default (compiled)", lambda hd=hd: ns.simulate(drill, t_span=(0.0, d["T"]), h=hd))}
        if math.isclose(hd, d["h_numpy"]):
            ours["np"] = ("ours, numpy loop `compiled=False`",
                          lambda hd=hd: ns.simulate(drill, t_span=(0.0, d["T"]), h=hd, compiled=False))
        opts = {k: dp[k] for k in ("a", "c", "M", "gamma0", "gamma1", "tau")} | {"h": hd, "T": d["T"]}
        rows, res, runs = bench.run(ours, {"sic": ("Siconos, Python callbacks (Newton)", "_siconos_drill.py", opts,
                                                   d_steps)})
        for key, r in res.items():
            rows[key].note = f"{r.newton_iterations[1:].mean():.2f} Newton it./step, {r.backend}"
        if "sic" in runs:
            rows["sic"].note = (f"{runs['sic']['newton_iterations'] / runs['sic']['steps']:.2f} Newton it./step, "
                                f"{runs['sic']['solver']}")
        sic = rows["sic"] if rows["sic"].ok else None
        say()
        say(f"### h = {hd:g} ({Kd:,} steps)")
        say()
        for line in table(list(rows.values()), sic):
            say(line)
        summary.append(("Drill", f"h = {hd:g}", rows["c"], sic, GOALS["drill"]))
        di = np.array(d_steps)
        say()
        say("| comparison | max abs difference in x | max abs difference in λ |")
        say("|---|---:|---:|")
        if "sic" in runs:
            sx, sl = sampled(runs["sic"], d_steps)
            ex, el = max_diff(res["c"].x[di], sx), max_diff(res["c"].lam[di], sl)
            say(f"| ours vs Siconos, {len(d_steps)} sampled steps (incl. the load jump) | {fmt_err(ex)} | "
                f"{fmt_err(el)} |")
            accuracy.append(("Drill", f"ours vs Siconos, h = {hd:g}", ex, el, TOL_SICONOS))
        if "np" in res:
            ex, el = max_diff(res["c"].x, res["np"].x), max_diff(res["c"].lam, res["np"].lam)
            say(f"| ours compiled vs ours numpy loop, every step | {fmt_err(ex)} | {fmt_err(el)} |")
            accuracy.append(("Drill", f"compiled vs numpy, every step, h = {hd:g}", ex, el, TOL_NUMPY))
            numpy_drill[hd] = (rows["c"], rows["np"])
        eq1 = drill.facts["equilibrium_after"]
        say(f"| ours at T vs the γ1 equilibrium {np.array2string(eq1, precision=4)} | "
            f"{fmt_err(max_diff(res['c'].x[-1], eq1))} | — |")

    # ================= Diode bridge
    bp = BRIDGE
    bridge = bridge_system(ns, bp)
    bx0 = np.array([bp["V0"], 0.0])
    (wall_first_b, _), first_b = timed(lambda: ns.simulate(bridge, bx0, (0.0, 1e-5), h=1e-6, theta=bp["theta"]))
    say()
    say("## Diode bridge (LTI complementarity, m = 4; Siconos' DiodeBridge example, θ = 0.5)")
    say()
    say("`LinearSystem(A, B, C, law=Complementarity(), D=D)` with Siconos' matrices unchanged "
        "(x' = A x + B λ, y = C x + D λ, 0 ≤ y ⊥ λ ≥ 0, x = (v_L, i_L), λ = (−v_DR1, −v_DF2, i_DF1, i_DR2)), "
        f"x0 = ({bp['V0']:g} V, 0 A).")
    say()
    say(f"- compiled loop (`lti`, m = 4) in this process, before timing: `extras['compile_time']` "
        f"{first_b.extras.get('compile_time', math.nan):.3f} s (first call {wall_first_b:.3f} s)")
    for i, (hb, Tb) in enumerate(BRIDGE["configs"]):
        Kb = round(Tb / hb)
        b_steps = sample_steps_for(Kb, 50)
        ours = {"c": ("ours, default (compiled)",
                      lambda hb=hb, Tb=Tb: ns.simulate(bridge, bx0, (0.0, Tb), h=hb, theta=bp["theta"]))}
        if i == 0:
            ours["np"] = ("ours, numpy loop `compiled=False`",
                          lambda hb=hb, Tb=Tb: ns.simulate(bridge, bx0, (0.0, Tb), h=hb, theta=bp["theta"],
                                                           compiled=False))
        opts = {k: bp[k] for k in ("L", "Cap", "R", "V0", "theta")} | {"h": hb, "T": Tb}
        rows, res, runs = bench.run(ours, {"sic": ("Siconos, TimeStepping + EulerMoreauOSI + LCP",
                                                   "_siconos_diode_bridge.py", opts, b_steps)})
        rows["c"].note = (f"{res['c'].backend}, previous mode held {res['c'].extras.get('previous_mode_held', 0):,}, "
                          f"Lemke calls {res['c'].extras.get('lemke_calls', 0):,}")
        if "np" in res:
            rows["np"].note = f"backend {res['np'].backend}"
        if "sic" in runs:
            rows["sic"].note = f"solver {runs['sic']['solver']}, Python step loop"
        sic = rows["sic"] if rows["sic"].ok else None
        say()
        say(f"### h = {hb:g}, T = {Tb:g} ({Kb:,} steps)")
        say()
        for line in table(list(rows.values()), sic):
            say(line)
        summary.append(("Diode bridge", f"h = {hb:g}", rows["c"], sic, GOALS["bridge"]))
        bi = np.array(b_steps)
        say()
        say("| comparison | max abs difference in x | max abs difference in λ |")
        say("|---|---:|---:|")
        if "sic" in runs:
            sx, sl = sampled(runs["sic"], b_steps)
            ex, el = max_diff(res["c"].x[bi], sx), max_diff(res["c"].lam[bi], sl)
            say(f"| ours vs Siconos, {len(b_steps)} sampled steps | {fmt_err(ex)} | {fmt_err(el)} |")
            accuracy.append(("Diode bridge", f"ours vs Siconos, h = {hb:g}", ex, el, TOL_SICONOS))
            say(f"| (scale: max abs x, λ over the samples) | {np.max(np.abs(sx)):.3g} | {np.max(np.abs(sl)):.3g} |")
        if "np" in res:
            ex, el = max_diff(res["c"].x, res["np"].x), max_diff(res["c"].lam, res["np"].lam)
            say(f"| ours compiled vs ours numpy loop, every step | {fmt_err(ex)} | {fmt_err(el)} |")
            accuracy.append(("Diode bridge", f"compiled vs numpy, every step, h = {hb:g}", ex, el, TOL_NUMPY))
        say()
        say(f"Final state ours: {np.array2string(res['c'].x[-1], precision=10)}" +
            (f"; Siconos: {np.array2string(np.array(runs['sic']['x_final']), precision=10)}" if "sic" in runs else ""))

    # ================= Rectifier with a sinusoidal source
    rp = RECTIFIER
    rect = rectifier_system(ns, np, rp)
    import numba

    rect_nb = rectifier_system(ns, np, rp, jit=numba.njit)
    rx0 = np.array([0.0])
    (wall_first_r, _), first_r = timed(lambda: ns.simulate(rect, rx0, (0.0, 1e-5), h=1e-6, theta=rp["theta"]))
    (wall_first_rn, _), _ = timed(lambda: ns.simulate(rect_nb, rx0, (0.0, 1e-5), h=1e-6, theta=rp["theta"]))
    say()
    say("## Rectifier driven by a sinusoidal source (LTI complementarity, m = 4, time-dependent input; "
        "Siconos' DiodeBridgePowSup example, θ = 0.5)")
    say()
    say(f"Ours: `LinearSystem(A, B, C, law=Complementarity(), D=D, e=source)` with `source(t)` a plain Python function "
        f"returning e(t) = z0 + {rp['amplitude']:g} cos({rp['omega']:g} t) (0, 0, −1, 1) (evaluated by the library "
        "chunk by chunk in Python, then the compiled loop). Siconos: `plugin` — the example's `FirstOrderLinearR` "
        "with the C plugin `SinPo` for e(t); `python` — `FirstOrderLinearTIR` whose e vector the Python step loop "
        "rewrites before each step. × Siconos against the faster of the two. `ours, e(t) a numba function`: the same "
        "`source` passed through `numba.njit`, so the library tabulates it in compiled code (the analogue of "
        "Siconos' C plugin).")
    say()
    say(f"- compiled loop in this process, before timing (`lti`, n = 1, m = 4): "
        f"`extras['compile_time']` {first_r.extras.get('compile_time', math.nan):.3f} s "
        f"(first call {wall_first_r:.3f} s; the numba source's first call, its tabulator compiled or loaded: "
        f"{wall_first_rn:.3f} s)")
    for i, (hr, Tr) in enumerate(rect_configs):
        Kr = round(Tr / hr)
        r_steps = sample_steps_for(Kr, 50)
        ours = {"c": ("ours, default (compiled)",
                      lambda hr=hr, Tr=Tr: ns.simulate(rect, rx0, (0.0, Tr), h=hr, theta=rp["theta"])),
                "nb": ("ours, default (compiled), e(t) a numba function",
                       lambda hr=hr, Tr=Tr: ns.simulate(rect_nb, rx0, (0.0, Tr), h=hr, theta=rp["theta"]))}
        if i == 0:
            ours["np"] = ("ours, numpy loop `compiled=False`",
                          lambda hr=hr, Tr=Tr: ns.simulate(rect, rx0, (0.0, Tr), h=hr, theta=rp["theta"],
                                                           compiled=False))
        opts = {k: rp[k] for k in ("R", "Cf", "threshold", "omega", "amplitude", "theta")} | {"h": hr, "T": Tr}
        how = {"plugin": "C plugin (FirstOrderLinearR)", "python": "Python loop (FirstOrderLinearTIR)"}
        sic_cfg = {f"sic_{src}": (f"Siconos, e(t) by {how[src]}", "_siconos_rectifier.py", opts | {"source": src},
                                  r_steps) for src in how}
        rows, res, runs = bench.run(ours, sic_cfg)
        rows["c"].note = (f"{res['c'].backend}, previous mode held {res['c'].extras.get('previous_mode_held', 0):,}, "
                          f"Lemke calls {res['c'].extras.get('lemke_calls', 0):,}")
        if "np" in res:
            rows["np"].note = f"backend {res['np'].backend}"
        sics = [rows[k] for k in sic_cfg if rows[k].ok]
        sic = max(sics, key=lambda t: t.rate) if sics else None
        say()
        say(f"### h = {hr:g}, T = {Tr:g} ({Kr:,} steps)")
        say()
        for line in table(list(rows.values()), sic):
            say(line)
        summary.append(("Rectifier, e(t)", f"h = {hr:g}, T = {Tr:g}", rows["c"], sic, None))
        summary.append(("Rectifier, numba e(t)", f"h = {hr:g}, T = {Tr:g}", rows["nb"], sic, None))
        ri = np.array(r_steps)
        say()
        say("| comparison | max abs difference in x | max abs difference in λ |")
        say("|---|---:|---:|")
        for key in sic_cfg:
            if key in runs:
                sx, sl = sampled(runs[key], r_steps)
                ex, el = max_diff(res["c"].x[ri], sx), max_diff(res["c"].lam[ri], sl)
                say(f"| ours vs Siconos `{key[4:]}`, {len(r_steps)} sampled steps | {fmt_err(ex)} | {fmt_err(el)} |")
                accuracy.append(("Rectifier", f"ours vs Siconos ({key[4:]}), h = {hr:g}, T = {Tr:g}", ex, el,
                                 TOL_SICONOS))
        if "np" in res:
            ex, el = max_diff(res["c"].x, res["np"].x), max_diff(res["c"].lam, res["np"].lam)
            say(f"| ours compiled vs ours numpy loop, every step | {fmt_err(ex)} | {fmt_err(el)} |")
            # its step problem is not a P-matrix: where λ forms a continuum (x unique) the compiled loop takes
            # Lemke's vertex (Siconos' too) and the numpy loop the minimum-norm point, so λ is not compared
            accuracy.append(("Rectifier", f"compiled vs numpy, every step, T = {Tr:g} (x; λ is a continuum at "
                             "some steps, each loop takes another point of it)", ex, el, TOL_NUMPY, True))
        ex, el = max_diff(res["c"].x, res["nb"].x), max_diff(res["c"].lam, res["nb"].lam)
        say(f"| ours, numba e(t) vs Python e(t), every step | {fmt_err(ex)} | {fmt_err(el)} |")
        accuracy.append(("Rectifier", f"numba vs Python e(t), every step, T = {Tr:g}", ex, el, TOL_NUMPY))

    # ================= Compile / cache
    compile_rows, drill_walls = [], []
    if cold:
        say()
        say("## Compile and cache (fresh processes, `NUMBA_CACHE_DIR` = a new empty temporary directory per loop)")
        say()
        try:
            compile_rows, drill_walls = compile_cache_times(sys.executable, R)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            say(f"(compile measurement failed: {exc})")
        if compile_rows:
            say("| loop | run | process | whole process wall [s] | import nonsmooth [s] | `simulate()` [s] | "
                "`extras['compile_time']` [s] |")
            say("|---|---|---:|---:|---:|---:|---:|")
            for loop, what, i, wall, probe in compile_rows:
                kind = "1 (empty cache)" if i == 1 else str(i)
                say(f"| {loop} | {what} | {kind} | {wall:.2f} | {probe['import_s']:.2f} | {probe['simulate_s']:.2f} | "
                    f"{probe['compile_time']:.2f} |")
        if drill_walls:
            say()
            say(f"- whole wall time of `python -c \"{DRILL_COMMAND}\"` with the warm cache "
                f"(30 000 steps), {len(drill_walls)} runs: " + ", ".join(f"{v:.2f}" for v in drill_walls) +
                f" s (best {min(drill_walls):.2f} s; target < {TARGET_WARM:g} s)")

    # ================= Summary
    say()
    say("## Summary against the issue's goals")
    say()
    say("| problem | configuration | steps | ours steps/s | Siconos steps/s | × Siconos (wall) | × Siconos (CPU) "
        "| × Siconos (first runs alone) | goal | met |")
    say("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for prob, cfg, ours_t, sic_t, goal in summary:
        rr = ratio(ours_t, sic_t)
        met = "—" if goal is None or not math.isfinite(rr) else ("yes" if rr >= goal else "**no**")
        first = ours_t.first_rate / sic_t.first_rate if sic_t and sic_t.ok else math.nan
        say(f"| {prob} | {cfg} | {ours_t.steps:,} | {fmt_rate(ours_t.rate)} | "
            f"{fmt_rate(sic_t.rate) if sic_t else '—'} | {fmt_ratio(rr)} | {fmt_ratio(ratio(ours_t, sic_t, True))} | "
            f"{fmt_ratio(first)} | {'≥ %g×' % goal if goal else '—'} | {met} |")
    say()
    say("| problem | comparison | max abs Δx | max abs Δλ | goal | met |")
    say("|---|---|---:|---:|---:|---|")
    for prob, what, ex, el, tol, *x_only in accuracy:
        met = "yes" if (ex if x_only else max(ex, el)) <= tol else "**no**"
        say(f"| {prob} | {what} | {fmt_err(ex)} | {fmt_err(el)} | {'x ' if x_only else ''}≤ {tol:g} | {met} |")
    for hd, (c_t, np_t) in numpy_drill.items():
        say()
        say(f"Drill h = {hd:g}: compiled {fmt_rate(c_t.rate)} steps/s vs numpy loop {fmt_rate(np_t.rate)} steps/s "
            f"({c_t.rate / np_t.rate:.3g}× faster compiled).")
    if compile_rows:
        firsts = [(loop, wall, probe["compile_time"]) for loop, _, i, wall, probe in compile_rows if i == 1]
        say()
        say("Compile: first-ever compile (`extras['compile_time']`, empty cache) " +
            "; ".join(f"{loop} {ct:.1f} s (whole process {wall:.1f} s)" for loop, wall, ct in firsts) +
            f" — target < {TARGET_COLD:g} s: " +
            ("met" if all(ct < TARGET_COLD for _, _, ct in firsts) else "**not met** for " +
             ", ".join(loop for loop, _, ct in firsts if ct >= TARGET_COLD)) + ".")
        if drill_walls:
            say(f"Second process (the drill command, warm cache): best {min(drill_walls):.2f} s — target < "
                f"{TARGET_WARM:g} s: {'met' if min(drill_walls) < TARGET_WARM else '**not met**'}.")
    say()
    say(f"- `uptime` at end: {uptime()}; whole run {time.perf_counter() - t_run:.0f} s")
    head_end, _ = git_state()
    now = source_digests()
    changed = sorted(p for p in set(digests) | set(now) if digests.get(p) != now.get(p))
    if changed:
        say(f"- **sources changed during the run** (another engineer at work; HEAD now {head_end}): "
            f"{', '.join(changed)}. A change in nonsmooth/methods, the laws, systems or problems invalidates numba's "
            "cache (a recompile inside a timed call shows as an outlier, the best of the repeats avoids it) and "
            "the rows may mix versions")
    else:
        say("- the sources of nonsmooth/ and problems/ did not change during the run")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
        print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main()
