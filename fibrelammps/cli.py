"""Command line: ``fibrelammps run|config|scenes|build-plugins``."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from .config import SCHEMA, ConfigError, parse_set, resolve

EXIT_BAD_INPUT = 2
EXIT_UNSTABLE = 3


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


def cmd_run(args) -> int:
    from .engine import Simulation
    from .rundir import default_run_dir, is_complete

    cfg = _resolve(args.target, args.set)
    out = Path(args.out) if args.out else default_run_dir(cfg)
    if is_complete(out) and not args.force:
        print(f"{out}: a complete run with these parameters exists (use --force to run again)")
        return 0
    sim = Simulation(cfg, run_dir=out, progress=not args.quiet)
    m = sim.model
    if sim.rundir.rank == 0:
        note = getattr(sim.scene, "scale_note", lambda cfg: "")(cfg)
        if note:
            print(note, flush=True)
        print(
        f"scene {cfg.values['scene']}: {sim.topology.n_atoms} segments in "
        f"{int(sim.topology.molecule.max())} fibres; dt = {m.dt:.3g} s "
        f"({m.timestep.limiting}-limited), {m.n_steps} steps -> {out}",
        flush=True,
        )
    path = sim.run()
    if sim.rundir.rank != 0:
        return 0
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
    return 0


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
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"fibrelammps: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:
        from .engine import SimulationUnstable

        if isinstance(exc, SimulationUnstable):
            print(f"fibrelammps: run stopped: {exc}", file=sys.stderr)
            return EXIT_UNSTABLE
        raise


if __name__ == "__main__":
    sys.exit(main())
