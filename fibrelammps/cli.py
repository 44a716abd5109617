"""Command line: ``fibrelammps run|resume|config|scenes|keys|build-plugins|sweep|compare|calibrate|report|
fit-attrition|fit-strength|bench``."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from .config import SCHEMA, ConfigError, parse_set, resolve

#: exit statuses (README "Exit statuses"); a run stopped by a signal after writing its
#: checkpoint exits with 128 + the signal number, as shells report it (130 SIGINT, 143 SIGTERM)
EXIT_DONE = 0
EXIT_BAD_INPUT = 2
EXIT_UNSTABLE = 3
EXIT_SIGNAL_BASE = 128


def _resolve(target: str | None, sets: list[str]):
    overrides = parse_set(sets)
    if target is None:
        return resolve(overrides=overrides)
    if target.endswith(".toml") or Path(target).is_file():
        return resolve(file=target, overrides=overrides)
    return resolve(scene=target, overrides={"scene": target, **overrides})


def _derived(cfg):
    from .engine import scene_model

    return scene_model(cfg).describe()


def cmd_config(args) -> int:
    cfg = _resolve(args.target, args.set)
    derived = _derived(cfg)
    sys.stdout.write(cfg.to_toml())
    sys.stdout.write("\n# derived (model units: mm, s, g, uN; see README)\n")
    for k, v in derived.items():
        sys.stdout.write(f"# {k} = {json.dumps(v, default=str)}\n")
    return 0


def cmd_scenes(args) -> int:
    from .scenes import DEFAULT_SCENE, SCENES

    for name, s in sorted(SCENES.items()):
        mark = " (default)" if name == DEFAULT_SCENE else ""
        print(f"{name}{mark}: {s.description}")
    return 0


def cmd_keys(args) -> int:
    for key, f in SCHEMA.items():
        unit = f" [{f.dim}]" if f.dim else ""
        print(f"{key}{unit} = {f.default!r}: {f.doc}")
    return 0


def cmd_build_plugins(args) -> int:
    from .plugins import build_all

    for name, path in build_all(force=args.force).items():
        print(f"{name}: {path}")
    return 0


def _announce(sim, cfg, out) -> None:
    m = sim.model
    note = getattr(sim.scene, "scale_note", lambda cfg: "")(cfg)
    if note:
        print(note, flush=True)
    print(
        f"scene {cfg.values['scene']}: {sim.topology.n_atoms} segments in "
        f"{int(sim.topology.molecule.max())} fibres; dt = {m.dt:.3g} s "
        f"({m.timestep.limiting}-limited), {m.n_steps} steps -> {out}",
        flush=True,
    )


def _interrupted_run(out: Path, cfg) -> bool:
    """Whether ``out`` has an interrupted run to continue (says so); refuses other settings."""
    from . import checkpoint as ckpt
    from .config import flatten, same_settings
    from .rundir import find_partial

    found = find_partial(out)
    if found is None:
        return False
    final, partial = found
    point = ckpt.find(partial)
    if point is None:
        _say(f"{out}: an interrupted run without a checkpoint is there; starting it again")
        return False
    saved = (partial / "config.toml").read_text() if (partial / "config.toml").exists() else ""
    if not same_settings(saved, cfg):
        from .config import tomllib

        a, b = flatten(tomllib.loads(saved)) if saved else {}, flatten(tomllib.loads(cfg.to_toml()))
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise ConfigError(f"{out}: holds an interrupted run with other settings ({', '.join(keys[:4])}); continue it "
                          f"with 'fibrelammps resume {out}', or start again with --force")
    info = ckpt.info(point)
    _say(f"{out}: continuing the interrupted run from its checkpoint at step {info.get('step')} "
         f"(t = {info.get('time_s', 0):.6g} s, written {info.get('written')})")
    return True


def _say(msg: str) -> None:
    from .rundir import mpi_rank_size

    if mpi_rank_size()[0] == 0:
        print(msg, flush=True)


def _run(cfg, out: Path, quiet: bool, resume: bool) -> int:
    from .engine import Simulation

    sim = Simulation(cfg, run_dir=out, progress=not quiet, resume=resume)
    if sim.rundir.rank == 0:
        _announce(sim, cfg, out)
    path = sim.run()
    if sim.rundir.rank != 0:
        return EXIT_DONE
    summary = json.loads((path / "summary.json").read_text())
    c = summary.get("contacts")
    closest = ""
    if c:
        near = [v for v in (c["min_between_D"], c["min_image_D"]) if v is not None]
        closest = f", closest centre lines {min(near):.2f} D" if near else ", no contacts within the cutoff"
    print(
        f"done: {summary['steps']} steps in {summary['wall_time_s']:.1f} s wall "
        f"({summary['segment_steps_per_s']:.3g} segment-steps/s), max bond strain "
        f"{100 * summary['max_bond_strain']:.2f} %{closest}; results in {path}"
    )
    return EXIT_DONE


def cmd_run(args) -> int:
    from .rundir import default_run_dir, is_complete

    cfg = _resolve(args.target, args.set)
    out = Path(args.out) if args.out else default_run_dir(cfg)
    if is_complete(out) and not args.force:
        print(f"{out}: a complete run with these parameters exists (use --force to run again)")
        return EXIT_DONE
    resume = not args.force and _interrupted_run(out, cfg)
    return _run(cfg, out, args.quiet, resume)


def cmd_resume(args) -> int:
    from .rundir import find_partial, is_complete

    out = Path(args.run_dir)
    found = find_partial(out)
    if found is None:
        if is_complete(out):
            print(f"{out}: the run is complete; nothing to resume")
            return EXIT_DONE
        raise ConfigError(f"{out}: no interrupted run here (nor in .{out.name}.partial beside it)")
    final, partial = found
    if not (partial / "config.toml").exists():
        raise ConfigError(f"{partial}: has no config.toml; start the run again with 'fibrelammps run'")
    cfg = resolve(file=partial / "config.toml")
    resume = _interrupted_run(final, cfg)
    return _run(cfg, final, args.quiet, resume)


def cmd_fit_attrition(args) -> int:
    from .analysis.attrition_fit import fit_command

    return fit_command(args.run_dir, n_boot=args.bootstrap, seed=args.seed)


def cmd_report(args) -> int:
    from .report import write_report

    print(f"report written to {write_report(args.target, out=args.out, experiment=args.experiment)}")
    return EXIT_DONE


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(args.name, args.passthrough, out=args.out)


def cmd_sweep(args) -> int:
    from .sweep_exec import execute, parse_points, print_status

    if args.status:
        return print_status(args.sweep_file, out=args.out, sets=parse_set(args.set))
    return execute(args.sweep_file, out=args.out, executor=args.executor, jobs=args.jobs, ranks=args.ranks,
                   time_limit=args.time, partition=args.partition, account=args.account, mem_gb=args.mem_gb,
                   launcher=args.mpi_launcher, collect_only=args.collect, dry_run=args.dry_run,
                   sets=parse_set(args.set), replicates=args.replicates, points=parse_points(args.points))


def cmd_compare(args) -> int:
    from .experiment import compare_run, compare_sweep, load_experiment, plot

    exp = load_experiment(args.experiment)
    target = Path(args.target)
    if (target / "sweep.csv").exists() or (target / "sweep.parquet").exists():
        table = compare_sweep(target, exp)
    else:
        import pandas as pd

        table = pd.DataFrame([compare_run(target, exp)])
    print(f"{target} against {exp.source} (model interpolated to the experiment's times):")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    if args.plot:
        print(f"plot: {plot(target, exp, Path(args.plot))}")
    return 0


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate, report, sweep_data
    from .experiment import load_experiment
    from .rundir import write_json
    from .sweep import read_table

    exp = load_experiment(args.experiment)
    target = Path(args.sweep_dir)
    cal = calibrate(sweep_data(read_table(target), exp, str(target)), bootstrap=args.bootstrap, seed=args.seed,
                    experiment_noise=args.experiment_noise)
    print(report(cal, exp, target))
    out = Path(args.out) if args.out else target / f"calibration-{Path(args.experiment).stem}.json"
    write_json(out, {"sweep_dir": str(target), "experiment": exp.source, **cal.as_dict()})
    print(f"written: {out}")
    return 0
def cmd_fit_strength(args) -> int:
    from .analysis.strength_report import run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fibrelammps", description="Direct fibre simulation of fibre breakage in shear, on LAMMPS.")
    sub = p.add_subparsers(dest="command", required=True)

    def target(sp):
        sp.add_argument("target", nargs="?", help="built-in scene name or CONFIG.toml (default: the default scene)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key (repeatable)")

    r = sub.add_parser("run", help="run a scene and write a run directory")
    target(r)
    r.add_argument("--out", help="run directory (default runs/<scene>-<hash>)")
    r.add_argument("--force", action="store_true", help="run again even if a complete run exists")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    rs = sub.add_parser("resume", help="continue an interrupted run from its checkpoint")
    rs.add_argument("run_dir", help="the run directory (as 'run' names it, or its .<name>.partial)")
    rs.add_argument("--quiet", action="store_true", help="no progress bar")
    rs.set_defaults(func=cmd_resume)
    c = sub.add_parser("config", help="print the fully resolved config")
    target(c)
    c.set_defaults(func=cmd_config)
    s = sub.add_parser("scenes", help="list the built-in scenes")
    s.set_defaults(func=cmd_scenes)
    k = sub.add_parser("keys", help="list every config key with its unit and default")
    k.set_defaults(func=cmd_keys)
    b = sub.add_parser("build-plugins", help="compile the C++ LAMMPS plugins")
    b.add_argument("--force", action="store_true")
    b.set_defaults(func=cmd_build_plugins)
    fa = sub.add_parser("fit-attrition", help="fit the Phelps-Tucker attrition model to a run's fragment lengths")
    fa.add_argument("run_dir", help="a run directory (its dump's fragment ids give the length histograms)")
    fa.add_argument("--bootstrap", type=int, default=30, metavar="N", help="parametric bootstrap fits for the errors")
    fa.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    fa.set_defaults(func=cmd_fit_attrition)
    rp = sub.add_parser("report", help="write one self-contained HTML page of a run or a sweep")
    rp.add_argument("target", help="a run directory, or a sweep directory holding run directories")
    rp.add_argument("--experiment", metavar="FILE", help="CSV of measured lengths: 'time [s], Ln [mm], Lw [mm]'")
    rp.add_argument("--out", metavar="FILE", help="the page (default TARGET/report.html)")
    rp.set_defaults(func=cmd_report)
    from .bench import describe

    bn = sub.add_parser("bench", help="run a benchmark of the engine (speed against error) and print its table",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="benchmarks (from a source checkout; results in benchmarks/results/):\n" + describe(),
                        epilog="arguments after -- go to the benchmark script (e.g. -- --help)")
    bn.add_argument("name", help="speed, error or tolerance")
    bn.add_argument("--out", metavar="FILE", help="also write the table to FILE")
    bn.set_defaults(func=cmd_bench)
    sw = sub.add_parser("sweep", help="run a parameter sweep (grid or list, replicates) and write its table")
    sw.add_argument("sweep_file", help="SWEEP.toml (README 'Sweeps')")
    sw.add_argument("--out", help="sweep directory (default runs/sweeps/<file stem>)")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key at every point (repeatable; not a swept key)")
    sw.add_argument("--executor", default="local", help="'local' (default: points side by side here) or 'slurm' (a job array)")
    sw.add_argument("--jobs", type=int, default=None,
                    help="points running at once (local; default: the cores over --ranks), array parallelism (slurm; "
                         "default 2)")
    sw.add_argument("--ranks", type=int, default=1, help="MPI ranks per point (runs mpirun -n RANKS fibrelammps run ...)")
    sw.add_argument("--mpi-launcher", help="MPI launcher for --ranks > 1 (default: the mpirun beside this Python)")
    sw.add_argument("--time", default="24 h", help="wall-time limit per point (slurm --time; local timeout)")
    sw.add_argument("--partition", help="slurm partition")
    sw.add_argument("--account", help="slurm account")
    sw.add_argument("--mem-gb", type=float, help="slurm memory per point (GB)")
    sw.add_argument("--dry-run", action="store_true", help="write the point commands (slurm: and the job script); run and submit nothing")
    sw.add_argument("--collect", action="store_true", help="run nothing; write the table of the complete points")
    sw.add_argument("--status", action="store_true",
                    help="run nothing; print where each run stands (complete, running, interrupted at t, pending) "
                         "with the wall time spent and left")
    sw.add_argument("--replicates", type=int, default=None, metavar="N",
                    help="run only the first N replicates (packing seeds) of every point; the rest stay pending")
    sw.add_argument("--points", default=None, metavar="LABEL,...",
                    help="run only the points of these labels (comma-separated); the rest stay pending")
    sw.set_defaults(func=cmd_sweep)
    cp = sub.add_parser("compare", help="error metrics of a run or a sweep against an experiment's Ln, Lw")
    cp.add_argument("target", help="a run directory or a sweep directory")
    cp.add_argument("--experiment", required=True, help="CSV with units in the header: time [s], Ln [mm], Lw [mm]")
    cp.add_argument("--plot", help="also write the curves with the experiment on top to this PNG (plot extra)")
    cp.set_defaults(func=cmd_compare)
    ca = sub.add_parser("calibrate", help="fit a sweep's swept parameters to an experiment")
    ca.add_argument("sweep_dir", help="a sweep directory (with sweep.csv)")
    ca.add_argument("--experiment", required=True, help="CSV with units in the header: time [s], Ln [mm], Lw [mm]")
    ca.add_argument("--bootstrap", type=int, default=500, help="bootstrap refits for the uncertainty (default 500)")
    ca.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    ca.add_argument("--experiment-noise", default="model",
                    help="'model' (default: the experiment scatters like one model run) or 'none'")
    ca.add_argument("--out", help="result JSON (default SWEEP_DIR/calibration-<experiment>.json)")
    ca.set_defaults(func=cmd_calibrate)
    fs = sub.add_parser("fit-strength", help="fit eq. 17 to break radii (maximum likelihood), Weibull plot")
    fs.add_argument("radii", help="CSV with a radius column with a unit (break_radius_um, radius_mm, 'radius [um]')")
    fs.add_argument("--column", help="the radius column (default: the first radius column, break radii first)")
    fs.add_argument("--r-min", help="R_min of eq. 17, e.g. '119 um' (with --r-max; default: fitted)")
    fs.add_argument("--r-max", help="R_max of eq. 17, e.g. '371 um'")
    fs.add_argument("--profile", help="a loop-test loop_profile.csv: fit the per-joint law through the loop's "
                    "weakest link (needs --r-min, --r-max)")
    fs.add_argument("--level", type=float, default=0.95, help="confidence level of the interval for m")
    fs.add_argument("--bootstrap", type=int, default=200, help="bootstrap refits when the endpoints are fitted")
    fs.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    fs.add_argument("--plot", help="Weibull plot PNG (default: RADII_weibull.png beside the CSV)")
    fs.set_defaults(func=cmd_fit_strength)
    return p


def _end_mpi() -> None:
    """Under mpirun, every rank waits for the others before it exits (see _lammps.mpi_finalize)."""
    from .rundir import mpi_rank_size

    if mpi_rank_size()[1] > 1:
        from ._lammps import mpi_finalize

        mpi_finalize()


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # what follows "--" goes to a benchmark script untouched (argparse's subcommands mishandle it)
    passthrough = []
    if "--" in argv:
        k = argv.index("--")
        argv, passthrough = argv[:k], argv[k + 1:]
    args = build_parser().parse_args(argv)
    if passthrough and args.command != "bench":
        build_parser().error("arguments after -- are for 'fibrelammps bench' only")
    args.passthrough = passthrough
    try:
        status = args.func(args)
        _end_mpi()
        return status
    except ConfigError as exc:
        print(f"fibrelammps: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:
        from .diagnosis import SimulationUnstable
        from .lock import RunLocked
        from .operations import RunInterrupted

        if isinstance(exc, SimulationUnstable):
            print(f"fibrelammps: run stopped: {exc}", file=sys.stderr)
            return EXIT_UNSTABLE
        if isinstance(exc, RunInterrupted):  # the ranks stopped together (their checkpoint is collective)
            print(f"fibrelammps: {exc}", file=sys.stderr)
            _end_mpi()
            return EXIT_SIGNAL_BASE + exc.signum
        if isinstance(exc, RunLocked):
            print(f"fibrelammps: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        raise


if __name__ == "__main__":
    sys.exit(main())
