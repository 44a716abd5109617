"""Statistics of the implicit step's solve (fix fibre/implicit, ID ``drag``): conjugate-gradient
iterations per step, mean and largest, for summary.json. The iterations count how strongly the
contacts couple the fibres (a free fibre's step takes one: its chain is solved exactly by the
preconditioner), so they are the solver's health reading in a dense cell."""

from __future__ import annotations

from .base import Context, Operation

#: the fix's global vector: [1] last, [2] mean, [3] largest, [4] residual, [6] solves, [7] iterations,
#: [8] contact Newton iterations, [9] steps that took any
_LARGEST, _SOLVES, _ITERATIONS, _NEWTON, _NEWTON_STEPS = 2, 5, 6, 7, 8
_KEYS = ("solves", "iterations", "largest", "newton", "newton_steps")


class ImplicitSolverStats(Operation):
    """Reads the fix's counters at every chunk end. A chunk's LAMMPS set-up keeps them; a resumed
    run starts a new fix, so the counts of earlier sessions are carried in the checkpoint."""

    name = "implicit_solver"
    order = 15

    def __init__(self):
        self.before = dict.fromkeys(_KEYS, 0)  # earlier sessions
        self.now = dict(self.before)

    def _read(self, sim, index: int) -> float:
        return float(sim.lmp.extract_fix("drag", 0, 1, index))

    def _counts(self, sim) -> dict:
        return {"solves": int(self._read(sim, _SOLVES)), "iterations": int(self._read(sim, _ITERATIONS)),
                "newton": int(self._read(sim, _NEWTON)), "newton_steps": int(self._read(sim, _NEWTON_STEPS))}

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        got = self._counts(sim)
        # (the packed cell's settling ran on a fix of its own: not counted)
        self.now = {k: self.before[k] + got[k] for k in got}
        self.now["largest"] = max(self.before["largest"], int(self._read(sim, _LARGEST)))

    def state(self) -> dict:
        return dict(self.now)

    def restore(self, state: dict) -> None:
        # (checkpoints written before the contact iterations existed lack their counts)
        self.before = {k: int(state.get(k, 0)) for k in _KEYS}
        self.now = dict(self.before)

    def summary(self) -> dict:
        n = self.now["solves"]
        return {"implicit_solver": {"steps": n, "mean_iterations": self.now["iterations"] / n if n else 0.0,
                                    "max_iterations": self.now["largest"],
                                    "contact_newton_iterations": self.now["newton"],
                                    "steps_with_contact_newton": self.now["newton_steps"]}}
