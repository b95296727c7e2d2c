#!/usr/bin/env python
r"""Work-precision study: error versus CPU time, time-stepping (every backend) and the event-driven reference.

For each problem (registered name, with the parameters of ``tests/test_accuracy.py``):

* the *truth* is the event-driven reference at ``rtol = 1e-12, atol = 1e-13``;
* the **time-stepping** (implicit Euler, θ = ``--theta``) runs for ``h = 2^-k`` with
  ``auto`` (the compiled loop where it applies) and with every installed backend
  through the numpy loop (``compiled=False``); a backend that rejects the
  problem or is not installed is listed as skipped;
* the **event-driven reference** runs at several tolerances ``rtol`` (``atol =
  rtol/100``).

The error is ``max_t ‖x(t) − x_true(t)‖∞``: over the time-stepping's grid, and over a
uniform grid of 2001 points of the reference's dense output. The cost is the
process CPU time of the ``simulate()`` call (``time.process_time``), after one
warm-up run of each configuration so that imports and JIT compilation are not
counted. Both go to a log-log plot (one panel per problem) written to ``--out``,
and to a table on stdout (``--json`` writes the numbers).

Usage::

    .venv/bin/python scripts/work_precision.py --out work_precision.png [--problems watt relay_feedback]
        [--ks 6 8 10 12] [--rtols 1e-4 1e-6 1e-8 1e-10] [--backends closed_form lemke osqp] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import nonsmooth as ns  # noqa: E402
from nonsmooth.errors import BackendNotAvailable, BackendRejected  # noqa: E402

#: name -> (parameters, t_span): the accuracy tests' cases.
PROBLEMS = {
    "watt": ({}, (0.0, 12.0)),
    "drill": ({"gamma1": 1.2}, (0.0, 10.0)),
    "chua": ({}, (0.0, 5.0)),
    "stiction": ({"x0": (2.0, 0.0)}, (0.0, 10.0)),
    "relay_feedback": ({}, (0.0, 5.0)),
}
TRUTH = dict(rtol=1e-12, atol=1e-13)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="plot file (png, pdf, svg)")
    p.add_argument("--problems", nargs="+", default=["watt", "relay_feedback", "stiction"], choices=list(PROBLEMS))
    p.add_argument("--ks", nargs="+", type=int, default=[6, 8, 10, 12], help="step sizes h = 2^-k")
    p.add_argument("--rtols", nargs="+", type=float, default=[1e-4, 1e-6, 1e-8, 1e-10],
                   help="tolerances of the event-driven runs")
    p.add_argument("--backends", nargs="+", default=None,
                   help="backends for the numpy loop (default: every installed one)")
    p.add_argument("--theta", type=float, default=1.0)
    p.add_argument("--max-steps", type=int, default=20_000,
                   help="skip numpy-loop runs with more steps than this (the compiled 'auto' runs always)")
    p.add_argument("--json", type=Path, help="also write the numbers as JSON")
    p.add_argument("--quick", action="store_true", help="two step sizes, two tolerances, three backends")
    args = p.parse_args(argv)
    if args.quick:
        args.ks, args.rtols = args.ks[:2], args.rtols[:2]
        args.backends = args.backends or ["closed_form", "lemke", "osqp"]
    return args


def cpu_timed(fn):
    t = time.process_time()
    out = fn()
    return out, time.process_time() - t


def grid_error(res, truth) -> float:
    return float(np.max(np.abs(res.x - truth(res.t))))


def study(name: str, args) -> dict:
    params, t_span = PROBLEMS[name]
    prob = ns.get_problem(name, **params)
    run = lambda **kw: ns.simulate(prob, t_span=t_span, **kw)  # noqa: E731
    truth_res = run(method="event", **TRUTH)
    truth = truth_res.extras["dense"]
    out = {"problem": name, "t_span": t_span, "params": params, "curves": {}, "skipped": {}}

    # the event-driven reference at several tolerances
    grid = np.linspace(*t_span, 2001)
    pts = []
    for rtol in args.rtols:
        kw = dict(method="event", rtol=rtol, atol=rtol / 100)
        run(**kw)  # warm-up
        res, cpu = cpu_timed(lambda: run(**kw))
        err = float(np.max(np.abs(res.extras["dense"](grid) - truth(grid))))
        pts.append({"rtol": rtol, "cpu": cpu, "error": err, "events": len(res.events)})
    out["curves"]["event-driven (DOP853)"] = pts

    # the time-stepping: auto (compiled where possible), then each backend in the numpy loop
    names = ["auto"] + (args.backends if args.backends is not None else ns.backends.available())
    for backend in names:
        options = dict(theta=args.theta, backend=backend, throw=False)
        if backend != "auto":
            options["compiled"] = False
        pts, why, label = [], "", f"time-stepping: {backend}"
        try:
            h0 = 2.0 ** -args.ks[0]  # warm-up on 20 steps (imports, JIT compilation)
            ns.simulate(prob, t_span=(t_span[0], t_span[0] + 20 * h0), **{**options, "h": h0})
        except (BackendRejected, BackendNotAvailable, ImportError) as exc:
            out["skipped"][backend] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
            continue
        for k in args.ks:
            h = 2.0 ** -k
            steps = math.ceil((t_span[1] - t_span[0]) / h)
            if backend != "auto" and steps > args.max_steps:
                why = f"h <= 2^-{k} skipped (> --max-steps {args.max_steps} steps)"
                break
            res, cpu = cpu_timed(lambda: ns.simulate(prob, t_span=t_span, **{**options, "h": h}))
            if backend != "auto" and res.backend != backend:  # the engine solved the steps otherwise
                used = f"time-stepping: {res.backend}"
                out["skipped"][backend] = f"the engine solved the steps with {res.backend!r} (see its curve)"
                if used in out["curves"] or res.backend in names:
                    pts = []
                    break
                label = used
            if not res.success:
                pts.append({"h": h, "cpu": cpu, "error": math.nan, "status": res.status})
                continue
            pts.append({"h": h, "cpu": cpu, "error": grid_error(res, truth), "status": "success",
                        "picked": res.backend})
        if pts:
            if backend == "auto":
                label += f" ({pts[0].get('picked', '')})"
            out["curves"][label] = pts
        if why:
            out.setdefault("notes", {})[backend] = why
    return out


def print_table(result: dict) -> None:
    print(f"\n## {result['problem']}  t_span = {result['t_span']}  params = {result['params']}")
    print(f"{'method':48s} {'h / rtol':>10s} {'CPU [s]':>10s} {'max error':>10s}")
    for label, pts in result["curves"].items():
        for p in pts:
            knob = p.get("h", p.get("rtol"))
            print(f"{label:48s} {knob:10.3g} {p['cpu']:10.4f} {p['error']:10.2e}  {p.get('status', '')}")
    for backend, why in result["skipped"].items():
        print(f"{'time-stepping: ' + backend:48s} skipped: {why}")
    for backend, why in result.get("notes", {}).items():
        print(f"{'time-stepping: ' + backend:48s} {why}")


def plot(results: list[dict], path: Path, theta: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.6), squeeze=False)
    labels = list(dict.fromkeys(lb for r in results for lb in r["curves"] if not lb.startswith("event")))
    cmap = plt.get_cmap("tab20")
    color = {lb: cmap(i % 20) for i, lb in enumerate(labels)}  # one colour per method in every panel
    legend = {}
    for ax, result in zip(axes[0], results):
        for label, pts in result["curves"].items():
            ok = [p for p in pts if np.isfinite(p["error"]) and p["error"] > 0]
            if not ok:
                continue
            cpu = [max(p["cpu"], 1e-5) for p in ok]
            err = [p["error"] for p in ok]
            if label.startswith("event"):
                (line,) = ax.loglog(cpu, err, "k-o", lw=2)
                for p, c in zip(ok, cpu):
                    ax.annotate(f"{p['rtol']:.0e}", (c, p["error"]), fontsize=7, xytext=(4, 2),
                                textcoords="offset points")
            else:
                (line,) = ax.loglog(cpu, err, "-s" if "auto" in label else "--.", ms=4, alpha=0.85, color=color[label])
            legend.setdefault(label.replace("time-stepping: ", "TS "), line)
        ax.set_title(f"{result['problem']}  (t ∈ [{result['t_span'][0]:g}, {result['t_span'][1]:g}])")
        ax.set_xlabel("CPU time [s]")
        ax.set_ylabel("max error over t")
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=min(6, len(legend)), fontsize=7,
               frameon=False)
    fig.suptitle(f"Work–precision: implicit θ-method (θ = {theta:g}, h = 2^-k) and the event-driven reference")
    fig.tight_layout(rect=(0, 0.12, 1, 0.95))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    results = []
    for name in args.problems:
        t = time.perf_counter()
        results.append(study(name, args))
        print_table(results[-1])
        print(f"({name}: {time.perf_counter() - t:.1f} s wall)")
    plot(results, args.out, args.theta)
    print(f"\nplot written to {args.out}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float))
        print(f"numbers written to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
