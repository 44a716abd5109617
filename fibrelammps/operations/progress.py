"""The progress bar: simulated time and the time left."""

from __future__ import annotations

from .base import Context, Operation


class ProgressBar(Operation):
    """A tqdm bar over simulated time (rank 0; off when ``enabled`` is false)."""

    name = "progress"
    order = 90

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar = None

    def start(self, sim, resumed: bool) -> None:
        from tqdm import tqdm

        m = sim.model
        self.bar = tqdm(total=m.duration, initial=min(sim.step * m.dt, m.duration),
                        disable=not (self.enabled and sim.rundir.rank == 0), desc=sim.scene.name,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} s simulated "
                                   "[{elapsed}<{remaining}]")

    def __call__(self, ctx: Context) -> None:
        self.bar.update(min(ctx.t, ctx.sim.model.duration) - self.bar.n)

    def close(self, status: str) -> None:
        if self.bar is not None:
            self.bar.close()
