"""The implicit step's time-step ladder on the paper's own cell, from a fresh packing, with
breakage: which steps run, and how their breaks and lengths compare with the small step's.

    .venv/bin/fibrelammps sweep studies/sweeps/implicit_timestep.toml --ranks 2 \
        --out runs/paper/implicit_timestep
    .venv/bin/python benchmarks/paper_cell_timestep.py runs/paper/implicit_timestep \
        > runs/paper/implicit_timestep/timestep.md

Reads every run of the sweep, complete or stopped (``*.unstable``): its step, seed, how far it
got and why it stopped, the cumulative break count at fixed times, Ln and Lw at its last
record, its wall time and CG iterations.
"""

from __future__ import annotations

import argparse
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from fibrelammps.physics.breakage import bead_angles, joint_beads

TIMES_MS = [0.5, 1.0, 5.0, 14.0, 50.0, 100.0, 300.0, 490.0]


def run_row(d: Path) -> dict:
    cfg = tomllib.loads((d / "config.toml").read_text())
    br = pd.read_csv(d / "breaks.csv")
    ln = pd.read_csv(d / "lengths.csv")
    if not d.name.endswith(".partial"):
        s = json.loads((d / "summary.json").read_text())
    else:  # still running, or left unfinished (a summary there is an earlier session's): what its outputs reached
        s = {"status": "not finalised", "simulated_time_s": float(ln.time_s.iloc[-1]), "wall_time_s": float("nan"),
             "implicit_solver": {"mean_iterations": float("nan")}, "messages": []}
    t_end = float(s["simulated_time_s"])
    row = {"dt_s": float(cfg["run"]["timestep"].split()[0]), "seed": cfg["run"]["seed"],
           # runs made before numerics.break_substeps existed had none
           "break_substeps": cfg["numerics"].get("break_substeps", "none"),
           "step_displacement": cfg["numerics"].get("step_displacement", "none"), "status": s["status"],
           "reached_s": t_end}
    for t in TIMES_MS:
        # a stopped run has no count beyond where it stopped
        row[f"breaks_by_{t:g}ms"] = int((br.time_s <= t * 1e-3 + 1e-12).sum()) if t * 1e-3 <= t_end + 1e-12 else None
    q = br.radius_um.quantile([0.25, 0.5, 0.75]) if len(br) else pd.Series([np.nan] * 3)
    row.update(break_radius_um_q25=round(float(q.iloc[0]), 1), break_radius_um_median=round(float(q.iloc[1]), 1),
               break_radius_um_q75=round(float(q.iloc[2]), 1))
    last = ln.iloc[-1]
    row.update(Ln_mm_last=float(last.Ln_mm), Lw_mm_last=float(last.Lw_mm), last_record_s=float(last.time_s),
               wall_s=round(float(s["wall_time_s"]), 1),
               wall_per_simulated_s=round(float(s["wall_time_s"]) / t_end, 1) if t_end > 0 else None,
               cg_iterations_per_step=round(s["implicit_solver"]["mean_iterations"], 1),
               lammps_s_per_simulated_s_after_300ms=late_rate(d / "log.lammps", 0.3),
               substeps_per_step=(round(s["substeps_run"] / s["substepped_steps"], 2)
                                  if s.get("substepped_steps") else None),
               substepped_fraction=(round(s["substepped_steps"] / s["steps"], 3) if "substepped_steps" in s else None),
               largest_step_um=round(s["implicit_solver"].get("largest_step_displacement_um", float("nan")), 1))
    if s["status"] not in ("complete", "not finalised"):
        # the run's own last word, in the sweep's log of that point
        log = d.parent / "logs" / f"{d.name.removesuffix('.unstable')}.log"
        said = [l for l in log.read_text().splitlines() if "run stopped" in l] if log.exists() else []
        row["stopped_because"] = said[-1].removeprefix("fibrelammps: ")[:230] if said else s["status"]
    return row


def late_rate(log: Path, t0: float) -> float | None:
    """LAMMPS' own loop time per simulated second over the runs that end after t0 (s): the
    cost once the early breaking is over, without the set-up, packing and our layer."""
    text = log.read_text() if log.exists() else ""
    spent, t_first, t_last = 0.0, None, None
    for block, loop in re.findall(r"\n\s*Step\s+Time\s+c_maxbond\s*\n(.*?)\nLoop time of ([0-9.eE+-]+)", text, re.S):
        rows = [l.split() for l in block.splitlines() if len(l.split()) == 3 and l.split()[0].isdigit()]
        if not rows:
            continue
        a, b = float(rows[0][1]), float(rows[-1][1])
        if a >= t0 - 1e-12:
            spent += float(loop)
            t_first = a if t_first is None else t_first
            t_last = b
    if t_first is None or t_last <= t_first:
        return None
    return round(spent / (t_last - t_first), 1)


def errors(df: pd.DataFrame) -> pd.DataFrame:
    """Each run's break count against the 6e-5 s run of its seed, at the fixed times, %."""
    ref = df[df.dt_s == df.dt_s.min()].set_index("seed")
    cols = [c for c in df.columns if c.startswith("breaks_by_")]
    rows = []
    for _, r in df[df.dt_s > df.dt_s.min()].iterrows():
        if r.seed not in ref.index:
            continue
        out = {"dt_s": r.dt_s, "seed": r.seed, "break_substeps": r.break_substeps,
               "step_displacement": r.step_displacement}
        for c in cols:
            a, b = r[c], ref.loc[r.seed, c]
            out[c.replace("breaks_by_", "dbreaks_%_by_")] = (round(100.0 * (a - b) / b, 1)
                                                             if pd.notna(a) and pd.notna(b) and b > 0 else None)
        rows.append(out)
    return pd.DataFrame(rows)


def packing_joints(d: Path, radii_um=(200.0, 250.0, 300.0)) -> dict:
    """Joint angles of a run's packed start (its topology.data, written before any step): the
    percentiles, and for each critical radius the joints and fibres that start beyond l/R_c."""
    cfg = tomllib.loads((d / "config.toml").read_text())
    lines = (d / "topology.data").read_text().splitlines()
    box = {}
    for ln in lines[:40]:
        for ax in "xyz":
            if ln.endswith(f"{ax}lo {ax}hi"):
                lo, hi = map(float, ln.split()[:2])
                box[ax] = hi - lo
    start = next(k for k, ln in enumerate(lines) if ln.startswith("Atoms")) + 2
    rows = []
    for ln in lines[start:]:
        if not ln.strip():
            break
        rows.append([float(v) for v in ln.split()])
    a = np.array(rows)
    a = a[np.argsort(a[:, 0])]
    # the packed start is whole: bonds join consecutive beads of each fibre (molecule); the
    # project's own joint angle (minimum image: the packed box is not tilted yet)
    mol = a[:, 1]
    k = np.nonzero(mol[:-1] == mol[1:])[0]
    bonds = np.column_stack([k, k + 1])
    alpha = bead_angles(a[:, 3:6], bonds, (box["x"], box["y"], box["z"], 0.0, 0.0, 0.0))
    joints = joint_beads(len(a), bonds)
    allang = alpha[joints]
    angles = [alpha[joints[mol[joints] == m]] for m in np.unique(mol)]
    value, unit = cfg["fibres"]["segment_length"].split()
    l_seg = float(value) * {"um": 1.0, "mm": 1e3}[unit]  # um
    out = {"seed": cfg["run"]["seed"], "joints": int(len(allang))}
    for p in (50, 90, 99):
        out[f"angle_p{p}_rad"] = round(float(np.percentile(allang, p)), 3)
    out["angle_max_rad"] = round(float(allang.max()), 4)
    for rc in radii_um:
        lim = l_seg / rc
        out[f"joints_beyond_l/R_c_{rc:g}um_%"] = round(100.0 * float(np.mean(allang > lim)), 1)
        out[f"fibres_with_one_{rc:g}um"] = int(sum(bool(np.any(g > lim)) for g in angles))
    return out


def md_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        out.append("| " + " | ".join("" if (v is None or (isinstance(v, float) and np.isnan(v))) else f"{v:g}"
                                     if isinstance(v, float) else str(v) for v in (r[c] for c in cols)) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description="table of the implicit_timestep sweep's runs")
    ap.add_argument("sweep_dir", type=Path, nargs="+", help="the sweeps' --out directories (the reference's first)")
    roots = ap.parse_args(argv).sweep_dir
    done, rest = [], []
    for root in roots:
        here = [d for d in sorted(root.glob("couette-*")) if (d / "summary.json").exists()]
        names = {d.name.removesuffix(".unstable") for d in here}
        # runs not finalised (their .partial folder), unless the same run is there finished
        rest += [d for d in sorted(root.glob(".couette-*.partial"))
                 if d.name[1:].removesuffix(".partial") not in names and (d / "lengths.csv").exists()]
        done += here
    rows = [run_row(d) for d in done + rest]
    df = pd.DataFrame(rows).sort_values(["seed", "dt_s", "break_substeps", "step_displacement"],
                                        key=lambda c: c.astype(str)).reset_index(drop=True)
    print("# The implicit step on the paper's cell from a fresh packing (1000 x 2.5 mm, R_c = 200 um, A = 500 mN)\n")
    print("Cumulative breaks at fixed times (blank: the run had stopped before; each break adds a fibre, so "
          "Ln(t) = 2500 mm / (1000 + breaks)), Ln and Lw at the last length record (every 0.05 s), wall time "
          "(packing and settling included) on 2 MPI ranks of this 2-core machine, runs one after the other.\n")
    print(md_table(df[[c for c in df.columns if c != "stopped_because"]]))
    if "stopped_because" in df:
        print("\nStopped runs:\n")
        for _, r in df[~df.status.isin(["complete", "not finalised"])].iterrows():
            print(f"- dt {r.dt_s:g} s, seed {r.seed}: {r.stopped_because}")
    err = errors(df)
    if len(err):
        print("\n## Break counts against the smallest step's run of the same seed (%)\n")
        print(md_table(err))
    # one packed start per seed (every step of a seed starts from the same packing)
    firsts = {}
    for d in done + rest:
        seed = tomllib.loads((d / "config.toml").read_text())["run"]["seed"]
        if seed not in firsts and (d / "topology.data").exists():
            firsts[seed] = d
    print("\n## The packed start: joint angles, and the joints already beyond l/R_c\n")
    print(md_table(pd.DataFrame([packing_joints(firsts[k]) for k in sorted(firsts)])))
    print(f"\nCommand: python benchmarks/paper_cell_timestep.py {' '.join(str(r) for r in roots)}")


if __name__ == "__main__":
    main()
