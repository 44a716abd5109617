"""The run-directory contract, stand-alone inputs, instability handling and the analysis layer."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis import FibreOrientation, open_run, read_dump, read_lengths
from fibrelammps.engine import SimulationUnstable

FILES = ["config.toml", "provenance.json", "in.lammps", "log.lammps", "topology.data", "traj.lammpsdump",
         "lengths.csv", "summary.json"]


@pytest.fixture(scope="module")
def shear_run(tmp_path_factory):
    cfg = make_cfg("shear-cell", fibres__count=4, fibres__length="0.6 mm", run__duration="0.3 s",
                   run__output_interval="0.03 s")
    sim, out, summary = run_sim(cfg, tmp_path_factory.mktemp("r") / "run")
    return sim, out, summary


def test_run_directory_contract(shear_run):
    sim, out, summary = shear_run
    for name in FILES:
        assert (out / name).is_file(), name
    assert not any(p.name.startswith(".") for p in out.iterdir())
    prov = json.loads((out / "provenance.json").read_text())
    for key in ("versions", "lammps_version", "git_commit", "command", "seed", "config_hash", "started", "ended",
                "units", "file_units"):
        assert key in prov
    assert prov["versions"]["lammps"] and prov["versions"]["python"] and prov["versions"]["MDAnalysis"]
    assert prov["units"]["length"] == "mm" and prov["units"]["time"] == "s"
    assert summary["status"] == "complete" and summary["steps"] == sim.model.n_steps
    assert summary["dt_s"] == sim.model.dt and summary["segment_steps_per_s"] > 0
    assert 0 < summary["max_bond_strain"] < 0.02
    lengths = pd.read_csv(out / "lengths.csv")
    assert list(lengths.columns) == ["time_s", "n_fibres", "Ln_mm", "Lw_mm"]
    assert np.all(lengths.n_fibres == 4) and np.allclose(lengths.Ln_mm, 0.6) and np.allclose(lengths.Lw_mm, 0.6)
    assert lengths.time_s.iloc[-1] == pytest.approx(0.3, rel=1e-3)
    header = (out / "traj.lammpsdump").read_text().split("\n")[:9]
    assert "xy xz yz" in header[4] and header[8].split()[2:8] == ["id", "mol", "type", "xu", "yu", "zu"]
    assert "Bonds" in (out / "topology.data").read_text() and "Angles" in (out / "topology.data").read_text()


def test_analysis_reads_the_run_with_mdanalysis(shear_run):
    sim, out, _ = shear_run
    u = open_run(out)
    assert len(u.residues) == 4 and len(u.atoms) == 4 * 6 and len(u.bonds) == 4 * 5
    assert u.trajectory.n_frames == len(read_lengths(out))
    ana = FibreOrientation(u).run()
    r = ana.results
    assert r.end_to_end.shape == (u.trajectory.n_frames, 4, 3)
    assert np.allclose(np.linalg.norm(r.end_to_end, axis=-1), 0.5, rtol=0.02)  # (N-1) l, bonds ~rigid
    assert np.allclose(np.trace(r.orientation_tensor, axis1=1, axis2=2), 1.0)
    assert r.times[-1] == pytest.approx(0.3, rel=1e-3)
    # same frames as the double-precision reader
    d = read_dump(out / "traj.lammpsdump")
    u.trajectory[-1]
    assert np.allclose(d.positions()[-1], u.atoms.positions[np.argsort(u.atoms.ids)], atol=1e-5)
    # fibres rotate towards the flow direction x
    assert np.abs(r.orientation[-1, :, 0]).mean() > np.abs(r.orientation[0, :, 0]).mean()


def test_rendered_input_runs_standalone_with_lmp(shear_run, tmp_path):
    _, out, _ = shear_run
    work = tmp_path / "standalone"
    work.mkdir()
    for name in ("in.lammps", "topology.data"):
        (work / name).write_text((out / name).read_text())
    lmp = Path(sys.executable).with_name("lmp")
    r = subprocess.run([str(lmp), "-in", "in.lammps", "-log", "log.standalone"], cwd=work, capture_output=True,
                       text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Total wall time" in r.stdout
    frames = read_dump(work / "traj.lammpsdump")
    assert frames.steps[-1] > 0


def test_large_user_timestep_warns_and_an_unstable_run_stops_with_advice(tmp_path):
    cfg = make_cfg("single-fibre", fibres__length="1 mm", run__timestep="4e-4 s", run__duration="0.2 s",
                   run__output_interval="0.004 s", numerics__integrator="explicit")  # (its stability limits)
    with pytest.warns(UserWarning, match="exceeds the stability limit"):
        with pytest.raises(SimulationUnstable, match="run.timestep = 0.0004 s exceeds the 'bonds' stability limit"):
            run_sim(cfg, tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    kept = tmp_path / "bad.unstable"
    assert json.loads((kept / "summary.json").read_text())["status"] == "unstable"


def test_cli_default_run_and_rerun(tmp_path):
    env = {**os.environ}
    args = [sys.executable, "-m", "fibrelammps.cli", "run", "--quiet", "--set", "run.duration=0.02 s",
            "--set", "run.output_interval=0.01 s"]
    r = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    runs = [p for p in (tmp_path / "runs").iterdir()]
    assert len(runs) == 1 and runs[0].name.startswith("couette-")
    r2 = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert r2.returncode == 0 and "exists" in r2.stdout
