"""Speed against error of the explicit and the implicit overdamped step, on four hard cases.

    .venv/bin/python benchmarks/speed_error.py [--seeds 3] [--cell-duration 0.2] \
        > benchmarks/results/speed_error.md

For each case the reference is the explicit scheme at its own (stability-limited) step, and
the implicit step runs a ladder of time steps; every run goes through the engine
(``Simulation``) as a user's would, one after the other on this machine.

(a) Jeffery: a 2.5 mm fibre (25 segments) tumbling at G = 16.65 1/s with rotational friction;
    error of the period against the reference and against the rigid-rod formula.
(b) Bending relaxation: the lowest bending mode of a near-straight 12-bead chain at rest; error
    of the fitted decay rate against beam theory (reference.lowest_bending_mode).
(c) Buckling: a 2.5 mm fibre set at 170 deg (in the compressional quadrant, nearly aligned,
    so that it rotates slowly through it) with a small seeded bend, which the flow's
    compression (~16x the Euler load at 135 deg) buckles; error of the peak joint angle and of
    when it comes.
(d) Dense cell: the default cell (60 fibres x 0.6 mm, 30 wt%, A = 250 mN) with critical
    breakage at 200 um; Ln, Lw and the break count at the end, per packing seed, against the
    explicit run of the same seed, next to the spread between seeds.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]

from fibrelammps.analysis.dump import read_dump  # noqa: E402
from fibrelammps.analysis.modes import mode_amplitude  # noqa: E402
from fibrelammps.analysis.rotation import angle_in_shear_plane, tumbling_period  # noqa: E402
from fibrelammps.config import resolve  # noqa: E402
from fibrelammps.engine import Simulation  # noqa: E402
from fibrelammps.physics.bending import Bending  # noqa: E402
from fibrelammps.physics.bonds import peak_tension  # noqa: E402
from fibrelammps.physics.hydro import jeffery_period  # noqa: E402
from fibrelammps.physics.reference import lowest_bending_mode  # noqa: E402
from fibrelammps.scenes.base import Topology  # noqa: E402
from fibrelammps.scenes.single_fibre import compressed_start  # noqa: E402

L_SEG, D, G = 0.1, 0.019, 16.65
ZETA = 3 * math.pi * 200.0 * L_SEG
K = Bending(7.3e10, D, L_SEG).K
WORK = Path(tempfile.mkdtemp(prefix="fl-se-"))
#: the implicit step's schemes to run (numerics.implicit_scheme); main() sets them from --schemes
SCHEMES = ["euler"]


def ladder(dts):
    """(integrator label, integrator, dt, overrides) of the explicit reference, then the implicit
    step at every dt for every scheme."""
    out = [("explicit", "explicit", "auto", {})]
    for scheme in SCHEMES:
        label = "implicit" if SCHEMES == ["euler"] else f"implicit {scheme}"
        out += [(label, "implicit", d, {"numerics__implicit_scheme": scheme}) for d in dts]
    return out


def resolve_model(scene: str, **over):
    from fibrelammps.engine import scene_model

    return scene_model(resolve(scene=scene, overrides={"scene": scene, **{k.replace("__", "."): v for k, v in over.items()}}))


def run(scene: str, name: str, topology=None, **over):
    cfg = resolve(scene=scene, overrides={"scene": scene, **{k.replace("__", "."): v for k, v in over.items()}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # user steps beyond the accuracy limit warn by design
        sim = Simulation(cfg, run_dir=WORK / name, progress=False, topology=topology)
        t0 = time.perf_counter()
        out = sim.run()
        wall = time.perf_counter() - t0
    return sim, out, wall


def joint_angles(pos):
    b = np.diff(pos, axis=1)
    b /= np.linalg.norm(b, axis=2, keepdims=True)
    return np.arccos(np.clip(np.einsum("fij,fij->fi", b[:, :-1], b[:, 1:]), -1.0, 1.0))


def case_jeffery(dts):
    n = 25
    T = jeffery_period(n, L_SEG, D, G)
    rows = []
    for label, integ, dt, extra in ladder(dts):
        sim, out, wall = run("single-fibre", f"jeff-{label}-{dt}", fibres__length="2.5 mm", flow__shear_rate=f"{G} 1/s",
                             fibres__initial_angle="90 deg", hydro__rotational_friction_fix="plugin",
                             numerics__integrator=integ, run__timestep=dt, run__duration=f"{0.56 * T} s",
                             run__output_interval=f"{T / 400} s", **extra)
        d = read_dump(out / "traj.lammpsdump")
        t = d.steps * sim.model.dt
        ang = angle_in_shear_plane(d.positions())
        period = tumbling_period(t, ang)
        rows.append(dict(integrator=label, dt=sim.model.dt, period=period, wall_per_s=wall / (0.56 * T)))
    ref = rows[0]["period"]
    for r in rows:
        r["err_vs_ref"] = r["period"] / ref - 1
        r["err_vs_rigid_rod"] = r["period"] / T - 1
    return pd.DataFrame(rows), T


def case_relaxation(dts):
    n = 12
    rate, shape = lowest_bending_mode(n, L_SEG, K, ZETA)
    shape = shape / np.max(np.abs(shape))
    x0 = np.column_stack([0.2 + L_SEG * np.arange(n), 0.6 + 1e-4 * L_SEG * shape, np.full(n, 0.6)])
    topo = Topology.from_chains([x0], np.array([2.0, 1.2, 1.2]), 1e-7)
    t_end = 2.0 / rate
    rows = []
    for label, integ, dt, extra in ladder(dts):
        sim, out, wall = run("single-fibre", f"relax-{label}-{dt}", topology=topo, fibres__length=f"{0.1 * n:.1f} mm",
                             flow__shear_rate="0 1/s", hydro__rotational_friction=False, numerics__integrator=integ,
                             run__timestep=dt, run__duration=f"{t_end} s", run__output_interval=f"{t_end / 40} s",
                             **extra)
        d = read_dump(out / "traj.lammpsdump")
        t = d.steps * sim.model.dt
        amp = mode_amplitude(d.positions(), shape)
        fit = -np.polyfit(t, np.log(amp), 1)[0]
        rows.append(dict(integrator=label, dt=sim.model.dt, lambda_dt=sim.model.dt * rate, rate=fit,
                         err_vs_beam_theory=fit / rate - 1,
                         implicit_euler_rate=math.log1p(sim.model.dt * rate) / sim.model.dt, wall_per_s=wall / t_end))
    return pd.DataFrame(rows), rate


def case_buckling(dts, seed=4):
    n = 25
    topo = compressed_start(n, L_SEG, 170.0, seed=seed)
    duration = 10.0 / G
    # the implicit model's bond springs are stiffer (at least 100 K/l^2); the reference is the
    # explicit scheme with those springs (max_bond_strain chosen to give them), the explicit
    # default springs are shown too
    k_implicit = resolve_model(scene="single-fibre", fibres__length="2.5 mm", flow__shear_rate=f"{G} 1/s",
                               numerics__integrator="implicit").bonds.k
    matched = peak_tension(ZETA, G, L_SEG, n) / (k_implicit * L_SEG)
    rows = []
    cases = [("explicit, implicit's springs", "auto", dict(numerics__max_bond_strain=matched)),
             ("explicit, own springs", "auto", {})] + [(lab, d, ex) for lab, _, d, ex in ladder(dts)[1:]]
    for label, dt, extra in cases:
        integ = label.split(",")[0].split()[0]
        sim, out, wall = run("single-fibre", f"buck-{label}-{dt}", topology=topo, fibres__length="2.5 mm",
                             flow__shear_rate=f"{G} 1/s", hydro__rotational_friction_fix="plugin",
                             numerics__integrator=integ, run__timestep=dt, run__duration=f"{duration} s",
                             run__output_interval=f"{duration / 600} s", **extra)
        d = read_dump(out / "traj.lammpsdump")
        t = d.steps * sim.model.dt
        a = joint_angles(d.positions()).max(axis=1)
        k = int(np.argmax(a))
        rows.append(dict(integrator=label, dt=sim.model.dt, bond_k=sim.model.bonds.k, peak_joint_angle=a[k],
                         peak_time=t[k], wall_per_s=wall / duration))
    ref = rows[0]
    for r in rows:
        r["angle_err"] = r["peak_joint_angle"] / ref["peak_joint_angle"] - 1
        r["time_err"] = r["peak_time"] / ref["peak_time"] - 1
    return pd.DataFrame(rows)


def case_cell(dts, seeds, duration):
    rows = []
    for seed in seeds:
        for label, integ, dt, extra in ladder(dts):
            sim, out, wall = run("couette", f"cell-{seed}-{label}-{dt}", contact__A="250 mN", run__seed=seed,
                                 run__duration=f"{duration} s", run__output_interval=f"{duration / 20} s",
                                 breakage__model="critical", breakage__critical_radius="200 um",
                                 numerics__integrator=integ, run__timestep=dt, **extra)
            last = pd.read_csv(out / "lengths.csv").iloc[-1]
            n_breaks = len(pd.read_csv(out / "breaks.csv"))
            rows.append(dict(seed=seed, integrator=label, dt=sim.model.dt, Ln_mm=last.Ln_mm, Lw_mm=last.Lw_mm,
                             breaks=n_breaks, wall_per_s=wall / duration))
    return pd.DataFrame(rows)


def fmt(df, cols):
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = ""
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--cell-duration", type=float, default=0.2, help="s")
    ap.add_argument("--dts", nargs="+", default=["3e-5 s", "6e-5 s", "1.2e-4 s", "2.4e-4 s", "4.8e-4 s"])
    ap.add_argument("--cases", nargs="+", default=["a", "b", "c", "d"])
    ap.add_argument("--schemes", nargs="+", default=["euler"], choices=["euler", "bdf2"],
                    help="the implicit step's schemes (numerics.implicit_scheme), each over the dt ladder")
    args = ap.parse_args(argv)
    SCHEMES[:] = args.schemes
    print("# Speed against error: explicit and implicit steps\n")
    print("Every run through the engine, one after the other on this machine (2 cores, serial). "
          "'wall_per_s' is wall seconds per simulated second of that scene. G dt = 1e-3 at dt = 6e-5 s.\n")
    if "a" in args.cases:
        df, T = case_jeffery(args.dts)
        print(f"## (a) Jeffery period, 2.5 mm fibre, G = {G} 1/s (rigid-rod formula {T:.3f} s)\n")
        print(fmt(df, ["integrator", "dt", "period", "err_vs_ref", "err_vs_rigid_rod", "wall_per_s"]))
    if "b" in args.cases:
        df, rate = case_relaxation(args.dts)
        print(f"## (b) Bending relaxation, lowest mode of a 12-bead chain (beam theory {rate:.4g} 1/s)\n")
        print(fmt(df, ["integrator", "dt", "lambda_dt", "rate", "implicit_euler_rate", "err_vs_beam_theory", "wall_per_s"]))
    if "c" in args.cases:
        df = case_buckling(args.dts)
        print("## (c) Buckling in the compressional quadrant, 2.5 mm fibre from 170 deg\n")
        print(fmt(df, ["integrator", "dt", "bond_k", "peak_joint_angle", "peak_time", "angle_err", "time_err", "wall_per_s"]))
    if "d" in args.cases:
        df = case_cell(args.dts[:4], list(range(1, args.seeds + 1)), args.cell_duration)
        print(f"## (d) Dense cell, {args.cell_duration:g} s, critical breakage at 200 um, A = 250 mN, "
              f"{args.seeds} packing seeds\n")
        print(fmt(df, ["seed", "integrator", "dt", "Ln_mm", "Lw_mm", "breaks", "wall_per_s"]))
        ex = df[df.integrator == "explicit"].set_index("seed")
        summary = []
        for (label, dt), g in df[df.integrator != "explicit"].groupby(["integrator", "dt"], sort=False):
            g = g.set_index("seed")
            summary.append(dict(integrator=label, dt=dt, mean_dLn_mm=(g.Ln_mm - ex.Ln_mm).mean(), mean_dLw_mm=(g.Lw_mm - ex.Lw_mm).mean(),
                                mean_dbreaks=(g.breaks - ex.breaks).mean(), mean_abs_dbreaks=(g.breaks - ex.breaks).abs().mean(),
                                speedup=ex.wall_per_s.mean() / g.wall_per_s.mean()))
        print("Implicit minus explicit, same seed, averaged over seeds; the explicit seed-to-seed spread (std) is "
              f"Ln {ex.Ln_mm.std():.4f} mm, Lw {ex.Lw_mm.std():.4f} mm, breaks {ex.breaks.std():.2f}.\n")
        print(fmt(pd.DataFrame(summary), ["integrator", "dt", "mean_dLn_mm", "mean_dLw_mm", "mean_dbreaks", "mean_abs_dbreaks", "speedup"]))
    print(f"Command: python benchmarks/speed_error.py --seeds {args.seeds} --cell-duration {args.cell_duration:g} "
          f"--cases {' '.join(args.cases)} --schemes {' '.join(args.schemes)} --dts {' '.join(args.dts)}")


if __name__ == "__main__":
    sys.exit(main())
