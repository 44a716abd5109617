"""The stability check at every chunk end: positions finite and bounded, bonds within their
bound, no atom lost. A crossing stops the run with a diagnosis (:mod:`fibrelammps.diagnosis`)."""

from __future__ import annotations

import math

import numpy as np

from ..diagnosis import diagnose
from .base import Context, Operation

#: largest bond strain before the run counts as unstable (the bonds are set for ~1 %)
MAX_STRAIN = 0.25
#: positions beyond this many box edges from the box are runaway (LAMMPS wraps the rest)
RUNAWAY_BOXES = 10.0


class StabilityCheck(Operation):
    """Raises :class:`~fibrelammps.diagnosis.SimulationUnstable` at the first limit crossed;
    records the largest bond strain seen."""

    name = "stability"
    order = 10

    def __init__(self):
        self.max_bond_strain = 0.0

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        found = self.symptom(ctx)
        if found:
            raise diagnose(found, ctx.step, sim.model, sim.cfg, sim.contact_dt_limit())

    def symptom(self, ctx: Context) -> str | None:
        """The limit crossed now, in words, or None."""
        sim = ctx.sim
        n = sim.system.atom_count()
        if n != sim.system.n_atoms:
            return f"{sim.system.n_atoms - n} atoms were lost (LAMMPS holds {n} of {sim.system.n_atoms})"
        x = ctx.x
        if not np.all(np.isfinite(x)):
            bad = int(np.sum(~np.all(np.isfinite(x), axis=1)))
            return f"positions of {bad} beads became non-finite"
        box = sim.system.box()
        reach = RUNAWAY_BOXES * max(box[:3])
        if np.max(np.abs(x)) > reach:
            return f"beads ran away (a position {np.max(np.abs(x)):.3g} mm from the box, bound {reach:.3g} mm)"
        r = np.linalg.norm(ctx.bond_vectors, axis=1)
        if len(r) == 0:
            return None
        strain = float(np.max(np.abs(r / sim.model.segment_length - 1.0)))
        if strain > MAX_STRAIN or not math.isfinite(strain):
            return f"a bond stretched by {100 * strain:.0f} % (bound {100 * MAX_STRAIN:.0f} %)"
        self.max_bond_strain = max(self.max_bond_strain, strain)
        return None

    def state(self) -> dict:
        return {"max_bond_strain": self.max_bond_strain}

    def restore(self, state: dict) -> None:
        self.max_bond_strain = float(state["max_bond_strain"])

    def summary(self) -> dict:
        return {"max_bond_strain": self.max_bond_strain}
