"""The A scale in the dense sheared cell: closest centre lines, close pairs, bond strain, time
step and cost for the paper's A = 250, 500, 750 and 1665 read as uN and as mN.

    python benchmarks/contact_scale.py [--fibres 104 --length "0.8 mm" --duration "0.1 s"]

Default cell: 104 fibres of 0.8 mm at 30 wt% (0.96 x 0.43 x 0.43 mm: Lx = 1.2 L and a
cross-section of 0.54 L, the proportions of the paper's 1000-fibre cell), G = 16.65 1/s, no
ramp, breakage off, auto numerics. Writes benchmarks/results/contact_scale.md.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import pandas as pd

from fibrelammps.config import resolve
from fibrelammps.engine import Simulation

PAPER_A = (250, 500, 750, 1665)


def run_point(a: str, args, out: Path) -> dict:
    """Run one A (or reuse a complete run directory with --reuse) and read its results back."""
    sets = {"fibres.count": args.fibres, "fibres.length": args.length, "run.duration": args.duration,
            "run.output_interval": args.output, "contact.A": a, "breakage.model": "none"}
    cfg = resolve("couette", overrides=sets)
    path = out / a.replace(" ", "")
    sim = Simulation(cfg, run_dir=path, progress=False)
    if not (args.reuse and (path / "summary.json").exists()):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                sim.run()
            except Exception:  # an unstable run is a result here: its summary says so
                path = path.with_name(path.name + ".unstable")
    summary = json.loads((path / "summary.json").read_text())
    c = pd.read_csv(path / "contacts.csv")
    later = c[c.time_s > 0]  # after the packed start (pairs at d ~ D there)
    return {"A": a, "min_between_D": c.min_between_D.min(), "min_between_after_start_D": later.min_between_D.min(),
            "min_image_D": c.min_image_D.min(),
            "max_pairs_below_0.9D": int(c["n_pairs_below_0.9D"].max()), "max_pairs_below_0.5D": int(c["n_pairs_below_0.5D"].max()),
            "max_pair_force_mN": c.max_pair_force_uN.max() / 1e3,
            "max_pair_force_after_start_mN": later.max_pair_force_uN.max() / 1e3,
            "max_bond_strain_pct": 100 * summary["max_bond_strain"], "dt_s": summary["dt_s"],
            "dt_limiting": summary["timestep_limiting"],
            "measured_contact_limit_after_start_s": later.contact_dt_limit_s.min(),
            "wall_s_per_simulated_s": summary["wall_time_s"] / summary["simulated_time_s"],
            "status": summary["status"], "box_mm": [round(v, 3) for v in summary["scene_info"]["box_mm"]]}


def fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return "" if v is None else str(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fibres", type=int, default=104)
    ap.add_argument("--length", default="0.8 mm")
    ap.add_argument("--duration", default="0.1 s")
    ap.add_argument("--output", default="0.01 s")
    ap.add_argument("--units", nargs="+", default=["uN", "mN"])
    ap.add_argument("--values", nargs="+", type=float, default=list(PAPER_A), help="the paper's A numbers to run")
    ap.add_argument("--out", default="/tmp/fibrelammps-contact-scale")
    ap.add_argument("--reuse", action="store_true", help="read complete run directories instead of rerunning")
    ap.add_argument("--table", default=str(Path(__file__).parent / "results" / "contact_scale.md"))
    args = ap.parse_args()
    rows = []
    for unit in args.units:
        for a in args.values:
            rows.append(run_point(f"{a:g} {unit}", args, Path(args.out)))
            print(rows[-1], flush=True)
    cols = list(rows[0])
    lines = [f"# A scale in the dense sheared cell ({args.fibres} fibres of {args.length}, 30 wt%, "
             f"box {rows[0]['box_mm']} mm, {args.duration} of shear at 16.65 1/s)", "",
             "Command: `python benchmarks/contact_scale.py " + " ".join(
                 f"--{k} '{getattr(args, k)}'" for k in ("fibres", "length", "duration", "output")) +
             " --values " + " ".join(f"{v:g}" for v in args.values) + " --units " + " ".join(args.units) + "`", "",
             "| " + " | ".join(c for c in cols if c != "box_mm") + " |",
             "|" + "---|" * (len(cols) - 1)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[c]) for c in cols if c != "box_mm") + " |")
    Path(args.table).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
