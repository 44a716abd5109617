"""The adaptive step: how many sub-steps the next chunk takes, from what this one did."""

from __future__ import annotations

import math

from .base import Context, Operation

#: the most sub-steps the adaptive step splits one step into
MAX_SUBSTEPS = 64
#: a chunk in which a bead moved farther than this many ``step_displacement`` is run again
REJECT = 3.0


class AdaptiveStep(Operation):
    """After every chunk, choose the sub-steps of the next (the run's own steps, its clock and
    outputs stay as they are; :meth:`Simulation._run_chunk` runs them).

    Parameters
    ----------
    break_substeps : int
        Sub-steps of the chunk after a breakage check that cut joints (their arms spring back
        within a few joint relaxation times).
    step_displacement : float or None
        Largest displacement of a bead relative to the flow per (sub-)step, mm: the fastest
        bead's speed in this chunk, times the run's step, over it gives the next chunk's
        sub-steps; a chunk that went REJECT times farther is run again. None: off.

    Runs after the breakage check (which reports the breaks) and before the checkpoint writer,
    so that a checkpoint holds the next chunk's choice.
    """

    name = "adaptive_step"
    order = 95

    def __init__(self, break_substeps: int, step_displacement: float | None):
        self.break_substeps = break_substeps
        self.bound = step_displacement
        self.substeps = 1  # of the next chunk
        self.substepped = [0, 0]  # steps run in sub-steps, and their sub-steps
        self.run_again = 0  # chunks run again in more sub-steps
        self.run_again_stretched = 0  # of those, for a bond past l_max
        self.run_again_overlap = 0  # for a contact pair carried past D/2 into its partner

    def retry(self, d: float, stretched: bool = False, overlap: bool = False) -> bool:
        """Whether a chunk that moved a bead by ``d`` (mm) in one (sub-)step, in which a bond
        went past l_max (``stretched``), or in which a step carried a contact pair past D/2 into
        its partner (``overlap``), is run again; if so, with more sub-steps (at least twice as
        many)."""
        if self.bound is None or self.substeps >= MAX_SUBSTEPS or (d <= REJECT * self.bound and not (stretched or overlap)):
            return False
        self.run_again += 1
        self.run_again_stretched += int(stretched)
        self.run_again_overlap += int(overlap and not stretched)
        self.substeps = min(MAX_SUBSTEPS, max(2 * self.substeps, math.ceil(self.substeps * d / self.bound - 1e-9)))
        return True

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        if self.substeps > 1:
            n = ctx.step - sim.step_before
            self.substepped[0] += n
            self.substepped[1] += n * self.substeps
        m = self.break_substeps if ctx.events.get("breaks") else 1
        d = ctx.events.get("step_displacement_mm")
        if d is not None and self.bound:
            need = math.ceil(d * self.substeps / self.bound - 1e-9)
            if need > MAX_SUBSTEPS:
                sim.warn_once("substeps", f"the step adapts to at most {MAX_SUBSTEPS} sub-steps, and a bead moved "
                                          f"{1e3 * d:.3g} um relative to the flow in one of them at t = {ctx.t:.6g} s "
                                          f"(numerics.step_displacement = {1e3 * self.bound:.3g} um): lower run.timestep")
            m = max(m, min(MAX_SUBSTEPS, need))
        self.substeps = m

    def state(self) -> dict:
        return {"substeps": self.substeps, "substepped": list(self.substepped), "run_again": self.run_again,
                "run_again_stretched": self.run_again_stretched, "run_again_overlap": self.run_again_overlap}

    def restore(self, state: dict) -> None:
        self.substeps = int(state["substeps"])
        self.substepped = [int(v) for v in state["substepped"]]
        self.run_again = int(state["run_again"])
        self.run_again_stretched = int(state.get("run_again_stretched", 0))  # (older checkpoints lack it)
        self.run_again_overlap = int(state.get("run_again_overlap", 0))

    def summary(self) -> dict:
        return {"substepped_steps": self.substepped[0], "substeps_run": self.substepped[1],
                "steps_run_again": self.run_again, "steps_run_again_stretched": self.run_again_stretched,
                "steps_run_again_overlap": self.run_again_overlap}
