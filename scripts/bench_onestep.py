#!/usr/bin/env python
r"""One-step benchmark: µs per solve of every available backend, fresh versus prepared.

Problem classes (one fixed matrix per class and size m, K = 16 different q):

* ``box``: SPD box QP, ``W = AAᵀ/m + 0.1 I``, bounds ``±u``, ``u ~ U(0.2, 1)``, ``q ~ N(0, 1.5²)``;
* ``lcp_sym``: LCP with ``M = AAᵀ/m + 0.1 I``, ``q ~ N(0, 1)``;
* ``lcp_mono``: LCP with ``M = I + S + 0.1 E`` (``S`` skew, ``E`` random): non-symmetric, monotone;
* ``lcp_P``: LCP with ``M = P (I + U) Pᵀ``, ``U`` strictly upper triangular ``N(0, 2²)``: a
  P-matrix with indefinite symmetric part (badly scaled at m = 30).

Per cell (backend × class × m):

* **fresh**: ``backend.solve(BoxVI(M, q, lb, ub))`` — everything a one-off call costs
  (capability checks, setup, factorization, the solve, our residual check);
* **prepared**: ``p = backend.prepare(M, lb, ub)`` once (untimed), then ``p.solve(q)``,
  warm-started from the previous solution (what the time stepper does every step).

The K q's are cycled (each call starts from a different active set: pessimistic for warm
starts). One untimed warm-up pass, then timed calls until at least ``--min-calls`` calls and
``--min-time`` seconds; the median is reported. Timing is ``perf_counter_ns`` around the call
only. The residual is our natural-map residual (max over every call), ``✗f`` counts the
instances (of K) that failed at least once. Each cell runs in a forked child with a time
limit (``--cell-timeout``), so a slow or crashing backend cannot stall the run.

Reference rows call the compiled solvers directly, without any wrapper, in the same run:
``daqp direct`` (``daqp.solve``, AVI mode for non-symmetric M), ``quadprog direct``
(``quadprog.solve_qp``), ``osqp direct`` (set up once, ``update(q)``, warm-started from the
previous solve, the ``osqp`` backend's tolerances) and ``lemke kernel`` (the numba kernel of
``nonsmooth.backends.lemke``, box reduction precomputed), so the cost of our wrapper is visible.

``--isolation`` measures instead what running a native solver in the worker process of
:mod:`nonsmooth.backends._isolated` costs (``time_limit=`` set): the prepared solve in-process
versus isolated (median µs, the same problems), the worker's start (interpreter, imports)
and the recovery after a solve is killed at its limit.

Usage::

    .venv/bin/python scripts/bench_onestep.py [--quick] [--sizes 1,3,10,30] [--backends a,b] [--out FILE.md]
    .venv/bin/python scripts/bench_onestep.py --isolation [--backends qpsolvers:daqp,proxsuite] [--sizes 1,3,10]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from nonsmooth.onestep import BoxVI, natural_residual  # noqa: E402

CLASSES = ("box", "lcp_sym", "lcp_mono", "lcp_P")
TITLES = {
    "box": "Box QP (W SPD, bounds ±u)",
    "lcp_sym": "LCP, symmetric PD M",
    "lcp_mono": "LCP, non-symmetric monotone M = I + skew + 0.1E",
    "lcp_P": "LCP, non-symmetric P-matrix with indefinite symmetric part",
}
REFERENCES = ("daqp direct", "quadprog direct", "osqp direct", "lemke kernel")
K = 16


def make_problem(kind: str, m: int, seed: int = 0):
    """``(M, lb, ub, qs)`` of class ``kind`` and size ``m`` (deterministic)."""
    rng = np.random.default_rng([seed, m, CLASSES.index(kind)])
    if kind in ("box", "lcp_sym"):
        A = rng.standard_normal((m, m))
        M = A @ A.T / m + 0.1 * np.eye(m)
    elif kind == "lcp_mono":
        S = rng.standard_normal((m, m))
        M = np.eye(m) + (S - S.T) + 0.1 * rng.standard_normal((m, m))
    else:
        U = np.triu(rng.normal(0.0, 2.0, (m, m)), 1)
        perm = rng.permutation(m)
        M = (np.eye(m) + U)[np.ix_(perm, perm)]
    if kind == "box":
        u = rng.uniform(0.2, 1.0, m)
        lb, ub = -u, u
        qs = [1.5 * rng.standard_normal(m) for _ in range(K)]
    else:
        lb, ub = np.zeros(m), np.full(m, np.inf)
        qs = [rng.standard_normal(m) for _ in range(K)]
    return np.ascontiguousarray(M), lb, ub, qs


# -- the callables timed ---------------------------------------------------------------------


def backend_calls(name: str, M, lb, ub, qs):
    """``{"fresh": f, "prepared": g}`` with ``f(k) -> z or None``, or a string saying why not."""
    from nonsmooth.backends import get_backend

    backend = get_backend(name)
    probe = BoxVI(M, qs[0], lb, ub)
    reason = backend.rejection(probe)
    if reason is not None:
        return "rejected"

    def fresh(k):
        r = backend.solve(BoxVI(M, qs[k], lb, ub))
        return r.z if r.success else None

    prepared = backend.prepare(M, lb, ub)

    def warm(k):
        r = prepared.solve(qs[k])
        return r.z if r.success else None

    return {"fresh": fresh, "prepared": warm}


def reference_calls(name: str, M, lb, ub, qs):
    """Direct calls of compiled solvers, no wrapper (``{"direct": f}``) or why not."""
    m = M.shape[0]
    symmetric = np.allclose(M, M.T)
    if name == "daqp direct":
        import daqp

        A, sense = np.zeros((0, m)), np.zeros(m, dtype=np.intc)
        avi = not symmetric  # on lcp_P this is DAQP's AVI mode on a non-monotone problem, measured anyway

        def f(k):
            x, _, flag, _ = daqp.solve(M, qs[k], A, ub, lb, sense, is_avi=avi)
            return x if flag > 0 else None

        return {"direct": f}
    if name == "quadprog direct":
        if not symmetric:
            return "rejected"
        import quadprog

        finite_lb, finite_ub = np.isfinite(lb), np.isfinite(ub)
        C = np.hstack([np.eye(m)[:, finite_lb], -np.eye(m)[:, finite_ub]])
        b = np.concatenate([lb[finite_lb], -ub[finite_ub]])

        def f(k):
            try:
                return quadprog.solve_qp(M, -qs[k], C, b, 0)[0]
            except ValueError:
                return None

        return {"direct": f}
    if name == "osqp direct":
        if not symmetric or np.linalg.eigvalsh(M)[0] < 0:
            return "rejected"
        import osqp
        import scipy.sparse as sp

        solver = osqp.OSQP()
        solver.setup(P=sp.csc_matrix(np.triu(M)), q=qs[0], A=sp.identity(m, format="csc"), l=lb, u=ub, verbose=False,
                     eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=20000)
        null = open(os.devnull, "w")

        def f(k):
            solver.update(q=qs[k])
            saved, sys.stdout = sys.stdout, null  # OSQP's "Polishing not needed" message
            try:
                res = solver.solve(raise_error=False)
            finally:
                sys.stdout = saved
            return res.x if res.info.status_val in (1, 2) else None

        return {"direct": f}
    if name == "lemke kernel":
        from nonsmooth.backends import lemke

        if np.all(lb == 0) and np.all(ub == np.inf):
            kernel, args = lemke.compiled_lemke(), (M,)
        else:
            kernel, args = lemke.compiled_lemke_affine(), lemke.box_reduction(M, lb, ub)
        cap = lemke.default_max_pivots(args[0].shape[0])

        def f(k):
            z, code, _ = kernel(*args, qs[k], cap)
            return z if code == 0 else None

        return {"direct": f}
    raise ValueError(name)


def time_calls(f, qs, M, lb, ub, min_calls: int, min_time: float):
    """Warm-up pass, then timed calls: ``(median µs, max residual, failed instances)``."""
    failed = set()
    worst = 0.0

    def record(k, z):
        nonlocal worst
        if z is None or not np.all(np.isfinite(z)):
            failed.add(k)
            return
        r = natural_residual(M, qs[k], lb, ub, np.asarray(z, dtype=float))
        worst = max(worst, r)
        if r > 1e-9:
            failed.add(k)

    for k in range(K):
        record(k, f(k))
    times = []
    start = time.perf_counter()
    n = 0
    while n < min_calls or time.perf_counter() - start < min_time:
        k = n % K
        t0 = time.perf_counter_ns()
        z = f(k)
        times.append(time.perf_counter_ns() - t0)
        if n < 2 * K:
            record(k, z)
        n += 1
    return statistics.median(times) / 1e3, worst, len(failed)


def run_cell(name: str, kind: str, m: int, min_calls: int, min_time: float) -> dict:
    M, lb, ub, qs = make_problem(kind, m)
    try:
        calls = (reference_calls if name in REFERENCES else backend_calls)(name, M, lb, ub, qs)
    except Exception as exc:  # a backend that cannot even be set up for this problem
        return {"error": f"{type(exc).__name__}: {exc}"[:120]}
    if isinstance(calls, str):
        return {"skip": calls}
    out = {}
    for mode, f in calls.items():
        out[mode] = time_calls(f, qs, M, lb, ub, min_calls, min_time)
    return out


def _child(conn, *args):
    # solver banners (HiGHS prints one per process, from C) must not interleave with the table
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        conn.send(run_cell(*args))
    except Exception:
        conn.send({"error": traceback.format_exc(limit=2).splitlines()[-1][:120]})
    conn.close()


def run_cell_limited(args, timeout: float) -> dict:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, *args))
    proc.start()
    child.close()
    if parent.poll(timeout):
        try:
            result = parent.recv()
        except EOFError:
            result = {"error": "child died"}
    else:
        result = {"timeout": timeout}
    proc.join(1.0)
    if proc.is_alive():
        proc.kill()
        proc.join()
    if proc.exitcode not in (0, None) and "error" not in result and "timeout" not in result:
        result = {"error": f"child exit code {proc.exitcode}"}
    return result


# -- formatting --------------------------------------------------------------------------------


def fmt_us(us: float) -> str:
    if us >= 1e4:
        return f"{us / 1e3:.0f}k"
    if us >= 1e3:
        return f"{us / 1e3:.1f}k"
    return f"{us:.1f}" if us < 100 else f"{us:.0f}"


def fmt_mode(t) -> str:
    us, res, fails = t
    text = f"{fmt_us(us)} · {res:.0e}" if res > 0 else f"{fmt_us(us)} · 0"
    return text + (f" ✗{fails}" if fails else "")


def fmt_cell(result: dict) -> str:
    if "skip" in result:
        return result["skip"]
    if "timeout" in result:
        return f"timeout (>{result['timeout']:.0f} s)"
    if "error" in result:
        return "error: " + result["error"].replace("|", "/")
    if "direct" in result:
        return fmt_mode(result["direct"])
    return f"{fmt_mode(result['fresh'])} / {fmt_mode(result['prepared'])}"


def ratios(results: dict, sizes) -> list[str]:
    """Key ratios (prepared vs fresh, wrapper vs direct) at each size, where measured."""
    def us(name, kind, m, mode):
        r = results.get((name, kind, m), {})
        return r[mode][0] if mode in r else None

    lines = []
    pairs = [
        ("osqp", "prepared", "osqp", "fresh", "osqp: prepared (set up once, update q) / fresh (set up every call)"),
        ("proxsuite", "prepared", "proxsuite", "fresh", "proxsuite: prepared / fresh"),
        ("daqp", "prepared", "daqp direct", "direct", "daqp backend prepared / daqp direct (our wrapper's overhead)"),
        ("qpsolvers:daqp", "fresh", "daqp direct", "direct", "qpsolvers:daqp / daqp direct (qpsolvers + wrapper)"),
        ("qpsolvers:quadprog", "fresh", "quadprog direct", "direct", "qpsolvers:quadprog / quadprog direct"),
        ("lemke", "prepared", "lemke kernel", "direct", "lemke backend prepared / lemke kernel (wrapper overhead)"),
        ("osqp", "prepared", "osqp direct", "direct", "osqp backend prepared / osqp direct (wrapper overhead)"),
        ("osqp", "prepared", "daqp direct", "direct", "osqp prepared / daqp direct"),
        ("closed_form", "prepared", "daqp direct", "direct",
         "closed_form prepared (the wrapper's floor) / daqp direct"),
    ]
    for a, am, b, bm, label in pairs:
        cells = []
        for kind in ("box", "lcp_sym"):
            for m in sizes:
                x, y = us(a, kind, m, am), us(b, kind, m, bm)
                if x is not None and y is not None and y > 0:
                    cells.append(f"{kind} m={m}: {x / y:.1f}×")
        if cells:
            lines.append(f"* {label}: " + ", ".join(cells))
    return lines


def machine_text() -> str:
    import numpy
    import scipy

    versions = [f"numpy {numpy.__version__}", f"scipy {scipy.__version__}"]
    for mod in ("osqp", "proxsuite", "daqp", "qpsolvers", "numba"):
        try:
            versions.append(f"{mod} {__import__(mod).__version__}")
        except Exception:
            pass
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            + ", ".join(versions) + f"; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1,3,10,30", help="comma-separated m values (default 1,3,10,30)")
    p.add_argument("--backends", default="", help="comma-separated backend names (default: all available + references)")
    p.add_argument("--classes", default=",".join(CLASSES), help="comma-separated problem classes")
    p.add_argument("--quick", action="store_true", help="few calls per cell (a smoke run, not numbers to quote)")
    p.add_argument("--min-calls", type=int, default=32)
    p.add_argument("--min-time", type=float, default=0.25, help="seconds of timed calls per cell and mode")
    p.add_argument("--cell-timeout", type=float, default=60.0, help="seconds per cell before it is abandoned")
    p.add_argument("--out", default="", help="also write the markdown to this file")
    p.add_argument("--isolation", action="store_true", help="measure the worker-process isolation instead")
    args = p.parse_args(argv)
    if args.isolation:
        return isolation(args)

    from nonsmooth.backends import available

    sizes = [int(s) for s in args.sizes.split(",") if s]
    classes = [c for c in args.classes.split(",") if c]
    names = [n for n in args.backends.split(",") if n] or [*available(), *REFERENCES]
    if args.quick:
        args.min_calls, args.min_time, args.cell_timeout = 8, 0.01, min(args.cell_timeout, 20.0)
    # compile / import in the parent once, so the forked cells time solves, not JIT or imports
    for m in sizes:
        for kind in classes:
            M, lb, ub, qs = make_problem(kind, m)
            if "lemke kernel" in names:
                reference_calls("lemke kernel", M, lb, ub, qs)["direct"](0)
    try:
        import qpsolvers  # noqa: F401  (imports every installed solver: do it once here)
    except ImportError:
        pass

    results = {}
    out = ["# One-step backends: µs per solve\n", f"Machine: {machine_text()}.\n",
           f"Cell: `fresh / prepared` — median µs per solve · max natural residual · ✗f = f of K = {K} "
           "instances failed (residual > 1e-9 or no solution). Reference rows (no wrapper): one time. "
           "`rejected`: the backend's capabilities refuse the problem class.\n"]
    t_start = time.perf_counter()
    for kind in classes:
        out.append(f"\n## {TITLES[kind]}\n")
        out.append("| backend | " + " | ".join(f"m={m}" for m in sizes) + " |")
        out.append("|---|" + "---|" * len(sizes))
        for name in names:
            cells = []
            for m in sizes:
                res = run_cell_limited((name, kind, m, args.min_calls, args.min_time), args.cell_timeout)
                results[(name, kind, m)] = res
                cells.append(fmt_cell(res))
            row = f"| {name} | " + " | ".join(cells) + " |"
            out.append(row)
            print(row, file=sys.stderr, flush=True)
    out.append("\n## Key ratios (median µs)\n")
    out.extend(ratios(results, sizes))
    out.append(f"\nTotal benchmark time {time.perf_counter() - t_start:.0f} s.")
    text = "\n".join(out) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


def isolation(args) -> int:
    """In-process versus isolated prepared solves, worker start and kill-and-replace (see the docstring)."""
    import statistics

    from nonsmooth.backends import _isolated, available, get_backend

    names = [n for n in args.backends.split(",") if n] or [
        n for n in ("qpsolvers:daqp", "proxsuite", "qpsolvers:highs", "qpsolvers:osqp") if n in available()]
    sizes = [int(s) for s in args.sizes.split(",") if s] if args.sizes != "1,3,10,30" else [1, 3, 10]
    calls = 50 if args.quick else 400
    out = ["# Worker-process isolation of native solvers (time_limit set)\n", f"Machine: {machine_text()}.\n",
           f"Prepared solves of the `box` class, K = {K} q's cycled, {calls} calls, median µs per solve.\n",
           "| backend | m | in-process µs | isolated µs | overhead µs |", "|---|---:|---:|---:|---:|"]

    def median_us(prepared, qs):
        for q in qs:
            prepared.solve(q)
        times = []
        for i in range(calls):
            t = time.perf_counter_ns()
            prepared.solve(qs[i % len(qs)])
            times.append(time.perf_counter_ns() - t)
        return statistics.median(times) / 1e3

    w = _isolated.worker()
    t = time.perf_counter()
    w.ensure(_isolated.backend_spec(get_backend(names[0])))
    start = time.perf_counter() - t
    for name in names:
        for m in sizes:
            M, lb, ub, qs = make_problem("box", m)
            local = median_us(get_backend(name).prepare(M, lb, ub), qs)
            remote = median_us(get_backend(name, time_limit=10.0).prepare(M, lb, ub), qs)
            out.append(f"| {name} | {m} | {local:.1f} | {remote:.1f} | {remote - local:.1f} |")
            print(out[-1], file=sys.stderr, flush=True)
    out.append(f"\nWorker start (interpreter + `{names[0]}`'s imports): {start:.2f} s.")
    M, lb, ub, qs = make_problem("box", 3)
    prepared = get_backend(names[0], time_limit=10.0).prepare(M, lb, ub)
    prepared.solve(qs[0])
    w.kill()  # what a timeout does
    t = time.perf_counter()
    prepared.solve(qs[1])
    out.append(f"Solve after the worker was killed (start, import, prepare again, solve): "
               f"{time.perf_counter() - t:.2f} s.")
    text = "\n".join(out) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
