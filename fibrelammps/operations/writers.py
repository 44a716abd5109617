"""Writers: lengths.csv, orientation.csv, breaks.csv, contacts.csv and the position in LAMMPS' dump."""

from __future__ import annotations

import math
import os

import numpy as np

from .base import Context, Operation
from .files import CsvFile, cut_back

LENGTH_COLUMNS = ("time_s", "n_fibres", "Ln_mm", "Lw_mm")
ORIENTATION_COLUMNS = ("time_s", "a_xx", "a_yy", "a_zz", "a_xy", "a_xz", "a_yz")
BREAK_COLUMNS = ("time_s", "fibre", "atom_a", "atom_b", "joint_atom", "radius_um")
CONTACT_COLUMNS = ("time_s", "min_between_D", "min_image_D", "n_pairs_below_0.9D", "n_pairs_below_0.5D",
                   "n_contacts", "max_pair_force_uN", "contact_dt_limit_s")


def length_averages(lengths: np.ndarray) -> tuple[int, float, float]:
    """(count, Ln = sum L / n, Lw = sum L^2 / sum L)."""
    n = len(lengths)
    s = float(np.sum(lengths))
    return n, s / n, float(np.sum(lengths**2)) / s


class _FileOperation(Operation):
    """An operation that owns one CSV file."""

    file: CsvFile

    def prepare(self, sim, resumed: bool) -> None:
        self.file.open(sim.rundir.path, sim.rundir.rank == 0)

    def state(self) -> dict:
        return {"file": self.file.state()}

    def restore(self, state: dict) -> None:
        self.file.restore(state["file"])

    def close(self, status: str) -> None:
        self.file.close()


class LengthsWriter(_FileOperation):
    """lengths.csv: number and number-/weight-average length of the fragments at every output."""

    name = "lengths"
    # the tables of an output describe the state its dump frame shows, which LAMMPS wrote at the
    # step's end: before the step's breakage check (20); a joint cut at an output step counts
    # from the next output
    order = 17

    def __init__(self, every: int):
        self.every = every
        self.file = CsvFile("lengths.csv", LENGTH_COLUMNS)

    def start(self, sim, resumed: bool) -> None:
        if not resumed:
            self(Context(sim, 0))

    def __call__(self, ctx: Context) -> None:
        sim = ctx.sim
        n, ln, lw = length_averages(sim.system.current().fragment_lengths(sim.model.segment_length))
        self.file.write(f"{ctx.t:.10g},{n},{ln:.10g},{lw:.10g}")


class OrientationWriter(_FileOperation):
    """orientation.csv: the per-segment (length-weighted) orientation tensor a_ij at every output.

    Written during the run so that alignment over time does not need the dump, which a long
    run's resume on another machine may not have (and which studies do not commit).
    """

    name = "orientation"
    order = 18  # (before the breakage check: see LengthsWriter)

    _PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))

    def __init__(self, every: int):
        self.every = every
        self.file = CsvFile("orientation.csv", ORIENTATION_COLUMNS)
        self.off = False

    def restore_missing(self) -> bool:
        # a run begun before the run wrote orientation.csv goes on without it (its dump has
        # the frames: fibrelammps.analysis.OrientationTensor derives the same table)
        self.every, self.off = 0, True
        return True

    def prepare(self, sim, resumed: bool) -> None:
        if not self.off:
            super().prepare(sim, resumed)

    def state(self) -> dict:
        return {"off": True} if self.off else super().state()

    def restore(self, state: dict) -> None:
        if state.get("off"):
            self.restore_missing()
        else:
            super().restore(state)

    def start(self, sim, resumed: bool) -> None:
        if not resumed:
            self(Context(sim, 0))

    def __call__(self, ctx: Context) -> None:
        from ..physics.geometry import bond_orientation_tensor

        x = ctx.x  # collective: before the rank test
        if not ctx.root:
            return
        a, _ = bond_orientation_tensor(x, ctx.sim.system.bonds, ctx.sim.system.box())
        self.file.write(f"{ctx.t:.10g}," + ",".join(f"{a[j, k]:.8g}" for j, k in self._PAIRS))


class BreaksWriter(_FileOperation):
    """breaks.csv: the rows the breakage check reports in ``ctx.events['breaks']``."""

    name = "breaks_file"
    order = 30

    def __init__(self):
        self.file = CsvFile("breaks.csv", BREAK_COLUMNS)

    def __call__(self, ctx: Context) -> None:
        for r in ctx.events.get("breaks", ()):
            self.file.write(f"{r['time_s']:.10g},{r['fibre']},{r['atom_a']},{r['atom_b']},{r['joint_atom']},"
                            f"{r['radius_um']:.6g}")


class ContactCensus(_FileOperation):
    """contacts.csv: closest approaches and the contact step limit at every output; warns once
    when contacts do not hold or the step exceeds twice the limit the forces carried set."""

    name = "contacts"
    order = 19  # (before the breakage check: see LengthsWriter)

    def __init__(self, every: int, params: dict, dt: float):
        self.every = every
        self.params = params
        self._dt = dt  # the run's step, s
        self.file = CsvFile("contacts.csv", CONTACT_COLUMNS)
        self.rows: list[dict] = []

    def start(self, sim, resumed: bool) -> None:
        if not resumed:
            self(Context(sim, 0))

    def __call__(self, ctx: Context) -> None:
        from ..physics.contacts import contact_census

        sim, c = ctx.sim, self.params
        x = ctx.x  # collective: before the rank test
        if not ctx.root:
            return
        cen = contact_census(x, sim.system.bonds, sim.system.box(), diameter=c["D"], A=c["A"], B=c["B"],
                             d_cut=c["d_cut"], zeta=sim.model.drag.zeta, ext=c["ext"], shift=c["shift"])
        row = dict(zip(CONTACT_COLUMNS, (ctx.t, cen.min_between_D, cen.min_image_D, cen.n_below_0p9, cen.n_below_0p5,
                                         cen.n_contacts, cen.max_pair_force_uN, cen.contact_dt_limit_s)))
        self.rows.append({k: float(v) for k, v in row.items()})
        self.file.write(",".join(f"{row[k]:.8g}" for k in CONTACT_COLUMNS))
        if cen.n_below_0p5:
            sim.warn_once("leak", f"contacts do not hold: {cen.n_below_0p5} segment pairs closer than 0.5 D at "
                          f"t = {ctx.t:.4g} s (closest {cen.min_D:.2f} D), fibres pass through each other; raise "
                          f"contact.A (now {sim.cfg.raw['contact.A']})")
        # the measured limit is a Gershgorin bound (exact for an isolated pair): runs are stable
        # somewhat above it, so warn from twice it on
        # (the explicit update's bound: the implicit step is stable beyond it)
        if sim.model.extras.get("integrator") != "implicit" and sim.model.dt > 2.0 * cen.contact_dt_limit_s:
            sim.warn_once("step", f"the contact forces carried at t = {ctx.t:.4g} s (largest pair "
                          f"{cen.max_pair_force_uN:.4g} uN) set a step limit of {cen.contact_dt_limit_s:.3g} s, "
                          f"below half the step {sim.model.dt:.3g} s: the run may go unstable; lower "
                          f"numerics.safety or set run.timestep")

    @property
    def last_dt_limit(self) -> float | None:
        """The step limit the contact forces set at the last output, s."""
        return self.rows[-1]["contact_dt_limit_s"] if self.rows else None

    def state(self) -> dict:
        return {**super().state(), "rows": list(self.rows)}

    def restore(self, state: dict) -> None:
        super().restore(state)
        self.rows = [dict(r) for r in state["rows"]]

    def summary(self) -> dict:
        """Run-wide extremes of contacts.csv."""
        rows = self.rows
        if not rows:
            return {"contacts": None}
        dt_lim = min(r["contact_dt_limit_s"] for r in rows)

        def finite(v):
            return v if math.isfinite(v) else None

        out = {
            "min_between_D": min(r["min_between_D"] for r in rows),
            "min_image_D": min(r["min_image_D"] for r in rows),
            "max_pairs_below_0.9D": max(r["n_pairs_below_0.9D"] for r in rows),
            "max_pairs_below_0.5D": max(r["n_pairs_below_0.5D"] for r in rows),
            "max_pair_force_uN": max(r["max_pair_force_uN"] for r in rows),
            "min_contact_dt_limit_s": dt_lim,
            "dt_over_contact_limit": self._dt / dt_lim,
            "outputs": len(rows),
        }
        return {"contacts": {k: finite(float(v)) for k, v in out.items()}}


class DumpFile(Operation):
    """Keeps the byte position of LAMMPS' trajectory dump, so that a resumed run cuts it back.

    A new dump writes a frame when its first run starts on an output step; the resumed dump
    is told to skip the frame that the file already holds (``dump_modify delay``). A run
    resumed where the dump is absent (a checkpoint carried to another machine without its
    bulk) starts a new dump at the resume: ``starts_s`` is then its first frame's time.
    """

    name = "dump"
    order = 5

    def __init__(self, dump_id: str = "traj", filename: str = "traj.lammpsdump"):
        self.dump_id = dump_id
        self.filename = filename
        self.size = 0
        self.starts_s = 0.0
        self._fresh = False  # resumed without the file: the dump begins again here

    def define_commands(self, every: int, append: bool = False) -> list[str]:
        """The LAMMPS commands that define the dump (the input's, and a re-definition)."""
        return [f"dump            {self.dump_id} all custom {every} {self.filename} id mol type xu yu zu i_frag",
                f"dump_modify     {self.dump_id} sort id format float %.10g" + (" append yes" if append else "")]

    def prepare(self, sim, resumed: bool) -> None:
        self.path = sim.rundir.path / self.filename
        self.root = sim.rundir.rank == 0
        # every rank decides alike (the run directory is shared by the ranks of one job)
        self._fresh = resumed and self.size > 0 and not self.path.exists()
        if self._fresh:
            self.starts_s = sim.step * sim.model.dt
            sim.warn_once("dump", f"{self.path.name} was not there to continue: a new dump starts at the resume, "
                          f"t = {self.starts_s:.6g} s (the frames before it are not in this run directory)")
        elif resumed and self.root and self.path.exists():
            cut_back(self.path, self.size)

    def lammps_commands(self, sim, resumed: bool) -> list[str]:
        if not resumed:
            return []
        # a new file takes the resume step's frame too (when it is an output step)
        return [f"dump_modify {self.dump_id} append yes delay {sim.step + (0 if self._fresh else 1)}"]

    def bytes_now(self) -> int:
        """The file's size now on rank 0 (0 elsewhere, and before the file exists)."""
        return os.path.getsize(self.path) if self.root and self.path.exists() else 0

    def cut_back(self, size: int) -> None:
        """Drop what the dump wrote after the file had ``size`` bytes (a chunk run again from
        its start, whose size :meth:`bytes_now` read; undumped first)."""
        if self.root and self.path.exists():
            cut_back(self.path, size)

    def __call__(self, ctx: Context) -> None:
        if self.root:
            self.size = os.path.getsize(self.path) if self.path.exists() else 0

    def state(self) -> dict:
        return {"bytes": self.size, "starts_s": self.starts_s}

    def restore(self, state: dict) -> None:
        self.size = int(state["bytes"])
        self.starts_s = float(state.get("starts_s", 0.0))  # (older checkpoints lack it)

    def summary(self) -> dict:
        return {"dump_starts_s": self.starts_s}
