"""How to lay a sweep out on a small machine: one point on all cores (MPI ranks) or one point
per core side by side. Measured on the paper cell's plateau, from one checkpoint.

    .venv/bin/python benchmarks/sweep_layout.py --state RUN.partial --cores 2 \
        > benchmarks/results/sweep_layout.md

``--state`` is an interrupted run directory of the paper cell (its checkpoint and small tables,
``fibrelammps.rundir.carry_files``). Each round continues copies of it for ``--window``
simulated seconds: once on ``--cores`` ranks, and ``--cores`` serial copies started together.
The figure of merit is a sweep's throughput, simulated seconds of finished points per wall
second: window / loop for the ranks, cores x window / the slowest copy's loop side by side
(LAMMPS' loop times of the resumed session; the packing that a resume repeats is set-up, not
loop). The rounds alternate the order, as the machine's speed drifts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plateau_solve_error import _cli, _launcher, _variant_dir  # noqa: E402


def _loop_s(run: Path) -> float:
    log = (run / "log.lammps").read_text()
    session = log[log.rfind("read_restart"):]
    return sum(float(line.split()[3]) for line in session.splitlines() if line.startswith("Loop time of"))


def _start(work: Path, state: Path, name: str, t_end: float, window: float, ranks: int):
    run = _variant_dir(work, state, name, {"run.duration": f"{t_end:.10g} s",
                                           "run.output_interval": f"{window:.10g} s"})
    cmd = (_launcher(ranks) if ranks > 1 else []) + [_cli(), "resume", str(run), "--quiet"]
    return run, subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                 env={**os.environ, "OMP_NUM_THREADS": "1"})


def _wait(jobs) -> list[float]:
    loops = []
    for run, proc in jobs:
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"{run}: exit {proc.returncode}: {err.strip()[-400:]}")
        loops.append(_loop_s(run))
    return loops


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/sweep_layout"))
    ap.add_argument("--state", type=Path, required=True, help="an interrupted paper-cell run directory")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--window", type=float, default=0.05, help="simulated s per run")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    work, state = args.work.resolve(), args.state.resolve()
    work.mkdir(parents=True, exist_ok=True)
    info = json.loads((state / "checkpoint" / "COMPLETE").read_text())
    t0 = float(info["time_s"])
    t_end = t0 + args.window
    lengths = [ln.split(",") for ln in (state / "lengths.csv").read_text().splitlines()[1:]]
    n_frag = next((int(r[1]) for r in reversed(lengths) if float(r[0]) <= t0 + 1e-9), None)
    rows = []
    for rnd in range(args.repeats):
        order = ["ranks", "side"] if rnd % 2 == 0 else ["side", "ranks"]
        res = {}
        for kind in order:
            if kind == "ranks":
                (loop,) = _wait([_start(work, state, f"r{rnd}_ranks", t_end, args.window, args.cores)])
                res[kind] = (loop, args.window / loop)
            else:
                loops = _wait([_start(work, state, f"r{rnd}_side{k}", t_end, args.window, 1)
                               for k in range(args.cores)])
                res[kind] = (max(loops), args.cores * args.window / max(loops))
            print(f"# round {rnd} {kind}: loop {res[kind][0]:.1f} s", file=sys.stderr, flush=True)
        rows.append(res)

    print(f"# Sweep layout on {args.cores} cores: one point on {args.cores} MPI ranks, or {args.cores} "
          f"serial points side by side\n")
    print(f"From the checkpoint of `{state.name}` at t = {t0:.4g} s ({n_frag} fragments then), {args.window} s "
          f"of shear per run, {args.repeats} rounds (order alternating).\n")
    print("| round | ranks: loop s | ranks: simulated s per wall s | side by side: slowest loop s "
          "| side by side: simulated s per wall s (all points) | throughput side by side / ranks |")
    print("|---|---|---|---|---|---|")
    for rnd, res in enumerate(rows):
        (lr, tr), (ls, ts) = res["ranks"], res["side"]
        print(f"| {rnd} | {lr:.1f} | {tr:.2e} | {ls:.1f} | {ts:.2e} | {ts / tr:.2f} |")
    print(f"\nCommand: python benchmarks/sweep_layout.py {' '.join(argv or sys.argv[1:])}")


if __name__ == "__main__":
    main()
