"""Runs that survive: SIGKILL at random moments and resume, signals, the run lock, and an
operation added without touching the loop."""

import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from conftest import make_cfg
from fibrelammps import checkpoint as ckpt
from fibrelammps.analysis.dump import read_dump
from fibrelammps.engine import RunInterrupted, Simulation, scene_model
from fibrelammps.operations import Operation
from fibrelammps.rundir import BULK, carry_files, partial_dir

MPIRUN = Path(sys.executable).with_name("mpirun")

# a small packed couette cell whose joints break from the start (per-check draws use the RNG at
# every check), with a checkpoint every 300 steps (the run has 8936)
CELL = ["couette", "--quiet", "--set", "fibres.count=40", "--set", "fibres.length=0.5 mm",
        "--set", "run.duration=0.008 s", "--set", "run.output_interval=0.001 s",
        "--set", "breakage.model=probabilistic", "--set", "breakage.sampling=per_check",
        "--set", "breakage.max_radius=600 um", "--set", "run.checkpoint_interval=300",
        # the explicit update (the implicit step's resume tests below set theirs; a later --set wins)
        "--set", "numerics.integrator=explicit"]
OUTPUTS = ("lengths.csv", "orientation.csv", "breaks.csv", "contacts.csv", "traj.lammpsdump")
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


SHORT = [*CELL, "--set", "run.duration=0.004 s"]  # the last --set wins


def _cli(out, *args, ranks=1):
    cmd = [sys.executable, "-m", "fibrelammps.cli", "run", *args, "--out", str(out)]
    if ranks > 1:
        cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", str(ranks), *cmd]
    return cmd


def _run(cmd, cwd):
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return r


def _descendants(pid):
    """pid and every process below it (mpirun's ranks sit in process groups of their own)."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def _kill_tree(p):
    pids = _descendants(p.pid)
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    # wait until the killed processes are gone (or zombies): a rank still dying holds the lock
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        live = []
        for pid in pids:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except (OSError, IndexError):
                continue
            if state not in ("Z", "X"):
                live.append(pid)
        if not live:
            return
        time.sleep(0.05)


def _wait_for_checkpoint(run, p, limit):
    """Until the run has a checkpoint (its first, or the one it resumed from), it ended, or limit s."""
    deadline = time.monotonic() + limit
    ck = partial_dir(run) / ckpt.CURRENT
    while time.monotonic() < deadline and p.poll() is None and not ck.exists():
        time.sleep(0.02)


def _kill_and_resume(tmp_path, name, seed, kills, ranks=1, cell=CELL):
    """SIGKILL the run at seeded random moments after it has a checkpoint, rerun the same command
    each time; the stdout of every start. (The moments count from the checkpoint, not from the
    start: on a loaded machine the set-up's share of the wall time varies, and a kill before the
    first checkpoint restarts from scratch, which a continued run is not.)"""
    rng = random.Random(seed)
    ref = tmp_path / "ref"
    t0 = time.monotonic()
    _run(_cli(ref, *cell, ranks=ranks), tmp_path)
    wall = time.monotonic() - t0
    said = []
    for _ in range(kills):
        p = subprocess.Popen(_cli(tmp_path / name, *cell, ranks=ranks), cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)
        _wait_for_checkpoint(tmp_path / name, p, 2.0 * wall + 60.0)
        time.sleep(rng.uniform(0.05, 0.3) * wall)
        _kill_tree(p)
        out, _ = p.communicate()
        said.append(out)
    said.append(_run(_cli(tmp_path / name, *cell, ranks=ranks), tmp_path).stdout)
    return ref, tmp_path / name, said


def _same_outputs(a, b):
    for f in OUTPUTS:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_killed_runs_resume_to_the_uninterrupted_result(tmp_path):
    ref, out, said = _kill_and_resume(tmp_path, "killed", seed=12, kills=4)
    assert sum("continuing the interrupted run from its checkpoint" in s for s in said) >= 3
    assert len((ref / "breaks.csv").read_text().splitlines()) > 5  # joints did break
    _same_outputs(ref, out)  # byte for byte: no row lost or doubled, the same trajectory
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["resumed_at_steps"]
    # provenance names the code of every session: the one that started it first
    prov = json.loads((out / "provenance.json").read_text())
    assert len(prov["git_commit_by_session"]) == len(summary["resumed_at_steps"]) + 1
    assert prov["git_commit"] == prov["git_commit_by_session"][0]
    assert not (out / "checkpoint").exists() and not partial_dir(out).exists()
    assert not (tmp_path / f".{out.name}.lock").exists()


@pytest.mark.skipif(not MPIRUN.exists() and not shutil.which("mpirun"), reason="no mpirun")
def test_killed_runs_resume_under_two_ranks(tmp_path):
    ref, out, said = _kill_and_resume(tmp_path, "killed", seed=5, kills=2, ranks=2, cell=SHORT)
    assert any("continuing the interrupted run" in s for s in said)
    assert json.loads((out / "summary.json").read_text())["mpi_ranks"] == 2
    _same_outputs(ref, out)


def summary_dt(run):
    return json.loads((run / "summary.json").read_text())["dt_s"]


def test_a_run_carried_without_its_bulk_continues_elsewhere_to_the_same_tables(tmp_path):
    """A session's end: the run is stopped, only its carry files travel (a commit), and a clean
    checkout in another place continues it with the same command."""
    ref = tmp_path / "ref"
    t0 = time.monotonic()
    _run(_cli(ref, *CELL), tmp_path)
    wall = time.monotonic() - t0
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    p = subprocess.Popen(_cli(here / "run", *CELL), cwd=here, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=ENV, start_new_session=True)
    _wait_for_checkpoint(here / "run", p, 2.0 * wall + 60.0)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 143, err
    part = partial_dir(here / "run")
    stopped_at = ckpt.info(ckpt.find(part))["time_s"]
    carried = carry_files(part)
    assert not {f.name for f in carried} & set(BULK) and any(f.name == ckpt.RESTART for f in carried)
    for f in carried:
        dest = there / part.name / f.relative_to(part)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest)
    r = _run(_cli(there / "run", *CELL), there)
    assert "continuing the interrupted run" in r.stdout
    out = there / "run"
    # the stop checkpoint re-initialised LAMMPS where the reference ran on (neighbour order, so
    # the last bits, which the dense contacts amplify to ~1e-6 within 8000 steps): the same
    # breaks, tables equal to that
    for f in ("lengths.csv", "breaks.csv", "topology.data"):
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f
    assert len((ref / "breaks.csv").read_text().splitlines()) > 5
    for f in ("orientation.csv", "contacts.csv"):
        a, b = np.loadtxt(out / f, delimiter=",", skiprows=1), np.loadtxt(ref / f, delimiter=",", skiprows=1)
        assert a.shape == b.shape and np.allclose(a, b, rtol=1e-4, atol=1e-5), f
    # the dump begins again at the resume: the reference's frames from there on
    new, old = read_dump(out / "traj.lammpsdump"), read_dump(ref / "traj.lammpsdump")
    assert 0 < len(new.steps) < len(old.steps)
    np.testing.assert_array_equal(new.steps, old.steps[-len(new.steps):])
    assert new.steps[0] * summary_dt(out) >= stopped_at - 1e-12
    np.testing.assert_allclose(new.positions(), old.positions()[-len(new.steps):], atol=1e-4)  # mm
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["dump_starts_s"] == pytest.approx(stopped_at)
    assert any("a new dump starts at the resume" in m for m in summary["messages"])


def test_a_run_interrupted_under_an_older_version_continues(tmp_path):
    """A checkpoint written before a setting and an output existed (here: its config without
    numerics.contact_newton_tolerance, as if that key were new, and no orientation writer's
    state): the same command continues it, the setting at its default, and the output it lacks
    stands aside."""
    ref = tmp_path / "ref"
    t0 = time.monotonic()
    _run(_cli(ref, *CELL), tmp_path)
    wall = time.monotonic() - t0
    p = subprocess.Popen(_cli(tmp_path / "old", *CELL), cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)
    _wait_for_checkpoint(tmp_path / "old", p, 2.0 * wall + 60.0)
    _kill_tree(p)
    p.communicate()
    part = partial_dir(tmp_path / "old")
    point = ckpt.find(part)
    assert point is not None

    def older(text):
        assert "contact_newton_tolerance = 0.2" in text  # the default
        return "".join(ln for ln in text.splitlines(keepends=True) if not ln.startswith("contact_newton_tolerance"))

    (part / "config.toml").write_text(older((part / "config.toml").read_text()))
    st = json.loads((point / "state.json").read_text())
    st["config"] = older(st["config"])
    del st["operations"]["orientation"]
    (point / "state.json").write_text(json.dumps(st))
    (part / "orientation.csv").unlink()
    r = _run(_cli(tmp_path / "old", *CELL), tmp_path)
    assert "continuing the interrupted run" in r.stdout
    out = tmp_path / "old"
    for f in ("lengths.csv", "breaks.csv", "contacts.csv", "traj.lammpsdump"):
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f
    assert not (out / "orientation.csv").exists()


def test_same_config_and_seed_give_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _run(_cli(a, *SHORT), tmp_path)
    _run(_cli(b, *SHORT), tmp_path)
    for f in ("lengths.csv", "breaks.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert len((a / "breaks.csv").read_text().splitlines()) > 3


# ------------------------------------------------------------------ signals
SHEAR = ["shear-cell", "--quiet", "--set", "run.duration=0.6 s", "--set", "run.output_interval=0.05 s",
         "--set", "run.checkpoint_interval=off", "--set", "numerics.integrator=explicit"]  # (long enough to signal)


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_writes_a_checkpoint_and_exits_with_its_status(tmp_path, sig, status):
    out = tmp_path / "run"
    p = subprocess.Popen(_cli(out, *SHEAR), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=ENV)
    assert p.stdout.readline().startswith("scene shear-cell")  # set up, running
    time.sleep(1.0)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == status, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"interrupted by signal {int(sig)}" in lines[0]
    assert "fibrelammps resume" in lines[0] and "Traceback" not in err
    part = partial_dir(out)
    point = ckpt.find(part)
    assert point is not None and ckpt.info(point)["step"] > 0
    assert json.loads((part / "summary.json").read_text())["status"] == "interrupted"
    if sig == signal.SIGTERM:  # and it continues to the end
        r = subprocess.run([sys.executable, "-m", "fibrelammps.cli", "resume", str(out), "--quiet"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=600, env=ENV)
        assert r.returncode == 0, r.stderr
        assert "continuing the interrupted run" in r.stdout
        rows = (out / "lengths.csv").read_text().splitlines()
        times = [float(row.split(",")[0]) for row in rows[1:]]
        assert len(times) == 13 and np.allclose(np.diff(times), 0.05)  # every row once


# --------------------------------------------------------------------- lock
def test_a_live_lock_refuses_a_second_writer(tmp_path):
    out = tmp_path / "run"
    lock = tmp_path / ".run.lock"
    lock.write_text(f"{socket.gethostname()} {os.getpid()}\n")  # this test process is alive
    r = subprocess.run(_cli(out, *SHEAR), cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "another fibrelammps run" in lines[0] and str(os.getpid()) in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".run.lock"]  # nothing written


def test_a_stale_lock_is_taken_over_with_a_note(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".run.lock").write_text(f"{socket.gethostname()} {dead.pid}\n")
    r = subprocess.run(_cli(tmp_path / "run", "shear-cell", "--quiet", "--set", "run.duration=0.05 s",
                            "--set", "run.output_interval=0.05 s"),
                       cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 0, r.stderr
    assert "took over a stale lock" in r.stdout and f"pid {dead.pid} is gone" in r.stdout
    assert not (tmp_path / ".run.lock").exists()


def test_a_host_pid_file_names_a_live_process_only_on_its_host(tmp_path):
    """The one reading of a lock or a sweep's pid file: a live process of this host; not a
    finished one (nor a zombie its parent has not reaped), another host's, or garbage."""
    from fibrelammps.lock import live_local_pid, read_host_pid

    f = tmp_path / "pid"
    host = socket.gethostname()
    assert live_local_pid(f) is None and read_host_pid(f) is None  # no file
    f.write_text(f"{host} {os.getpid()}\n")
    assert live_local_pid(f) == os.getpid()
    f.write_text(f"{host} {os.getpid()} ready\n")  # the lock's own third word
    assert live_local_pid(f) == os.getpid()
    f.write_text(f"not-{host} {os.getpid()}\n")
    assert live_local_pid(f) is None and read_host_pid(f) == (f"not-{host}", os.getpid())
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    for _ in range(200):  # exited, not reaped yet
        if Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
            break
        time.sleep(0.02)
    f.write_text(f"{host} {zombie.pid}\n")
    assert live_local_pid(f) is None
    zombie.wait()
    assert live_local_pid(f) is None
    for junk in ("", "one-word\n", f"{host} pid\n"):
        f.write_text(junk)
        assert live_local_pid(f) is None and read_host_pid(f) is None


# ---------------------------------------------------- an operation of our own
class Stopper(Operation):
    """Sends this process SIGTERM at one step (a signal at a known moment)."""

    name = "stopper"
    order = 95

    def __init__(self, at):
        self.every = at
        self.at = at

    def __call__(self, ctx):
        if ctx.step == self.at:
            os.kill(os.getpid(), signal.SIGTERM)


class CountFragments(Operation):
    """A test's own operation: counts fragments at every breakage check, and checks that the
    per-bead properties LAMMPS holds (i_seg, d_rotc, i_frag) follow the topology."""

    name = "fragments"

    def __init__(self, every):
        self.every = every
        self.counts = []
        self.properties_ok = True

    def __call__(self, ctx):
        system = ctx.sim.system
        self.counts.append((ctx.step, int(system.current().fragment_ids().max())))
        held, want = system.lammps_properties(), system.properties()
        self.properties_ok &= all(np.array_equal(held[k], want[k]) for k in want)

    def state(self):
        return {"counts": self.counts}

    def restore(self, state):
        self.counts = [tuple(c) for c in state["counts"]]


def test_an_added_operation_runs_and_is_checkpointed_without_loop_changes(tmp_path):
    cfg = make_cfg("couette", fibres__count=40, fibres__length="0.5 mm", run__duration="0.004 s",
                   run__output_interval="0.001 s", breakage__model="critical", breakage__critical_radius="250 um",
                   run__checkpoint_interval=300, numerics__integrator="explicit")  # (steps to stop at 2100)
    every = scene_model(cfg).breakage_every
    warnings.simplefilter("ignore")
    ref = CountFragments(every)
    Simulation(cfg, run_dir=tmp_path / "ref", progress=False, operations=[ref]).run()
    first = CountFragments(every)
    with pytest.raises(RunInterrupted, match="signal 15 at step 2100"):
        Simulation(cfg, run_dir=tmp_path / "cut", progress=False, operations=[first, Stopper(2100)]).run()
    saved = ckpt.load(ckpt.find(partial_dir(tmp_path / "cut")))
    assert saved["operations"]["fragments"]["counts"] == [list(c) for c in first.counts]
    assert saved["step"] == 2100 and saved["operations"]["breakage"]["n_breaks"] > 0
    again = CountFragments(every)
    Simulation(cfg, run_dir=tmp_path / "cut", progress=False, operations=[again, Stopper(2100)],
               resume=True).run()
    assert again.counts == ref.counts and ref.counts[-1][1] > ref.counts[0][1]  # fibres broke
    assert again.properties_ok and ref.properties_ok  # the restart kept i_seg, d_rotc, i_frag
    _same_outputs(tmp_path / "ref", tmp_path / "cut")


# ----------------------------------------------------------- checkpoint files
def test_checkpoint_swap_falls_back_to_the_previous_complete_one(tmp_path):
    for name, step in ((ckpt.OLD, 300), (ckpt.NEW, 600)):
        d = tmp_path / name
        d.mkdir()
        (d / ckpt.RESTART).write_bytes(b"x")
        (d / "COMPLETE").write_text(json.dumps({"step": step}))
    assert ckpt.find(tmp_path).name == ckpt.NEW  # complete new, renamed halfway
    (tmp_path / ckpt.NEW / "COMPLETE").unlink()  # a new one cut off while being written
    assert ckpt.find(tmp_path).name == ckpt.OLD
    (tmp_path / ckpt.OLD / "COMPLETE").unlink()
    assert ckpt.find(tmp_path) is None


def test_a_run_with_other_settings_is_not_continued(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(_cli(out, *SHEAR), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=ENV)
    assert p.stdout.readline().startswith("scene shear-cell")
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=120)
    assert p.returncode == 143
    r = subprocess.run(_cli(out, *SHEAR, "--set", "run.output_interval=0.1 s"), cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env=ENV)
    assert r.returncode == 2 and "run.output_interval" in r.stderr and "fibrelammps resume" in r.stderr
    assert ckpt.find(partial_dir(out)) is not None  # left as it was


def test_killed_implicit_runs_resume_to_the_uninterrupted_result(tmp_path):
    """The implicit step resumes bit for bit too (with its adaptive sub-steps and a chunk run again): its solve's warm start restarts at every run
    start, and its re-neighbouring reference and reach are set at every set-up, where a
    continued run and the uninterrupted one both have one."""
    # (a displacement bound tight enough that the adaptive step runs a chunk again, too)
    cell = [*CELL, "--set", "numerics.integrator=implicit", "--set", "run.timestep=1e-4 s",
            "--set", "run.duration=0.25 s", "--set", "run.checkpoint_interval=100",
            "--set", "numerics.step_displacement=2.5 um"]
    ref, out, said = _kill_and_resume(tmp_path, "killed", seed=3, kills=3, cell=cell)
    assert any("continuing the interrupted run from its checkpoint" in s for s in said)
    assert len((ref / "breaks.csv").read_text().splitlines()) > 5  # joints did break
    summary = json.loads((ref / "summary.json").read_text())
    assert summary["substepped_steps"] > 100 and summary["steps_run_again"] > 0
    _same_outputs(ref, out)
    assert json.loads((out / "summary.json").read_text())["status"] == "complete"


def test_killed_implicit_runs_resume_bit_for_bit_through_a_shear_ramp(tmp_path):
    """A ramp issues the flow's fix deform anew at every rate step. It keeps its place in the fix
    list (before the implicit fix, whose end of step brings the ghosts to the remapped
    positions), as in a continued run's input: unfix and fix moved it behind, and a run continued
    within a later rate step then differed from the uninterrupted one. And a run continued at a
    rate step's first step starts in that step: switched there, LAMMPS gave the new fix the
    checkpoint's tilt origin (the box jumped by 0.03 mm)."""
    cell = [*CELL, "--set", "numerics.integrator=implicit", "--set", "run.timestep=1e-4 s",
            "--set", "run.duration=0.1 s", "--set", "run.checkpoint_interval=50",
            "--set", "flow.ramp_time=0.08 s", "--set", "flow.ramp_steps=8"]
    ref, out, said = _kill_and_resume(tmp_path, "killed", seed=5, kills=2, cell=cell)
    resumed = json.loads((out / "summary.json").read_text())["resumed_at_steps"]
    # continued within the ramp after its first rate step (each is 100 steps; a checkpoint at a
    # step's start holds that step's fix deform: the switch comes before the operations)
    assert any(100 <= s < 800 for s in resumed), resumed
    _same_outputs(ref, out)
