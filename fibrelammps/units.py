"""Units: pint parsing of user quantities and the one conversion to LAMMPS units.

LAMMPS runs with ``units lj`` and no scaling; we interpret its numbers in one consistent
physical system, the **g-mm-s** system:

==========  ============  ==========================
quantity    model unit    in SI
==========  ============  ==========================
length      mm            1e-3 m
time        s             1 s
mass        g             1e-3 kg
force       uN            g*mm/s^2 = 1e-6 N
energy      nJ            uN*mm = 1e-9 J
viscosity   Pa*s          g/(mm*s) = 1 Pa*s
drag coeff  uN*s/mm       1e-3 N*s/m
stiffness   uN/mm         1e-3 N/m
==========  ============  ==========================

Every file of a run directory (data file, dump, log, CSV) is in these units, and
``provenance.json`` says so. Conversion happens here and nowhere else.
"""

from __future__ import annotations

import functools

import pint

ureg = pint.UnitRegistry()
Q_ = ureg.Quantity

#: the model's base units per pint dimension
BASE = {"[mass]": "g", "[length]": "mm", "[time]": "s"}

#: units of every model quantity, as written into provenance.json
MODEL_UNITS = {
    "length": "mm",
    "time": "s",
    "mass": "g",
    "force": "uN",
    "energy": "nJ (uN*mm)",
    "velocity": "mm/s",
    "viscosity": "Pa*s (g/(mm*s))",
    "drag_coefficient": "uN*s/mm",
    "bending_stiffness_EI": "uN*mm^2",
    "angle": "rad (data file, angle/local: deg where LAMMPS says so)",
    "lammps_units_command": "units lj, numbers interpreted in the g-mm-s system",
}


@functools.lru_cache(maxsize=None)
def _model_unit(dims: tuple) -> pint.Unit:
    unit = ureg.dimensionless
    for dim, power in dims:
        if dim not in BASE:
            raise ValueError(f"dimension {dim} has no model unit")
        unit = unit * ureg(BASE[dim]).units ** power
    return unit


def to_model(q) -> float:
    """Magnitude of quantity ``q`` in the model's g-mm-s units."""
    if not isinstance(q, pint.Quantity):
        return float(q)
    dims = tuple(sorted(q.dimensionality.items()))
    return float(q.to(_model_unit(dims)).magnitude)


def from_model(value: float, like: str) -> pint.Quantity:
    """Quantity of a model-unit magnitude with the dimension of unit expression ``like``."""
    dims = tuple(sorted(ureg(like).dimensionality.items()))
    return Q_(value, _model_unit(dims))
