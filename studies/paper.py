"""Reproduce the seed paper's studies (Chang et al. 2020, Figs. 6, 7/8, 10/11, 14, 15) on the
paper's own shear cell (1000 fibres of 2.5 mm; A read in mN, README "The A scale").

    python studies/paper.py run [STUDY ...] [--jobs 2] [--set KEY=VALUE]   # simulate (skips complete points)
    python studies/paper.py report                                         # tables and plots in runs/paper/
    python studies/paper.py park --stage                                   # a session's end: stop, stage checkpoints
    python studies/paper.py status --write                                 # where every run stands, wall time left

Each study is a sweep file in ``studies/sweeps/`` (Table 2 is ``table2.toml``) over
``studies/paper_scaled.toml``, run by ``fibrelammps sweep`` into ``runs/paper/work/<study>/``
(one hash-named run directory per point, ``sweep.json`` mapping the point labels to them);
``--set`` shrinks every point (a test's small cell; ``report`` needs the same ``--set`` to find
them), ``--replicates N`` runs only the first N packing seeds, ``--points a,b`` only the points
of those labels, ``--executor slurm`` and the
other sweep options pass through. ``report`` reads the run directories' ``lengths.csv``,
``breaks.csv``, ``contacts.csv``, ``orientation.csv`` (written by the run; derived from the dump
for runs older than that) and ``summary.json``: the dump is not committed, the small tables are.
``park`` stops the runs at a session's end (SIGTERM to the sweep, which passes it on once to
each running point: each writes a checkpoint) and stages every interrupted run's checkpoint
and small tables, so that ``run`` on a clean checkout elsewhere continues them; the dump then
begins again at the resume (``summary.json``'s ``dump_starts_s``).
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
    "fig12_loop_test": SWEEPS / "fig12_loop_test.toml",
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
    from fibrelammps.sweep_exec import execute, parse_points

    names = args.studies or list(STUDIES)
    bad = [n for n in names if n not in STUDIES]
    if bad:
        print(f"paper.py: error: unknown study {bad[0]!r}; choose from {', '.join(STUDIES)}", file=sys.stderr)
        return 2
    failed = 0
    try:
        sets = parse_set(args.set)
        wanted = parse_points(args.points)
        chosen = {n: None for n in names}
        if wanted:  # each study runs the labels that are its own; a label in none of them is an error
            labels = {n: list(STUDIES[n]) for n in names}
            unknown = [w for w in wanted if not any(w in lab for lab in labels.values())]
            if unknown:
                raise ConfigError(f"--points: no point labelled {unknown[0]!r} in the studies {', '.join(names)}")
            chosen = {n: [w for w in wanted if w in labels[n]] for n in names if set(wanted) & set(labels[n])}
        for n, points in chosen.items():
            rc = execute(STUDY_FILES[n], out=args.work / n, executor=args.executor, jobs=args.jobs,
                         ranks=args.ranks, sets=sets, replicates=args.replicates, points=points)
            if rc >= 128:  # stopped (park, Ctrl-C): the next study does not start
                return rc
            failed += rc
    except ConfigError as exc:
        print(f"paper.py: error: {exc}", file=sys.stderr)
        return 2
    return 1 if failed else 0


def status_markdown(work: Path = WORK, sets: dict | None = None) -> str:
    """Where every study's runs stand (``fibrelammps.sweep_status``), with the totals of the
    campaign: the wall time spent and left on this machine's pace."""
    from fibrelammps.sweep import load
    from fibrelammps.sweep_status import run_rows, status_table

    parts, spent, left, unknown = [], 0.0, 0.0, 0
    for name, f in STUDY_FILES.items():
        rows = run_rows(load(f, sets), work / name)
        parts.append(status_table(rows, f"{name} (`{f.relative_to(ROOT)}`)"))
        spent += sum(r["wall_s"] or 0.0 for r in rows)
        todo = [r for r in rows if r["status"] in ("running", "interrupted", "pending")]
        left += sum(r["wall_left_s"] for r in todo if r["wall_left_s"] is not None)
        unknown += sum(r["wall_left_s"] is None for r in todo)
    head = ["# Where the paper study's runs stand (`python studies/paper.py status`)", "",
            f"Wall time spent {spent / 3600:.1f} h; left {left / 3600:.1f} h at the pace of the runs so far"
            + (f", and {unknown} runs not estimated (no complete run of their study to take a pace from)"
               if unknown else "") + ". A run's own pace counts its start (the packing's burst, sub-stepped) in full,"
            " so a run past its start finishes sooner than its row says.", ""]
    return "\n".join(head + parts)


def cmd_status(args) -> int:
    from fibrelammps.config import ConfigError, parse_set

    try:
        text = status_markdown(args.work, parse_set(args.set))
    except ConfigError as exc:
        print(f"paper.py: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    if args.write:
        from fibrelammps.rundir import write_atomic

        args.out.mkdir(parents=True, exist_ok=True)
        write_atomic(args.out / "STATUS.md", text + "\n")
    return 0


def _shown(path: Path) -> str:
    """A path relative to the repository when it lies inside it."""
    path = Path(path).absolute()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def cmd_park(args) -> int:
    """Stop the studies running here, each run with a checkpoint, and name (or stage) what a
    commit must carry for another machine to continue them: every interrupted run's
    checkpoint and small tables (``fibrelammps.rundir.carry_files``; not the dump)."""
    import os
    import signal
    import subprocess
    import time

    from fibrelammps import checkpoint as ckpt
    from fibrelammps.lock import held, signal_holder
    from fibrelammps.rundir import carry_files
    from fibrelammps.sweep_exec import sweep_process

    roots = [args.work / n for n in STUDIES if (args.work / n).is_dir()]

    def locked_runs():  # run directories whose lock a live job holds
        return [d for r in roots for f in r.glob(".*.lock") if held(d := f.with_name(f.name[1:-len(".lock")]))]

    swept = set()
    for r in roots:
        pid = sweep_process(r)
        if pid is not None:  # the sweep passes the signal on to its running points, once
            os.kill(pid, signal.SIGTERM)
            swept.add(r)
            print(f"asked the sweep in {r.name} (pid {pid}) to stop")
    for run_dir in locked_runs():  # runs without a sweep above them (a second signal would kill)
        if run_dir.parent not in swept and signal_holder(run_dir, signal.SIGTERM):
            print(f"asked the run {run_dir.name} to stop")
    deadline = time.monotonic() + args.wait
    while (locked_runs() or any(sweep_process(r) is not None for r in swept)) and time.monotonic() < deadline:
        time.sleep(1.0)
    while locked_runs() and time.monotonic() < deadline:
        time.sleep(1.0)
    still = [d.name for d in locked_runs()]
    if still:
        print(f"paper.py: error: still running after {args.wait:g} s: {', '.join(still)}", file=sys.stderr)
        return 1
    carry = []
    for part in sorted(p for r in roots for p in r.glob(".*.partial")):
        try:
            files = carry_files(part)
        except ValueError as exc:
            print(f"  {exc} (not carried: it starts again)")
            continue
        print(f"  {_shown(part)}: checkpoint at t = {ckpt.info(ckpt.find(part)).get('time_s', 0):.4g} s, "
              f"{sum(f.stat().st_size for f in files) / 1e6:.1f} MB in {len(files)} files")
        carry += files
    if not carry:
        print("nothing to carry: no interrupted run")
        return 0
    rel = [_shown(f) for f in carry]
    if args.stage:
        subprocess.run(["git", "add", "-f", "--", *rel], cwd=ROOT, check=True)
        print(f"staged {len(rel)} files (git add -f): commit them; 'paper.py run' continues the runs from there")
    else:
        print("to carry them: git add -f -- " + " ".join(rel))
    return 0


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
    r.add_argument("--points", default=None, metavar="LABEL,...",
                   help="run only these points of the studies named (comma-separated labels of their sweep files)")
    r.set_defaults(func=cmd_run)
    pk = sub.add_parser("park", help="stop the running studies with checkpoints and stage what a commit carries")
    pk.add_argument("--stage", action="store_true", help="git add -f the interrupted runs' carry files")
    pk.add_argument("--wait", type=float, default=900.0, help="seconds to wait for the runs to stop (default 900)")
    pk.set_defaults(func=cmd_park)
    st = sub.add_parser("status", help="where each study's runs stand, with the wall time spent and left")
    st.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="the overrides the runs were made with (run --set), to find their directories")
    st.add_argument("--write", action="store_true", help="also write it to STATUS.md in --out")
    st.set_defaults(func=cmd_status)
    rep = sub.add_parser("report", help="tables and plots from the run directories")
    rep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="the overrides the runs were made with (run --set), to find their directories")
    rep.add_argument("--experiment", default=None, metavar="CSV",
                     help="the Couette experiment's lengths over time ('time [s], Ln [mm], Lw [mm]'; "
                          "README 'Experiments'): overlaid on the plots and compared with every point")
    rep.add_argument("--loop-radii", default=None, metavar="CSV",
                     help="your loop test's break radii (a radius column with its unit, as fibrelammps "
                          "fit-strength reads): fitted and drawn beside the virtual loop test (Fig. 12)")
    rep.set_defaults(func=_report)
    args = p.parse_args(argv)
    return args.func(args)


def _report(args) -> int:
    from fibrelammps.config import ConfigError, parse_set

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from paper_report import loop_range, report

    from fibrelammps.analysis.strength_report import read_radii
    from fibrelammps.experiment import load_experiment

    try:
        dirs = run_dirs(args.work, parse_set(args.set))
        exp = load_experiment(args.experiment) if args.experiment else None
        loops = read_radii(args.loop_radii)[0] if args.loop_radii else None
        if loops is not None:
            lo, hi = loop_range(STUDIES)
            if loops.min() < lo or loops.max() > hi:
                raise ConfigError(f"--loop-radii: the radii span {loops.min():.4g}-{loops.max():.4g} um, outside "
                                  f"eq. 17's range {lo:g}-{hi:g} um (studies/sweeps/fig12_loop_test.toml)")
    except ConfigError as exc:
        print(f"paper.py: error: {exc}", file=sys.stderr)
        return 2
    return report(STUDIES, dirs, args.out, exp, None if loops is None else (loops, args.loop_radii))


if __name__ == "__main__":
    sys.exit(main())
