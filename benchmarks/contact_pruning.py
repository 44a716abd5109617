"""Contact-pair pruning (pair_style fibre/contact ``prune M``) in the paper's full shear cell.

    .venv/bin/python benchmarks/contact_pruning.py [--warmup 600] [--steps 300] \
        [--prune-um 0 2 5 10 20] > benchmarks/results/contact_pruning.md

Generates the cell once (configs/paper_cell.toml: 1000 fibres x 2.5 mm at 30 wt%, A = 500 mN),
renders the run's input and runs it stand-alone with the wheel's ``lmp`` (plugin rotational
friction and contacts, no Python callbacks), once per inner-list margin M, one after the
other: a warm-up past the packed start, then a timed stretch. Prints ms/step, the LAMMPS
timing shares, the pairs the style visits per bead, the inner-list builds, and whether the
final positions equal those of the unpruned run bit for bit (they must: pruning leaves out
only pairs that are provably beyond d_cut, and keeps the order of the force sums).
"""

from __future__ import annotations

import argparse
import hashlib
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

PROBE = """compute cpb all pair fibre/contact
thermo_style custom step time c_maxbond c_cpb[1] c_cpb[4] c_cpb[5]
thermo_modify norm no
thermo {every}
"""


def variant(text: str, prune_mm: float, warmup: int, steps: int) -> str:
    """The rendered input with ``prune M``, a warm-up run and a timed run, then a final dump."""
    text = re.sub(r"^(pair_style\s+fibre/contact .*)$", rf"\1 prune {prune_mm:.10g}", text, flags=re.M)
    tail = (PROBE.format(every=steps) + f"run {warmup}\nrun {steps}\n"
            "write_dump all custom final.dump id x y z modify sort id format float %.17g\n")
    return re.sub(r"^run .*$", tail.replace("\\", "\\\\"), text, count=1, flags=re.M)


def thermo_last(log: str) -> list[float]:
    """The last thermo row of the log (step time maxbond contacts listed builds)."""
    rows = re.findall(r"^\s*(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$", log, re.M)
    return [float(v) for v in rows[-1]]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--warmup", type=int, default=600)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--prune-um", type=float, nargs="+", default=[0.0, 2.0, 5.0, 10.0, 20.0])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper_cell.toml"))
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="fl-prune-"))
    cfg = resolve(file=args.config, overrides={"run.output_interval": "1e-3 s", "run.duration": "1e-3 s"})
    sim = Simulation(cfg, run_dir=work / "run", progress=False)
    sim.write_inputs(work)
    base = (work / "in.lammps").read_text()
    lmp = Path(sys.executable).with_name("lmp")
    mpirun = Path(sys.executable).with_name("mpirun")
    n = sim.topology.n_atoms
    rows = []
    for ranks in args.ranks:
        for m_um in args.prune_um:
            tag = f"{ranks}-{m_um:g}"
            (work / f"in.{tag}").write_text(variant(base, 1e-3 * m_um, args.warmup, args.steps))
            cmd = [str(lmp), "-in", f"in.{tag}", "-log", f"log.{tag}", "-screen", "none"]
            if ranks > 1:
                cmd = [str(mpirun), "-np", str(ranks)] + cmd
            t0 = time.perf_counter()
            subprocess.run(cmd, cwd=work, check=True)
            wall = time.perf_counter() - t0
            (work / "final.dump").rename(work / f"final.{tag}.dump")
            log = (work / f"log.{tag}").read_text()
            # the second "Loop time" is the timed run
            t = timing_of_last(log)
            th = thermo_last(log)
            digest = hashlib.sha256((work / f"final.{tag}.dump").read_bytes().split(b"ITEM: ATOMS", 1)[1]).hexdigest()
            rows.append(dict(ranks=ranks, m=m_um, t=t, contacts=th[3], listed=th[4], builds=th[5], digest=digest,
                             wall=wall))
    dt = sim.model.dt
    print(f"# Contact-pair pruning in the paper cell ({n} beads, A = {cfg.values['contact.A']}, dt {dt:.3g} s)\n")
    print(f"Warm-up {args.warmup} steps from the packed start, then {args.steps} timed steps; "
          "one variant after the other on this machine (2 cores).\n")
    print("| ranks | M (um) | ms/step | speed-up | Pair % | Neigh % | Modify % | pairs visited per bead | contacts per bead "
          "| inner builds (all steps) | same final positions |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    ref = {r["ranks"]: r for r in rows if r["m"] == 0.0}
    for r in rows:
        b = ref.get(r["ranks"], rows[0])
        ms = 1e3 * r["t"]["loop"] / args.steps
        same = "yes" if r["digest"] == b["digest"] else "NO"
        print(f"| {r['ranks']} | {r['m']:g} | {ms:.1f} | {b['t']['loop'] / r['t']['loop']:.2f} | {r['t']['Pair']:.0f} | "
              f"{r['t']['Neigh']:.0f} | {r['t']['Modify']:.0f} | {r['listed'] / n:.1f} | {r['contacts'] / n:.2f} | "
              f"{r['builds']:.0f} | {same} |")
    print(f"\nCommand: python benchmarks/contact_pruning.py --warmup {args.warmup} --steps {args.steps} "
          f"--prune-um {' '.join(f'{m:g}' for m in args.prune_um)} --ranks {' '.join(map(str, args.ranks))}")


def timing_of_last(log: str) -> dict:
    """LAMMPS timing shares of the last run in a log."""
    last = log[log.rindex("Loop time of"):]
    return timing_text(last)


if __name__ == "__main__":
    main()
