"""How close pairs come, and how hard they are pressed, at large implicit steps: the paper's full
cell, with and without the step's contact iterations, against a small step.

    .venv/bin/python benchmarks/contact_accuracy.py [--state-s 0.1] [--span-ms 9.6] \
        > benchmarks/results/contact_accuracy.md

From the cell sheared for ``--state-s`` (benchmarks/engine_speed.py: sheared_state), every
variant runs the same span of shear; a census of all piece pairs (fibrelammps.physics.contacts)
is taken ten times on the way. In the small-step reference every pair stays >= 1.2 D (pressed by
at most ~0.2 N): pairs below that, and the largest pair force, measure what the large step gets
wrong. The CG and contact-iteration counts are the fix's own (per step, over the span).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from engine_speed import render, sheared_state  # noqa: E402


def run_variant(work: Path, state: Path, dt: float, newton: int, span: float, samples: int) -> dict:
    from lammps import lammps

    from fibrelammps.physics.contacts import contact_census
    from fibrelammps import templates as tpl

    text, _, sim = render({"numerics.integrator": "implicit", "run.timestep": f"{dt} s",
                           "numerics.contact_newton": str(newton)}, work, "gen")
    text = text.replace("read_data       topology.data", f"read_data       {state}")
    setup, _ = tpl.split_run(text)
    setup = re.sub(r"^(dump|dump_modify) .*$", "", setup, flags=re.M)
    cwd = os.getcwd()
    os.chdir(work)
    lmp = lammps(cmdargs=["-screen", "none", "-log", "none"])
    try:
        sim.system.lmp = lmp  # the run's own readers of positions and box
        lmp.commands_string(setup)
        lmp.command(f"timestep {dt}")
        c = sim.scene.contact_parameters(sim.cfg, sim.model)
        n = int(round(span / dt))
        every = max(1, n // samples)
        rows, wall = [], 0.0
        for s in range(0, n, every):
            t0 = time.perf_counter()
            lmp.command(f"run {every} pre {'yes' if s == 0 else 'no'} post no")
            wall += time.perf_counter() - t0
            rows.append(contact_census(sim.system.positions(), sim.system.bonds, sim.system.box(),
                                       diameter=c["D"], A=c["A"], B=c["B"],
                                       d_cut=c["d_cut"], zeta=sim.model.drag.zeta, ext=c["ext"],
                                       shift=c["shift"]))
        steps = float(lmp.extract_fix("drag", 0, 1, 5))
        cg = float(lmp.extract_fix("drag", 0, 1, 6)) / steps
        nt = float(lmp.extract_fix("drag", 0, 1, 7)) / steps
    finally:
        lmp.close()
        os.chdir(cwd)
    return {"dt (s)": dt, "contact iterations": "on" if newton else "off",
            "closest (D), smallest": min(r.min_between_D for r in rows),
            "closest (D), median of samples": float(np.median([r.min_between_D for r in rows])),
            "samples with a pair < 1.2 D": sum(r.n_below_1p2 > 0 for r in rows),
            "pairs < 1.2 D, most": max(r.n_below_1p2 for r in rows),
            "largest pair force (N)": max(r.max_pair_force_uN for r in rows) / 1e6,
            "CG iterations/step": cg, "contact iterations/step": nt, "ms/step (loaded machine)": 1e3 * wall / n}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--state-s", type=float, default=0.1)
    ap.add_argument("--state", type=Path, help="reuse a sheared state written by an earlier run")
    ap.add_argument("--span-ms", type=float, default=9.6)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--dt", type=float, nargs="+", default=[1.2e-4, 2.4e-4, 4.8e-4])
    ap.add_argument("--ref-dt", type=float, default=3e-5)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-contact-"))
    state = args.state.resolve() if args.state else sheared_state(work, args.state_s)
    span = 1e-3 * args.span_ms
    rows = [run_variant(work, state, args.ref_dt, 8, span, args.samples)]
    for dt in args.dt:
        for newton in (0, 8):
            rows.append(run_variant(work, state, dt, newton, span, args.samples))
    cols = list(rows[0])
    print(f"# Contacts at large implicit steps, paper cell (25000 beads, A = 500 mN)\n")
    print(f"From the cell sheared {args.state_s:g} s; each variant shears {args.span_ms:g} ms more, "
          f"{args.samples} censuses of all piece pairs on the way. First row: the small-step reference.\n")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    source = "--state sheared.data" if args.state else f"--state-s {args.state_s:g}"
    print(f"\nCommand: python benchmarks/contact_accuracy.py {source} --span-ms {args.span_ms:g} "
          f"--dt {' '.join(f'{d:g}' for d in args.dt)} --ref-dt {args.ref_dt:g}")


if __name__ == "__main__":
    main()
