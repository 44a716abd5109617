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

# the variants of this checkout: (label, config overrides, extra keywords of the fix)
LEVERS = [
    ("contact iterations on (the default)", {"numerics.contact_newton": "8"}, ""),
    ("contact iterations off", {"numerics.contact_newton": "0"}, ""),
    ("sgs preconditioner, contact iterations off", {"numerics.contact_newton": "0"}, "precondition sgs"),
]

_RENDER = r'''
import re, sys
from pathlib import Path
root, work, dt, steps, over, fix_extra, state = sys.argv[1], Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5], sys.argv[6], sys.argv[7]
sys.path.insert(0, root + "/benchmarks")
import engine_speed as es
overrides = dict(kv.split("=", 1) for kv in over.split(";") if kv)
text, _, _ = es.render({"numerics.integrator": "implicit", "run.timestep": dt + " s", **overrides}, work, "gen")
text = text.replace("read_data       topology.data", "read_data       " + state)
text = re.sub(r"^dump.*$", "", text, flags=re.M)
if fix_extra:
    text = text.replace(" reneighbor shear", " " + fix_extra + " reneighbor shear")
text = re.sub(r"^run .*$", "thermo_style custom step f_drag[2]\nthermo %d\nrun 4\nrun %d" % (steps, steps), text, count=1, flags=re.M)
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


def time_variant(tree: Path, work: Path, dt: float, steps: int, ranks: int, over: dict, fix_extra: str,
                 state: Path) -> tuple[float, float]:
    """ms per step and mean CG iterations of one variant."""
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    # (run from the variant's folder: `python -c` puts the working directory ahead of PYTHONPATH)
    subprocess.run([sys.executable, "-c", _RENDER, str(tree), str(work), f"{dt}", str(steps),
                    ";".join(f"{k}={v}" for k, v in over.items()), fix_extra, str(state)], env=env, check=True,
                   cwd=work)
    cmd = [str(Path(sys.executable).with_name("lmp")), "-in", "in.m", "-log", "log.m", "-screen", "none"]
    if ranks > 1:
        cmd = [str(Path(sys.executable).with_name("mpirun")), "-np", str(ranks)] + cmd
    subprocess.run(cmd, cwd=work, check=True, env=env)
    log = (work / "log.m").read_text()
    loop = float(re.findall(r"Loop time of ([0-9.]+) on", log)[-1])
    it = float(log.split("Loop time")[-2].strip().split("\n")[-1].split()[1])
    return 1e3 * loop / steps, it


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--state", type=Path, required=True, help="sheared.data (benchmarks/engine_speed.py)")
    ap.add_argument("--compare", default="b9bd371", help="git commit of the earlier engine")
    ap.add_argument("--dt", type=float, nargs="+", default=[2.4e-4, 4.8e-4])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-levers-"))
    state = args.state.resolve()
    old = earlier_tree(args.compare, work)
    try:
        rows = []
        for ranks in args.ranks:
            for dt in args.dt:
                ms0, it0 = time_variant(old, work / f"old-{ranks}-{dt:g}", dt, args.steps, ranks, {}, "", state)
                rows.append((ranks, dt, f"engine of {args.compare}", ms0, it0, 1.0))
                for k, (label, over, extra) in enumerate(LEVERS):
                    ms, it = time_variant(ROOT, work / f"new-{ranks}-{dt:g}-{k}", dt, args.steps, ranks, over, extra,
                                          state)
                    rows.append((ranks, dt, label, ms, it, ms0 / ms))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    print(f"# The implicit engine's levers against the engine of {args.compare}, paper cell (25000 beads)\n")
    print(f"Same sheared state for every variant; 4 steps, then {args.steps} timed; one after the other.\n")
    print("| ranks | dt (s) | engine | ms/step | h for 150 s | CG iterations/step | speed-up vs " + args.compare + " |")
    print("|---|---|---|---|---|---|---|")
    for ranks, dt, label, ms, it, up in rows:
        print(f"| {ranks} | {dt:.3g} | {label} | {ms:.1f} | {ms * 1e-3 * 150.0 / dt / 3600:.1f} | {it:.1f} | {up:.2f} |")
    print(f"\nCommand: python benchmarks/engine_levers.py --state sheared.data --compare {args.compare} "
          f"--dt {' '.join(f'{d:g}' for d in args.dt)} --ranks {' '.join(map(str, args.ranks))} --steps {args.steps}")


if __name__ == "__main__":
    main()
