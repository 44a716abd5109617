"""The checkpoint writer: at an interval in steps or wall time, and when a signal asks."""

from __future__ import annotations

import time

from .base import Context, Operation

#: in wall-time mode checkpoints fall on multiples of this many steps (or of the output
#: interval, if shorter), where the run always re-runs LAMMPS' set-up, written or not: the
#: trajectory does not depend on when the wall clock says to write
SYNC_STEPS = 1000


class RunInterrupted(Exception):
    """A signal stopped the run after a checkpoint; ``signum`` names it."""

    def __init__(self, signum: int, message: str):
        super().__init__(message)
        self.signum = signum


class CheckpointWriter(Operation):
    """Writes checkpoints (the state of the whole run) and answers signals.

    Parameters
    ----------
    interval : tuple or None
        ``("steps", n)``, ``("wall", seconds)`` or None (only on signals).
    output_every : int
        Steps between outputs (the wall-time mode's grid is no coarser).
    signals : SignalCatcher or None
        Its ``caught`` is the signal number received, or None.
    """

    name = "checkpoint"
    order = 100

    def __init__(self, interval, output_every: int, signals=None):
        self.interval = interval
        self.signals = signals
        if interval is None:
            self.every = None
        elif interval[0] == "steps":
            self.every = int(interval[1])
        else:
            self.every = min(output_every, SYNC_STEPS)
        self.wall_every = interval[1] if interval and interval[0] == "wall" else None
        self.written = 0
        self.seconds = 0.0  # wall time spent writing checkpoints
        self._last = time.monotonic()

    def due(self, step: int) -> bool:
        return True  # every chunk end: a signal is answered at once

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        if ctx.step >= sim.model.n_steps:
            return  # the run ends here: nothing left to continue
        on_grid = bool(self.every) and ctx.step % self.every == 0
        if on_grid:
            sim.request_setup()  # the same set-up whether written or not (see SYNC_STEPS)
        want = 0
        if on_grid and (self.wall_every is None or time.monotonic() - self._last >= self.wall_every):
            want = 1
        if self.signals is not None and self.signals.caught:
            want = 2
        if self.wall_every is not None or sim.rundir.size > 1:
            want = sim.agree(want)  # ranks decide together (their clocks and signals differ)
        if want == 0:
            return
        self.write(sim)
        if want == 2:
            self._stop(sim, ctx)

    def write(self, sim) -> None:
        t0 = time.perf_counter()
        sim.write_checkpoint()
        self.written += 1
        self.seconds += time.perf_counter() - t0
        self._last = time.monotonic()

    def _stop(self, sim, ctx: Context) -> None:
        signum = self.signals.caught if self.signals is not None and self.signals.caught else 15
        raise RunInterrupted(signum, f"interrupted by signal {signum} at step {ctx.step} (t = {ctx.t:.6g} s); "
                                     f"checkpoint written: continue with 'fibrelammps resume {sim.rundir.final}'")

    def state(self) -> dict:
        return {"written": self.written, "seconds": self.seconds}

    def restore(self, state: dict) -> None:
        self.written = int(state["written"])
        self.seconds = float(state["seconds"])

    def summary(self) -> dict:
        return {"checkpoints_written": self.written, "checkpoint_wall_time_s": self.seconds}
