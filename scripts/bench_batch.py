#!/usr/bin/env python
r"""Batch benchmark: trajectory-steps per second of ``simulate_batch``.

Side by side with a loop of ``simulate`` and with Siconos 4.4 (one trajectory at a time: it has
no batch engine), in one run.

Problems (implicit Euler, θ = 1):

* **Watt governor** (LTI, m = 1), h = 1e-3, T = 30; members differ by their initial state
  (normal around the paper's start).
* **Drill** (nonlinear, m = 1), h = 1e-3, T = 10; members differ by the load after the jump,
  ``gamma1`` evenly in [0.1, 0.9] (each member starts at its own γ0 equilibrium).

For N = 1, 10², 10⁴ (and 10⁵ for Watt) members: the batch wall time (the compiled kernels warmed up
before timing: their compile / cache-load time is reported on its own), the peak resident
memory growth of the process, and for N ≤ 10² the same members through a Python loop of
``simulate``. Siconos runs one trajectory (``scripts/_siconos_watt.py``,
``scripts/_siconos_drill.py`` under ``/usr/bin/python3``), its steps/s the reference of the
ratio column. Every timing is the best of ``--repeats``.

Usage::

    .venv/bin/python scripts/bench_batch.py [--quick] [--repeats N] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import datetime
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_timestepping import run_siconos, siconos_available  # noqa: E402

import nonsmooth as ns  # noqa: E402

#: Members per problem (the drill stops at 10^4: 10^5 members × 10^4 steps take ~15 min on two cores here).
SIZES = {"watt": (1, 100, 10_000, 100_000), "drill": (1, 100, 10_000)}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="N up to 10^4 and short horizons (a smoke run)")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--siconos-python", default="/usr/bin/python3")
    p.add_argument("--out", help="also write the table to this markdown file")
    return p.parse_args(argv)


def members(problem: str, N: int, T: float):
    """``(simulate_batch kwargs, list of per-member simulate calls)`` for ``N`` members."""
    if problem == "watt":
        x0 = ns.get_problem("watt").x0 + 0.3 * np.random.default_rng(0).normal(size=(N, 3))
        batch = dict(system_or_problem="watt", x0=x0, t_span=(0.0, T), h=1e-3)
        singles = [lambda row=row: ns.simulate(ns.get_problem("watt", x0=row, t_span=(0.0, T)), h=1e-3) for row in x0]
    else:
        g = np.linspace(0.1, 0.9, N)
        batch = dict(system_or_problem="drill", params={"gamma1": g}, t_span=(0.0, T), h=1e-3)
        singles = [lambda v=v: ns.simulate(ns.get_problem("drill", gamma1=float(v), t_span=(0.0, T)), h=1e-3)
                   for v in g]
    return batch, singles


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench(problem: str, sizes, T: float, repeats: int) -> list[dict]:
    rows = []
    kwargs, _ = members(problem, 2, T)
    warm = ns.simulate_batch(**kwargs)  # compile / load the kernels once
    for N in sizes:
        kwargs, singles = members(problem, N, T)
        rss0 = peak_rss_mib()
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = ns.simulate_batch(**kwargs)
            best = min(best, time.perf_counter() - t0)
        steps = int(res.n_steps.sum())
        row = dict(problem=problem, N=N, steps=steps, batch=steps / best, wall=best, ok=int(res.success.sum()),
                   rss=peak_rss_mib() - rss0, loop=None, compile=warm.compile_time)
        if N <= 100:
            t0 = time.perf_counter()
            for run in singles:
                run()
            row["loop"] = steps / (time.perf_counter() - t0)
        rows.append(row)
        print(f"  {problem:6s} N = {N:>6d}: {row['batch']:.3g} trajectory-steps/s "
              f"({best:.2f} s, {row['ok']}/{N} ok, +{row['rss']:.0f} MiB peak)", flush=True)
    return rows


def siconos_rate(python: str, problem: str, T: float) -> float | None:
    ok, why = siconos_available(python)
    if not ok:
        print(f"  Siconos not available ({why}): the ratio column is left empty")
        return None
    if problem == "watt":
        out = run_siconos(python, "_siconos_watt.py", {"h": 1e-3, "T": T, "repeats": 2}, [])
    else:
        out = run_siconos(python, "_siconos_drill.py", {"h": 1e-3, "T": T, "repeats": 2}, [])
    return out["steps"] / min(out["walls"])


def main(argv=None):
    args = parse_args(argv)
    horizons = {"watt": 3.0 if args.quick else 30.0, "drill": 2.0 if args.quick else 10.0}
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE.parent).stdout.strip()
    import numba

    print(f"# bench_batch: {datetime.date.today()}, commit {commit}, {numba.config.NUMBA_NUM_THREADS} threads")
    print(f"# load: {load}")
    table = ["| problem | N | trajectory-steps/s (batch) | loop of simulate | × Siconos | wall (s) | "
             "peak memory growth (MiB) |", "|---|---|---|---|---|---|---|"]
    for problem in ("watt", "drill"):
        sizes = SIZES[problem][:3] if args.quick else SIZES[problem]
        rows = bench(problem, sizes, horizons[problem], args.repeats)
        sic = siconos_rate(args.siconos_python, problem, horizons[problem])
        if sic:
            print(f"  Siconos {problem}: {sic:.3g} steps/s (one trajectory)")
        for r in rows:
            loop = f"{r['loop']:.3g}" if r["loop"] else "–"
            ratio = f"{r['batch'] / sic:.0f}×" if sic else "–"
            table.append(f"| {problem} | {r['N']} | {r['batch']:.3g} | {loop} | {ratio} | {r['wall']:.2f} | "
                         f"{r['rss']:.0f} |")
        table.append(f"| {problem} | Siconos, one trajectory | {sic:.3g} steps/s | | 1× | | |" if sic else
                     f"| {problem} | Siconos | not available | | | | |")
    text = "\n".join(table)
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(f"Measured {datetime.date.today()}, commit {commit}, load: {load}\n\n{text}\n")


if __name__ == "__main__":
    main()
