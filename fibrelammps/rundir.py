"""Run directories: one per parameter point, named by the physics hash; provenance beside
the outputs; built under a temporary name and renamed into place when complete."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

from . import __version__
from . import checkpoint as ckpt
from .units import MODEL_UNITS

#: units of every file in a run directory
FILE_UNITS = {
    "topology.data": "LAMMPS data file (atom_style molecular; molecule id = fibre id): lengths mm, masses g",
    "traj.lammpsdump": ("columns id mol type xu yu zu i_frag; unwrapped coordinates mm; box mm (triclinic); 'time' = "
                        "step*dt s; a run resumed where its dump was absent writes its frames from the resume on "
                        "(summary.json: dump_starts_s)"),
    "log.lammps": "thermo: time s, c_maxbond (longest bond) mm",
    "lengths.csv": "time_s (s), n_fibres (count), Ln_mm and Lw_mm (number- and weight-average length, mm)",
    "orientation.csv": ("time_s (s); a_xx ... a_yz: per-segment orientation tensor <p_i p_j> over the bonds "
                        "(length-weighted, trace 1; x flow, y gradient, z vorticity), dimensionless"),
    "contacts.csv": ("time_s (s); min_between_D, min_image_D: closest centre lines between bodies and to a body's "
                     "own periodic image, in units of the fibre diameter D; n_pairs_below_0.9D, n_pairs_below_0.5D, "
                     "n_contacts (segment pairs within the cutoff): counts; max_pair_force_uN (uN); "
                     "contact_dt_limit_s: explicit step limit from the forces carried (s)"),
    "summary.json": "keys carry their unit as a suffix (_s, _mm, ...)",
    "in.lammps": "units lj read as g-mm-s (see units)",
}

DEPENDENCIES = ("lammps", "mpich", "numpy", "scipy", "pandas", "MDAnalysis", "jinja2", "pint", "tqdm", "tomli_w")


def mpi_rank_size() -> tuple[int, int]:
    """This process's MPI rank and the world size, from the launcher's environment
    (mpich/hydra PMI_*, Open MPI OMPI_COMM_WORLD_*); (0, 1) when not launched by mpirun."""
    for r, n in (("PMI_RANK", "PMI_SIZE"), ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),
                 ("PMIX_RANK", "PMIX_SIZE")):
        if r in os.environ and n in os.environ:
            return int(os.environ[r]), int(os.environ[n])
    return 0, 1


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def write_atomic(path: Path, text: str) -> None:
    """Write a file under a temporary name in its folder, then rename it into place."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: Path, data: dict) -> None:
    write_atomic(path, json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        if out.returncode == 0:
            dirty = subprocess.run(
                ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True, text=True, timeout=5,
            ).stdout.strip()
            return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return None


def versions() -> dict:
    out = {"fibrelammps": __version__, "python": platform.python_version()}
    for dist in DEPENDENCIES:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def provenance(cfg, model, lammps_version: str | None, started: str, ended: str | None, status: str,
               commits: list | None = None) -> dict:
    """What a run ran with. ``commits``: the code's git commit in each session of the run (the
    first started it; a resumed run adds one per session), else the commit now."""
    commits = list(commits) if commits else [git_commit()]
    return {
        "package": "fibrelammps",
        "versions": versions(),
        "lammps_version": lammps_version,
        "git_commit": commits[0],
        "git_commit_by_session": commits,
        "command": sys.argv,
        "host": platform.node(),
        "seed": cfg.values["run.seed"],
        "scene": cfg.values["scene"],
        "config_hash": cfg.physics_hash(),
        "config_source": cfg.source,
        "started": started,
        "ended": ended,
        "status": status,
        "units": MODEL_UNITS,
        "file_units": FILE_UNITS,
        "derived": model.describe(),
    }


def default_run_dir(cfg, root: Path | str = "runs") -> Path:
    return Path(root) / f"{cfg.values['scene']}-{cfg.physics_hash()}"


class RunDir:
    """A run directory built under ``.<name>.partial`` and moved to ``<name>`` when complete.

    The partial directory has a fixed name, so that an interrupted run is found again and
    continued from its checkpoint. An existing complete run of the same name is never touched
    until the new one is complete; an unstable or failed run is kept as ``<name>.unstable`` /
    ``<name>.failed`` for inspection. Only rank 0 writes.
    """

    def __init__(self, final: Path):
        self.final = Path(final).absolute()
        self.rank, self.size = mpi_rank_size()
        self.tmp = partial_dir(self.final)

    @property
    def path(self) -> Path:
        return self.tmp

    def create(self, fresh: bool = True) -> Path:
        """Make the partial directory (``fresh``: empty; else keep what an interrupted run left)."""
        if self.rank != 0:
            return self.tmp
        if fresh and self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True, exist_ok=True)
        return self.tmp

    def commit(self) -> Path:
        if self.rank != 0:
            return self.final
        old = None
        if self.final.exists():
            old = self.final.with_name(f".{self.final.name}.old{os.getpid()}")
            os.replace(self.final, old)
        os.replace(self.tmp, self.final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.final

    def fail(self, suffix: str = "failed") -> Path:
        dest = self.final.with_name(f"{self.final.name}.{suffix}")
        if self.rank != 0:
            return dest
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(self.tmp, dest)
        return dest


def partial_dir(final: Path) -> Path:
    """Where the run of final directory ``final`` is built (and left when interrupted)."""
    final = Path(final).absolute()
    return final.with_name(f".{final.name}.partial")


def find_partial(path: Path) -> tuple[Path, Path] | None:
    """(final, partial) of an interrupted run named by its final or its partial directory."""
    path = Path(path).absolute()
    if path.name.startswith(".") and path.name.endswith(".partial") and path.is_dir():
        return path.with_name(path.name[1:-len(".partial")]), path
    if partial_dir(path).is_dir():
        return path, partial_dir(path)
    return None


def is_complete(path: Path) -> bool:
    try:
        return json.loads((Path(path) / "summary.json").read_text()).get("status") == "complete"
    except (OSError, ValueError):
        return False


#: what a run directory can be continued without: rewritten (topology.data), begun again at
#: the resume (traj.lammpsdump) or appended to (log.lammps)
BULK = ("traj.lammpsdump", "topology.data", "log.lammps")


def carry_files(partial: Path) -> list[Path]:
    """The files an interrupted run needs to be continued elsewhere (another machine, a clean
    checkout): its last complete checkpoint and the small tables, without :data:`BULK`.

    Raises ValueError when ``partial`` has no complete checkpoint.
    """
    partial = Path(partial)
    point = ckpt.find(partial)
    if point is None:
        raise ValueError(f"{partial}: no complete checkpoint to carry")
    files = [f for f in sorted(partial.iterdir()) if f.is_file() and f.name not in BULK]
    return files + sorted(f for f in point.iterdir() if f.is_file())
