"""fibrelammps: direct fibre simulation of glass-fibre breakage in sheared polymer melts,
on LAMMPS."""

__version__ = "0.1.0"

# The LAMMPS wheel cannot find its MPI library by itself: open it now, so that
# `import fibrelammps; import lammps; lammps.lammps()` works without any exported variable.
from ._lammps import preload_mpi as _preload_mpi

try:
    _preload_mpi()
except OSError:  # pragma: no cover - reported when LAMMPS is first started
    pass
