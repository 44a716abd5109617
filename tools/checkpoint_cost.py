"""What a checkpoint costs at the paper's 1000-fibre cell (configs/paper_cell.toml).

Runs the cell twice for the same few hundred steps, once without checkpoints and once with one
every ``EVERY`` steps, and reports the wall time of a checkpoint (write_restart, our state, the
positions, the set-up the next chunk re-runs) and that as a fraction of run time at the default
interval (10 min) and at the test's dense interval. Serial, on this machine.

    python tools/checkpoint_cost.py [duration]     # default "3e-4 s" (334 steps at 9e-7 s)
"""

import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

from fibrelammps.config import resolve
from fibrelammps.engine import Simulation

EVERY = 50


def run(folder: Path, interval, duration: str) -> tuple[dict, float]:
    cfg = resolve(file="configs/paper_cell.toml",
                  overrides={"run.duration": duration, "run.output_interval": duration,
                             "run.checkpoint_interval": interval})
    sim = Simulation(cfg, run_dir=folder, progress=False)
    t0 = time.perf_counter()
    out = sim.run()
    return json.loads((out / "summary.json").read_text()), time.perf_counter() - t0


def main() -> None:
    warnings.simplefilter("ignore")
    duration = sys.argv[1] if len(sys.argv) > 1 else "3e-4 s"
    with tempfile.TemporaryDirectory() as tmp:
        plain, _ = run(Path(tmp) / "plain", "off", duration)
        ck, _ = run(Path(tmp) / "ck", EVERY, duration)
    n = ck["checkpoints_written"]
    per_step = plain["wall_time_s"] / plain["steps"]
    extra = (ck["wall_time_s"] - plain["wall_time_s"]) / n
    write = ck["checkpoint_wall_time_s"] / n
    print(f"beads {plain['n_beads']}, steps {plain['steps']}, dt {plain['dt_s']:.3g} s, "
          f"wall per step {per_step:.4f} s")
    print(f"checkpoints {n} (every {EVERY} steps): write {write:.3f} s each, run-time increase {extra:.3f} s each")
    setup = max(extra - write, 0.0)  # the set-up the next chunk re-runs
    print(f"fraction of run time: every {EVERY} steps {extra / (EVERY * per_step):.2%}; "
          f"every 10 min (default) {extra / 600:.4%}, plus the set-up on the wall-time mode's grid "
          f"(every 1000 steps, written or not) {setup / (1000 * per_step):.2%}")


if __name__ == "__main__":
    main()
