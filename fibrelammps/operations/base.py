"""What an operation is: something the run loop calls at the end of the chunks it asks for,
which owns its state and can save and restore it (a checkpoint is the sum of them)."""

from __future__ import annotations

from functools import cached_property


class Context:
    """What an operation sees at the end of a chunk.

    Attributes
    ----------
    sim : Simulation
        The run (model, config, system, run directory, ...).
    step : int
        Steps completed.
    t : float
        Simulated time, s.
    events : dict
        What earlier operations of this chunk end report to later ones (``"breaks"``: rows).
    """

    def __init__(self, sim, step: int):
        self.sim = sim
        self.step = step
        self.t = step * sim.model.dt
        self.events: dict = {}

    @cached_property
    def x(self):
        """Bead positions by tag, gathered once per chunk end (collective: every rank asks)."""
        return self.sim.system.positions()

    @cached_property
    def bond_vectors(self):
        """Minimum-image vectors x_b - x_a of the current bonds (a, b) (:attr:`System.bonds`), mm,
        computed once per chunk end for the operations that read them (the stability and breakage
        checks: the bonds do not change between them)."""
        return self.sim.system.bond_vectors(self.x)

    @property
    def root(self) -> bool:
        """True on the rank that writes files."""
        return self.sim.rundir.rank == 0


class Operation:
    """Base class of the run loop's operations (HOOMD-style updaters, writers, computes).

    Subclasses set ``name`` (their key in a checkpoint), ``every`` (steps between calls; None:
    every chunk end, 0: never called by the loop) and ``order`` (calls at one step go in
    ascending order), and override what they need of the methods below.
    """

    name = "operation"
    every: int | None = None
    order = 50

    def prepare(self, sim, resumed: bool) -> None:
        """Called before LAMMPS starts (open or cut back output files)."""

    def start(self, sim, resumed: bool) -> None:
        """Called once LAMMPS holds the system (fresh, or read back from a checkpoint)."""

    def lammps_commands(self, sim, resumed: bool) -> list[str]:
        """LAMMPS commands this operation needs after the set-up (fresh or resumed)."""
        return []

    def next_stop(self, step: int) -> int | None:
        """The next step after ``step`` at which this operation wants a chunk to end."""
        if not self.every:
            return None
        return (step // self.every + 1) * self.every

    def due(self, step: int) -> bool:
        """Whether the loop calls this operation at the end of a chunk at ``step``."""
        if self.every is None:
            return True
        return self.every > 0 and step % self.every == 0

    def __call__(self, ctx: Context) -> None:
        """Act at the end of a chunk."""

    def state(self) -> dict:
        """What a checkpoint must hold to continue this operation exactly (JSON and arrays)."""
        return {}

    def restore(self, state: dict) -> None:
        """Take back a :meth:`state` (before :meth:`start` with ``resumed=True``)."""

    def restore_missing(self) -> bool:
        """A checkpoint written before this operation existed holds no state of it: whether the
        run may go on without it (the operation then stands aside); False refuses the resume."""
        return False

    def summary(self) -> dict:
        """Entries for summary.json."""
        return {}

    def close(self, status: str) -> None:
        """The run ends (``status``: complete, unstable, interrupted, failed)."""
