"""The engine under mpirun -np 2 gives the serial run (plugin rotational friction)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fibrelammps.analysis.dump import read_dump

MPIRUN = Path(sys.executable).with_name("mpirun")
pytestmark = pytest.mark.skipif(not MPIRUN.exists() and not shutil.which("mpirun"), reason="no mpirun")


def _cli_run(tmp_path, name, ranks, args, timeout=600):
    """``fibrelammps run ARGS --quiet --out tmp_path/name`` on ``ranks`` MPI ranks; its run directory."""
    cmd = [sys.executable, "-m", "fibrelammps.cli", "run", *args, "--quiet", "--out", str(tmp_path / name)]
    if ranks > 1:
        cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", str(ranks), *cmd]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return tmp_path / name


def _run(tmp_path, name, ranks, extra=()):
    # the explicit update, which two ranks reproduce to round-off (the implicit step's parity, to
    # its solve's tolerance, is tested below)
    return _cli_run(tmp_path, name, ranks, ["shear-cell", "--set", "run.duration=0.1 s",
                                            "--set", "hydro.rotational_friction_fix=plugin",
                                            "--set", "numerics.integrator=explicit", *extra])


def test_two_ranks_reproduce_the_serial_run(tmp_path):
    a = _run(tmp_path, "serial", 1)
    b = _run(tmp_path, "mpi", 2)
    da, db = read_dump(a / "traj.lammpsdump"), read_dump(b / "traj.lammpsdump")
    assert np.max(np.abs(da.positions() - db.positions())) < 1e-9
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    assert sb["mpi_ranks"] == 2 and sa["mpi_ranks"] == 1
    assert sa["max_bond_strain"] == pytest.approx(sb["max_bond_strain"], rel=1e-6)
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no stray temporary folders


def test_python_rotational_friction_refuses_mpi_with_a_clear_error(tmp_path):
    cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", "2", sys.executable, "-m",
           "fibrelammps.cli", "run", "shear-cell", "--quiet", "--out", str(tmp_path / "x"), "--set",
           "run.duration=0.02 s", "--set", "hydro.rotational_friction_fix=python"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "hydro.rotational_friction_fix" in r.stderr and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_couette_with_breakage_breaks_the_same_joints_on_two_ranks(tmp_path):
    """Contacts, plugin rotational friction and the breakage callback under MPI."""
    args = ["couette", "--set", "run.duration=0.03 s", "--set", "run.output_interval=0.01 s",
            "--set", "breakage.model=critical", "--set", "breakage.critical_radius=300 um",
            "--set", "numerics.integrator=explicit"]  # (the implicit step's: the two tests below)
    s_dir, m_dir = _cli_run(tmp_path, "s", 1, args), _cli_run(tmp_path, "m", 2, args)
    serial, mpi = ((d / "breaks.csv").read_text().splitlines() for d in (s_dir, m_dir))
    assert len(serial) > 2  # the packed cell has joints past 300 um at once
    # the same joints break; round-off differs between the rank layouts and the packed, stiff
    # contact network amplifies it, so a joint near its threshold may go a check or two apart
    a = {tuple(row.split(",")[1:5]): float(row.split(",")[0]) for row in serial[1:]}
    b = {tuple(row.split(",")[1:5]): float(row.split(",")[0]) for row in mpi[1:]}
    assert a.keys() == b.keys()
    dt_check = min(t for t in a.values())  # the first check
    assert max(abs(a[k] - b[k]) for k in a) <= 3 * dt_check + 1e-9
    assert sum(a[k] == b[k] for k in a) >= 0.9 * len(a)
    # and so the length statistics: the final fragment count and averages agree
    ls, lm = (pd.read_csv(d / "lengths.csv") for d in (s_dir, m_dir))
    assert len(ls) == len(lm) and ls.n_fibres.iloc[-1] == lm.n_fibres.iloc[-1]
    assert np.allclose(ls[["Ln_mm", "Lw_mm"]].iloc[-1], lm[["Ln_mm", "Lw_mm"]].iloc[-1], rtol=1e-9)


@pytest.mark.parametrize("newton,bound", [(0, 1e-6), (8, 5e-2)], ids=["linear", "contact-iterations"])
def test_implicit_step_on_two_ranks_follows_the_serial_run(tmp_path, newton, bound):
    """The implicit step's solve (CG through LAMMPS' forward and reverse communication) and its
    shear-aware re-neighbouring under MPI: the dense cell's beads end where the serial run's
    do, to the solver tolerance amplified by the contacts, and the same joints break at the same
    checks. With the contact iterations (the default) the trajectories agree less closely: their
    start is a threshold, which round-off (the ranks' summation order) can tip at a step
    (measured: one step of 200 took an iteration on one layout and not on the other, and the
    dense cell carried the difference to 1.7e-2 of the motion); the breaks still agree. The
    adaptive step's sub-steps are such a threshold too (the fastest bead's displacement, reduced
    over the ranks, against numerics.step_displacement): on with the contact iterations (the
    defaults), off for the plain linear step. (The Euler step: from this unsettled start, its
    packing's overlaps let go at once, BDF2 carries a round-off difference to 2e-3 of the motion
    within 100-200 steps, and either scheme does within 100 on straight fibres; the next test
    checks BDF2 from the settled start.)"""
    args = ["couette", "--set", "run.duration=0.02 s", "--set", "run.output_interval=0.01 s",
            "--set", "numerics.integrator=implicit", "--set", "numerics.implicit_scheme=euler",
            "--set", "run.timestep=1e-4 s",
            "--set", "numerics.implicit_tolerance=1e-10", "--set", "numerics.solve_error=off",
            "--set", f"numerics.contact_newton={newton}",
            "--set", "numerics.settle_time=0 s",
            "--set", f"numerics.step_displacement={'off' if newton == 0 else 'auto'}",
            "--set", "breakage.model=critical", "--set", "breakage.critical_radius=300 um"]
    a, b = _cli_run(tmp_path, "s", 1, args), _cli_run(tmp_path, "m", 2, args)
    pa, pb = read_dump(a / "traj.lammpsdump").positions(), read_dump(b / "traj.lammpsdump").positions()
    moved = np.max(np.linalg.norm(pa[-1] - pa[0], axis=-1))
    assert moved > 1e-3  # the cell did move
    assert np.max(np.abs(pa - pb)) < bound * max(moved, 1e-3)
    ba, bb = (pd.read_csv(d / "breaks.csv") for d in (a, b))
    assert len(ba) > 5 and ba.iloc[:, :5].equals(bb.iloc[:, :5])  # the same joints, at the same checks
    assert np.allclose(ba.iloc[:, 5], bb.iloc[:, 5], rtol=1e-9 if newton == 0 else 1e-3)


@pytest.mark.parametrize("rotfric", ["plugin", "implicit"])
def test_bdf2_on_two_ranks_follows_the_serial_run(tmp_path, rotfric):
    """BDF2's history (the last step's displacement and bonded forces, per atom) travels with its
    atoms between the ranks and through the set-ups at every output (chunks of 10 steps): from the
    settled packing, 40 steps at 1e-4 s with the burst of breaks at R_c = 300 um, the two-rank run
    ends where the serial one does to round-off, and the same joints break at the same checks.
    An atom that arrived without its history would take a step short by a third of its last one
    (~1 um here). With the rotational friction in the linear system (implicit), its coefficients
    and BDF2's extrapolated geometry come from ghost atoms too."""
    args = ["couette", "--set", f"hydro.rotational_friction_fix={rotfric}",
            "--set", "run.duration=0.004 s", "--set", "run.output_interval=0.001 s",
            "--set", "numerics.integrator=implicit", "--set", "numerics.implicit_scheme=bdf2",
            "--set", "run.timestep=1e-4 s", "--set", "numerics.implicit_tolerance=1e-10",
            "--set", "numerics.solve_error=off", "--set", "numerics.contact_newton=0",
            "--set", "numerics.step_displacement=off",
            "--set", "breakage.model=critical", "--set", "breakage.critical_radius=300 um"]
    a, b = _cli_run(tmp_path, "s", 1, args), _cli_run(tmp_path, "m", 2, args)
    pa, pb = read_dump(a / "traj.lammpsdump").positions(), read_dump(b / "traj.lammpsdump").positions()
    assert np.max(np.linalg.norm(pa[-1] - pa[0], axis=-1)) > 1e-3  # the cell did move
    assert np.max(np.abs(pa - pb)) < 1e-7
    ba, bb = (pd.read_csv(d / "breaks.csv") for d in (a, b))
    assert len(ba) > 5 and ba.iloc[:, :5].equals(bb.iloc[:, :5])
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["implicit_solver"]["steps"] == sb["implicit_solver"]["steps"] == 40
    assert sa["implicit_solver"]["bdf2_steps"] == sb["implicit_solver"]["bdf2_steps"] > 10  # (Euler after each break)


def test_chunks_run_again_on_two_ranks(tmp_path):
    """A chunk run again from its start issues the same LAMMPS commands on every rank. Only
    rank 0 knows the dump file's size, and the ranks once decided from it apart: rank 1 wrote the
    start's frame again (a set-up) while rank 0 ran the sub-steps, and both waited on each other
    for good (found in the paper cell at a displacement bound of 2 D). The bound here is so tight
    that chunks after the first are run again."""
    args = ["couette", "--set", "run.duration=0.03 s", "--set", "run.output_interval=0.005 s",
            "--set", "numerics.integrator=implicit", "--set", "run.timestep=2e-4 s",
            "--set", "numerics.step_displacement=0.5 um", "--set", "numerics.settle_time=0 s",
            "--set", "breakage.model=critical", "--set", "breakage.critical_radius=300 um"]
    out = _cli_run(tmp_path, "m", 2, args, timeout=300)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "complete" and s["mpi_ranks"] == 2
    d = read_dump(out / "traj.lammpsdump")
    every = round(0.005 / 2e-4)
    assert list(d.steps) == list(range(0, s["steps"] + 1, every))
    # chunks were run again after the first output (where the ranks' views of the file differed)
    assert s["steps_run_again"] > 2 and "dump_modify traj delay" in (out / "log.lammps").read_text()


SLOW_RANK0 = """
import sys, time
from fibrelammps.config import resolve
from fibrelammps.engine import Simulation
from fibrelammps.operations import Operation

class SlowClose(Operation):  # rank 0 still writing when rank 1 is done
    name = "slow_close"
    def close(self, status):
        if self.sim.rundir.rank == 0:
            time.sleep(2.0)
    def start(self, sim, resumed):
        self.sim = sim

cfg = resolve("shear-cell", overrides={"run.duration": "0.01 s", "hydro.rotational_friction_fix": "plugin"})
Simulation(cfg, run_dir=sys.argv[1], progress=False, operations=[SlowClose()]).run()
"""


def test_a_rank_that_finishes_first_waits_for_rank_0_to_commit(tmp_path):
    """Under mpich's launcher a rank that exits ends the others, silently and with status 0: rank
    0 was killed while it wrote the summary (long 2-rank runs left unfinalised, exit 0)."""
    script = tmp_path / "slow.py"
    script.write_text(SLOW_RANK0)
    cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", "2", sys.executable, str(script),
           str(tmp_path / "run")]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "complete"
    assert not (tmp_path / ".run.partial").exists()


def test_the_cli_prints_its_result_line_on_two_ranks(tmp_path):
    cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", "2", sys.executable, "-c",
           "import sys, time\n"
           "from fibrelammps import cli\n"
           "from fibrelammps.rundir import mpi_rank_size\n"
           "real = cli._run\n"
           "def slow(*a):\n"
           "    out = real(*a)\n"
           "    if mpi_rank_size()[0] == 0:\n"
           "        time.sleep(2.0)\n"
           "        print('rank 0 still here')\n"
           "    return out\n"
           "cli._run = slow\n"
           "sys.exit(cli.main(sys.argv[1:]))\n",
           "run", "shear-cell", "--quiet", "--out", str(tmp_path / "run"), "--set", "run.duration=0.01 s",
           "--set", "hydro.rotational_friction_fix=plugin"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "done:" in r.stdout and "rank 0 still here" in r.stdout


def test_a_warning_is_said_once_on_two_ranks(tmp_path):
    """Every rank meets the same problem, and one of them says it (each rank printed each
    warning: twice on 2 ranks). The step here is above the accuracy limit of the shear rate."""
    cmd = [str(MPIRUN if MPIRUN.exists() else shutil.which("mpirun")), "-np", "2", sys.executable, "-m",
           "fibrelammps.cli", "run", "couette", "--quiet", "--out", str(tmp_path / "run"),
           "--set", "run.duration=0.002 s", "--set", "run.output_interval=0.001 s",
           "--set", "numerics.integrator=implicit", "--set", "numerics.implicit_scheme=euler",
           "--set", "run.timestep=2e-4 s"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    said = [line for line in r.stderr.splitlines() if "exceeds the accuracy limit" in line]
    assert len(said) == 1, r.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert any("exceeds the accuracy limit" in m for m in summary["messages"])
