"""Loading the LAMMPS library from the PyPI wheel.

The ``lammps`` wheel links against ``libmpi.so.12`` from the ``mpich`` wheel but cannot find
it on its own (LD_LIBRARY_PATH set from inside Python is too late). Opening the library with
RTLD_GLOBAL before the first :class:`lammps.lammps` makes its symbols available.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from pathlib import Path

_PRELOADED: list[ctypes.CDLL] = []


class LammpsUnavailable(RuntimeError):
    """LAMMPS (or its MPI library) could not be loaded."""


def _libmpi_path() -> Path | None:
    try:
        files = importlib.metadata.files("mpich") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name == "libmpi.so.12":
            return Path(f.locate()).resolve()
    return None


def preload_mpi() -> None:
    """Open the mpich wheel's ``libmpi.so.12`` globally (idempotent)."""
    if _PRELOADED:
        return
    path = _libmpi_path()
    if path is None:
        # A system MPI may provide it; let the LAMMPS import decide.
        return
    _PRELOADED.append(ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL))


def mpi_finalize() -> None:
    """End MPI in this process, if LAMMPS started it (collective: each rank waits here for all).

    Under mpich's launcher a rank that exits without MPI_Finalize ends the whole job at once,
    silently and with exit status 0: a rank that finishes first killed rank 0 while it was still
    writing the run's summary. Call it on every rank once the work is done, and not after an
    error that only some ranks met (they would wait for ranks that wait elsewhere).
    """
    preload_mpi()
    if not _PRELOADED:
        return
    lib = _PRELOADED[0]
    flag = ctypes.c_int(0)
    lib.MPI_Initialized(ctypes.byref(flag))
    if not flag.value:
        return
    lib.MPI_Finalized(ctypes.byref(flag))
    if not flag.value:
        lib.MPI_Finalize()


def lammps_module():
    """Return the imported :mod:`lammps` module, with MPI preloaded."""
    preload_mpi()
    try:
        import lammps  # noqa: PLC0415  (import after the preload)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise LammpsUnavailable(f"cannot import lammps: {exc}") from exc
    return lammps


def new_lammps(log: str | Path | None = None, screen: bool = False, args: list[str] | None = None):
    """Create a LAMMPS instance.

    Parameters
    ----------
    log : path or None
        LAMMPS log file; ``None`` disables it.
    screen : bool
        Echo LAMMPS output to the terminal.
    args : list of str, optional
        Extra command-line arguments.
    """
    lammps = lammps_module()
    cmd = ["-log", str(log) if log else "none", "-nocite"]
    if not screen:
        cmd += ["-screen", "none"]
    cmd += list(args or [])
    try:
        return lammps.lammps(cmdargs=cmd)
    except Exception as exc:  # pragma: no cover
        raise LammpsUnavailable(f"cannot start LAMMPS: {exc}") from exc


def lammps_version_info() -> dict:
    """Version strings of the LAMMPS wheel and its MPI, without starting LAMMPS twice."""
    out = {}
    for dist in ("lammps", "mpich"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def lammps_include_dirs() -> list[Path]:
    """Header directories needed to compile a plugin against the wheel."""
    lammps = lammps_module()
    inc = Path(lammps.__file__).parent / "include" / "lammps"
    dirs = [inc]
    mpi = _libmpi_path()
    if mpi is not None:
        # mpich wheel: <prefix>/lib/libmpi.so.12 and <prefix>/include/mpi.h
        cand = mpi.parent.parent / "include"
        if (cand / "mpi.h").exists():
            dirs.append(cand)
    return dirs
