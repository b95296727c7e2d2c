r"""Siconos half of ``bench_timestepping.py``: a diode-bridge rectifier driven by a sinusoidal source.

Runs under the system interpreter that has ``siconos``
(``/usr/bin/python3 scripts/_siconos_rectifier.py ...``), never imports
``nonsmooth``, and prints one JSON object on stdout.

The circuit is Siconos' own example ``examples/electronics/DiodeBridgePowSup``
(siconos-tutorials): a sinusoidal voltage source ``V(t) = V cos(ω t)``
(V = 10 V, ω = 10⁴ rad/s) rectified by a bridge of four diodes with a
threshold (0.21 V) into a filtering capacitor (300 nF) in parallel with a
1 kΩ load. State ``x = v_C`` (n = 1), m = 4::

    x' = A x + B λ,   y = C x + D λ + e(t),   0 ≤ y ⊥ λ ≥ 0
    A = −1/(R C_f),   B = (1/C_f, 0, 1/C_f, 0),   C = (1, 0, 1, 0)ᵀ
    D = [[0, −1, 0, 0], [1, 0, 1, −1], [0, −1, 0, 0], [0, 1, 0, 0]]
    e(t) = z0 + V(t) (0, 0, −1, 1),   z0 = D off_λ − off_y   (the diode thresholds)

The source is the time-dependent ``e`` of the relation, two ways
(``--source``):

* ``plugin`` — exactly the example: ``FirstOrderLinearR`` whose ``e`` is a C
  plugin (``SinPo``, compiled here with the system ``cc`` into a temporary
  directory; ω and V as ``-D`` macros), ``z0`` in the DS's ``z`` vector.
  Siconos evaluates it at ``t_{k+1}`` (``computeh`` at the step's end), as
  nonsmooth does with ``e(t_{k+1})``.
* ``python`` — ``FirstOrderLinearTIR`` whose ``e`` vector (a live numpy view)
  is overwritten with ``e(t_{k+1})`` from the Python step loop before every
  ``computeOneStep`` (the same trick as the drill's load jump).

Scheme: ``TimeStepping`` + ``EulerMoreauOSI(θ)`` (θ = 0.5 in the example) +
``LCP`` (default solver: Lemke). Only the step loop is timed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import tempfile
import time

import numpy as np
import siconos
import siconos.kernel as sk
import siconos.numerics as sn

PLUGIN = r"""
#include <math.h>
void SinPo(double time, unsigned int sizeOfE, double* EPtr, unsigned int sizeOfZ, double* z)
{
  double VSinPo = AMPLITUDE * cos(OMEGA * time);
  for (unsigned int i = 0; i < sizeOfE; i++) EPtr[i] = z[i];
  EPtr[2] -= VSinPo;
  EPtr[3] += VSinPo;
  z[4] = VSinPo;
}
"""


def matrices(R, Cf, threshold):
    A = [[-1.0 / (R * Cf)]]
    B = [[1.0 / Cf, 0.0, 1.0 / Cf, 0.0]]
    C = [[1.0], [0.0], [1.0], [0.0]]
    D = np.zeros((4, 4))
    D[0, 1], D[1, 0], D[1, 2], D[1, 3], D[2, 1], D[3, 1] = -1.0, 1.0, 1.0, -1.0, -1.0, 1.0
    offset_y = -threshold * np.array([1.0, 0.0, 1.0, 1.0])
    offset_lambda = -threshold * np.array([0.0, 1.0, 0.0, 0.0])
    z0 = D @ offset_lambda - offset_y
    return A, B, C, D, z0


def build_plugin(directory, omega, amplitude):
    src = os.path.join(directory, "SinPoPlugin.c")
    lib = os.path.join(directory, "SinPoPlugin.so")
    with open(src, "w") as fh:
        fh.write(PLUGIN)
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", f"-DOMEGA={omega!r}", f"-DAMPLITUDE={amplitude!r}",
                    "-o", lib, src, "-lm"], check=True, capture_output=True, text=True)
    return lib


def run_once(args, sample_steps, plugin):
    A, B, C, D, z0 = matrices(args.R, args.Cf, args.threshold)
    if plugin:
        ds = sk.FirstOrderLinearDS([args.x0], A)
        ds.setzPtr(np.concatenate([z0, [0.0]]))
        relation = sk.FirstOrderLinearR(C, B)
        relation.setDPtr(D)
        relation.setComputeEFunction(plugin, "SinPo")
        e_view = None
    else:
        ds = sk.FirstOrderLinearTIDS([args.x0], A)
        relation = sk.FirstOrderLinearTIR(C, B)
        relation.setDPtr(D)
        relation.setePtr(z0.copy())
        e_view = relation.e()  # a live view of Siconos' e vector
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
    h, omega, amp, e2, e3 = args.h, args.omega, args.amplitude, float(z0[2]), float(z0[3])
    t0, c0 = time.perf_counter(), time.process_time()
    while sim.hasNextEvent():
        if e_view is not None:
            v = amp * math.cos(omega * (k + 1) * h)
            e_view[2] = e2 - v
            e_view[3] = e3 + v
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
    for name, default in (("R", 1e3), ("Cf", 300e-9), ("threshold", 0.21), ("omega", 1e4), ("amplitude", 10.0),
                          ("x0", 0.0), ("h", 1e-6), ("T", 5e-3), ("theta", 0.5)):
        p.add_argument(f"--{name}", type=float, default=default)
    p.add_argument("--source", choices=("plugin", "python"), default="plugin")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--sample-steps", type=int, nargs="*", default=[], help="step indices k (t = k h) to report")
    args = p.parse_args()
    sample_steps = set(args.sample_steps)
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        plugin = build_plugin(tmp, args.omega, args.amplitude) if args.source == "plugin" else None
        for _ in range(args.repeats):
            steps, wall, cpu, x_final, lam_final, samples, solver = run_once(args, sample_steps, plugin)
            walls.append(wall)
            cpus.append(cpu)
    print(json.dumps({
        "engine": f"siconos (siconos.version = {getattr(siconos, 'version', '?')})",
        "solver": solver, "source": args.source, "steps": steps, "walls": walls, "cpus": cpus,
        "x_final": x_final, "lam_final": lam_final, "samples": {str(k): v for k, v in sorted(samples.items())},
    }))


if __name__ == "__main__":
    main()
