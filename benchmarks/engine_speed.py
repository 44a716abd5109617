"""Speed of the paper's full shear cell for each integrator and time step, side by side with the
engine of an earlier commit (default d421125, before issue 9).

    .venv/bin/python benchmarks/engine_speed.py [--warmup-ms 2] [--timed-ms 1] [--ranks 1 2] \
        > benchmarks/results/engine_speed.md

Generates the cell once (configs/paper_cell.toml: 1000 fibres x 2.5 mm at 30 wt%, A = 500 mN),
renders the run's input for every variant and runs it stand-alone with the wheel's ``lmp``
(plugin rotational friction and contacts, no Python callbacks), one after the other on this
machine. The packed start is violent (fast relaxation, a pair list rebuilt at every step), so
the cell is first sheared once to ``--state-s`` of simulated time (implicit step, 1.2e-4 s) and
its state written; every variant starts from that state, runs a short warm-up, then a timed
stretch. The baseline uses the contact plugin compiled from the earlier commit's source
and LAMMPS' own neighbour list and check, as that engine ran. Prints ms/step, the LAMMPS
timing shares, CG iterations, list builds, and the wall time that 150 s of the cell would take.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from paper_cell_speed import timing_text  # noqa: E402

from fibrelammps.config import resolve  # noqa: E402
from fibrelammps.engine import Simulation  # noqa: E402
from fibrelammps.plugins import _compiler, lammps_include_dirs  # noqa: E402

PAPER_SECONDS = 150.0


def baseline_plugin(ref: str, work: Path) -> Path:
    """Compile the contact plugin as it was at commit ``ref``."""
    src = work / "base_src" / "pair_fibre_contact"
    (work / "base_src" / "common").mkdir(parents=True, exist_ok=True)
    src.mkdir(parents=True, exist_ok=True)
    for rel in ("pair_fibre_contact/pair_fibre_contact.cpp", "common/fibre_plugin.h"):
        text = subprocess.run(["git", "show", f"{ref}:plugins/{rel}"], cwd=ROOT, check=True, capture_output=True,
                              text=True).stdout
        (work / "base_src" / rel).write_text(text)
    out = work / "pair_fibre_contact_base.so"
    cmd = [_compiler(), "-std=c++17", "-O3", "-fPIC", "-shared", "-DNDEBUG"]
    for d in lammps_include_dirs():
        cmd += ["-I", str(d)]
    subprocess.run(cmd + [str(src / "pair_fibre_contact.cpp"), "-o", str(out)], check=True)
    return out


_TOPOLOGY = {}


def render(overrides: dict, work: Path, name: str) -> tuple[str, float, Simulation]:
    """The rendered input of one variant (the cell is packed once and shared)."""
    # no settling at rest before t = 0 (the variants start from a given state; the inputs are
    # edited at their first run command)
    cfg = resolve(file=str(ROOT / "configs" / "paper_cell.toml"),
                  overrides={"run.output_interval": "1e-2 s", "run.duration": "1e-2 s",
                             "numerics.settle_time": "0 s", **overrides})
    sim = Simulation(cfg, run_dir=work / name, progress=False, topology=_TOPOLOGY.get("cell"))
    _TOPOLOGY.setdefault("cell", sim.topology)
    text = sim.render_input()
    sim.write_inputs(work)  # the data file (the same cell for every variant)
    return text, sim.model.dt, sim


def sheared_state(work: Path, seconds: float) -> Path:
    """The cell after ``seconds`` of shear (implicit step 1.2e-4 s), as a data file."""
    text, dt, _ = render({"numerics.integrator": "implicit", "run.timestep": "1.2e-4 s"}, work, "gen-state")
    steps = max(1, int(round(seconds / dt)))
    text = re.sub(r"^dump.*$", "", text, flags=re.M)
    text = re.sub(r"^run .*$", f"thermo {max(1, steps // 10)}\nrun {steps}\nwrite_data state.data nocoeff", text,
                  count=1, flags=re.M)
    (work / "in.state").write_text(text)
    subprocess.run([str(Path(sys.executable).with_name("lmp")), "-in", "in.state", "-log", "log.state", "-screen", "none"],
                   cwd=work, check=True)
    # write_data names the per-bead properties' section by the fix ID; read_data here takes it
    # under the name the input gives
    text = (work / "state.data").read_text()
    out = work / "sheared.data"
    out.write_text(re.sub(r"^fprops\b.*$", "FibreProps", text, count=1, flags=re.M))
    return out


def with_runs(text: str, warm: int, timed: int, implicit: bool, own_list: bool = True) -> str:
    probe = ["compute cpb all pair fibre/contact",
             "thermo_style custom step time c_maxbond c_cpb[1]" + (" c_cpb[5]" if own_list else "")
             + (" f_drag[2] f_drag[5]" if implicit else ""),
             "thermo_modify norm no", f"thermo {timed}", f"run {warm}", f"run {timed}"]
    return re.sub(r"^run .*$", "\n".join(probe).replace("\\", "\\\\"), text, count=1, flags=re.M)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--state-s", type=float, default=0.1, help="simulated s of shear before the variants start")
    ap.add_argument("--state", type=Path, help="reuse the sheared state (sheared.data) of an earlier run")
    ap.add_argument("--warmup-ms", type=float, default=0.5, help="simulated ms of each variant before timing")
    ap.add_argument("--timed-ms", type=float, default=1.0, help="simulated ms timed (at least 20 steps)")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1])
    ap.add_argument("--baseline", default="d421125", help="git commit of the engine to compare with")
    ap.add_argument("--implicit-dt", nargs="+", default=["3e-5 s", "6e-5 s", "1.2e-4 s", "2.4e-4 s"])
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-speed-"))
    variants = [("baseline " + args.baseline, {"numerics.integrator": "explicit"}, "base"),
                ("explicit", {"numerics.integrator": "explicit"}, "explicit")]
    variants += [(f"implicit {dt}", {"numerics.integrator": "implicit", "run.timestep": dt}, "implicit")
                 for dt in args.implicit_dt]
    base_so = baseline_plugin(args.baseline, work)
    if args.state is not None:
        state = work / "sheared.data"
        state.write_bytes(args.state.read_bytes())
    else:
        state = sheared_state(work, args.state_s) if args.state_s > 0 else None
    lmp = Path(sys.executable).with_name("lmp")
    mpirun = Path(sys.executable).with_name("mpirun")
    rows = []
    n_atoms = None
    for ranks in args.ranks:
        for label, over, kind in variants:
            text, dt, sim = render(over, work, f"gen-{kind}")
            n_atoms = sim.topology.n_atoms
            if kind == "base":
                # the earlier engine: its plugin (no 'prune'), LAMMPS' own neighbour list and check
                text = re.sub(r"plugin load \S*pair_fibre_contact\.so", f"plugin load {base_so}", text)
                text = re.sub(r" prune \S+", "", text)
            if state is not None:
                text = text.replace("read_data       topology.data", f"read_data       {state.name}")
            warm = max(1, int(round(1e-3 * args.warmup_ms / dt)))
            timed = max(20, int(round(1e-3 * args.timed_ms / dt)))
            tag = f"{ranks}-{len(rows)}"
            (work / f"in.{tag}").write_text(with_runs(text, warm, timed, kind == "implicit", kind != "base"))
            cmd = [str(lmp), "-in", f"in.{tag}", "-log", f"log.{tag}", "-screen", "none"]
            if ranks > 1:
                cmd = [str(mpirun), "-np", str(ranks)] + cmd
            t0 = time.perf_counter()
            subprocess.run(cmd, cwd=work, check=True)
            log = (work / f"log.{tag}").read_text()
            last = log[log.rindex("Loop time of"):]
            t = timing_text(last)
            head = log[log.rindex("Step "):log.rindex("Loop time of")].split("\n")
            cols = head[0].split()
            vals = [float(v) for v in head[-2].split()]
            row = dict(zip(cols, vals))
            builds = int(re.search(r"Neighbor list builds = (\d+)", last).group(1))
            row["pair_builds"] = (row["c_cpb[5]"] - float(head[1].split()[cols.index("c_cpb[5]")])
                                  if "c_cpb[5]" in row else builds)    # the baseline builds with LAMMPS' list
            rows.append(dict(ranks=ranks, label=label, dt=dt, steps=timed, t=t, row=row, builds=builds,
                             wall=time.perf_counter() - t0))
    print(f"# Engine speed in the paper cell ({n_atoms} beads, 1000 fibres x 2.5 mm, 30 wt%, A = 500 mN)\n")
    start = (f"the cell sheared for {args.state_s:g} s (implicit, 1.2e-4 s) from the packed start"
             if state is not None else "the packed start")
    print(f"Each variant starts from {start}: warm-up {args.warmup_ms:g} ms of simulated time, then "
          f"{args.timed_ms:g} ms (at least 20 steps) timed; one variant after the other on this machine (2 cores).\n")
    print("| ranks | engine | dt (s) | ms/step | wall s per simulated s | h for 150 s | speed-up vs baseline | "
          "Pair % | Neigh % | Modify % | CG iterations/step | re-neighbourings per 100 steps | "
          "contact-list builds per 100 steps | max bond (mm) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ms = 1e3 * r["t"]["loop"] / r["steps"]
        per_s = ms * 1e-3 / r["dt"]
        base = next(b for b in rows if b["ranks"] == 1 and b["label"].startswith("baseline"))
        base_per_s = 1e3 * base["t"]["loop"] / base["steps"] * 1e-3 / base["dt"]
        it = r["row"].get("f_drag[2]")
        print(f"| {r['ranks']} | {r['label']} | {r['dt']:.3g} | {ms:.1f} | {per_s:.0f} | {per_s * PAPER_SECONDS / 3600:.1f} | "
              f"{base_per_s / per_s:.1f} | {r['t']['Pair']:.0f} | {r['t']['Neigh']:.0f} | {r['t']['Modify']:.0f} | "
              f"{'' if it is None else f'{it:.0f}'} | {100 * r['builds'] / r['steps']:.0f} | "
              f"{100 * r['row']['pair_builds'] / r['steps']:.0f} | {r['row']['c_maxbond']:.4f} |")
    print("\n'CG iterations/step' is the running mean over warm-up and timed steps. Command: python "
          f"benchmarks/engine_speed.py --state-s {args.state_s:g} --warmup-ms {args.warmup_ms:g} --timed-ms {args.timed_ms:g} "
          f"--ranks {' '.join(map(str, args.ranks))} --baseline {args.baseline}")


if __name__ == "__main__":
    main()
