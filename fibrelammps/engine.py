"""The engine: renders the input, starts LAMMPS (fresh or from a checkpoint) and runs the loop
that drives it in chunks and calls the operations (:mod:`fibrelammps.operations`) at their
intervals.

Data flow: config -> model -> scene topology -> rendered input -> LAMMPS -> run dir. The loop
knows only steps, phases of the shear-rate schedule and the operations' wishes; everything
else (breakage, writers, rotational friction, checks, progress, checkpoints) is an operation.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np

from . import __version__
from . import checkpoint as ckpt
from . import templates as tpl
from ._lammps import new_lammps
from .config import Config, ConfigError, same_settings
from .diagnosis import SimulationUnstable, diagnose
from .lock import RunLock
from .model import Model, build_model
from .operations import (BREAK_COLUMNS, CONTACT_COLUMNS, LENGTH_COLUMNS, AdaptiveStep, BreakageCheck, BreaksWriter,
                         CheckpointWriter, ContactCensus, Context, DumpFile, LengthsWriter, Operation,
                         OrientationWriter, ProgressBar, ImplicitSolverStats, PythonRotationalFriction, RunInterrupted,
                         StabilityCheck, length_averages)
from .plugins import load_commands
from .resources import check_resources
from .rundir import RunDir, default_run_dir, git_commit, now_iso, provenance, write_atomic, write_json
from .scenes import SCENES
from .scenes.base import Topology
from .signals import SignalCatcher
from .system import FibreSystem

__all__ = ["Simulation", "SimulationUnstable", "RunInterrupted", "scene_model", "length_averages",
           "CONTACT_COLUMNS", "LENGTH_COLUMNS", "BREAK_COLUMNS"]


def scene_model(cfg: Config) -> Model:
    """The model of a config, with the stability limits its scene adds (contacts ...)."""
    scene = SCENES[cfg.values["scene"]]
    model = build_model(cfg)
    extra = scene.timestep_limits(cfg, model)
    model = build_model(cfg, extra_limits=extra) if extra else model
    model.extras.update(scene.model_extras(cfg, model))
    return model


def _bead_ids(ids) -> bool:
    """Whether ``ids`` is a non-empty sequence of positive integers (LAMMPS atom IDs)."""
    if isinstance(ids, (str, bytes)):
        return False
    try:
        return len(ids) > 0 and all(int(i) == i and int(i) > 0 for i in ids)
    except (TypeError, ValueError):
        return False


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
        LAMMPS commands added after the model's fixes (loads, probes).
    clamp : list of int or "all", optional
        Bead IDs held out of the overdamped update (either integrator): they move with the flow
        only (stand still without shear). Use it, not ``fix setforce 0``: the implicit step's
        solve couples a bead to its neighbours, so a zeroed force does not hold it.
    operations : list of Operation, optional
        Operations added to the scene's (called at their intervals; saved in checkpoints).
    resume : bool
        Continue the interrupted run in the run directory from its checkpoint (if it has one).
    """

    def __init__(self, cfg: Config, run_dir: Path | str | None = None, progress: bool = True, lammps_args=None,
                 topology=None, extra_commands=None, operations=(), resume: bool = False, clamp=None):
        self.cfg = cfg
        self.scene = SCENES[cfg.values["scene"]]
        self.model: Model = scene_model(cfg)
        self.rundir = RunDir(Path(run_dir) if run_dir else default_run_dir(cfg))
        self.lammps_args = list(lammps_args or [])
        self.extra_commands = list(extra_commands or [])
        if clamp is not None and not (clamp == "all" or _bead_ids(clamp)):
            raise ValueError(f"clamp: bead IDs (positive integers) or 'all', got {clamp!r}")
        self.clamp = "union all" if clamp == "all" else ("id " + " ".join(str(int(i)) for i in clamp) if clamp else None)
        # (here, before anything is built: a scene that moves beads itself has its own mobile group)
        if self.clamp and self.scene.context(cfg, self.model).get("mobile_group", "all") != "all":
            raise ValueError(f"clamp: the {cfg.values['scene']} scene moves some beads itself; it takes no clamp")
        self.resume = resume
        if self.rundir.size > 1 and self.rotfric_kind == "python":
            raise ConfigError(
                "hydro.rotational_friction_fix: the 'python' fix runs serial only; use 'plugin' under MPI"
            )
        if topology is None:
            check_resources(cfg, self.model, self.rundir.final)  # before anything is allocated
        rng = np.random.default_rng(self.model.seed)
        self.topology = topology if topology is not None else self.scene.build(cfg, self.model, rng)
        # the scene's packed start settles at rest before t = 0; a given topology starts as given
        self.settle = self.model.extras.get("settle") if topology is None else None
        m = self.model
        self.system = FibreSystem(self.topology, m.rotational.c_r if m.rotational else 0.0)
        strengths = m.breakage.strengths(self.topology.n_atoms, rng)
        self.messages: list[str] = list(m.timestep.warnings)
        self.warned: set = set()
        self.step = 0
        self.phase = 0
        self.lmp = None
        self.signals = SignalCatcher()
        self.resumed_at: list[int] = []
        self._wall_before = 0.0  # wall time of earlier sessions of this run, s
        self._setup = True
        self._deform_start = 0  # the step at which the flow's fix deform was issued (its tilt's origin)
        self.step_before = 0  # the step the current chunk started from
        self._rate_now = m.phases()[0]["rate"]
        self.started = None
        self.commits: list = []  # the code's git commit in each session of the run
        self.operations = self._scene_operations(rng, strengths, progress) + list(operations)
        self.operations.sort(key=lambda op: op.order)  # stable: equal orders keep their order
        names = [op.name for op in self.operations]
        if len(set(names)) != len(names):
            raise ValueError(f"operation names must be unique (checkpoint keys): {names}")

    def _scene_operations(self, rng, strengths, progress) -> list[Operation]:
        m = self.model
        ops: list[Operation] = [StabilityCheck(), DumpFile(), LengthsWriter(m.output_every),
                                OrientationWriter(m.output_every)]
        if m.extras.get("integrator") == "implicit":
            ops.append(ImplicitSolverStats())
        if self.rotfric_kind == "python":
            ops.append(PythonRotationalFriction(m.drag.zeta))
        if m.breakage.active:
            ops += [BreakageCheck(m.breakage, m.breakage_every, m.extras["breakage_start"], strengths, rng),
                    BreaksWriter()]
        contact = self.scene.contact_parameters(self.cfg, m)
        if contact is not None:
            ops.append(ContactCensus(m.output_every, contact, m.dt))
        ops += self.scene.operations(self.cfg, m)
        ops += [AdaptiveStep(m.break_substeps, m.step_displacement),
                ProgressBar(progress), CheckpointWriter(self.cfg.values["run.checkpoint_interval"], m.output_every,
                                                        self.signals)]
        return ops

    def operation(self, name: str) -> Operation | None:
        """The operation of that name, or None."""
        return next((op for op in self.operations if op.name == name), None)

    # ------------------------------------------------------------------ input
    @property
    def rotfric_kind(self) -> str | None:
        """'python', 'plugin', 'implicit' or None (rotational friction off)."""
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
            "dump_commands": self.operation("dump").define_commands(m.output_every),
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
            "implicit_tol": f"{m.extras['implicit_tolerance']:.6g}",
            "implicit_scheme": m.extras.get("implicit_scheme", "euler"),
            "solve_error": (" error {:.6g} {:.10g}".format(*m.extras["solve_error"])
                            if m.extras.get("solve_error") else ""),
            "contact_newton": f"{m.extras['contact_newton']} {m.extras['contact_newton_tolerance']:.6g}",
            # with the adaptive step a bond past l_max is run again, not an error on one rank
            "implicit_stretch": "retry" if m.step_displacement is not None else "error",
            "rotational_friction": self.rotfric_kind or "none",
            "output_every": m.output_every,
            "dt": f"{m.dt:.12g}",
            "extra_commands": self.extra_commands,
            "mobile_group": "all",  # the beads the overdamped update moves (a scene may move some itself)
        }
        ctx.update(self.scene.context(self.cfg, m))
        if self.clamp:  # (a scene with its own mobile group takes none: checked in __init__)
            ctx["clamp"], ctx["mobile_group"] = self.clamp, "mobile"
        if self.settle is not None:
            ctx["settle"] = {"steps": self.settle["steps"], "dt": f"{self.settle['dt_s']:.12g}"}
        return ctx

    def render_input(self) -> str:
        return tpl.render(self.scene.template, **self.template_context())

    def _resume_setup(self, restart_file: str) -> str:
        """The set-up that reads a checkpoint: the phase it stopped in comes first."""
        ctx = self.template_context()
        ctx["phases"] = ctx["phases"][self.phase:]
        ctx["restart_file"] = restart_file
        setup, _ = tpl.split_run(tpl.render(self.scene.template, **ctx))
        return setup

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

    # --------------------------------------------------------------- helpers
    def current_topology(self) -> Topology:
        """The scene's beads with the bonds and angles that remain now (after breaks)."""
        return self.system.current()

    @property
    def shear_rate_now(self) -> float:
        """Shear rate of the current phase, 1/s."""
        return self._rate_now

    def request_setup(self) -> None:
        """Make the next chunk re-run LAMMPS' set-up (after a topology change or a checkpoint)."""
        self._setup = True

    def warn_once(self, kind: str, msg: str) -> None:
        """Warn (and note in summary.json) the first time a kind of problem shows in a run."""
        if kind in self.warned:
            return
        self.warned.add(kind)
        self.messages.append(msg)
        if self.rundir.rank == 0:  # every rank sees the same problem; one says it
            warnings.warn(msg, stacklevel=3)

    def contact_dt_limit(self) -> float | None:
        """The contact step limit measured at the last output, s (None without contacts)."""
        census = self.operation("contacts")
        return census.last_dt_limit if census is not None else None

    def agree(self, value: int) -> int:
        """The largest ``value`` over all ranks (serial: ``value``). Collective.

        Each rank puts its value on its own atoms through an internal variable; a reduce over
        the atoms is LAMMPS' allreduce.
        """
        if self.rundir.size == 1:
            return value
        self.lmp.set_internal_variable("fl_flag", float(value))
        return int(round(self.lmp.extract_compute("fl_agree", 0, 0)))

    # --------------------------------------------------------------- running
    def run(self) -> Path:
        """Run the scene to the end (or continue it from its checkpoint); return the final run
        directory. Raises SimulationUnstable, RunInterrupted (checkpoint written) or RunLocked."""
        lock = RunLock(self.rundir.final, self.rundir.rank, self.rundir.size).acquire()
        if lock.note and self.rundir.rank == 0:
            print(f"fibrelammps: note: {lock.note}", flush=True)
        try:
            return self._run_locked(lock)
        finally:
            lock.release()

    def _run_locked(self, lock: RunLock) -> Path:
        if self.rundir.rank != 0:
            lock.wait_ready()
        found = ckpt.find(self.rundir.path) if self.resume else None
        self.started = now_iso()
        commit_now = git_commit()  # the code of this session (provenance: one per session)
        folder = self.rundir.create(fresh=found is None)
        lock.mark_ready()
        if found is not None:
            self._restore(ckpt.load(found))
            if not (folder / "topology.data").exists():  # a checkpoint carried here without the run's bulk
                self.write_inputs(folder)
        else:
            self.write_inputs(folder)
        self.commits = [*self.commits, commit_now]
        if self.rundir.rank == 0:  # every rank has the same warnings; one says them
            for w in self.messages if found is None else self.model.timestep.warnings:
                warnings.warn(w, stacklevel=3)
        status = "failed"
        self._t_session = t0 = time.perf_counter()
        cwd = os.getcwd()
        try:
            with self.signals:
                os.chdir(folder)  # the input names its files relative to the run directory
                for op in self.operations:
                    op.prepare(self, resumed=found is not None)
                self._start_lammps(folder, found)
                for op in self.operations:
                    op.start(self, resumed=found is not None)
                self._loop()
            status = "complete"
        except SimulationUnstable:
            status = "unstable"
            raise
        except RunInterrupted:
            status = "interrupted"
            raise
        finally:
            os.chdir(cwd)
            for op in self.operations:
                op.close(status)
            self._finish(folder, status, self._wall_before + time.perf_counter() - t0)
            if status != "complete":
                self._close_lammps()
            if status not in ("complete", "interrupted"):
                self.final_path = self.rundir.fail(status)
        if self.rundir.rank == 0:
            ckpt.discard(folder)  # a complete run has nothing to continue
        self.final_path = self.rundir.commit()
        # no rank leaves before rank 0 has written and committed: under mpich's launcher a rank
        # that exits ends the others (see _lammps.mpi_finalize)
        self.agree(0)
        self._close_lammps()
        return self.final_path

    def _close_lammps(self) -> None:
        if self.lmp is not None:
            self.lmp.close()
            self.lmp = None

    def _start_lammps(self, folder: Path, found: Path | None) -> None:
        args = ["-var", "driver", "1"] + self.lammps_args
        if found is None:
            setup, _ = tpl.split_run(self.render_input())
            self.lmp = new_lammps(log=folder / "log.lammps", args=args)
        else:
            setup = self._resume_setup(os.path.relpath(found / ckpt.RESTART, folder))
            self.lmp = new_lammps(log=None, args=args)
            self.lmp.command(f"log {folder / 'log.lammps'} append")
        self.system.lmp = self.lmp
        try:
            self.lmp.commands_string(setup)
            if found is not None:
                self.system.scatter_positions(self._positions)
            for op in self.operations:
                self.lmp.commands_list(op.lammps_commands(self, resumed=found is not None))
            if self.rundir.size > 1:  # see agree(); defined before the first run's init
                self.lmp.commands_list(["variable fl_flag internal 0", "variable fl_flag_atom atom v_fl_flag",
                                        "compute fl_agree all reduce max v_fl_flag_atom"])
        except Exception as exc:
            raise self._lammps_error(exc, self.step) from None

    def _loop(self) -> None:
        """Run chunk by chunk; a chunk ends where an operation or the phase schedule asks."""
        phases = self.model.phases()
        total = self.model.n_steps
        while self.step < total:
            k = next(i for i, ph in enumerate(phases) if self.step < ph["stop"])
            if k != self.phase:  # (a checkpoint written before the switch came at a chunk's end)
                self._switch_phase(k, phases[k])
            ph = phases[k]
            stops = [ph["stop"]] + [op.next_stop(self.step) for op in self.operations]
            stop = min(s for s in stops if s is not None)
            self.step_before = self.step
            try:
                d = self._run_chunk(ph, stop)
            except SimulationUnstable:
                raise
            except Exception as exc:  # LAMMPS' own error: lost or stretched-apart atoms, a style's guard
                raise self._lammps_error(exc, stop) from None
            self.step = stop
            if stop == ph["stop"] and k + 1 < len(phases):
                # the next rate step begins here, before the operations (and a checkpoint) act: a
                # continued run then starts in it, with its fix deform in the checkpoint (LAMMPS
                # gives a checkpoint's fix state to every fix of that ID defined before the
                # session's first set-up, so a switch there would take back the old tilt origin)
                self._switch_phase(k + 1, phases[k + 1])
            ctx = Context(self, stop)
            if d is not None:
                ctx.events["step_displacement_mm"] = d
            for op in self.operations:
                if op.due(stop):
                    op(ctx)

    def _run_chunk(self, ph: dict, stop: int) -> float | None:
        """Run the steps up to ``stop``; return the largest displacement of a bead relative to the
        flow in one (sub-)step of it (mm; None without the implicit step).

        With the adaptive step, a chunk in which a bead moved farther than REJECT times
        numerics.step_displacement (:mod:`~fibrelammps.operations.adaptive`) is run again from its start in more sub-steps: the step
        linearised its contacts where they stood, and one that goes that far can carry a pair
        through (measured in the paper cell: a 2.4e-4 s step that moved a bead 3.2 D stretched a
        bond past l_max in the next). A chunk in which a bond went past l_max (the contact style
        records one it meets, and the fix checks every bond at each step's end and stands still
        after one: ``stretch retry``, reduced over the ranks) is run again in at least twice the
        sub-steps too. The break rule and the controller of the next chunk keep such
        repeats rare.
        """
        solver = self.operation("implicit_solver")
        step = self.operation("adaptive_step")
        snap = self.system.snapshot() if solver is not None and step.bound is not None else None
        if snap is not None:
            snap["dump_bytes"] = self.operation("dump").bytes_now()
        while True:
            if step.substeps > 1:
                self._run_substeps(stop, step.substeps)
            else:
                pre = "yes" if self._setup else "no"
                self._setup = False
                self.lmp.command(f"run {stop - self.step} start {self._deform_start} stop {ph['stop']} pre {pre} post no")
            if solver is None:
                return None
            d = solver.displacement(self)
            # (only with the adaptive step: the fix's stretch retry)
            stretched, overlap = solver.stretched(self), solver.overlap(self)
            if stretched > 0.0 or overlap > 0.0:
                if snap is None or not step.retry(d, stretched=stretched > 0.0, overlap=overlap > 0.0):
                    what = (f"a bond stretched to {stretched:.4g} mm, past l_max" if stretched > 0.0 else
                            f"a step carried a contact pair {overlap:.2f} D into its partner (past D/2)")
                    raise diagnose(f"{what}, in {step.substeps} sub-steps per step", stop, self.model, self.cfg,
                                   self.contact_dt_limit(), substeps=step.substeps)
            elif snap is None or not step.retry(d):
                return d
            self._restore_chunk_start(snap, ph)

    def _restore_chunk_start(self, snap: dict, ph: dict) -> None:
        """Back to the start of the chunk: positions, images and tilt, LAMMPS' step and clock, the
        dump file (a frame the chunk wrote goes), and the flow (fix deform issued anew: a flip it
        has pending belongs to the chunk undone)."""
        dump = self.operation("dump")
        self.lmp.command(f"undump {dump.dump_id}")
        dump.cut_back(snap["dump_bytes"])
        self.system.restore_snapshot(snap)
        self.lmp.commands_list([*self._clock_to(self.step), self._flow_command(ph["rate"])])
        # only rank 0 knows the file, and every rank must issue the same commands
        if self.agree(int(snap["dump_bytes"] == 0) if self.rundir.rank == 0 else 0):
            # the run's first chunk: its t = 0 frame, written by the chunk's set-up, went too
            self.lmp.command("run 0 post no")
            dump(Context(self, self.step))
        else:  # the file holds this step's frame already
            self.lmp.command(f"dump_modify {dump.dump_id} delay {self.step + 1}")
        self._deform_start = self.step
        self._setup = True

    def _run_substeps(self, stop: int, m: int) -> None:
        """Run the steps up to ``stop`` as m sub-steps each; LAMMPS' step counter and clock are
        then put back on the run's own steps, so that schedules, the flow's tilt (fix deform
        measures it from its phase's start step) and the outputs stay as they are.

        LAMMPS resets its step counter only without a dump, so the dump is defined anew
        (appending); a chunk that ends on an output step writes that frame at once (run 0), before
        the operations act on the step, as an unbroken run does.
        """
        dt = self.model.dt
        cmds = [f"undump {self.operation('dump').dump_id}", f"timestep {dt / m:.12g}",
                f"run {(stop - self.step) * m} pre yes post no", f"timestep {dt:.12g}", *self._clock_to(stop)]
        if stop % self.model.output_every == 0:
            cmds.append("run 0 post no")
        self.lmp.commands_list(cmds)
        self._setup = True

    def _clock_to(self, step: int) -> list[str]:
        """LAMMPS' step counter and clock to the run's ``step``, and the dump defined again
        (appending): LAMMPS resets its counter only while no dump is defined (undump first)."""
        return [f"reset_timestep {step} time {step * self.model.dt:.12g}",
                *self.operation("dump").define_commands(self.model.output_every, append=True)]

    def _switch_phase(self, k: int, ph: dict) -> None:
        """Switch the shear rate (a new fix deform measures tilt from the phase start)."""
        self.phase = k
        self._rate_now = ph["rate"]
        self.lmp.command(self._flow_command(ph["rate"]))
        self._deform_start = ph["start"]
        self._setup = True

    @staticmethod
    def _flow_command(rate: float) -> str:
        """fix deform issued anew (its tilt's origin is now). The same ID replaces it in its place
        in the fix list: before the overdamped update's fix, whose end of step brings the ghosts
        to the remapped positions (unfix and fix would move it behind, and a continued run, whose
        input defines it first, would then differ)."""
        return f"fix flow all deform 1 xy erate {rate:.12g} remap x flip yes"

    def _lammps_error(self, exc: Exception, step: int) -> SimulationUnstable:
        import re

        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        at = re.search(r"at step (\d+)", first)  # LAMMPS names the step for lost bond atoms
        step = int(at.group(1)) if at else step
        return diagnose(f"LAMMPS stopped ({first})", step, self.model, self.cfg, self.contact_dt_limit())

    # ------------------------------------------------------------ checkpoints
    def checkpoint_state(self) -> dict:
        """Everything of ours a checkpoint holds (the LAMMPS state goes into its restart file)."""
        return {
            "step": self.step,
            "time_s": self.step * self.model.dt,
            "written": now_iso(),
            "phase": self.phase,
            "deform_start": self._deform_start,
            "wall_s": self._wall_before + time.perf_counter() - self._t_session,
            "started": self.started,
            "commits": list(self.commits),
            "messages": list(self.messages),
            "warned": sorted(self.warned),
            "resumed_at": list(self.resumed_at),
            "config": self.cfg.to_toml(),
            "system": self.system.state(),
            "operations": {op.name: op.state() for op in self.operations},
        }

    def write_checkpoint(self) -> Path:
        """Write a checkpoint of the run now (collective); the next chunk re-runs the set-up.

        The positions are stored too, as LAMMPS holds them after write_restart: reading a
        restart file maps them through box coordinates, which changes their last bits, and a
        dense contact network amplifies that to visible differences within a few hundred steps.
        """
        root = self.rundir.rank == 0
        new = ckpt.begin(self.rundir.path, root)
        self.lmp.command(f"write_restart {new / ckpt.RESTART}")
        self._setup = True  # write_restart re-initialised LAMMPS
        state = self.checkpoint_state()
        state["positions"] = self.system.positions()
        return ckpt.finish(self.rundir.path, state, root)

    def _restore(self, state: dict) -> None:
        if not same_settings(state["config"], self.cfg):
            raise ConfigError(f"{self.rundir.path}: its checkpoint was written with another config; resume it with "
                              f"'fibrelammps resume {self.rundir.final}' or start again with --force")
        self.started = state["started"]
        self.commits = list(state.get("commits", []))  # (older checkpoints lack it)
        self.step = int(state["step"])
        self.phase = int(state["phase"])
        self._deform_start = int(state.get("deform_start", self.model.phases()[self.phase]["start"]))
        self._rate_now = self.model.phases()[self.phase]["rate"]
        self._wall_before = float(state["wall_s"])
        self.messages = list(state["messages"])
        self.warned = set(state["warned"])
        self.resumed_at = list(state["resumed_at"]) + [self.step]
        self.system.restore(state["system"])
        self._positions = np.asarray(state["positions"], float)
        saved = state["operations"]
        missing = [op.name for op in self.operations if op.name not in saved and not op.restore_missing()]
        if missing:
            raise ConfigError(f"{self.rundir.path}: its checkpoint lacks the state of {', '.join(missing)}; "
                              f"start again with --force")
        for op in self.operations:
            if op.name in saved:
                op.restore(saved[op.name])

    # ----------------------------------------------------------------- summary
    def _finish(self, folder: Path, status: str, wall: float) -> None:
        m = self.model
        if self.rundir.rank != 0:
            return
        steps = self.step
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
            "max_bond_strain": 0.0,
            "n_breaks": 0,
            "n_fibres_final": len(self.current_topology().fragment_lengths(m.segment_length)),
            "breakage_check_every_steps": m.breakage_every if m.breakage.active else None,
            "breakage_max_joint_angle_change_per_check_rad": 0.0,
            "contacts": None,
            "resumed_at_steps": self.resumed_at,
            # the packed cell's settling at rest before t = 0 (couette; None: none)
            "settle": self.settle,
        }
        for op in self.operations:
            summary.update(op.summary())
        summary.update({
            "timestep_limits_s": m.timestep.limits,
            "timestep_limiting": m.timestep.limiting,
            "scene_info": self.topology.info,
            "messages": self.messages,
        })
        write_json(folder / "summary.json", summary)
        version = None
        if self.lmp is not None:
            version = str(self.lmp.version())
        write_json(folder / "provenance.json", provenance(self.cfg, m, version, self.started, now_iso(), status,
                                                             self.commits))
