r"""Siconos half of ``bench_timestepping.py``: the 4-diode bridge rectifier (LTI complementarity, m = 4).

Runs under the system interpreter that has ``siconos``
(``/usr/bin/python3 scripts/_siconos_diode_bridge.py ...``), never imports
``nonsmooth``, and prints one JSON object on stdout.

The circuit is Siconos' own example ``examples/electronics/DiodeBridge``
(siconos-tutorials; also the Python tutorial "A 4-diodes bridge wave
rectifier"): an LC oscillator (L = 10 mH, C = 1 µF, v_C(0) = 10 V, i_L(0) = 0)
feeding a 1 kΩ load through a full-wave bridge of four ideal diodes. State
``x = (v_L, i_L)``, multipliers ``λ = (−v_DR1, −v_DF2, i_DF1, i_DR2)``,
outputs ``y = (i_DR1, i_DF2, −v_DF1, −v_DR2)``::

    x' = A x + B λ,   y = C x + D λ,   0 ≤ y ⊥ λ ≥ 0

    A = [[0, −1/C], [1/L, 0]],   B = [[0, 0, −1/C, 1/C], [0, 0, 0, 0]],
    C = [[0, 0], [0, 0], [−1, 0], [1, 0]],
    D = [[1/R, 1/R, −1, 0], [1/R, 1/R, 0, −1], [1, 0, 0, 0], [0, 1, 0, 0]]

(``FirstOrderLinearTIDS`` + ``FirstOrderLinearTIR`` with ``D`` +
``ComplementarityConditionNSL(4)``), so ``LinearSystem(A, B, C,
law=Complementarity(), D=D)`` in nonsmooth is the same system with the same
signs. Scheme: ``TimeStepping`` + ``EulerMoreauOSI(θ)`` (the example uses
θ = 0.5) + ``LCP`` (default solver: Lemke).

Only the step loop (``computeOneStep``/``nextStep``) is timed; building the
model is not.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import siconos
import siconos.kernel as sk
import siconos.numerics as sn


def matrices(L, Cap, R):
    A = [[0.0, -1.0 / Cap], [1.0 / L, 0.0]]
    B = [[0.0, 0.0, -1.0 / Cap, 1.0 / Cap], [0.0, 0.0, 0.0, 0.0]]
    C = [[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]
    D = [[1.0 / R, 1.0 / R, -1.0, 0.0], [1.0 / R, 1.0 / R, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    return A, B, C, D


def run_once(args, sample_steps):
    A, B, C, D = matrices(args.L, args.Cap, args.R)
    ds = sk.FirstOrderLinearTIDS([args.V0, 0.0], A)
    relation = sk.FirstOrderLinearTIR(C, B)
    relation.setDPtr(D)
    interaction = sk.Interaction(sk.ComplementarityConditionNSL(4), relation)
    nsds = sk.NonSmoothDynamicalSystem(0.0, args.T)
    nsds.insertDynamicalSystem(ds)
    nsds.link(interaction, ds)
    osnspb = sk.LCP()
    sim = sk.TimeStepping(nsds, sk.TimeDiscretisation(0.0, args.h), sk.EulerMoreauOSI(args.theta), osnspb)
    x = ds.x()
    lam = interaction.lambda_(0)
    samples = {}
    k = 0
    t0, c0 = time.perf_counter(), time.process_time()
    while sim.hasNextEvent():
        sim.computeOneStep()
        sim.nextStep()
        k += 1
        if k in sample_steps:
            samples[k] = (np.array(x).tolist(), np.array(lam).tolist())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    solver = sn.solver_options_id_to_name(osnspb.numericsSolverOptions().solverId)
    return k, wall, cpu, np.array(x).tolist(), np.array(lam).tolist(), samples, solver


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in (("L", 1e-2), ("Cap", 1e-6), ("R", 1e3), ("V0", 10.0), ("h", 1e-6), ("T", 5e-3),
                          ("theta", 0.5)):
        p.add_argument(f"--{name}", type=float, default=default)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--sample-steps", type=int, nargs="*", default=[], help="step indices k (t = k h) to report")
    args = p.parse_args()
    sample_steps = set(args.sample_steps)
    walls, cpus = [], []
    for _ in range(args.repeats):
        steps, wall, cpu, x_final, lam_final, samples, solver = run_once(args, sample_steps)
        walls.append(wall)
        cpus.append(cpu)
    print(json.dumps({
        "engine": f"siconos (siconos.version = {getattr(siconos, 'version', '?')})",
        "solver": solver, "steps": steps, "walls": walls, "cpus": cpus, "x_final": x_final, "lam_final": lam_final,
        "samples": {str(k): v for k, v in sorted(samples.items())},
    }))


if __name__ == "__main__":
    main()
