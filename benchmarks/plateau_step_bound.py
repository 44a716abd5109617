"""What the adaptive step's displacement bound costs, and who sets it, on the paper cell's plateau.

    mpirun -np 2 .venv/bin/python benchmarks/plateau_step_bound.py --duration 0.42 --from 0.3 \
        --windows 0.30:6.333 0.34:12.67 0.38:19 --out /tmp/plateau > runs/paper/step_bound/plateau.md
    .venv/bin/python benchmarks/plateau_step_bound.py --table /tmp/plateau.speeds.json   # tabulate again

Runs studies/paper_scaled.toml (1000 fibres of 2.5 mm, A = 500 mN, R_c = 200 um, critical
breakage; seed 1, 2.4e-4 s, the adaptive step at its defaults) from a fresh packing. From the
time of ``--from`` on it records at every chunk end the speeds of the beads relative to the flow
(fix fibre/implicit sets v = delta/dt of its last sub-step), the chunk's sub-steps, the solver's
counters and the wall clock. Each window ``T:BOUND_UM`` sets numerics.step_displacement from
time T on (the same run: the windows follow one another in one cell state, so compare them as a
sequence, not as replicates); ``--set KEY=VALUE`` overrides another config key for the whole
run. Prints one row per window and what the fastest beads are.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def record(args) -> Path:
    from fibrelammps.config import resolve
    from fibrelammps.engine import Simulation
    from fibrelammps.operations.base import Operation

    windows = sorted((float(a), float(b) * 1e-3) for a, b in (w.split(":") for w in args.windows))
    out = Path(args.out)
    rows_path = Path(out.as_posix() + ".speeds.json")
    cfg = resolve(file=ROOT / "studies" / "paper_scaled.toml", overrides={
        "numerics.integrator": "implicit", "run.timestep": "2.4e-4 s", "run.seed": str(args.seed),
        "run.duration": f"{args.duration} s", "run.output_interval": "0.05 s",
        **dict(kv.split("=", 1) for kv in args.set)})

    class Speeds(Operation):
        name = "plateau_speeds"
        order = 90  # after the solver's counters (15) and the breakage check (20), before the adaptive step (95)

        def __init__(self):
            self.rows = []

        def __call__(self, ctx):
            sim = ctx.sim
            step = sim.operation("adaptive_step")
            m = step.substeps  # this chunk's (the adaptive step chooses the next one after us)
            for t, bound in windows:
                if ctx.t >= t - 1e-12:
                    step.bound = bound
            if ctx.t < args.start - 1e-12:
                return
            raw = sim.lmp.gather_atoms("v", 1, 3)  # collective
            v = np.ctypeslib.as_array(raw, shape=(3 * sim.system.n_atoms,)).reshape(-1, 3)
            if not ctx.root:
                return
            s = np.linalg.norm(v, axis=1)
            top = np.argsort(s)[::-1][:12]
            topo = sim.system.current()
            frag = topo.fragment_ids()
            size = np.bincount(frag)[frag]
            end = topo.segment_flags() != 3  # a bead without a bond on one side
            st = sim.operation("implicit_solver").now
            self.rows.append({
                "t": ctx.t, "substeps": m, "bound_um": 1e3 * step.bound, "wall_s": time.perf_counter(),
                "solves": st["solves"], "iterations": st["iterations"],
                "breaks": len(ctx.events.get("breaks") or []),
                "d_um": 1e3 * ctx.events.get("step_displacement_mm", float("nan")),
                "q50": float(np.quantile(s, 0.5)), "q99": float(np.quantile(s, 0.99)),
                "q999": float(np.quantile(s, 0.999)), "max": float(s[top[0]]),
                "n_above_half_max": int(np.sum(s > 0.5 * s[top[0]])),
                "top": [[int(i), float(s[i]), int(size[i]), bool(end[i])] for i in top]})

        def summary(self):
            rows_path.write_text(json.dumps(self.rows))
            return {}

    shutil.rmtree(out, ignore_errors=True)
    Simulation(cfg, run_dir=out, progress=False, operations=[Speeds()]).run()
    return rows_path


def table(rows_path: Path) -> str:
    rows = json.loads(rows_path.read_text())
    dt = 2.4e-4
    lines = ["| from t (s) | bound (um) | steps | sub-steps per step | CG iterations per solve | wall s per simulated s "
             "| largest step (um) | breaks | bead speed median / 99 % / 99.9 % / max (mm/s) | beads above half the max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    bounds = sorted({r["bound_um"] for r in rows}, key=lambda b: next(r["t"] for r in rows if r["bound_um"] == b))
    tops = []
    for b in bounds:
        w = [r for r in rows if r["bound_um"] == b]
        if len(w) < 2:
            continue
        a, z = w[0], w[-1]
        steps = round((z["t"] - a["t"]) / dt)
        solves = z["solves"] - a["solves"]
        its = (z["iterations"] - a["iterations"]) / max(solves, 1)
        wall = (z["wall_s"] - a["wall_s"]) / (z["t"] - a["t"])
        q = [np.median([r[k] for r in w[1:]]) for k in ("q50", "q99", "q999", "max")]
        lines.append(f"| {a['t']:.4f} | {b:.2f} | {steps} | {solves / max(steps, 1):.2f} | {its:.1f} | {wall:.0f} "
                     f"| {max(r['d_um'] for r in w[1:]):.1f} | {sum(r['breaks'] for r in w[1:])} "
                     f"| {q[0]:.2f} / {q[1]:.1f} / {q[2]:.1f} / {q[3]:.1f} "
                     f"| {np.median([r['n_above_half_max'] for r in w[1:]]):.0f} |")
        tops += [t for r in w[1:] for t in r["top"][:3]]
    if tops:
        sizes = np.array([t[2] for t in tops])
        ends = np.array([t[3] for t in tops])
        lines += ["", f"The three fastest beads of every chunk ({len(tops)} in all): fragment of 1 segment "
                      f"{np.mean(sizes == 1):.0%}, 2-3 segments {np.mean((sizes >= 2) & (sizes <= 3)):.0%}, "
                      f"4-10 {np.mean((sizes >= 4) & (sizes <= 10)):.0%}, more {np.mean(sizes > 10):.0%}; "
                      f"at a fragment's end {np.mean(ends):.0%}; distinct beads {len({t[0] for t in tops})}."]
    lines += ["", "Medians over each window's chunks; wall time includes everything the run does (LAMMPS, "
                  "the breakage check, outputs). Command: " + " ".join(["python", "benchmarks/plateau_step_bound.py",
                                                                        *sys.argv[1:]])]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=0.42, help="simulated s")
    ap.add_argument("--from", dest="start", type=float, default=0.3, help="record from this time, s")
    ap.add_argument("--windows", nargs="*", default=["0.30:6.333", "0.34:12.67", "0.38:19"],
                    help="T:BOUND_UM: numerics.step_displacement from time T on")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="another config override")
    ap.add_argument("--out", default="/tmp/plateau_step_bound")
    ap.add_argument("--table", help="only tabulate this .speeds.json")
    args = ap.parse_args(argv)
    path = Path(args.table) if args.table else record(args)
    from fibrelammps.rundir import mpi_rank_size

    if args.table or mpi_rank_size()[0] == 0:
        print(table(path))


if __name__ == "__main__":
    main()
