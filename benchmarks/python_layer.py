"""What our own layer costs per step on the paper cell's plateau: the Python operations between
LAMMPS' runs (breakage check, stability check, writers, the adaptive step's snapshot and
queries) against LAMMPS' own stepping, from one checkpoint, on 1 and 2 ranks.

    .venv/bin/python benchmarks/python_layer.py --state RUN.partial --window 0.02 --ranks 1 2 \
        > benchmarks/results/python_layer.md

``--state`` is an interrupted run directory of the paper cell (its checkpoint and small
tables). Each rank count continues a copy of it for ``--window`` simulated seconds, with every
operation's call, the chunk's snapshot and every LAMMPS command timed on rank 0 (the ranks run
the same Python in lockstep). The set-up of the resume (the packing it repeats, reading the
restart) is outside the timed loop.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plateau_solve_error import _launcher, _variant_dir  # noqa: E402


def _worker(run: Path, out: Path) -> None:
    """Resume ``run`` with timers on the chunk loop; rank 0 writes the totals to ``out``."""
    import lammps

    from fibrelammps import engine
    from fibrelammps.cli import main
    from fibrelammps.operations import Operation
    from fibrelammps.system import FibreSystem

    spent: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    inside = {"loop": False}
    nested: list[float] = []  # time of the timed calls inside the one running (each part's own time)

    def timed(key, fn):
        def wrapper(*a, **k):
            if not inside["loop"]:
                return fn(*a, **k)
            name = key(*a) if callable(key) else key
            nested.append(0.0)
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t
                own = dt - nested.pop()
                if nested:
                    nested[-1] += dt
                spent[name] += own
                calls[name] += 1
        return wrapper

    def lammps_key(self, cmd, *_):
        return "LAMMPS: run (stepping, thermo, set-up)" if cmd.lstrip().startswith("run") else "LAMMPS: other commands"

    lammps.lammps.command = timed(lammps_key, lammps.lammps.command)
    lammps.lammps.commands_list = timed("LAMMPS: command lists (sub-steps, clock, dump)", lammps.lammps.commands_list)
    FibreSystem.snapshot = timed("snapshot at each chunk's start (positions, images)", FibreSystem.snapshot)

    def subclasses(cls):
        for c in cls.__subclasses__():
            yield c
            yield from subclasses(c)

    for cls in set(subclasses(Operation)):
        if "__call__" in cls.__dict__:
            cls.__call__ = timed(f"operation: {cls.name}", cls.__dict__["__call__"])
    loop = engine.Simulation._loop
    steps = {}

    def timed_loop(self):
        inside["loop"] = True
        s0, t0 = self.step, time.perf_counter()
        try:
            loop(self)
        finally:
            inside["loop"] = False
            steps.update(steps=self.step - s0, wall=time.perf_counter() - t0, rank=self.rundir.rank,
                         ranks=self.rundir.size)

    engine.Simulation._loop = timed_loop
    main(["resume", str(run), "--quiet"])
    if steps.get("rank") == 0:
        out.write_text(json.dumps({**steps, "spent": spent, "calls": calls}))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/python_layer"))
    ap.add_argument("--state", type=Path, help="an interrupted paper-cell run directory")
    ap.add_argument("--window", type=float, default=0.1, help="simulated s per measurement (whole output intervals)")
    ap.add_argument("--output-interval", type=float, default=0.1, help="s between outputs (the study's: 0.1)")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args.worker, args.json)
    if args.state is None:
        ap.error("--state: an interrupted paper-cell run directory is needed")
    from fibrelammps import checkpoint as ckpt

    from fibrelammps.config import resolve
    from fibrelammps.engine import scene_model

    t0 = float(ckpt.info(ckpt.find(args.state))["time_s"])
    # the run ends on an output (the writers' work per output, the contact census above all,
    # counts once per interval, as in the study): whole intervals of whole steps from t0 on
    dt = scene_model(resolve(file=args.state / "config.toml")).dt
    every = max(1, round(args.output_interval / dt))
    k_end = round(t0 / (every * dt)) + max(1, round(args.window / args.output_interval))
    rows = []
    for ranks in args.ranks:
        run = _variant_dir(args.work, args.state, f"r{ranks}", {"run.duration": f"{k_end * args.output_interval:.10g} s",
                                                                   "run.output_interval": f"{args.output_interval:.10g} s"})
        out = args.work / f"r{ranks}.json"
        out.unlink(missing_ok=True)
        cmd = (_launcher(ranks) if ranks > 1 else []) + [sys.executable, __file__, "--worker", str(run), "--json", str(out)]
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           env={**os.environ, "OMP_NUM_THREADS": "1"})
        if r.returncode != 0:
            raise SystemExit(f"{ranks} ranks: exit {r.returncode}: {r.stderr.strip()[-600:]}")
        rows.append(json.loads(out.read_text()))
    print(f"# Our own layer on the paper cell's plateau (from t = {t0:.4g} s, {rows[0]['steps']} steps of {dt:g} s per "
          f"rank count, outputs every {args.output_interval:g} s)\n")
    print("Milliseconds per step of the chunk loop, timed on rank 0; the share is of the loop's wall time.\n")
    keys = sorted({k for r in rows for k in r["spent"]}, key=lambda k: (not k.startswith("LAMMPS: run"), k))
    print("| part | " + " | ".join(f"{r['ranks']} rank{'s' if r['ranks'] > 1 else ''}: ms/step (share)" for r in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for k in keys + ["the rest of the loop (Python between the parts)"]:
        cells = []
        for r in rows:
            v = r["spent"].get(k) if k in r["spent"] else r["wall"] - sum(r["spent"].values())
            cells.append(f"{1e3 * v / r['steps']:.2f} ({100 * v / r['wall']:.1f} %)")
        print(f"| {k} | " + " | ".join(cells) + " |")
    print("| **loop, all** | " + " | ".join(f"{1e3 * r['wall'] / r['steps']:.1f} ({r['steps']} steps)" for r in rows) + " |")
    for r in rows:
        ours = r["wall"] - sum(v for k, v in r["spent"].items() if k.startswith("LAMMPS"))
        print(f"\n{r['ranks']} rank(s): our layer (everything but LAMMPS' commands) takes {100 * ours / r['wall']:.1f} % "
              f"of the loop.")
    print(f"\nCommand: python benchmarks/python_layer.py --state {args.state} --window {args.window:g} "
          f"--output-interval {args.output_interval:g} --ranks {' '.join(map(str, args.ranks))}")


if __name__ == "__main__":
    main()
