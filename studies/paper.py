"""Reproduce the seed paper's studies (Chang et al. 2020, Figs. 6, 7/8, 10/11, 14, 15) on the
paper's own shear cell (1000 fibres of 2.5 mm; A read in mN, README "The A scale").

    python studies/paper.py run [STUDY ...] [--jobs 2]   # simulate (skips complete points)
    python studies/paper.py report                       # tables and plots in runs/paper/

Each study point is one ``fibrelammps run`` of ``studies/paper_scaled.toml`` with a few keys
overridden; its run directory is ``runs/paper/work/<point>``. ``report`` reads only the run
directories' ``lengths.csv``, ``breaks.csv`` and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "studies" / "paper_scaled.toml"
OUT = ROOT / "runs" / "paper"
WORK = OUT / "work"

RAMP = {"flow.ramp_time": "1 s", "flow.ramp_steps": "10"}


def _grid() -> dict:
    pts = {}
    for rc in (200, 250, 300):
        for a in (250, 500, 750):
            pts[f"rc{rc}_A{a}"] = {"breakage.critical_radius": f"{rc} um", "contact.A": f"{a} mN"}
    return pts


# study -> {point label: config overrides}; the paper does not give R_c for Fig. 6: 200 um
# (the loop test's mean, 204.6 um, as in Fig. 11)
STUDIES: dict[str, dict[str, dict[str, str]]] = {
    "fig07_08_grid": _grid(),
    "fig06_empirical_A": {"rc200_A1665": {"breakage.critical_radius": "200 um", "contact.A": "1665 mN"}},
    "fig10_11_relaxation": {
        **{f"ramp_rc{rc}_A500": {**RAMP, "breakage.critical_radius": f"{rc} um"} for rc in (200, 250, 300)},
        # the ramp's first level is rest (0.1 s): let the packed joints relax there before they
        # are checked, the paper's aim for the ramp
        "ramp_rest_rc300_A500": {**RAMP, "breakage.critical_radius": "300 um", "breakage.start_time": "0.1 s"},
    },
    "fig14_15_probabilistic": {
        "ramp_prob_m15_A500": {**RAMP, "breakage.model": "probabilistic", "breakage.min_radius": "119 um",
                               "breakage.max_radius": "371 um", "breakage.m": "15", "run.duration": "20 s"},
    },
    # speed against error: the study's (default) numerics against strict ones (half the step,
    # bonds twice as stiff, half the break-check tolerance), and a second packing seed as the
    # yardstick of the noise, on the first second of the fastest-breaking grid point
    "numerics_check": {
        "check_fast_rc300_A500": {"breakage.critical_radius": "300 um", "run.duration": "1 s"},
        "check_strict_rc300_A500": {"breakage.critical_radius": "300 um", "run.duration": "1 s", "numerics.safety": "0.25",
                                    "numerics.max_bond_strain": "0.005", "breakage.check_tolerance": "0.01"},
        "check_seed2_rc300_A500": {"breakage.critical_radius": "300 um", "run.duration": "1 s", "run.seed": "2"},
    },
}


def fibrelammps_exe() -> str:
    exe = Path(sys.executable).with_name("fibrelammps")
    return str(exe) if exe.exists() else "fibrelammps"


def run_point(label: str, overrides: dict) -> tuple[str, float, int]:
    out = WORK / label
    cmd = [fibrelammps_exe(), "run", str(BASE), "--out", str(out), "--quiet"]
    for k, v in overrides.items():
        cmd += ["--set", f"{k}={v}"]
    t0 = time.time()
    WORK.mkdir(parents=True, exist_ok=True)
    with open(WORK / f"{label}.log", "w") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return label, time.time() - t0, rc


def cmd_run(args) -> int:
    names = args.studies or list(STUDIES)
    bad = [n for n in names if n not in STUDIES]
    if bad:
        print(f"paper.py: error: unknown study {bad[0]!r}; choose from {', '.join(STUDIES)}", file=sys.stderr)
        return 2
    points = [(lab, ov) for n in names for lab, ov in STUDIES[n].items()]
    # longest first, so that the two workers finish together
    points.sort(key=lambda p: -float(p[1].get("run.duration", "5 s").split()[0]))
    failed = 0
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for label, wall, rc in pool.map(lambda p: run_point(*p), points):
            print(f"{label}: exit {rc} after {wall:.0f} s wall (log: {WORK / (label + '.log')})", flush=True)
            failed += rc != 0
    return 1 if failed else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate the study points (complete ones are skipped)")
    r.add_argument("studies", nargs="*", help=f"studies to run (default all): {', '.join(STUDIES)}")
    r.add_argument("--jobs", type=int, default=2, help="simulations side by side (one core each)")
    r.set_defaults(func=cmd_run)
    rep = sub.add_parser("report", help="tables and plots from the run directories")
    rep.set_defaults(func=lambda a: __import__("paper_report").report(STUDIES, WORK, OUT))
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
