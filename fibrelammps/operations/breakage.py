"""The breakage check: cut the joints whose radius of curvature is below their strength."""

from __future__ import annotations

import numpy as np

from .base import Context, Operation


class BreakageCheck(Operation):
    """Every ``every`` steps from ``start_time`` on, cut the joints past their strength.

    Parameters
    ----------
    breakage : Breakage
        The model's breakage law.
    every : int
        Steps between checks.
    start_time : float
        No check before this time, s.
    strengths : (n_beads,) float
        Per-joint strength R_c, mm (drawn once per run).
    rng : numpy Generator
        The run's random stream (``per_check`` draws).

    Reports the rows of breaks.csv in ``ctx.events['breaks']`` for the writer after it.
    """

    name = "breakage"
    order = 20

    def __init__(self, breakage, every: int, start_time: float, strengths: np.ndarray, rng: np.random.Generator):
        self.breakage = breakage
        self.every = every
        self.start_time = start_time
        self.strengths = strengths
        self.rng = rng
        self.last_alpha: np.ndarray | None = None  # joint angles at the previous check, rad
        self.max_change = 0.0  # largest change of a joint angle between two checks, rad
        self.n_breaks = 0

    def __call__(self, ctx: Context) -> None:
        from ..physics.breakage import bead_angles

        if ctx.t < self.start_time - 1e-12:
            return
        # the outputs of a step show it before its check (the writers come first): the last
        # step's check would cut joints that no output shows
        if ctx.step >= ctx.sim.model.n_steps:
            return
        sim = ctx.sim
        system = sim.system
        if len(system.bonds) == 0:
            return
        x = ctx.x
        box = system.box()
        vec = ctx.bond_vectors  # (shared with the stability check: the same bonds, the same step)
        alpha = bead_angles(x, system.bonds, box, vec=vec if len(vec) == len(system.bonds) else None)
        if self.last_alpha is not None and len(self.last_alpha) == len(alpha):
            self.max_change = max(self.max_change, float(np.max(np.abs(alpha - self.last_alpha))))
        joints, cut = self.breakage.select(alpha, self.strengths, system.bonds, self.rng)
        if len(cut) == 0:
            self.last_alpha = alpha
            return
        l = sim.model.segment_length
        rows = []
        for j, k in zip(joints, cut):
            a, b = (int(v) for v in system.bonds[k])
            rows.append({"time_s": ctx.t, "fibre": int(system.topology.molecule[a]), "atom_a": a + 1,
                         "atom_b": b + 1, "joint_atom": int(j) + 1, "radius_um": 1e3 * l / alpha[j]})
        self.n_breaks += len(rows)
        ctx.events["breaks"] = rows
        system.delete_bonds(cut)
        # the beads of a cut bond lose their angle, so their angle changes by definition: measure
        # the next change from the angles of the new bond set
        self.last_alpha = bead_angles(x, system.bonds, box)
        sim.request_setup()  # LAMMPS drops the deleted bonds at its next set-up

    def state(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "strengths": self.strengths, "last_alpha": self.last_alpha,
                "max_change": self.max_change, "n_breaks": self.n_breaks}

    def restore(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.strengths = np.asarray(state["strengths"], float)
        self.last_alpha = None if state["last_alpha"] is None else np.asarray(state["last_alpha"], float)
        self.max_change = float(state["max_change"])
        self.n_breaks = int(state["n_breaks"])

    def summary(self) -> dict:
        return {"n_breaks": self.n_breaks, "breakage_max_joint_angle_change_per_check_rad": self.max_change}
