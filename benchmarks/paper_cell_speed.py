"""Speed of the paper's full shear cell (1000 fibres x 2.5 mm, 30 wt%), serial and 2 MPI ranks.

    .venv/bin/python benchmarks/paper_cell_speed.py [--steps 200] > benchmarks/results/paper_cell_speed.md

Generates the cell (timed), renders the run's input, and runs it stand-alone with the wheel's
``lmp`` (plugin rotational friction and contacts, no Python callbacks) for a few hundred steps,
serial and under ``mpirun -np 2``, side by side; prints ms/step, the LAMMPS timing shares, and
the wall time one simulated second would take at the derived time step.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fibrelammps.config import resolve
from fibrelammps.engine import Simulation

ROOT = Path(__file__).resolve().parents[1]


def timing(log: Path) -> dict:
    return timing_text(log.read_text())


def timing_text(text: str) -> dict:
    """Loop time and the LAMMPS timing shares (%) of the first run in a log's text."""
    loop = float(re.search(r"Loop time of ([0-9.eE+-]+) on", text).group(1))
    shares = {}
    for name in ("Pair", "Bond", "Neigh", "Comm", "Modify"):
        m = re.search(rf"^{name}\s*\|.*\|\s*([0-9.]+)\s*$", text, re.M)
        shares[name] = float(m.group(1)) if m else float("nan")
    return {"loop": loop, **shares}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_cell.toml"))
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-paper-"))
    cfg = resolve(file=args.config, overrides={"run.output_interval": "1e-3 s", "run.duration": "1e-3 s",
                                               "numerics.settle_time": "0 s"})  # its runs are edited below
    t0 = time.perf_counter()
    sim = Simulation(cfg, run_dir=work / "run", progress=False)
    gen = time.perf_counter() - t0
    sim.write_inputs(work)
    text = (work / "in.lammps").read_text()
    (work / "in.lammps").write_text(re.sub(r"^run .*$", f"run {args.steps}", text, flags=re.M))
    lmp = Path(sys.executable).with_name("lmp")
    mpirun = Path(sys.executable).with_name("mpirun")
    rows = []
    for ranks in (1, 2):
        cmd = [str(lmp), "-in", "in.lammps", "-log", f"log.{ranks}", "-screen", "none"]
        if ranks > 1:
            cmd = [str(mpirun), "-np", str(ranks)] + cmd
        subprocess.run(cmd, cwd=work, check=True)
        rows.append((ranks, timing(work / f"log.{ranks}")))
    info = sim.topology.info
    dt = sim.model.dt
    print(f"# Paper cell speed ({sim.topology.n_atoms} beads, volume fraction {info['volume_fraction']:.4f})\n")
    print(f"- generation (packing + model): {gen:.1f} s (packing {info['packing_seconds']:.1f} s, "
          f"min gap {1e3 * info['min_surface_gap_mm']:.3f} um, {info['n_bent_joints']}/{info['n_joints']} joints bent)")
    print(f"- time step {dt:.3g} s ({sim.model.timestep.limiting}-limited): {1 / dt:.3g} steps per simulated second\n")
    print("| MPI ranks | ms/step | speed-up | Pair % | Neigh % | Comm % | Modify % | wall h per simulated s |")
    print("|---|---|---|---|---|---|---|---|")
    base = rows[0][1]["loop"]
    for ranks, t in rows:
        ms = 1e3 * t["loop"] / args.steps
        print(f"| {ranks} | {ms:.1f} | {base / t['loop']:.2f} | {t['Pair']:.0f} | {t['Neigh']:.0f} | {t['Comm']:.0f} | "
              f"{t['Modify']:.0f} | {ms * 1e-3 / dt / 3600:.2f} |")
    print(f"\n{args.steps} steps each, stand-alone lmp, same machine, one after the other. "
          "Command: python benchmarks/paper_cell_speed.py")


if __name__ == "__main__":
    main()
