"""The packed start of the paper's full cell at a large implicit step, settled at rest first
(numerics.settle_time = auto, the default) and not (0 s): closest approach and largest pair force
at every step of the first milliseconds.

    .venv/bin/python benchmarks/settle_start.py [--dt "2.4e-4 s"] [--steps 10] \
        > benchmarks/results/settle.md

Each variant is a `fibrelammps run` of configs/paper_cell.toml (implicit step, the contact
iterations on and off), with an output (contacts.csv, the contact census) at every step.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def run_variant(work: Path, dt: str, steps: int, settle: str, newton: int) -> tuple[pd.DataFrame, dict]:
    from fibrelammps.config import resolve
    from fibrelammps.engine import Simulation

    step = float(dt.split()[0])
    cfg = resolve(file=str(ROOT / "configs" / "paper_cell.toml"),
                  overrides={"numerics.integrator": "implicit", "run.timestep": dt,
                             "run.duration": f"{steps * step!r} s", "run.output_interval": dt,
                             "numerics.settle_time": settle, "numerics.contact_newton": newton})
    out = Simulation(cfg, run_dir=work / f"settle-{settle.replace(' ', '')}-{newton}", progress=False).run()
    return pd.read_csv(out / "contacts.csv"), json.loads((out / "summary.json").read_text())


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dt", default="2.4e-4 s")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--contact-newton", type=int, nargs="+", default=[8, 0],
                    help="numerics.contact_newton of the variants (8: the default)")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-settle-"))
    print("# The packed start of the paper cell at a large step, settled and not\n")
    print(f"configs/paper_cell.toml (1000 x 2.5 mm, 30 wt%, A = 500 mN), implicit step {args.dt}; "
          "contacts.csv at every step. t = 0 is the state the clock starts from: the packing itself, or the "
          "packing after settling at rest.\n")
    for newton in args.contact_newton:
        for settle in ("auto", "0 s"):
            c, s = run_variant(work, args.dt, args.steps, settle, newton)
            plan = s["settle"]
            head = (f"settled at rest: {plan['steps']} steps of {plan['dt_s']:.3g} s ({1e3 * plan['time_s']:.2f} ms)"
                    if plan else "not settled")
            print(f"## numerics.contact_newton = {newton}, numerics.settle_time = {settle!r}: {head}; largest bond "
                  f"strain {100 * s['max_bond_strain']:.2f} %; wall {s['wall_time_s']:.0f} s\n")
            print("| t (ms) | closest centre lines (D) | pairs < 0.9 D | largest pair force (N) |")
            print("|---|---|---|---|")
            for _, r in c.iterrows():
                print(f"| {1e3 * r.time_s:.2f} | {r.min_between_D:.3f} | {int(r['n_pairs_below_0.9D'])} | "
                      f"{r.max_pair_force_uN / 1e6:.3f} |")
            print()
    print(f"Command: python benchmarks/settle_start.py --dt \"{args.dt}\" --steps {args.steps} --contact-newton "
          f"{' '.join(map(str, args.contact_newton))}")


if __name__ == "__main__":
    main()
