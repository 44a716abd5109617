"""The fibres as LAMMPS holds them: bead positions, the bonds and angles that remain after
breaks, and the per-bead properties that follow the topology.

The bonds and angles live twice, in LAMMPS and here (0-based bead ids); this class keeps the
two in step and is the one place that changes them.
"""

from __future__ import annotations

import numpy as np

from .physics.hydro import minimum_image
from .scenes.base import Topology


class FibreSystem:
    """The scene's beads and their current connectivity.

    Parameters
    ----------
    topology : Topology
        The beads, bonds and angles at t = 0.
    c_r : float
        Rotational friction coefficient per segment, uN*mm*s (0: off).
    """

    def __init__(self, topology: Topology, c_r: float = 0.0):
        self.topology = topology
        self.c_r = c_r
        self.bonds = topology.bonds.copy()
        self.angles = topology.angles.copy()
        self.lmp = None
        self.listeners = []  # called with the system after every topology change

    @property
    def n_atoms(self) -> int:
        return self.topology.n_atoms

    def current(self) -> Topology:
        """The scene's beads with the bonds and angles that remain now (after breaks)."""
        t = self.topology
        return Topology(t.positions, t.molecule, self.bonds, self.angles, t.box, t.bead_mass)

    # ------------------------------------------------------------- LAMMPS side
    def box(self) -> tuple:
        """(Lx, Ly, Lz, xy, xz, yz) of the LAMMPS box, mm."""
        lo, hi, xy, yz, xz, _, _ = self.lmp.extract_box()
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], xy, xz, yz)

    def positions(self) -> np.ndarray:
        """All bead positions ordered by tag, on every rank (collective)."""
        n = self.n_atoms
        raw = self.lmp.gather_atoms("x", 1, 3)
        return np.ctypeslib.as_array(raw, shape=(n * 3,)).reshape(n, 3).copy()

    def scatter_positions(self, x: np.ndarray) -> None:
        """Set all bead positions (by tag; the same array on every rank)."""
        import ctypes

        flat = np.ascontiguousarray(x, dtype=np.float64).ravel()
        self.lmp.scatter_atoms("x", 1, 3, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def snapshot(self) -> dict:
        """Positions, image flags (by tag) and the box tilt: what a step changes (collective)."""
        n = self.n_atoms
        image = np.ctypeslib.as_array(self.lmp.gather_atoms("image", 0, 1), shape=(n,)).copy()
        return {"x": self.positions(), "image": image, "xy": self.box()[3]}

    def restore_snapshot(self, snap: dict) -> None:
        """Put the positions, image flags and tilt of :meth:`snapshot` back (collective; the next
        run must re-run LAMMPS' set-up)."""
        import ctypes

        self.lmp.command(f"change_box all xy final {snap['xy']:.17g} units box")
        self.scatter_positions(snap["x"])
        image = np.ascontiguousarray(snap["image"], dtype=np.int32)
        self.lmp.scatter_atoms("image", 0, 1, image.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))

    def atom_count(self) -> int:
        """Atoms LAMMPS holds now (fewer than the scene's when atoms were lost)."""
        return int(self.lmp.get_natoms())

    def bond_vectors(self, x: np.ndarray) -> np.ndarray:
        """Minimum-image vectors x_b - x_a of the current bonds (a, b), mm, (n_bonds, 3)."""
        b = self.bonds
        if len(b) == 0:
            return np.zeros((0, 3))
        return minimum_image(x[b[:, 1]] - x[b[:, 0]], self.box())

    def bond_lengths(self, x: np.ndarray) -> np.ndarray:
        """Minimum-image lengths of the current bonds, mm."""
        return np.linalg.norm(self.bond_vectors(x), axis=1)

    def delete_bonds(self, rows: np.ndarray) -> None:
        """Delete the bonds at ``rows`` of :attr:`bonds` and the angles across them, in LAMMPS and here."""
        pairs = self.bonds[rows]
        keep = np.ones(len(self.bonds), bool)
        keep[rows] = False
        cmds = []
        drop = np.zeros(len(self.angles), bool)
        for a, b in pairs:
            cmds += [f"group fl_brk id {a + 1} {b + 1}", "delete_bonds fl_brk bond 1 remove", "group fl_brk delete"]
            hit = (np.sum((self.angles == a) | (self.angles == b), axis=1) == 2) & ~drop
            for i, j, k in self.angles[hit]:
                cmds += [f"group fl_brk id {i + 1} {j + 1} {k + 1}", "delete_bonds fl_brk angle 1 remove",
                         "group fl_brk delete"]
            drop |= hit
        self.bonds = self.bonds[keep]
        self.angles = self.angles[~drop]
        # special lists follow the new topology (pair exclusions of the bonded neighbours):
        # the last deletion rebuilds them
        cmds[-2] += " special"
        self.lmp.commands_list(cmds)
        self.refresh_properties()

    def properties(self) -> dict:
        """Per-bead i_seg (bond flags), d_rotc (rotational friction) and i_frag (fragment id)."""
        now = self.current()
        return {"i_seg": now.segment_flags(), "d_rotc": now.bond_rotational_friction(self.c_r),
                "i_frag": now.fragment_ids()}

    def lammps_properties(self) -> dict:
        """The same three properties as LAMMPS holds them, by tag (collective)."""
        n = self.n_atoms
        out = {}
        for name, kind in (("i_seg", 0), ("d_rotc", 1), ("i_frag", 0)):
            raw = self.lmp.gather_atoms(name, kind, 1)
            out[name] = np.ctypeslib.as_array(raw, shape=(n,)).copy()
        return out

    def refresh_properties(self) -> None:
        """Write the per-bead properties of the current topology into LAMMPS; tell listeners."""
        nlocal = self.lmp.extract_setting("nlocal")
        tags = np.asarray(self.lmp.numpy.extract_atom("id")[:nlocal]) - 1
        for name, values in self.properties().items():
            arr = self.lmp.numpy.extract_atom(name)
            arr[:nlocal] = values[tags]
        for listener in self.listeners:
            listener(self)

    # ------------------------------------------------------------- checkpoint
    def state(self) -> dict:
        return {"bonds": self.bonds.copy(), "angles": self.angles.copy()}

    def restore(self, state: dict) -> None:
        self.bonds = np.asarray(state["bonds"], dtype=self.topology.bonds.dtype).reshape(-1, 2)
        self.angles = np.asarray(state["angles"], dtype=self.topology.angles.dtype).reshape(-1, 3)
