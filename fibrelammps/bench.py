"""``fibrelammps bench``: the engine's benchmarks (speed against error), run from a source
checkout, their table printed and optionally written (to a temporary name, then renamed).

The scripts live in ``benchmarks/`` beside the package (they compile the earlier engine from git
and run the paper's full cell: not something an installed package carries); their committed
results are in ``benchmarks/results/``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from .config import ConfigError
from .rundir import write_atomic

#: name -> (script, what it measures)
BENCHMARKS = {
    "speed": ("engine_speed.py", "wall time per simulated second of the paper cell, per integrator, time step "
                                 "and rank count, side by side with an earlier engine"),
    "error": ("speed_error.py", "error against converged references (Jeffery period, bending relaxation, "
                                "buckling, dense-cell lengths over seeds) per integrator and time step"),
    "tolerance": ("solver_tolerance.py", "the implicit solve's error per tolerance against the time step's own, "
                                         "in the paper cell"),
    "contacts": ("contact_accuracy.py", "closest approaches and pair forces at large implicit steps, with and without "
                                        "the contact iterations, against a small step, in the paper cell"),
    "levers": ("engine_levers.py", "each lever of the implicit engine side by side with an earlier commit's engine, "
                                   "in the paper cell"),
    "settle": ("settle_start.py", "the paper cell's packed start at a large step, settled at rest first and not"),
    "layer": ("python_layer.py", "what our own Python layer (the operations between LAMMPS' runs) costs per step on "
                                 "the paper cell's plateau, on 1 and 2 ranks"),
}


def bench_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "benchmarks"


def run_bench(name: str, args: list[str], out: str | None = None) -> int:
    """Run benchmark ``name`` with ``args``; print its table (and write it to ``out``)."""
    if name not in BENCHMARKS:
        raise ConfigError(f"bench: unknown benchmark {name!r}; one of {', '.join(BENCHMARKS)}")
    script = bench_dir() / BENCHMARKS[name][0]
    if not script.exists():
        raise ConfigError(f"bench: {script} not found: the benchmarks run from a source checkout of fibrelammps")
    proc = subprocess.run([sys.executable, str(script), *args], stdout=subprocess.PIPE, text=True)
    sys.stdout.write(proc.stdout)
    if proc.returncode == 0 and out:
        write_atomic(Path(out), proc.stdout)
    return proc.returncode


def describe() -> str:
    return "\n".join(f"  {k:10s} {v[1]}" for k, v in BENCHMARKS.items())
