"""What the implicit solve's stopping rule costs and buys on the paper cell's plateau.

    .venv/bin/python benchmarks/plateau_solve_error.py --work /tmp/solve_error \
        > runs/paper/solve_error/plateau.md

Runs studies/paper_scaled.toml (1000 fibres of 2.5 mm, A = 500 mN, R_c = 200 um, critical
breakage, 2.4e-4 s, the adaptive step at its defaults, 2 MPI ranks) from a fresh packing to
``--from`` and keeps its checkpoint there (``--state`` reuses one). Every variant then continues
that same checkpoint (``fibrelammps resume`` on a copy whose config carries the variant):

- speed: ``--window`` simulated seconds, the variants in turn, ``--repeats`` rounds (the machine's
  speed drifts: compare within a round). LAMMPS' loop time (the resumed session's), and the CG
  iterations, solves and contact iterations of the window (the summary's counts less the
  checkpoint's);
- accuracy: one step and ``--steps`` steps, the bead positions against the same span solved to
  a relative residual of 1e-8 (solve_error off), RMS over the beads and largest.

Variants: ``off`` (the relative residual numerics.implicit_tolerance = 1e-4 alone, the rule before
numerics.solve_error) and each ``FRACTION:CAP_D`` of ``--rules`` (numerics.solve_error_fraction and
numerics.solve_error as a multiple of D).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "paper_scaled.toml"


def _launcher(ranks: int) -> list[str]:
    from fibrelammps.sweep_exec import default_mpi_launcher

    return [default_mpi_launcher(), "-np", str(ranks)]


def _diameter_mm() -> float:
    """The study's fibre diameter, mm (the rules' caps are given as multiples of it)."""
    from fibrelammps.config import resolve
    from fibrelammps.units import to_model

    return to_model(resolve(file=STUDY).values["fibres.diameter"])


def _cli() -> str:
    return str(Path(sys.executable).with_name("fibrelammps"))


def make_state(work: Path, seed: int, t0: float, dt: float, ranks: int) -> Path:
    """A partial run directory whose checkpoint stands at t0 (the run is stopped there)."""
    out = work / "state_run"
    steps = int(round(t0 / dt))
    cmd = _launcher(ranks) + [_cli(), "run", str(STUDY), "--quiet", "--out", str(out), "--force",
                              "--set", "numerics.integrator=implicit", "--set", f"run.timestep={dt} s",
                              "--set", f"run.seed={seed}", "--set", f"run.duration={t0 + 0.1} s",
                              "--set", "run.output_interval=0.05 s",
                              "--set", f"run.checkpoint_interval={steps} steps"]
    partial = work / f".{out.name}.partial"
    marker = partial / "checkpoint" / "COMPLETE"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while proc.poll() is None:
            if marker.exists() and json.loads(marker.read_text()).get("step") == steps:
                break
            time.sleep(2)
        else:
            raise SystemExit(f"the state run ended (status {proc.returncode}) before its checkpoint at step {steps}")
    finally:
        if proc.poll() is None:
            subprocess.run(["pkill", "-9", "-g", str(proc.pid)], check=False)
            proc.wait()
    state = work / "state"
    shutil.rmtree(state, ignore_errors=True)
    shutil.copytree(partial, state)
    return state


def _variant_dir(work: Path, state: Path, name: str, sets: dict) -> Path:
    """A copy of the checkpointed run whose config (and checkpoint's record of it) carry ``sets``."""
    from fibrelammps.config import resolve

    run = work / "variants" / name
    shutil.rmtree(run.parent / f".{name}.partial", ignore_errors=True)
    shutil.rmtree(run, ignore_errors=True)
    partial = run.parent / f".{name}.partial"
    partial.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(state, partial)
    text = resolve(file=partial / "config.toml", overrides=sets).to_toml()
    (partial / "config.toml").write_text(text)
    sj = partial / "checkpoint" / "state.json"
    st = json.loads(sj.read_text())
    st["config"] = text
    sj.write_text(json.dumps(st))
    return run


def resume(work: Path, state: Path, name: str, sets: dict, ranks: int) -> dict:
    run = _variant_dir(work, state, name, sets)
    subprocess.run(_launcher(ranks) + [_cli(), "resume", str(run), "--quiet"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = (run / "log.lammps").read_text()
    session = log[log.rfind("read_restart"):]
    loop = sum(float(line.split()[3]) for line in session.splitlines() if line.startswith("Loop time of"))
    summary = json.loads((run / "summary.json").read_text())
    before = json.loads((state / "checkpoint" / "state.json").read_text())["operations"]["implicit_solver"]
    s = summary["implicit_solver"]
    solves = s["steps"] - before["solves"]
    iterations = s["mean_iterations"] * s["steps"] - before["iterations"]
    return {"loop_s": loop, "solves": solves, "iterations": iterations / solves,
            "newton": (s["contact_newton_iterations"] - before["newton"]) / solves,
            "breaks": summary["n_breaks"], "run": run}


def last_frame(run: Path) -> np.ndarray:
    """Unwrapped bead positions (mm) of the dump's last frame, by atom ID."""
    from fibrelammps.analysis.dump import read_dump

    return read_dump(run / "traj.lammpsdump").positions()[-1]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/plateau_solve_error"))
    ap.add_argument("--state", type=Path, help="a partial run directory with its checkpoint at --from")
    ap.add_argument("--from", dest="t0", type=float, default=0.3, help="s of shear from the packing")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, default=2.4e-4)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--window", type=float, default=0.05, help="simulated s per speed run (whole output intervals)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--steps", type=int, default=25, help="steps of the longer accuracy span")
    ap.add_argument("--rules", nargs="*", default=["0.01:0.03", "0.03:0.1"])
    args = ap.parse_args(argv)
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    state = args.state.resolve() if args.state else make_state(work, args.seed, args.t0, args.dt, args.ranks)

    variants = {"off": {"numerics.solve_error": "off"}}
    D = _diameter_mm()
    for rule in args.rules:
        f, cap = rule.split(":")
        variants[f"{f} / {cap} D"] = {"numerics.solve_error_fraction": f,
                                      "numerics.solve_error": f"{float(cap) * D * 1e3:.6g} um"}
    t_end = args.t0 + args.window
    speed = {name: [] for name in variants}
    for rnd in range(args.repeats):
        for k, (name, sets) in enumerate(variants.items()):
            r = resume(work, state, f"speed{rnd}_{k}", {**sets, "run.duration": f"{t_end} s",
                                                         "run.output_interval": f"{args.window} s"}, args.ranks)
            speed[name].append(r)
            print(f"# round {rnd} {name}: loop {r['loop_s']:.1f} s", file=sys.stderr, flush=True)

    print(f"# The implicit solve's stopping rule on the paper cell's plateau (seed {args.seed}, from {args.t0} s, "
          f"{args.dt} s, {args.ranks} ranks)\n")
    print(f"## Speed: {args.window} s of shear from the same checkpoint, {args.repeats} rounds\n")
    print("| rule | CG iterations per solve | contact iterations per solve | solves | breaks at the end "
          "| LAMMPS loop s, by round | wall s per simulated s, by round | speed-up against off, by round |")
    print("|---|---|---|---|---|---|---|---|")
    base = [r["loop_s"] for r in speed["off"]]
    for name, rs in speed.items():
        loops = [r["loop_s"] for r in rs]
        print(f"| {name} | {rs[0]['iterations']:.1f} | {rs[0]['newton']:.2f} | {rs[0]['solves']} | {rs[0]['breaks']} "
              f"| {' / '.join(f'{x:.1f}' for x in loops)} | {' / '.join(f'{x / args.window:.0f}' for x in loops)} "
              f"| {' / '.join(f'{b / x:.2f}' for b, x in zip(base, loops))} |")

    print(f"\n## Accuracy: bead positions against the solve to a relative residual of 1e-8\n")
    print("| rule | after 1 step: RMS um | largest um | after "
          f"{args.steps} steps: RMS um | largest um |")
    print("|---|---|---|---|---|")
    spans = {1: args.dt, args.steps: args.steps * args.dt}
    ref = {}
    for n, span in spans.items():
        sets = {"numerics.solve_error": "off", "numerics.implicit_tolerance": "1e-8",
                "run.duration": f"{args.t0 + span:.10g} s", "run.output_interval": f"{span:.10g} s"}
        ref[n] = last_frame(resume(work, state, f"ref{n}", sets, args.ranks)["run"])
    for name, sets in variants.items():
        cells = []
        for n, span in spans.items():
            x = last_frame(resume(work, state, f"acc{n}", {**sets, "run.duration": f"{args.t0 + span:.10g} s",
                                                             "run.output_interval": f"{span:.10g} s"}, args.ranks)["run"])
            d = 1e3 * np.linalg.norm(x - ref[n], axis=1)
            cells += [f"{np.sqrt(np.mean(d ** 2)):.3g}", f"{d.max():.3g}"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\nCommand: python benchmarks/plateau_solve_error.py {' '.join(argv or sys.argv[1:])}")


if __name__ == "__main__":
    main()
