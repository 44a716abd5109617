"""fibrelammps: direct fibre simulation of glass-fibre breakage in sheared polymer melts,
on LAMMPS."""

__version__ = "0.1.0"
