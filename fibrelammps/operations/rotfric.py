"""The Python rotational friction: bond couples of eq. 8 from a ``fix external`` callback."""

from __future__ import annotations

import numpy as np

from ..physics.hydro import RotationalFrictionForce
from .base import Operation


class PythonRotationalFriction(Operation):
    """Registers the callback that LAMMPS calls at every force evaluation (serial only).

    Its state is the previous solution of the self-consistent couples, the starting guess of
    the next solve: a resumed run continues from it, so that it iterates as the run would have.
    """

    name = "rotational_friction"
    every = 0  # acts inside LAMMPS, not at chunk ends

    def __init__(self, zeta: float):
        self.zeta = zeta
        self.force: RotationalFrictionForce | None = None
        self._previous = None

    def start(self, sim, resumed: bool) -> None:
        self.sim = sim
        system = sim.system
        self.force = RotationalFrictionForce(self.zeta, system.bonds, self._bond_friction(system))
        if resumed and self._previous is not None:
            self.force._previous = self._previous
        system.listeners.append(self._topology_changed)
        sim.lmp.set_fix_external_callback("rotfric", self._callback, None)

    @staticmethod
    def _bond_friction(system) -> np.ndarray:
        return system.properties()["d_rotc"][system.bonds[:, 0]]

    def _topology_changed(self, system) -> None:
        self.force.set_bonds(system.bonds, self._bond_friction(system))

    def _callback(self, caller, ntimestep, nlocal, tag, x, fext):
        # atoms are reordered by LAMMPS (sorting, migration): index them by tag
        sim = self.sim
        tags = np.asarray(tag[:nlocal]) - 1
        idx = np.empty(sim.system.n_atoms, dtype=np.int64)
        idx[tags] = np.arange(nlocal)
        f = sim.lmp.numpy.extract_atom("f")[:nlocal]
        xs = np.asarray(x[:nlocal])
        fr_by_tag = self.force.forces(xs[idx], f[idx], sim.system.box(), sim.shear_rate_now)
        fext[:nlocal] = fr_by_tag[tags]

    def state(self) -> dict:
        prev = self.force._previous if self.force is not None else None
        return {"previous": None if prev is None else np.array(prev)}

    def restore(self, state: dict) -> None:
        self._previous = None if state["previous"] is None else np.asarray(state["previous"], float)
