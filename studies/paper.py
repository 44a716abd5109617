"""Reproduce the seed paper's studies (Chang et al. 2020, Figs. 6, 7/8, 10/11, 14, 15) on the
paper's own shear cell (1000 fibres of 2.5 mm; A read in mN, README "The A scale").

    python studies/paper.py run [STUDY ...] [--jobs 2] [--set KEY=VALUE]   # simulate (skips complete points)
    python studies/paper.py report                                         # tables and plots in runs/paper/

Each study is a sweep file in ``studies/sweeps/`` (Table 2 is ``table2.toml``) over
``studies/paper_scaled.toml``, run by ``fibrelammps sweep`` into ``runs/paper/work/<study>/``
(one hash-named run directory per point, ``sweep.json`` mapping the point labels to them);
``--set`` shrinks every point (a test's small cell; ``report`` needs the same ``--set`` to find
them), ``--replicates N`` runs only the first N packing seeds, ``--executor slurm`` and the
other sweep options pass through. ``report`` reads the run directories' ``lengths.csv``,
``breaks.csv``, ``contacts.csv`` and ``summary.json``, and derives ``orientation.csv`` from a
run's dump the first time (the dump is not committed; the small tables are).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "studies" / "paper_scaled.toml"
SWEEPS = ROOT / "studies" / "sweeps"
OUT = ROOT / "runs" / "paper"
WORK = OUT / "work"

#: study -> its sweep file (the paper does not give R_c for Fig. 6: 200 um, the loop test's mean)
STUDY_FILES = {
    "fig07_08_grid": SWEEPS / "table2.toml",
    "fig06_empirical_A": SWEEPS / "fig06_empirical_A.toml",
    "fig10_11_relaxation": SWEEPS / "fig10_11_relaxation.toml",
    "fig11_long": SWEEPS / "fig11_long.toml",
    "fig14_15_probabilistic": SWEEPS / "fig14_15_probabilistic.toml",
}
# (speed against error of the implicit step on this cell: runs/paper/adaptive_step, step_bound,
# solve_error, each against a 6e-5 s reference)


def _points(path: Path) -> dict[str, dict]:
    """Point label -> the config overrides of its (first) replicate, the file's [set] included."""
    from fibrelammps.sweep import load

    sweep = load(path)
    return {p.label: {**sweep.common, **p.overrides} for p in sweep.points if p.replicate == 0}


# study -> {point label: config overrides}, read from the sweep files
STUDIES: dict[str, dict[str, dict]] = {name: _points(f) for name, f in STUDY_FILES.items()}


def run_dirs(work: Path = WORK, sets: dict | None = None) -> dict[str, list[Path]]:
    """Point label -> the run directories of its replicates (replicate 0 first), where the
    studies' sweep files put them under ``work/<study>/`` (whether run yet or not; the report
    keeps the complete ones). ``sets``: the overrides the runs were made with (``run --set``)."""
    from fibrelammps.config import ConfigError
    from fibrelammps.sweep import assign_run_dirs, load

    out: dict[str, list[Path]] = {}
    for name, f in STUDY_FILES.items():
        try:
            sweep = load(f, sets)
        except ConfigError:  # a --set that this study's file sets per point: it cannot have run with it
            continue
        assign_run_dirs(sweep, work / name)
        for p in sorted(sweep.points, key=lambda q: q.replicate):
            out.setdefault(p.label, []).append(p.run_dir)
    return out


def cmd_run(args) -> int:
    from fibrelammps.config import ConfigError, parse_set
    from fibrelammps.sweep_exec import execute

    names = args.studies or list(STUDIES)
    bad = [n for n in names if n not in STUDIES]
    if bad:
        print(f"paper.py: error: unknown study {bad[0]!r}; choose from {', '.join(STUDIES)}", file=sys.stderr)
        return 2
    failed = 0
    try:
        for n in names:
            failed += execute(STUDY_FILES[n], out=args.work / n, executor=args.executor, jobs=args.jobs,
                              ranks=args.ranks, sets=parse_set(args.set), replicates=args.replicates)
    except ConfigError as exc:
        print(f"paper.py: error: {exc}", file=sys.stderr)
        return 2
    return 1 if failed else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, default=WORK, help="where the studies' sweep directories are")
    p.add_argument("--out", type=Path, default=OUT, help="where report writes (RESULTS.md, tables, plots)")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate the study points (complete ones are skipped)")
    r.add_argument("studies", nargs="*", help=f"studies to run (default all): {', '.join(STUDIES)}")
    r.add_argument("--jobs", type=int, default=2, help="simulations side by side (one core each)")
    r.add_argument("--ranks", type=int, default=1, help="MPI ranks per point")
    r.add_argument("--executor", default="local", help="'local' or 'slurm' (fibrelammps sweep --executor)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override at every point")
    r.add_argument("--replicates", type=int, default=None, metavar="N",
                   help="run only the first N packing seeds of each point (default: all the sweep file lists)")
    r.set_defaults(func=cmd_run)
    rep = sub.add_parser("report", help="tables and plots from the run directories")
    rep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="the overrides the runs were made with (run --set), to find their directories")
    rep.set_defaults(func=_report)
    args = p.parse_args(argv)
    return args.func(args)


def _report(args) -> int:
    from fibrelammps.config import ConfigError, parse_set

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from paper_report import report

    try:
        dirs = run_dirs(args.work, parse_set(args.set))
    except ConfigError as exc:
        print(f"paper.py: error: {exc}", file=sys.stderr)
        return 2
    return report(STUDIES, dirs, args.out)


if __name__ == "__main__":
    sys.exit(main())
