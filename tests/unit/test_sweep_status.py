"""Where a sweep stands (fibrelammps.sweep_status, `fibrelammps sweep --status`): each run's
state from its directory, and the wall time left from the runs' measured pace."""

import json
import os
import socket

import pytest

from fibrelammps import sweep as sw
from fibrelammps.cli import main
from fibrelammps.rundir import partial_dir
from fibrelammps.sweep_status import run_rows, status_table

SWEEP = """
base = "couette"
replicates = 2
base_seed = 3
[set]
"run.duration" = "2 s"
[[points]]
label = "a"
"contact.A" = "250 mN"
[[points]]
label = "b"
"contact.A" = "500 mN"
"""


def _summary(run, t, wall):
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"status": "complete", "simulated_time_s": t, "wall_time_s": wall}))


def _partial(run, t_ck, wall, t_now=None, lock_pid=None):
    part = partial_dir(run)
    ck = part / "checkpoint"
    ck.mkdir(parents=True)
    (ck / "lammps.restart").write_bytes(b"")
    (ck / "COMPLETE").write_text(json.dumps({"step": 1, "time_s": t_ck}))
    (ck / "state.json").write_text(json.dumps({"time_s": t_ck, "wall_s": wall}))
    rows = [0.0, t_ck] + ([t_now] if t_now else [])
    (part / "lengths.csv").write_text("time_s,n_fibres,Ln_mm,Lw_mm\n" + "".join(f"{t},10,1,1\n" for t in rows))
    if lock_pid:
        run.with_name(f".{run.name}.lock").write_text(f"{socket.gethostname()} {lock_pid}\n")


@pytest.fixture
def campaign(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SWEEP)
    root = tmp_path / "out"
    s = sw.load(f)
    sw.assign_run_dirs(s, root.absolute())
    run = {(p.label, p.replicate): p.run_dir for p in s.points}
    _summary(run["a", 0], 2.0, 3000.0)  # 1500 wall s per simulated s
    _summary(run["b", 0], 2.0, 5000.0)  # 2500
    _partial(run["a", 1], 0.5, 1000.0)  # interrupted at 0.5 s: 2000 per s so far
    _partial(run["b", 1], 0.8, 1200.0, t_now=1.1, lock_pid=os.getpid())  # a live job holds it: running
    return f, root


def test_each_run_is_read_from_its_directory_and_the_time_left_from_its_pace(campaign):
    f, root = campaign
    rows = {(r["label"], r["replicate"]): r for r in run_rows(sw.load(f), root)}
    assert [rows[k]["status"] for k in sorted(rows)] == ["complete", "interrupted", "complete", "running"]
    assert rows["a", 0]["wall_left_s"] == 0.0 and rows["a", 0]["t_s"] == 2.0
    # interrupted at 0.5 s after 1000 s: 1.5 s left at 2000 s per s
    assert rows["a", 1]["t_s"] == 0.5 and rows["a", 1]["wall_left_s"] == pytest.approx(3000.0)
    # running: its lengths reached 1.1 s; the pace is the checkpoint's, 1200 / 0.8 = 1500 s per s
    assert rows["b", 1]["t_s"] == pytest.approx(1.1) and rows["b", 1]["wall_left_s"] == pytest.approx(0.9 * 1500.0)
    text = status_table(list(rows.values()), "s")
    assert "2 complete, 1 running, 1 interrupted of 4 runs; wall spent 2.83 h" in text  # 10200 s
    assert f"left {(3000.0 + 1350.0) / 3600:.2f} h." in text


def test_a_run_not_begun_takes_the_mean_pace_of_the_complete_ones(campaign, tmp_path):
    f, root = campaign
    longer = tmp_path / "longer.toml"
    longer.write_text(SWEEP.replace("replicates = 2", "replicates = 3"))
    rows = [r for r in run_rows(sw.load(longer), root) if r["replicate"] == 2]
    # (3000 + 5000) / (2 + 2) = 2000 wall s per simulated s, 2 s each
    assert [r["status"] for r in rows] == ["pending", "pending"]
    assert all(r["wall_left_s"] == pytest.approx(4000.0) and "2 complete" in r["left_from"] for r in rows)


def test_the_cli_prints_the_table_and_runs_nothing(campaign, capsys):
    f, root = campaign
    before = sorted(p.name for p in root.iterdir())
    assert main(["sweep", str(f), "--out", str(root), "--status"]) == 0
    out = capsys.readouterr().out
    assert "| a | 1 | interrupted | 0.5 / 2 |" in out and "| b | 1 | running | 1.1 / 2 |" in out
    assert sorted(p.name for p in root.iterdir()) == before
