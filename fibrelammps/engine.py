"""The engine: renders the input, drives LAMMPS through its Python module in chunks,
applies our Python callbacks, and keeps all of our own run state in one place.

Data flow: config -> model -> scene topology -> rendered input -> LAMMPS -> run dir.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from . import templates as tpl
from ._lammps import new_lammps
from .config import Config, ConfigError
from .model import Model, build_model
from .physics.hydro import RotationalFrictionForce
from .plugins import load_commands
from .rundir import RunDir, default_run_dir, now_iso, provenance, write_atomic, write_json
from .scenes import SCENES
from .scenes.base import Topology


class SimulationUnstable(RuntimeError):
    """The run left the stable regime; the message says why and what to change."""


@dataclass
class RunState:
    """Everything of ours that evolves during a run (a checkpoint captures this whole).

    Attributes
    ----------
    step : int
        Steps completed.
    bonds : (nb, 2) int array
        Current bonds as 0-based bead ids (tag - 1).
    rng : numpy Generator
        The run's random stream (after placement).
    records : list of dict
        Rows of lengths.csv.
    max_bond_strain : float
        Largest bond strain seen at any output, dimensionless.
    messages : list of str
        Warnings and notes of the run.
    """

    step: int = 0
    bonds: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    rng: np.random.Generator | None = None
    records: list = field(default_factory=list)
    max_bond_strain: float = 0.0
    messages: list = field(default_factory=list)
    strengths: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per joint (bead id), mm
    angles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), int))
    breaks: list = field(default_factory=list)  # rows of breaks.csv
    last_joint_alpha: np.ndarray | None = None  # joint angles at the previous check, rad
    max_joint_change: float = 0.0  # largest change of a joint angle between two checks, rad
    contact_rows: list = field(default_factory=list)  # rows of contacts.csv
    warned: set = field(default_factory=set)  # kinds of once-per-run warnings already given


CONTACT_COLUMNS = ("time_s", "min_between_D", "min_image_D", "n_pairs_below_0.9D", "n_pairs_below_0.5D",
                   "n_contacts", "max_pair_force_uN", "contact_dt_limit_s")


def length_averages(lengths: np.ndarray) -> tuple[int, float, float]:
    """(count, Ln = sum L / n, Lw = sum L^2 / sum L)."""
    n = len(lengths)
    s = float(np.sum(lengths))
    return n, s / n, float(np.sum(lengths**2)) / s


def scene_model(cfg: Config) -> Model:
    """The model of a config, with the stability limits its scene adds (contacts ...)."""
    model = build_model(cfg)
    extra = SCENES[cfg.values["scene"]].timestep_limits(cfg, model)
    return build_model(cfg, extra_limits=extra) if extra else model


class Simulation:
    """One run of a scene.

    Parameters
    ----------
    cfg : Config
        A resolved configuration (:func:`fibrelammps.config.resolve`).
    run_dir : path, optional
        Final run directory; default ``runs/<scene>-<hash>``.
    progress : bool
        Show a progress bar (simulated time, ETA).
    lammps_args : list of str
        Extra LAMMPS command-line arguments.
    topology : Topology, optional
        Use these bead chains instead of building the scene's (custom geometries).
    extra_commands : list of str, optional
        LAMMPS commands added after the model's fixes (loads, clamps, probes).
    """

    def __init__(self, cfg: Config, run_dir: Path | str | None = None, progress: bool = True, lammps_args=None,
                 topology=None, extra_commands=None):
        self.cfg = cfg
        self.scene = SCENES[cfg.values["scene"]]
        self.model: Model = scene_model(cfg)
        self.rundir = RunDir(Path(run_dir) if run_dir else default_run_dir(cfg))
        self.progress = progress
        self.lammps_args = list(lammps_args or [])
        self.state = RunState(rng=np.random.default_rng(self.model.seed))
        self.topology = topology if topology is not None else self.scene.build(cfg, self.model, self.state.rng)
        self.extra_commands = list(extra_commands or [])
        self.state.bonds = self.topology.bonds.copy()
        self.state.angles = self.topology.angles.copy()
        self.state.strengths = self.model.breakage.strengths(self.topology.n_atoms, self.state.rng)
        self.state.messages += self.model.timestep.warnings
        self._contact = self.scene.contact_parameters(cfg, self.model)  # None: no contacts to census
        self._contacts_fh = None
        self.lmp = None
        self._rotfric: RotationalFrictionForce | None = None
        self._tag_index = None
        self.started = None
        self._rate_now = self.model.phases()[0]["rate"]
        if self.rundir.size > 1 and self.rotfric_kind == "python":
            raise ConfigError(
                "hydro.rotational_friction_fix: the 'python' fix runs serial only; use 'plugin' under MPI"
            )

    # ------------------------------------------------------------------ input
    @property
    def rotfric_kind(self) -> str | None:
        """'python', 'plugin' or None (rotational friction off)."""
        if self.model.rotational is None:
            return None
        return self.cfg.values["hydro.rotational_friction_fix"]

    def plugin_names(self) -> list[str]:
        names = ["angle_fibre_bend"] if self.model.bending.style == "exact" else []
        if self.rotfric_kind == "plugin":
            names.append("fix_fibre_rotfric")
        if self.model.extras.get("integrator") == "implicit":
            names.append("fix_fibre_implicit")
        return names + self.scene.plugins(self.cfg)

    def template_context(self) -> dict:
        m = self.model
        l = m.segment_length
        angle_style, angle_coeff = m.bending.lammps_style()
        ctx = {
            "version": __version__,
            "scene": self.scene.name,
            "config_hash": self.cfg.physics_hash(),
            "plugin_loads": load_commands(self.plugin_names()),
            "data_file": "topology.data",
            "dump_file": "traj.lammpsdump",
            "bond_coeff": m.bonds.lammps_coeff(),
            "angle_style": angle_style,
            "angle_coeff": angle_coeff,
            "skin": f"{m.neighbor_skin(l):.10g}",
            "comm_cutoff": f"{1.5 * l + m.neighbor_skin(l):.10g}",
            "phases": [{"rate": f"{ph['rate']:.12g}", "steps": ph["steps"]} for ph in m.phases()],
            "seed": m.seed % 900000000 + 1,
            "zeta": f"{m.drag.zeta:.12g}",
            "integrator": m.extras.get("integrator", "explicit"),
            # the implicit fix decides the rebuilds itself (shear-aware check)
            "neigh_modify": ("delay 0 every 1000000000 check no" if m.extras.get("integrator") == "implicit"
                             else "delay 0 every 1 check yes"),
            "bend_K": f"{m.bending.K:.12g}",
            "implicit_tol": f"{m.extras.get('implicit_tolerance', 1e-6):.6g}",
            "rotational_friction": self.rotfric_kind or "none",
            "output_every": m.output_every,
            "dt": f"{m.dt:.12g}",
            "extra_commands": self.extra_commands,
        }
        ctx.update(self.scene.context(self.cfg, m))
        return ctx

    def render_input(self) -> str:
        return tpl.render(self.scene.template, **self.template_context())

    def write_inputs(self, folder: Path) -> str:
        m = self.model
        text = self.render_input()
        if self.rundir.rank != 0:  # rank 0 writes the run directory
            return text
        write_atomic(folder / "in.lammps", text)
        write_atomic(folder / "topology.data", tpl.data_file(self.topology, f"fibrelammps {self.scene.name}",
                                                                c_r=m.rotational.c_r if m.rotational else 0.0))
        write_atomic(folder / "config.toml", self.cfg.to_toml())
        return text

    # --------------------------------------------------------------- callbacks
    def current_topology(self) -> Topology:
        """The scene's beads with the bonds and angles that remain now (after breaks)."""
        t = self.topology
        return Topology(t.positions, t.molecule, self.state.bonds, self.state.angles, t.box, t.bead_mass)

    def _box(self) -> tuple:
        lo, hi, xy, yz, xz, _, _ = self.lmp.extract_box()
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], xy, xz, yz)

    def _rotfric_callback(self, caller, ntimestep, nlocal, tag, x, fext):
        # atoms are reordered by LAMMPS (sorting, migration): index them by tag
        idx = np.empty(self.topology.n_atoms, dtype=np.int64)
        idx[np.asarray(tag[:nlocal]) - 1] = np.arange(nlocal)
        f = self.lmp.numpy.extract_atom("f")[:nlocal]
        xs = np.asarray(x[:nlocal])
        fr_by_tag = self._rotfric.forces(xs[idx], f[idx], self._box(), self.shear_rate_now)
        fext[:nlocal] = fr_by_tag[np.asarray(tag[:nlocal]) - 1]

    @property
    def shear_rate_now(self) -> float:
        """Shear rate of the current phase, 1/s."""
        return self._rate_now

    # --------------------------------------------------------------- running
    def _start_lammps(self, folder: Path, setup: str):
        self.lmp = new_lammps(log=folder / "log.lammps", args=["-var", "driver", "1"] + self.lammps_args)
        self.lmp.commands_string(setup)
        if self.rotfric_kind == "python":
            rotc = self.current_topology().bond_rotational_friction(self.model.rotational.c_r)
            self._rotfric = RotationalFrictionForce(self.model.drag.zeta, self.state.bonds, rotc[self.state.bonds[:, 0]])
            self.lmp.set_fix_external_callback("rotfric", self._rotfric_callback, None)

    def _check(self, t: float, x: np.ndarray | None = None) -> float:
        """Stability check: finite positions, bond strain bounded; returns the largest strain.

        Measured on the gathered positions with the minimum image (LAMMPS' own bond/local
        compute between runs sees ghost images one deform remap behind).
        """
        from .physics.hydro import minimum_image

        if x is None:
            x = self._positions_by_tag()
        if not np.all(np.isfinite(x)):
            raise SimulationUnstable(
                f"positions became non-finite at t = {t:.6g} s; reduce run.timestep "
                f"(stability limit {self.model.timestep.stability_limit:.3g} s)"
            )
        b = self.state.bonds
        if len(b) == 0:
            return 0.0
        r = np.linalg.norm(minimum_image(x[b[:, 1]] - x[b[:, 0]], self._box()), axis=1)
        strain = float(np.max(np.abs(r / self.model.segment_length - 1.0)))
        if strain > 0.25 or not math.isfinite(strain):
            raise SimulationUnstable(
                f"a bond stretched by {100 * strain:.0f} % at t = {t:.6g} s: the run went unstable; reduce "
                f"run.timestep (stability limit {self.model.timestep.stability_limit:.3g} s) or "
                f"numerics.safety (now {self.model.timestep.safety:g})"
            )
        return strain

    def _record(self, t: float) -> dict:
        n, ln, lw = length_averages(self.current_topology().fragment_lengths(self.model.segment_length))
        row = {"time_s": t, "n_fibres": n, "Ln_mm": ln, "Lw_mm": lw}
        self.state.records.append(row)
        return row

    def run(self) -> Path:
        """Run the scene to the end; return the final run directory."""
        from tqdm import tqdm

        m = self.model
        self.started = now_iso()
        folder = self.rundir.create()
        text = self.write_inputs(folder)
        setup, _ = tpl.split_run(text)
        for w in self.state.messages:
            warnings.warn(w, stacklevel=2)
        status = "failed"
        t0 = time.perf_counter()
        root = self.rundir.rank == 0
        lengths_fh = open(folder / "lengths.csv" if root else os.devnull, "w")
        lengths_fh.write("time_s,n_fibres,Ln_mm,Lw_mm\n")
        contacts_fh = None
        if self._contact is not None:
            contacts_fh = open(folder / "contacts.csv" if root else os.devnull, "w")
            contacts_fh.write(",".join(CONTACT_COLUMNS) + "\n")
        self._contacts_fh = contacts_fh
        breaks_fh = None
        if m.breakage.active:
            breaks_fh = open(folder / "breaks.csv" if root else os.devnull, "w")
            breaks_fh.write("time_s,fibre,atom_a,atom_b,joint_atom,radius_um\n")
        bar = tqdm(total=m.duration, disable=not (self.progress and root), desc=f"{self.scene.name}",
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} s simulated [{elapsed}<{remaining}]")
        cwd = os.getcwd()
        try:
            os.chdir(folder)  # the input names its files relative to the run directory
            self._start_lammps(folder, setup)
            self._write_record(lengths_fh, self._record(0.0))
            self._census(0.0)
            every = m.output_every
            for k, ph in enumerate(m.phases()):
                if self.state.step >= ph["stop"]:
                    continue
                self._start_phase(k, ph)
                self._run_phase(ph, every, lengths_fh, bar, breaks_fh)
            status = "complete"
        except SimulationUnstable:
            status = "unstable"
            raise
        finally:
            os.chdir(cwd)
            bar.close()
            lengths_fh.close()
            for fh in (breaks_fh, contacts_fh):
                if fh is not None:
                    fh.close()
            wall = time.perf_counter() - t0
            self._finish(folder, status, wall)
            if self.lmp is not None:
                self.lmp.close()
                self.lmp = None
            if status != "complete":
                self.final_path = self.rundir.fail(status)
        self.final_path = self.rundir.commit()
        return self.final_path

    def _start_phase(self, k: int, ph: dict) -> None:
        """Switch the shear rate (a new fix deform measures tilt from the phase start)."""
        self._rate_now = ph["rate"]
        if k > 0:
            self.lmp.command("unfix flow")
            self.lmp.command(f"fix flow all deform 1 xy erate {ph['rate']:.12g} remap x flip yes")
        self._phase_fresh = True

    def _run_phase(self, ph: dict, every: int, lengths_fh, bar, breaks_fh=None) -> None:
        m = self.model
        while self.state.step < ph["stop"]:
            # chunks end at outputs, breakage checks and the phase end
            n = min(every - self.state.step % every, ph["stop"] - self.state.step)
            if m.breakage.active:
                n = min(n, m.breakage_every - self.state.step % m.breakage_every)
            pre = "yes" if self._phase_fresh else "no"
            self._phase_fresh = False
            try:
                self.lmp.command(f"run {n} start {ph['start']} stop {ph['stop']} pre {pre} post no")
            except Exception as exc:  # LAMMPS' own error: lost or stretched-apart atoms
                t_fail = (self.state.step + n) * m.dt
                first = str(exc).splitlines()[0]
                if "l_max" in first:  # the contact style's bond-length guard: too soft bonds
                    advice = ("contacts stretched a bond past 1.1 segment lengths: lower numerics.max_bond_strain "
                              f"(now {self.cfg.values['numerics.max_bond_strain']:g}; stiffer bonds) or contact.A")
                else:
                    advice = (f"the run went unstable: reduce run.timestep (stability limit "
                              f"{self.model.timestep.stability_limit:.3g} s) or numerics.safety")
                raise SimulationUnstable(f"LAMMPS stopped before t = {t_fail:.6g} s ({first}); {advice}") from None
            self.state.step += n
            t = self.state.step * m.dt
            x = self._positions_by_tag()
            self.state.max_bond_strain = max(self.state.max_bond_strain, self._check(t, x))
            if m.breakage.active and self.state.step % m.breakage_every == 0 and t >= m.extras["breakage_start"] - 1e-12:
                if self._break_joints(t, breaks_fh, x):
                    self._phase_fresh = True  # LAMMPS drops the deleted bonds at its next set-up
            if self.state.step % every == 0:
                self._write_record(lengths_fh, self._record(t))
                self._census(t, x)
            bar.update(min(t, m.duration) - bar.n)

    # --------------------------------------------------------------- breakage
    def _positions_by_tag(self) -> np.ndarray:
        """All bead positions ordered by tag, on every rank (collective)."""
        n = self.topology.n_atoms
        raw = self.lmp.gather_atoms("x", 1, 3)
        return np.ctypeslib.as_array(raw, shape=(n * 3,)).reshape(n, 3).copy()

    def _break_joints(self, t: float, breaks_fh, x: np.ndarray) -> int:
        """Cut the joints (beads) whose radius of curvature is below their strength; return the count."""
        from .physics.breakage import bead_angles

        st = self.state
        if len(st.bonds) == 0:
            return 0
        alpha = bead_angles(x, st.bonds, self._box())
        if st.last_joint_alpha is not None and len(st.last_joint_alpha) == len(alpha):
            st.max_joint_change = max(st.max_joint_change, float(np.max(np.abs(alpha - st.last_joint_alpha))))
        joints, cut = self.model.breakage.select(alpha, st.strengths, st.bonds, st.rng)
        if len(cut) == 0:
            st.last_joint_alpha = alpha
            return 0
        l = self.model.segment_length
        for j, k in zip(joints, cut):
            a, b = (int(v) for v in st.bonds[k])
            row = {"time_s": t, "fibre": int(self.topology.molecule[a]), "atom_a": a + 1, "atom_b": b + 1,
                   "joint_atom": int(j) + 1, "radius_um": 1e3 * l / alpha[j]}
            st.breaks.append(row)
            breaks_fh.write(f"{t:.10g},{row['fibre']},{a + 1},{b + 1},{j + 1},{row['radius_um']:.6g}\n")
        breaks_fh.flush()
        pairs = st.bonds[cut]
        keep = np.ones(len(st.bonds), bool)
        keep[cut] = False
        st.bonds = st.bonds[keep]
        # the beads of a cut bond lose their angle, so their angle changes by definition: measure
        # the next change from the angles of the new bond set
        st.last_joint_alpha = bead_angles(x, st.bonds, self._box())
        self._delete_bonds(pairs)
        return len(cut)

    def _delete_bonds(self, pairs: np.ndarray) -> None:
        """Delete bonds (0-based bead pairs) and the angles across them, in LAMMPS and here."""
        st = self.state
        cmds = []
        drop = np.zeros(len(st.angles), bool)
        for a, b in pairs:
            cmds += [f"group fl_brk id {a + 1} {b + 1}", "delete_bonds fl_brk bond 1 remove", "group fl_brk delete"]
            hit = (np.sum((st.angles == a) | (st.angles == b), axis=1) == 2) & ~drop
            for i, j, k in st.angles[hit]:
                cmds += [f"group fl_brk id {i + 1} {j + 1} {k + 1}", "delete_bonds fl_brk angle 1 remove",
                         "group fl_brk delete"]
            drop |= hit
        st.angles = st.angles[~drop]
        # special lists follow the new topology (pair exclusions of the bonded neighbours):
        # the last deletion rebuilds them
        cmds[-2] += " special"
        self.lmp.commands_list(cmds)
        self._refresh_properties()

    def _refresh_properties(self) -> None:
        """Per-bead seg flags, rotational friction and fragment ids after a topology change."""
        now = self.current_topology()
        seg = now.segment_flags()
        c_r = self.model.rotational.c_r if self.model.rotational else 0.0
        rotc = now.bond_rotational_friction(c_r)
        frag = now.fragment_ids()
        nlocal = self.lmp.extract_setting("nlocal")
        tags = np.asarray(self.lmp.numpy.extract_atom("id")[:nlocal]) - 1
        for name, values in (("i_seg", seg), ("d_rotc", rotc), ("i_frag", frag)):
            arr = self.lmp.numpy.extract_atom(name)
            arr[:nlocal] = values[tags]
        if self._rotfric is not None:
            self._rotfric.set_bonds(self.state.bonds, rotc[self.state.bonds[:, 0]])

    # --------------------------------------------------------------- contacts
    def _census(self, t: float, x: np.ndarray | None = None) -> None:
        """Closest approaches and the contact step limit at an output (contacts.csv)."""
        from .physics.contacts import contact_census

        c = self._contact
        if c is None:
            return
        if x is None:
            x = self._positions_by_tag()
        if self.rundir.rank != 0:
            return
        cen = contact_census(x, self.state.bonds, self._box(), diameter=c["D"], A=c["A"], B=c["B"],
                             d_cut=c["d_cut"], zeta=self.model.drag.zeta, ext=c["ext"], shift=c["shift"])
        row = dict(zip(CONTACT_COLUMNS, (t, cen.min_between_D, cen.min_image_D, cen.n_below_0p9, cen.n_below_0p5,
                                         cen.n_contacts, cen.max_pair_force_uN, cen.contact_dt_limit_s)))
        self.state.contact_rows.append(row)
        self._contacts_fh.write(",".join(f"{row[k]:.8g}" for k in CONTACT_COLUMNS) + "\n")
        self._contacts_fh.flush()
        if cen.n_below_0p5:
            self._warn_once("leak", f"contacts do not hold: {cen.n_below_0p5} segment pairs closer than 0.5 D at "
                            f"t = {t:.4g} s (closest {cen.min_D:.2f} D), fibres pass through each other; raise "
                            f"contact.A (now {self.cfg.raw['contact.A']})")
        # the measured limit is a Gershgorin bound (exact for an isolated pair): runs are stable
        # somewhat above it, so warn from twice it on
        if self.model.dt > 2.0 * cen.contact_dt_limit_s:
            self._warn_once("step", f"the contact forces carried at t = {t:.4g} s (largest pair "
                            f"{cen.max_pair_force_uN:.4g} uN) set a step limit of {cen.contact_dt_limit_s:.3g} s, "
                            f"below half the step {self.model.dt:.3g} s: the run may go unstable; lower "
                            f"numerics.safety or set run.timestep")

    def _warn_once(self, kind: str, msg: str) -> None:
        """Warn (and note in summary.json) the first time a kind of problem shows in a run."""
        if kind in self.state.warned:
            return
        self.state.warned.add(kind)
        self.state.messages.append(msg)
        warnings.warn(msg, stacklevel=3)

    def contact_summary(self) -> dict | None:
        """Run-wide extremes of contacts.csv (None without contacts)."""
        rows = self.state.contact_rows
        if not rows:
            return None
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
            "dt_over_contact_limit": self.model.dt / dt_lim,
            "outputs": len(rows),
        }
        return {k: finite(float(v)) for k, v in out.items()}

    def _write_record(self, fh, row):
        fh.write(f"{row['time_s']:.10g},{row['n_fibres']},{row['Ln_mm']:.10g},{row['Lw_mm']:.10g}\n")
        fh.flush()

    def _finish(self, folder: Path, status: str, wall: float) -> None:
        m = self.model
        if self.rundir.rank != 0:
            return
        steps = self.state.step
        summary = {
            "status": status,
            "scene": self.scene.name,
            "steps": steps,
            "dt_s": m.dt,
            "simulated_time_s": steps * m.dt,
            "wall_time_s": wall,
            "n_beads": self.topology.n_atoms,
            "n_fibres_initial": int(self.topology.molecule.max()),
            "segment_steps_per_s": self.topology.n_atoms * steps / wall if wall > 0 else None,
            "mpi_ranks": self.rundir.size,
            "max_bond_strain": self.state.max_bond_strain,
            "n_breaks": len(self.state.breaks),
            "n_fibres_final": len(self.current_topology().fragment_lengths(m.segment_length)),
            "breakage_check_every_steps": m.breakage_every if m.breakage.active else None,
            "breakage_max_joint_angle_change_per_check_rad": self.state.max_joint_change,
            "contacts": self.contact_summary(),
            "timestep_limits_s": m.timestep.limits,
            "timestep_limiting": m.timestep.limiting,
            "scene_info": self.topology.info,
            "messages": self.state.messages,
        }
        write_json(folder / "summary.json", summary)
        version = None
        if self.lmp is not None:
            version = str(self.lmp.version())
        write_json(folder / "provenance.json", provenance(self.cfg, m, version, self.started, now_iso(), status))
