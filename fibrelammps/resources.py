"""What a run will need, checked against the machine before anything is allocated.

The numbers are measured on this project's 2-core machine (serial, couette scene; see
README "Resource limits"): peak resident memory grows by about ``BYTES_PER_BEAD`` per bead
(LAMMPS' atoms, bonds, angles, neighbour lists and ghosts, our numpy copies, the placement's
grid) on top of ``BASE_BYTES`` for Python, LAMMPS and the plugins.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .config import ConfigError

#: measured peak-RSS slope, bytes per bead (couette scene, 0.6 mm fibres: 123 MB at 360 beads,
#: 229 MB at 3600, 389 MB at 9000, 649 MB at 18000: 29-33 kB per bead)
BYTES_PER_BEAD = 30000
#: peak RSS of a tiny run less its beads, bytes
BASE_BYTES = 120e6
#: serial speed measured here, segment-steps per wall second (couette 3.1e5-3.5e5, shear-cell 5e5,
#: paper cell 4.7e5): the lower end, so that the estimate errs long
SEGMENT_STEPS_PER_S = 3.0e5
#: the implicit step, serial: a linear solve per step, plus a fixed cost per step (the driver's
#: chunks, checks and outputs): wall = steps x (overhead + beads / rate). Measured here: the
#: 60-fibre default cell 2.5 s for 210 steps of 360 beads; the paper cell (25000 beads) ~3500 s
#: for 20850 steps serial (1578-5224 s on 2 ranks, runs/paper/wall_times.csv)
IMPLICIT_SEGMENT_STEPS_PER_S = 1.5e5
IMPLICIT_STEP_OVERHEAD_S = 0.01
#: bytes per bead per dump frame (id mol type xu yu zu i_frag, %.10g)
DUMP_BYTES_PER_BEAD = 75


def step_wall_s(model, beads: int) -> float:
    """The serial wall time per step that the estimate assumes for this model's integrator, s."""
    if model.extras.get("integrator") == "implicit":
        return IMPLICIT_STEP_OVERHEAD_S + beads / IMPLICIT_SEGMENT_STEPS_PER_S
    return beads / SEGMENT_STEPS_PER_S


def bead_count(cfg, model) -> int:
    """Beads (segments) of the scene: fibres times segments per fibre."""
    return int(cfg.values["fibres.count"]) * int(model.n_segments)


def available_memory() -> float | None:
    """Memory available to a new allocation, bytes (MemAvailable; sysconf as a fallback)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB"


def estimate(cfg, model) -> dict:
    """Beads, peak memory (bytes) and output size (bytes) of a run."""
    beads = bead_count(cfg, model)
    frames = model.n_steps // model.output_every + 1
    return {"beads": beads, "memory_bytes": BASE_BYTES + BYTES_PER_BEAD * beads,
            "dump_bytes": DUMP_BYTES_PER_BEAD * beads * frames, "frames": frames,
            "wall_s": model.n_steps * step_wall_s(model, beads)}


def _duration(s: float) -> str:
    for unit, size in (("d", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def check_resources(cfg, model, run_dir: Path | None = None, memory: float | None = None,
                    disk: float | None = None) -> dict:
    """Refuse (ConfigError) a run whose memory or trajectory would not fit the machine.

    Parameters
    ----------
    memory, disk : float, optional
        Available bytes (default: this machine's free memory, and free disk at ``run_dir``).
    """
    est = estimate(cfg, model)
    memory = available_memory() if memory is None else memory
    if memory is not None and est["memory_bytes"] > memory:
        fit = max(0, int((memory - BASE_BYTES) / BYTES_PER_BEAD / model.n_segments))
        raise ConfigError(
            f"fibres.count: {cfg.values['fibres.count']} fibres ({est['beads']} beads) need about "
            f"{_gib(est['memory_bytes'])} of memory ({BYTES_PER_BEAD} bytes per bead), this machine has "
            f"{_gib(memory)} available; use at most {fit} fibres")
    if disk is None and run_dir is not None:
        probe = Path(run_dir).absolute()
        while not probe.exists():
            probe = probe.parent
        disk = shutil.disk_usage(probe).free
    if disk is not None and est["dump_bytes"] > disk:
        raise ConfigError(
            f"run.output_interval: {est['frames']} dump frames of {est['beads']} beads need about "
            f"{_gib(est['dump_bytes'])} of disk, {_gib(disk)} are free; raise run.output_interval or shorten "
            f"run.duration")
    limit = cfg.values["run.wall_time_limit"]
    if limit != "off":
        limit_s = float(limit.to("s").magnitude)
        if est["wall_s"] > limit_s:
            raise ConfigError(
                f"run.wall_time_limit: the run needs about {_duration(est['wall_s'])} of wall time ({model.n_steps} steps "
                f"of {est['beads']} beads at {1e3 * step_wall_s(model, est['beads']):.3g} ms each, serial), above the limit "
                f"{_duration(limit_s)}; shorten run.duration, use fewer fibres, or raise run.wall_time_limit")
    return est
