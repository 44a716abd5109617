"""What reusing the chains' factor across steps (numerics.implicit_refactor) buys on the paper
cell's plateau, and what it costs in accuracy.

    .venv/bin/python benchmarks/plateau_refactor.py --state RUN.partial > benchmarks/results/refactor.md

``--state`` is an interrupted paper-cell run directory (its checkpoint and small tables). Every
variant continues that checkpoint (``fibrelammps resume`` on a copy whose config carries it):

- speed: ``--window`` simulated seconds, the variants in turn, ``--repeats`` rounds (compare
  within a round): LAMMPS' loop time of the resumed session, CG iterations per solve, the
  share of the solves that ran on an older factor;
- accuracy: ``--steps`` steps, the bead positions against the same span solved to a relative
  residual of 1e-8 with a factor every step (RMS over the beads, and largest), beside the
  same figure for the factor every step at the run's own tolerance.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plateau_solve_error import last_frame, resume  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/plateau_refactor"))
    ap.add_argument("--state", type=Path, required=True, help="an interrupted paper-cell run directory")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--window", type=float, default=0.05, help="simulated s per speed run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--steps", type=int, default=25, help="steps of the accuracy span")
    ap.add_argument("--every", nargs="*", type=int, default=[1, 5, 20])
    args = ap.parse_args(argv)
    work, state = args.work.resolve(), args.state.resolve()
    work.mkdir(parents=True, exist_ok=True)
    t0 = float(json.loads((state / "checkpoint" / "COMPLETE").read_text())["time_s"])
    dt = float(json.loads((state / "summary.json").read_text())["dt_s"])
    speed = {n: [] for n in args.every}
    for rnd in range(args.repeats):
        for n in (args.every if rnd % 2 == 0 else args.every[::-1]):
            r = resume(work, state, f"speed{rnd}_{n}", {"numerics.implicit_refactor": n,
                                                          "run.duration": f"{t0 + args.window:.10g} s",
                                                          "run.output_interval": f"{args.window:.10g} s"}, args.ranks)
            s = json.loads((r["run"] / "summary.json").read_text())["implicit_solver"]
            r["reused"] = s.get("solves_on_an_older_factor", 0) / max(1, s["steps"])
            speed[n].append(r)
            print(f"# round {rnd} refactor {n}: loop {r['loop_s']:.1f} s", file=sys.stderr, flush=True)

    span = args.steps * dt
    acc = {"run.duration": f"{t0 + span:.10g} s", "run.output_interval": f"{span:.10g} s"}
    ref = last_frame(resume(work, state, "ref", {**acc, "numerics.solve_error": "off",
                                                 "numerics.implicit_tolerance": "1e-8"}, args.ranks)["run"])
    err = {}
    for n in args.every:
        x = last_frame(resume(work, state, f"acc{n}", {**acc, "numerics.implicit_refactor": n}, args.ranks)["run"])
        d = 1e3 * np.linalg.norm(x - ref, axis=1)
        err[n] = (float(np.sqrt(np.mean(d ** 2))), float(d.max()))

    print(f"# Reusing the chains' factor across steps on the paper cell's plateau ({args.ranks} ranks)\n")
    print(f"From the checkpoint of `{state.name}` at t = {t0:.4g} s, dt = {dt:.3g} s, {args.window} s of shear "
          f"per speed run, {args.repeats} rounds (order alternating); accuracy over {args.steps} steps against "
          "the solve to a relative residual of 1e-8.\n")
    print("| refactor every | CG iterations per solve | solves on an older factor | loop s, by round "
          "| speed-up against every step, by round | after the span: RMS um | largest um |")
    print("|---|---|---|---|---|---|---|")
    base = [r["loop_s"] for r in speed[args.every[0]]]
    for n, rs in speed.items():
        loops = [r["loop_s"] for r in rs]
        print(f"| {n} | {rs[0]['iterations']:.1f} | {rs[0]['reused']:.0%} | {' / '.join(f'{x:.1f}' for x in loops)} "
              f"| {' / '.join(f'{b / x:.2f}' for b, x in zip(base, loops))} | {err[n][0]:.3g} | {err[n][1]:.3g} |")
    print(f"\nCommand: python benchmarks/plateau_refactor.py {' '.join(argv or sys.argv[1:])}")


if __name__ == "__main__":
    main()
