"""Each lever of the implicit engine, timed side by side with an earlier commit's engine on the
same sheared paper cell, one run after the other on this machine.

    .venv/bin/python benchmarks/engine_levers.py --state sheared.data [--compare b9bd371] \
        [--dt 2.4e-4 4.8e-4] [--ranks 1 2] > benchmarks/results/engine_levers.md

The earlier engine is checked out from git into a temporary worktree and rendered from its own
sources (its templates and plugins); every variant reads the same state (a sheared.data from
benchmarks/engine_speed.py), runs 4 steps, then ``--steps`` timed.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the variants of this checkout: name -> (label, config overrides, extra keywords of the fix)
EULER = {"numerics.implicit_scheme": "euler"}
LEVERS = {
    "euler": ("Euler, contact iterations on", {**EULER, "numerics.contact_newton": "8"}, ""),
    "euler-linear": ("Euler, contact iterations off", {**EULER, "numerics.contact_newton": "0"}, ""),
    "euler-sgs": ("Euler, sgs preconditioner, contact iterations off", {**EULER, "numerics.contact_newton": "0"},
                  "precondition sgs"),
    "bdf2": ("BDF2 (the default), contact iterations on", {"numerics.implicit_scheme": "bdf2",
                                                           "numerics.contact_newton": "8"}, ""),
    "bdf2-linear": ("BDF2, contact iterations off", {"numerics.implicit_scheme": "bdf2",
                                                     "numerics.contact_newton": "0"}, ""),
    "bdf2-sgs": ("BDF2, sgs preconditioner, contact iterations on",
                 {"numerics.implicit_scheme": "bdf2", "numerics.contact_newton": "8"}, "precondition sgs"),
    "bdf2-rotfric": ("BDF2, rotational friction in the linear system (rotfric yes)",
                     {"numerics.implicit_scheme": "bdf2", "numerics.contact_newton": "8",
                      "hydro.rotational_friction_fix": "implicit"}, ""),
}
BDF2 = {"numerics.implicit_scheme": "bdf2", "numerics.contact_newton": "8"}
# levers outside the config: LAMMPS commands before the data file is read, and the plugins' build
# (name -> (label, commands, environment))
OUTSIDE = {
    "bdf2-ygrid": ("BDF2, ranks split along the gradient (processors 1 * 1)", "processors 1 * 1", {}),
    "bdf2-zgrid": ("BDF2, ranks split along the vorticity (processors 1 1 *)", "processors 1 1 *", {}),
    "bdf2-native": ("BDF2, plugins built with -march=native", "", {"FIBRELAMMPS_PLUGIN_FLAGS": "-march=native"}),
}
for _name, (_label, _pre, _env) in OUTSIDE.items():
    LEVERS[_name] = (_label, BDF2, "")

_RENDER = r'''
import re, sys
from pathlib import Path
root, work, dt, steps, over, fix_extra, state, pre = sys.argv[1], Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5], sys.argv[6], sys.argv[7], sys.argv[8]
sys.path.insert(0, root + "/benchmarks")
import engine_speed as es
overrides = dict(kv.split("=", 1) for kv in over.split(";") if kv)
text, _, _ = es.render({"numerics.integrator": "implicit", "run.timestep": dt + " s", **overrides}, work, "gen")
text = text.replace("read_data       topology.data", (pre + "\n" if pre else "") + "read_data       " + state)
text = re.sub(r"^dump.*$", "", text, flags=re.M)
if fix_extra:
    text = text.replace(" reneighbor shear", " " + fix_extra + " reneighbor shear")
# (this checkout's fix also reports its wall time by part, [14]-[18])
new = work.name.startswith("new")
cols = " f_drag[10]" + "".join(f" f_drag[{k}]" for k in range(14, 19)) if new else ""
text = re.sub(r"^run .*$", "thermo_style custom step f_drag[2]%s\nthermo %d\nrun 4\nrun %d" % (cols, steps, steps), text, count=1, flags=re.M)
(work / "in.m").write_text(text)
'''


def earlier_tree(commit: str, work: Path) -> Path:
    """A worktree of ``commit`` whose package finds its own templates and plugins."""
    tree = work / f"engine-{commit}"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), commit], check=True,
                   capture_output=True)
    # an editable install maps fibrelammps._templates/_plugins to this checkout: point them at the tree
    (tree / "fibrelammps" / "_templates").symlink_to(tree / "templates")
    (tree / "fibrelammps" / "_plugins").symlink_to(tree / "plugins")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, "-m", "fibrelammps.cli", "build-plugins"], env=env, check=True,
                   capture_output=True, cwd=tree)
    return tree


def state_from_checkpoint(run_dir: Path, work: Path) -> Path:
    """A data file of a run's last checkpoint (``run_dir/checkpoint``, its ``in.lammps`` beside
    it): the run's input up to its first run command, reading the restart file instead of the
    packing, then ``write_data``. So a benchmark can start where a study run stood (its plateau)."""
    lines, out = (run_dir / "in.lammps").read_text().splitlines(), []
    for line in lines:
        if line.startswith("fix             fprops"):
            continue  # defined after the restart file here (the template's order)
        if line.startswith("read_data"):
            out += [f"read_restart    {(run_dir / 'checkpoint' / 'lammps.restart').resolve()}",
                    "fix             fprops all property/atom d_rotc i_seg i_frag ghost yes"]
            continue
        if line.startswith("run "):
            out += ["run 0 post no", "write_data state.data nocoeff"]
            break
        out.append(line)
    work.mkdir(parents=True, exist_ok=True)
    (work / "in.state").write_text("\n".join(out) + "\n")
    subprocess.run([str(Path(sys.executable).with_name("lmp")), "-in", "in.state", "-log", "log.state", "-screen",
                    "none"], cwd=work, check=True)
    # (write_data names the per-bead section by the fix ID; the inputs read it as FibreProps)
    text = re.sub(r"^fprops\b.*$", "FibreProps", (work / "state.data").read_text(), count=1, flags=re.M)
    (work / "sheared.data").write_text(text)
    return work / "sheared.data"


FIX_PARTS = ["assembly", "right-hand side", "CG solve", "contact iterations", "of these: communication"]
LAMMPS_PARTS = ["Pair", "Bond", "Neigh", "Comm", "Output", "Modify", "Other"]


def time_variant(tree: Path, work: Path, dt: float, steps: int, ranks: int, over: dict, fix_extra: str,
                 state: Path, pre: str = "", extra_env: dict | None = None) -> tuple[float, float, float]:
    """ms per step, mean CG iterations and the largest displacement of a bead relative to the flow
    in one step of the timed ones (um; what the driver's adaptive step holds below
    numerics.step_displacement, 2D/3 = 12.7 um by default) of one variant."""
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", **(extra_env or {})}
    # (run from the variant's folder: `python -c` puts the working directory ahead of PYTHONPATH)
    subprocess.run([sys.executable, "-c", _RENDER, str(tree), str(work), f"{dt}", str(steps),
                    ";".join(f"{k}={v}" for k, v in over.items()), fix_extra, str(state), pre], env=env, check=True,
                   cwd=work)
    cmd = [str(Path(sys.executable).with_name("lmp")), "-in", "in.m", "-log", "log.m", "-screen", "none"]
    if ranks > 1:
        cmd = [str(Path(sys.executable).with_name("mpirun")), "-np", str(ranks)] + cmd
    subprocess.run(cmd, cwd=work, check=True, env=env)
    log = (work / "log.m").read_text()
    loop = float(re.findall(r"Loop time of ([0-9.]+) on", log)[-1])
    blocks = log.split("Loop time")
    last = blocks[-2].strip().split("\n")[-1].split()
    parts = {}
    if len(last) > 3:
        # the fix's parts over the timed steps: its cumulative timers less those after the warm-up
        warm = blocks[-3].strip().split("\n")[-1].split()
        for k, name in enumerate(FIX_PARTS):
            parts[name] = 1e3 * (float(last[3 + k]) - float(warm[3 + k])) / steps
    # LAMMPS' own breakdown of the timed run (its average over the ranks), ms per step
    for name in LAMMPS_PARTS:
        m = re.findall(rf"^{name}\s*\|\s*[0-9.e+-]+\s*\|\s*([0-9.e+-]+)\s*\|", blocks[-1], flags=re.M)
        if m:
            parts[name] = 1e3 * float(m[0]) / steps
    return 1e3 * loop / steps, float(last[1]), 1e3 * float(last[2]) if len(last) > 2 else float("nan"), parts


def main(argv=None):
    ap = argparse.ArgumentParser()
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--state", type=Path, help="sheared.data (benchmarks/engine_speed.py)")
    src.add_argument("--checkpoint", type=Path, help="a run directory with a checkpoint: start from its state")
    ap.add_argument("--compare", default="b9bd371", help="git commit of the earlier engine ('none': no comparison)")
    ap.add_argument("--levers", nargs="+", default=list(LEVERS), choices=list(LEVERS))
    ap.add_argument("--dt", type=float, nargs="+", default=[2.4e-4, 4.8e-4])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--breakdown", action="store_true",
                    help="also a table of where each variant of this checkout spends its step (LAMMPS' timers and "
                         "fix fibre/implicit's own)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run every variant this many times, interleaved (the table gives the fastest and the "
                         "spread: this machine's wall times vary by ~15 %% from run to run)")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-levers-"))
    state = args.state.resolve() if args.state else state_from_checkpoint(args.checkpoint, work / "state")
    old = earlier_tree(args.compare, work) if args.compare != "none" else None
    # the reference of the last column: the earlier engine, or the first lever at the first dt
    ref = f"engine of {args.compare}" if old else f"{LEVERS[args.levers[0]][0]} at {args.dt[0]:g} s"
    try:
        # every variant once per round, the rounds one after the other (a slow spell of the machine
        # then falls on every variant alike); each variant's fastest round is its figure
        variants = []
        for ranks in args.ranks:
            for dt in args.dt:
                if old:
                    variants.append((ranks, dt, None))
                variants += [(ranks, dt, name) for name in args.levers]
        times: dict = {v: [] for v in variants}
        for _ in range(args.repeat):
            for ranks, dt, name in variants:
                if name is None:
                    r = time_variant(old, work / f"old-{ranks}-{dt:g}", dt, args.steps, ranks, {}, "", state)
                else:
                    label, over, extra = LEVERS[name]
                    _, pre, env = OUTSIDE.get(name, ("", "", {}))
                    r = time_variant(ROOT, work / f"new-{ranks}-{dt:g}-{name}", dt, args.steps, ranks, over, extra,
                                     state, pre, env)
                times[(ranks, dt, name)].append(r)
        rows = []
        for ranks in args.ranks:
            ms0 = None
            for dt in args.dt:
                for name in ([None] if old else []) + list(args.levers):
                    rs = times[(ranks, dt, name)]
                    ms = min(r[0] for r in rs)
                    spread = max(r[0] for r in rs) - ms
                    it, disp = rs[0][1], rs[0][2]
                    label = f"engine of {args.compare}" if name is None else LEVERS[name][0]
                    if name is None or ms0 is None:
                        ms0, dt0 = ms, dt
                    # per simulated second when comparing within this checkout (dt varies)
                    up = ms0 / ms if old else (ms0 / dt0) / (ms / dt)
                    best = min(rs, key=lambda r: r[0])
                    rows.append((ranks, dt, label, ms, spread, it, disp, up, best[3]))
    finally:
        if old:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    print(f"# The implicit engine's levers{' against the engine of ' + args.compare if old else ''}, "
          "paper cell (25000 beads)\n")
    print(f"Same sheared state for every variant; 4 steps, then {args.steps} timed; one after the other"
          + (f", in {args.repeat} interleaved rounds: ms/step is a variant's fastest round, + its slowest's excess"
             if args.repeat > 1 else "") + ".\n")
    print("| ranks | dt (s) | engine | ms/step | h for 150 s | CG iterations/step | largest step (um) | speed-up vs "
          + ref + (" (per step)" if old else " (per simulated s)") + " |")
    print("|---|---|---|---|---|---|---|---|")
    for ranks, dt, label, ms, spread, it, disp, up, _ in rows:
        ms_txt = f"{ms:.1f} (+{spread:.1f})" if args.repeat > 1 else f"{ms:.1f}"
        print(f"| {ranks} | {dt:.3g} | {label} | {ms_txt} | {ms * 1e-3 * 150.0 / dt / 3600:.1f} | {it:.1f} | {disp:.2f} "
              f"| {up:.2f} |")
    if args.breakdown:
        names = LAMMPS_PARTS + FIX_PARTS
        print("\nWhere the step goes (ms per step, the fastest round; LAMMPS' timers averaged over the ranks, then "
              "fix fibre/implicit's parts of its Modify share, the mean over the ranks):\n")
        print("| ranks | dt (s) | engine | ms/step | " + " | ".join(names) + " |")
        print("|---|---|---|---|" + "---|" * len(names))
        for ranks, dt, label, ms, _, _, _, _, parts in rows:
            if parts.get("assembly") is None:
                continue
            print(f"| {ranks} | {dt:.3g} | {label} | {ms:.1f} | "
                  + " | ".join(f"{parts[n]:.1f}" if n in parts else "-" for n in names) + " |")
    source = f"--checkpoint {args.checkpoint}" if args.checkpoint else "--state sheared.data"
    print(f"\nCommand: python benchmarks/engine_levers.py {source} --compare {args.compare} "
          f"--levers {' '.join(args.levers)} --dt {' '.join(f'{d:g}' for d in args.dt)} "
          f"--ranks {' '.join(map(str, args.ranks))} --steps {args.steps} --repeat {args.repeat}"
          + (" --breakdown" if args.breakdown else ""))


if __name__ == "__main__":
    main()
