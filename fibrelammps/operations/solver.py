"""Statistics of the implicit step's solve (fix fibre/implicit, ID ``drag``): conjugate-gradient
iterations per step, mean and largest, for summary.json. The iterations count how strongly the
contacts couple the fibres (a free fibre's step takes one: its chain is solved exactly by the
preconditioner), so they are the solver's health reading in a dense cell."""

from __future__ import annotations

from .base import Context, Operation

#: the fix's global vector: [1] last, [2] mean, [3] largest, [4] residual, [6] solves, [7] iterations,
#: [8] contact Newton iterations, [9] steps that took any, [10] the largest displacement of a bead
#: relative to the flow in one step since the last read (mm; the read starts the next interval),
#: [11] the longest bond past l_max that the contact style met or the fix's end-of-step check saw since the
#: last read (mm; 0: none), [12] the deepest overlap 1 - d/D past D/2 that a step carried a contact pair
#: into, seen by the fix's end-of-step check since the last read (0: none), [13] steps taken by BDF2
#: (numerics.implicit_scheme = 'bdf2'; the rest are Euler's: a run's first, after a break, after sub-steps)
_LARGEST, _SOLVES, _ITERATIONS, _NEWTON, _NEWTON_STEPS, _DISPLACEMENT, _STRETCHED, _OVERLAP, _BDF2 = 2, 5, 6, 7, 8, 9, 10, 11, 12
_KEYS = ("solves", "iterations", "largest", "newton", "newton_steps", "bdf2_steps")


class ImplicitSolverStats(Operation):
    """Reads the fix's counters at every chunk end. A chunk's LAMMPS set-up keeps them; a resumed
    run starts a new fix, so the counts of earlier sessions are carried in the checkpoint."""

    name = "implicit_solver"
    order = 15

    def __init__(self):
        self.before = dict.fromkeys(_KEYS, 0)  # earlier sessions
        self.now = dict(self.before)
        self.largest_step = 0.0  # largest displacement relative to the flow in one step, mm

    def _read(self, sim, index: int) -> float:
        return float(sim.lmp.extract_fix("drag", 0, 1, index))

    def _counts(self, sim) -> dict:
        return {"solves": int(self._read(sim, _SOLVES)), "iterations": int(self._read(sim, _ITERATIONS)),
                "newton": int(self._read(sim, _NEWTON)), "newton_steps": int(self._read(sim, _NEWTON_STEPS)),
                "bdf2_steps": int(self._read(sim, _BDF2))}

    def displacement(self, sim) -> float:
        """The largest displacement of a bead relative to the flow in one step since the last
        call, mm (collective; the engine's adaptive step asks after every chunk)."""
        return self._read(sim, _DISPLACEMENT)

    def stretched(self, sim) -> float:
        """The longest bond past l_max that the contact style met, or the fix's end-of-step check
        saw, since the last call, mm (0: none; collective). Only a fix with ``stretch retry`` (the
        adaptive step) records them; otherwise the style stops the run."""
        return self._read(sim, _STRETCHED)

    def overlap(self, sim) -> float:
        """The deepest overlap 1 - d/D past D/2 that a step carried a contact pair into since the
        last call (0: none; collective; recorded with ``stretch retry``, as :meth:`stretched`)."""
        return self._read(sim, _OVERLAP)

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        self.largest_step = max(self.largest_step, ctx.events.get("step_displacement_mm", 0.0))
        got = self._counts(sim)
        # (the packed cell's settling ran on a fix of its own: not counted)
        self.now = {k: self.before[k] + got[k] for k in got}
        self.now["largest"] = max(self.before["largest"], int(self._read(sim, _LARGEST)))

    def state(self) -> dict:
        return {**self.now, "largest_step_mm": self.largest_step}

    def restore(self, state: dict) -> None:
        # (checkpoints written before the contact iterations existed lack their counts)
        self.before = {k: int(state.get(k, 0)) for k in _KEYS}
        self.now = dict(self.before)
        self.largest_step = float(state.get("largest_step_mm", 0.0))

    def summary(self) -> dict:
        n = self.now["solves"]
        return {"implicit_solver": {"steps": n, "mean_iterations": self.now["iterations"] / n if n else 0.0,
                                    "max_iterations": self.now["largest"],
                                    "contact_newton_iterations": self.now["newton"],
                                    "steps_with_contact_newton": self.now["newton_steps"],
                                    "bdf2_steps": self.now["bdf2_steps"],
                                    "largest_step_displacement_um": 1e3 * self.largest_step}}
