"""Breaks by time, solver counts and closest contacts of run directories, as one markdown table.

    .venv/bin/python benchmarks/breaks_by_time.py runs/paper/solve_error/breaking/couette-* \
        --keys numerics.solve_error run.seed --times-ms 0.5 5 25 50 75 100

For comparing runs of one cell through its breaking phase (e.g. a numerics setting against a
reference run): the breaks recorded up to each time (breaks.csv), the implicit solver's solves and
CG iterations per solve (summary.json), the closest centre lines between fibres at the outputs
(contacts.csv) and the wall time.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd


def label(run: Path, keys: list[str]) -> str:
    """The run's values of the config keys (dotted), else its folder name."""
    if not keys:
        return run.name
    from fibrelammps.config import flatten, tomllib

    flat = flatten(tomllib.loads((run / "config.toml").read_text()))
    return ", ".join(f"{k.split('.')[-1]} {flat.get(k)}" for k in keys)


def row(run: Path, times_ms: list[float], keys: list[str]) -> str:
    breaks = pd.read_csv(run / "breaks.csv")
    contacts = pd.read_csv(run / "contacts.csv")
    summary = json.loads((run / "summary.json").read_text())
    counts = " / ".join(str(int((breaks.time_s <= 1e-3 * t + 1e-12).sum())) for t in times_ms)
    s = summary.get("implicit_solver") or {}
    closest = min(contacts.min_between_D.min(), contacts.min_image_D.min())
    below = int(contacts["n_pairs_below_0.9D"].max())
    return (f"| {label(run, keys)} | {counts} | {s.get('steps', '-')} | {s.get('mean_iterations', float('nan')):.1f} "
            f"| {closest:.2f} D | {below} | {summary['wall_time_s']:.0f} |")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--keys", nargs="*", default=[], help="config keys that name the rows")
    ap.add_argument("--times-ms", nargs="+", type=float, default=[0.5, 5, 25, 50, 75, 100])
    args = ap.parse_args(argv)
    times = " / ".join(f"{t:g}" for t in args.times_ms)
    print(f"| run | breaks by {times} ms | solves | CG iterations per solve | closest centre lines at the outputs "
          "| most pairs below 0.9 D at an output | wall s |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        if (run / "summary.json").exists():
            print(row(run, args.times_ms, args.keys))


if __name__ == "__main__":
    main()
