"""``fibrelammps sweep`` end to end on a tiny sweep (2 points x 2 replicates, about a second of
simulation each): hash-named run directories, the tidy table, skipping complete points, rerunning
an interrupted one, and the Slurm path run on a stand-in cluster (fake sbatch and srun)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fibrelammps import sweep as sw
from fibrelammps.cli import main
from fibrelammps.rundir import default_run_dir

TINY = """
base = "couette"
replicates = 2
base_seed = 7
label = "rc{critical_radius}"
[set]
"fibres.count" = 40
"fibres.length" = "0.3 mm"
"contact.A" = "100 mN"
"numerics.safety" = 0.25
"breakage.model" = "critical"
"run.duration" = "0.005 s"
"run.output_interval" = "0.001 s"
[grid]
"breakage.critical_radius" = ["300 um", "550 um"]
"""


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    f = d / "tiny.toml"
    f.write_text(TINY)
    out = d / "out"
    status = main(["sweep", str(f), "--out", str(out), "--jobs", "2"])
    return f, out, status


def test_runs_every_point_into_hash_named_directories(done):
    f, out, status = done
    assert status == 0
    s = sw.load(f)
    run_dirs = sorted(p.name for p in out.iterdir() if p.name.startswith("couette-"))
    assert run_dirs == sorted(default_run_dir(p.cfg).name for p in s.points)  # rundir's hash, 4 distinct
    assert len(run_dirs) == 4 and not any(p.name.startswith(".") for p in out.iterdir())
    for name in run_dirs:
        assert json.loads((out / name / "summary.json").read_text())["status"] == "complete"
    man = json.loads((out / "sweep.json").read_text())
    assert {(q["label"], q["replicate"]): q["run_dir"] for q in man["points"]} == \
        {(p.label, p.replicate): default_run_dir(p.cfg).name for p in s.points}
    assert man["swept"] == {"breakage.critical_radius": "breakage.critical_radius [um]"}
    assert man["definition"]["grid"]["breakage.critical_radius"] == ["300 um", "550 um"]


def test_the_table_has_a_row_per_run_and_output_time(done):
    f, out, _ = done
    t = pd.read_csv(out / "sweep.csv")
    pq = pd.read_parquet(out / "sweep.parquet")
    pd.testing.assert_frame_equal(t, pq, check_dtype=False)
    assert list(t.columns) == ["point", "replicate", "seed", "run_dir", "time_s", "n_fibres", "Ln_mm", "Lw_mm",
                               "n_breaks", "breakage.critical_radius [um]"]
    assert len(t) == 4 * 6  # 0, 1, ..., 5 ms
    assert sorted(t.groupby(["point", "replicate"]).size().to_dict().items()) == \
        [(("rc300", 0), 6), (("rc300", 1), 6), (("rc550", 0), 6), (("rc550", 1), 6)]
    assert set(t["breakage.critical_radius [um]"]) == {300.0, 550.0}
    for run_dir, g in t.groupby("run_dir"):
        ln = pd.read_csv(out / run_dir / "lengths.csv")
        br = pd.read_csv(out / run_dir / "breaks.csv")
        assert np.allclose(g["Ln_mm"], ln["Ln_mm"]) and np.allclose(g["Lw_mm"], ln["Lw_mm"])
        # each break makes one more fibre: the count follows the fragments
        assert list(g["n_breaks"]) == [int((br.time_s <= tt + 1e-12).sum()) for tt in g["time_s"]]
        assert list(g["n_breaks"]) == list(g["n_fibres"] - 40)
    # a larger critical radius breaks more: every replicate, at the end
    end = t[t.time_s == t.time_s.max()].set_index(["replicate", "point"])["n_breaks"]
    assert all(end[(r, "rc550")] > end[(r, "rc300")] for r in (0, 1))


def test_a_second_invocation_runs_nothing(done, capsys):
    f, out, _ = done
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name.startswith("couette-")}
    jobs_before = sorted(os.listdir(out / "submitit"))
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "4 complete, 0 to run" in said and "exit" not in said
    assert sorted(os.listdir(out / "submitit")) == jobs_before  # no job submitted
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name.startswith("couette-")} == before


def test_an_interrupted_point_is_run_again(done, capsys):
    f, out, _ = done
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    victim = s.points[1].run_dir
    kept = (victim / "lengths.csv").read_text()
    # what an interrupted run leaves: no final directory, a partial one without a checkpoint
    shutil.rmtree(victim)
    partial = victim.with_name(f".{victim.name}.partial")
    partial.mkdir()
    (partial / "lengths.csv").write_text("time_s,n_fibres,Ln_mm,Lw_mm\n0,40,0.3,0.3\n")
    assert sw.status(victim) == "interrupted"
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "3 complete, 1 to run" in said and f"{victim.name}: exit 0" in said
    assert sw.status(victim) == "complete" and not partial.exists()
    assert (victim / "lengths.csv").read_text() == kept  # the same seed gives the same run
    assert len(pd.read_csv(out / "sweep.csv")) == 24


def _fake_cluster(tmp_path) -> Path:
    """sbatch that keeps the script and answers with a job id; srun that runs its command."""
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    (bin_ / "sbatch").write_text('#!/bin/sh\ncp "$1" "$FAKE_SBATCH_COPY"\necho "Submitted batch job 4242"\n')
    (bin_ / "srun").write_text('#!/bin/bash\nwhile [[ "$1" == --* ]]; do case "$1" in --unbuffered) shift;; '
                               '*) shift 2;; esac; done\nexec "$@"\n')
    for p in bin_.iterdir():
        p.chmod(0o755)
    return bin_


def test_slurm_array_on_a_stand_in_cluster(done, tmp_path, monkeypatch, capsys):
    f, local_out, _ = done
    bin_ = _fake_cluster(tmp_path)
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SBATCH_COPY", str(tmp_path / "submitted.sbatch"))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--executor", "slurm", "--jobs", "3", "--time", "1 h"]) == 0
    assert "submitted Slurm array job 4242 (4 runs, 3 at a time)" in capsys.readouterr().out
    script = (tmp_path / "submitted.sbatch").read_text()
    assert "#SBATCH --array=0-3%3" in script and "#SBATCH --time=60" in script
    assert json.loads((out / "sweep.json").read_text())["slurm"]["array_job_id"] == "4242"
    # the cluster runs array tasks 0 and 3 only (say the others are still queued)
    for task in (0, 3):
        env = {**os.environ, "SLURM_JOB_ID": str(5000 + task), "SLURM_ARRAY_JOB_ID": "4242",
               "SLURM_ARRAY_TASK_ID": str(task), "SLURM_PROCID": "0", "SLURM_NTASKS": "1", "SLURM_NODEID": "0",
               "SLURM_LOCALID": "0", "SLURM_JOB_NODELIST": "localhost", "SLURM_JOB_NUM_NODES": "1"}
        r = subprocess.run(["bash", str(tmp_path / "submitted.sbatch")], env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--collect"]) == 0
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    assert [sw.status(p.run_dir) for p in s.points] == ["complete", "pending", "pending", "complete"]
    t = pd.read_csv(out / "sweep.csv")
    assert set(zip(t.point, t.replicate)) == {(s.points[0].label, 0), (s.points[3].label, 1)}
    # array task i ran point i: the same numbers as the local sweep's runs of those points
    loc = pd.read_csv(local_out / "sweep.csv")
    for i in (0, 3):
        name = s.points[i].run_dir.name
        assert np.allclose(t[t.run_dir == name]["Ln_mm"], loc[loc.run_dir == name]["Ln_mm"])
    assert sys.executable in script


MPIRUN = Path(sys.executable).with_name("mpirun")


def test_a_local_dry_run_writes_the_commands_and_runs_nothing(tmp_path, capsys):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--ranks", "2", "--dry-run"]) == 0
    assert "nothing run" in capsys.readouterr().out
    lines = (out / "commands.txt").read_text().splitlines()
    assert len(lines) == 4 and all(" -n 2 " in c and " run " in c for c in lines)
    assert not list(out.glob("couette-*")) and not (out / "logs").exists()



def test_the_first_replicate_of_every_point_runs_first_and_replicates_limits(tmp_path, capsys):
    """A sweep stopped early holds every point once: the run order is replicate-major; and
    --replicates N leaves the later replicates pending without counting them as failures."""
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    assert main(["sweep", str(f), "--out", str(out), "--dry-run"]) == 0
    order = [next(p for p in s.points if p.run_dir.name in c) for c in (out / "commands.txt").read_text().splitlines()]
    assert [p.replicate for p in order] == [0, 0, 1, 1]
    assert [p.label for p in order[:2]] == [p.label for p in order[2:]]
    assert main(["sweep", str(f), "--out", str(out), "--dry-run", "--replicates", "1"]) == 0
    lines = (out / "commands.txt").read_text().splitlines()
    assert len(lines) == 2 and all(any(p.run_dir.name in c for p in s.points if p.replicate == 0) for c in lines)
    assert "(replicates 0-0 only)" in capsys.readouterr().out
    assert main(["sweep", str(f), "--out", str(out), "--replicates", "0"]) == 2


def test_points_runs_only_the_labels_named_and_names_the_labels_on_a_typo(tmp_path, capsys):
    """--points a,b leaves the other points pending (not failed); an unknown label is a one-line
    error that lists the sweep's labels, and nothing is run or written."""
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    labels = [p.label for p in s.points]
    assert sorted(set(labels)) == ["rc300", "rc550"]
    assert main(["sweep", str(f), "--out", str(out), "--dry-run", "--points", "rc550"]) == 0
    lines = (out / "commands.txt").read_text().splitlines()
    assert sorted(next(p for p in s.points if p.run_dir.name in c).replicate for c in lines) == [0, 1]
    assert all(any(p.run_dir.name in c for p in s.points if p.label == "rc550") for c in lines)
    assert "(points rc550 only)" in capsys.readouterr().out
    assert main(["sweep", str(f), "--out", str(out), "--dry-run", "--points", "rc550, rc300", "--replicates", "1"]) == 0
    lines = (out / "commands.txt").read_text().splitlines()
    assert sorted(next(p for p in s.points if p.run_dir.name in c).label for c in lines) == ["rc300", "rc550"]
    before = sorted(x.name for x in out.iterdir())
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--points", "rc350"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--points" in err[0] and "'rc350'" in err[0] and "rc300, rc550" in err[0]
    assert sorted(x.name for x in out.iterdir()) == before
    assert main(["sweep", str(f), "--out", str(out), "--points", " , "]) == 2

@pytest.mark.skipif(not MPIRUN.exists() and not shutil.which("mpirun"), reason="no mpirun")
def test_ranks_per_point_run_under_mpirun(tmp_path):
    f = tmp_path / "one.toml"
    f.write_text(TINY.replace("replicates = 2", "replicates = 1").replace('["300 um", "550 um"]', '["550 um"]')
                 .replace('"run.duration" = "0.005 s"', '"run.duration" = "0.002 s"'))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--ranks", "2"]) == 0
    (d,) = [p for p in out.iterdir() if p.name.startswith("couette-")]
    assert json.loads((d / "summary.json").read_text())["mpi_ranks"] == 2
    assert "mpirun" in (out / "logs" / f"{d.name}.log").read_text().splitlines()[0]


def test_a_failing_point_is_named_and_the_sweep_exits_1(tmp_path, capsys):
    f = tmp_path / "fail.toml"
    # 20 fibres make a pencil cell, refused when the run builds it (exit 2 of that run)
    f.write_text(TINY.replace("replicates = 2", "replicates = 1").replace('label = "rc{critical_radius}"\n', "")
                 .replace('"fibres.count" = 40\n', "").replace('"breakage.critical_radius" = ["300 um", "550 um"]',
                                                                 '"fibres.count" = [40, 20]')
                 .replace('"run.duration" = "0.005 s"', '"run.duration" = "0.001 s"'))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out)]) == 1
    said = capsys.readouterr().out
    assert "count=20 replicate 0: pending (log: " in said and ": exit 2" in said
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    log = (out / "logs" / f"{s.points[1].run_dir.name}.log").read_text()
    assert "fibrelammps: error: fibres.count: 20 fibres make a cell" in log
    assert set(pd.read_csv(out / "sweep.csv")["fibres.count"]) == {40}


def _wait_for_outputs(run_dir, proc, limit):
    """Until the running point has written two outputs past its start (or it ended, or limit s)."""
    import time

    lengths = run_dir.with_name(f".{run_dir.name}.partial") / "lengths.csv"
    t0 = time.time()
    while time.time() - t0 < limit and proc.poll() is None:
        if lengths.exists() and len(lengths.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)


def test_a_point_stopped_by_a_signal_continues_from_its_checkpoint(tmp_path, capsys):
    """SIGTERM to a point's run (as a scheduler's time limit sends): it checkpoints and stops;
    the next sweep continues it from there rather than from the start."""
    import signal

    f = tmp_path / "long.toml"
    f.write_text(TINY.replace("replicates = 2", "replicates = 1").replace('["300 um", "550 um"]', '["550 um"]')
                 .replace('"run.duration" = "0.005 s"', '"run.duration" = "0.05 s"'))
    out = tmp_path / "out"
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    (p,) = s.points
    cfg = sw.write_configs(s, out)[p.name]
    proc = subprocess.Popen([sys.executable, "-m", "fibrelammps.cli", "run", str(cfg), "--out", str(p.run_dir), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for_outputs(p.run_dir, proc, 120)
    proc.send_signal(signal.SIGTERM)
    said = proc.communicate(timeout=120)[0]
    assert proc.returncode == 143, said
    assert sw.status(p.run_dir) == "interrupted"
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    assert "0 complete, 1 to run" in capsys.readouterr().out
    log = (out / "logs" / f"{p.name}.log").read_text()
    assert "continuing the interrupted run from its checkpoint" in log
    summary = json.loads((p.run_dir / "summary.json").read_text())
    assert summary["status"] == "complete" and len(summary["resumed_at_steps"]) == 1
    assert summary["resumed_at_steps"][0] > 0


def test_local_points_side_by_side_default_to_one_rank_per_core(monkeypatch):
    from fibrelammps import sweep_exec

    monkeypatch.setattr(sweep_exec.os, "cpu_count", lambda: 2)
    assert sweep_exec.default_jobs("local", 1) == 2
    assert sweep_exec.default_jobs("local", 2) == 1  # two 2-rank points at once shared 2 cores
    assert sweep_exec.default_jobs("local", 4) == 1
    assert sweep_exec.default_jobs("slurm", 2) == 2


@pytest.mark.skipif(not MPIRUN.exists() and not shutil.which("mpirun"), reason="no mpirun")
def test_sigterm_to_the_sweep_stops_its_points_with_checkpoints_and_starts_no_more(tmp_path, capsys):
    """A session's end (``paper.py park``): SIGTERM to the sweep reaches each running point's
    ranks once (not their launcher, which would end them without a checkpoint); the point
    checkpoints, the next point does not start, and the same sweep command continues."""
    import signal

    from fibrelammps.sweep_exec import sweep_process

    f = tmp_path / "two.toml"
    f.write_text(TINY.replace("replicates = 2", "replicates = 1")
                 .replace('"run.duration" = "0.005 s"', '"run.duration" = "0.05 s"'))
    out = tmp_path / "out"
    s = sw.load(f)
    sw.assign_run_dirs(s, out)
    first, second = s.points
    proc = subprocess.Popen([sys.executable, "-m", "fibrelammps.cli", "sweep", str(f), "--out", str(out), "--jobs", "1",
                             "--ranks", "2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for_outputs(first.run_dir, proc, 180)
    pid = sweep_process(out)
    assert pid is not None and proc.poll() is None
    os.kill(pid, signal.SIGTERM)
    said = proc.communicate(timeout=180)[0]
    assert proc.returncode == 143, said
    assert "stopped by signal 15" in said
    assert sw.status(first.run_dir) == "interrupted" and sw.status(second.run_dir) == "pending"
    summary = json.loads((first.run_dir.with_name(f".{first.name}.partial") / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["mpi_ranks"] == 2
    assert sweep_process(out) is None and not (out / ".sweep.pid").exists()
    assert not list(out.glob(".*.lock"))  # the ranks ended cleanly (no stale lock)
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "1", "--ranks", "2"]) == 0
    assert "0 complete, 2 to run" in capsys.readouterr().out
    summary = json.loads((first.run_dir / "summary.json").read_text())
    assert summary["status"] == "complete" and len(summary["resumed_at_steps"]) == 1
    assert sw.status(second.run_dir) == "complete"
