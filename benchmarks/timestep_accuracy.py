"""Speed against error of the single-fibre engine: time-step settings vs the analytic
rotation of a rigid fibre.

    .venv/bin/python benchmarks/timestep_accuracy.py [--quick] > benchmarks/results/timestep_accuracy.md

Columns: the setting, the resulting dt, steps, wall time, wall time relative to the default
row (same machine, same run), and the error against the analytic result:
* material line (no rotational friction): max |phi - phi_exact| over 0.6 s, rad;
* Jeffery (rotational friction, N = 7, G = 16.65 1/s): relative error of the tumbling period.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fibrelammps.analysis.dump import read_dump
from fibrelammps.analysis.rotation import angle_in_shear_plane, tumbling_period
from fibrelammps.config import resolve
from fibrelammps.engine import Simulation
from fibrelammps.physics.hydro import jeffery_period


def _run(overrides, folder):
    cfg = resolve("single-fibre", overrides={"scene": "single-fibre", **overrides})
    sim = Simulation(cfg, run_dir=folder, progress=False)
    t0 = time.perf_counter()
    out = sim.run()
    wall = time.perf_counter() - t0
    d = read_dump(out / "traj.lammpsdump")
    ang = angle_in_shear_plane(d.positions())
    return sim, d.steps * sim.model.dt, ang, wall


def material_line(dt, tmp):
    G, phi0 = 16.65, 90.0
    sim, t, ang, wall = _run({"fibres.length": "1 mm", "hydro.rotational_friction": False,
                              "run.timestep": f"{dt} s", "run.duration": "0.6 s",
                              "run.output_interval": "0.01 s"}, tmp / f"ml-{dt}-{time.time_ns()}")
    exact = np.arctan2(1.0, 1.0 / math.tan(math.radians(phi0)) + G * t)
    err = float(np.max(np.abs(np.mod(ang, math.pi) - exact)))
    return sim, wall, err


def jeffery(tmp, n=7, G=16.65, safety=0.5, fix="python"):
    T = jeffery_period(n, 0.1, 0.019, G)
    sim, t, ang, wall = _run({"fibres.length": f"{0.1 * n:.1f} mm", "numerics.safety": safety,
                              "hydro.rotational_friction_fix": fix, "run.duration": f"{0.56 * T} s",
                              "run.output_interval": f"{T / 1000} s"}, tmp / f"j-{n}-{safety}-{fix}")
    period = tumbling_period(t, ang)
    return sim, wall, abs(period / T - 1)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer rows")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="fl-bench-"))
    material_line(2.5e-5, tmp / "warmup")  # first run pays imports and plugin loading
    print("## Material line (no rotational friction), 1 mm fibre, 0.6 s at G = 16.65 1/s\n")
    print("Analytic: cot(phi) = cot(phi0) + G t. The bending stability limit here is 5.0e-5 s.\n")
    print("| run.timestep (s) | G*dt | steps | wall (s) | wall / (dt = 2.5e-5) | max angle error (rad) |")
    print("|---|---|---|---|---|---|")
    rows = [4.5e-5, 2.5e-5, 1e-5, 5e-6] if not args.quick else [4.5e-5, 2.5e-5]
    res = {dt: material_line(dt, tmp) for dt in rows}
    ref = res[2.5e-5][1]
    for dt, (sim, wall, err) in res.items():
        print(f"| {dt:g} | {16.65 * dt:.1e} | {sim.model.n_steps} | {wall:.2f} | {wall / ref:.2f} | {err:.2e} |")
    print("\n## Jeffery tumbling with rotational friction (G = 16.65 1/s, glass, 73 GPa)\n")
    print("Analytic (rigid model fibre): T = 2 pi (r + 1/r)/G, r^2 = 1 + l^2 (N^2 - 1)/(2 D^2).\n")
    print("| N segments | fix | numerics.safety | dt (s) | steps | wall (s) | wall / python | T (s) | period rel. error |")
    print("|---|---|---|---|---|---|---|---|---|")
    cases = [(7, 0.5, "python"), (7, 0.5, "plugin"), (7, 0.9, "plugin"), (25, 0.5, "plugin"), (25, 0.9, "plugin")]
    if args.quick:
        cases = cases[:2]
    res = [(n, sf, fix, *jeffery(tmp, n=n, safety=sf, fix=fix)) for n, sf, fix in cases]
    ref = res[0][4]
    for n, sf, fix, sim, wall, err in res:
        T = jeffery_period(n, 0.1, 0.019, 16.65)
        print(f"| {n} | {fix} | {sf} | {sim.model.dt:.3g} | {sim.model.n_steps} | {wall:.2f} | {wall / ref:.3f} | {T:.3f} | {err:.1e} |")
    print(f"\nmachine: {sys.platform}, one LAMMPS rank; command: python benchmarks/timestep_accuracy.py")


if __name__ == "__main__":
    main()
