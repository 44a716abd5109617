"""Sweep files: expansion into points, seeds, run-directory names, bad files, the Slurm job script."""

import json
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

from fibrelammps import sweep as sw
from fibrelammps.cli import main
from fibrelammps.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]

GRID = """
base = "couette"
replicates = 3
base_seed = 11
label = "rc{critical_radius}_A{A}"
[set]
"run.duration" = "0.01 s"
[grid]
"breakage.critical_radius" = ["200 um", "300 um"]
"contact.A" = ["250 mN", "0.5 N"]
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_grid_is_the_cartesian_product_with_replicates_and_labels(tmp_path):
    s = sw.load(_write(tmp_path, GRID))
    assert len(s.points) == 2 * 2 * 3
    labels = list(dict.fromkeys(p.label for p in s.points))
    assert labels == ["rc200_A250", "rc200_A0.5", "rc300_A250", "rc300_A0.5"]
    assert s.swept == ["breakage.critical_radius", "contact.A"]
    for p in s.points:
        assert p.cfg.raw["run.duration"] == "0.01 s"  # [set] reaches every point
        assert p.cfg.raw["breakage.critical_radius"] == p.overrides["breakage.critical_radius"]
    # the parameter columns carry the unit of the first written value; 0.5 N reads as 500 mN
    cols = s.parameter_columns()
    name, conv = cols["contact.A"]
    assert name == "contact.A [mN]" and conv("0.5 N") == pytest.approx(500.0)
    assert cols["breakage.critical_radius"][0] == "breakage.critical_radius [um]"


def test_replicate_seeds_are_deterministic_distinct_and_shared_across_points(tmp_path):
    a, b = sw.load(_write(tmp_path, GRID)), sw.load(_write(tmp_path, GRID, "t.toml"))
    seeds_a = [p.cfg.values["run.seed"] for p in a.points]
    assert seeds_a == [p.cfg.values["run.seed"] for p in b.points]
    by_rep = {}
    for p in a.points:
        by_rep.setdefault(p.replicate, set()).add(p.cfg.values["run.seed"])
    # common random numbers: one seed per replicate at every point; distinct replicates
    assert all(len(v) == 1 for v in by_rep.values()) and len({next(iter(v)) for v in by_rep.values()}) == 3
    # another base seed gives other seeds; spawned children are independent streams
    other = sw.seeds(12, 3)
    assert not set(other) & set(sw.seeds(11, 3))
    ss = np.random.SeedSequence(11).spawn(3)
    assert sw.seeds(11, 3) == [int(c.generate_state(1)[0]) for c in ss]


def test_one_replicate_without_base_seed_keeps_the_config_seed_and_run_dir(tmp_path):
    from fibrelammps.config import resolve
    from fibrelammps.rundir import default_run_dir

    s = sw.load(_write(tmp_path, 'base = "shear-cell"\n[[points]]\nlabel = "slow"\n"flow.shear_rate" = "1 1/s"\n'))
    (p,) = s.points
    cfg = resolve(scene="shear-cell", overrides={"scene": "shear-cell", "flow.shear_rate": "1 1/s"})
    assert p.cfg.values["run.seed"] == 12345
    sw.assign_run_dirs(s, tmp_path / "sweep")
    # the same directory name 'fibrelammps run' gives these parameters (one hash, rundir's)
    assert p.run_dir.name == default_run_dir(cfg).name


def test_execution_settings_do_not_change_the_run_dir(tmp_path):
    a = sw.load(_write(tmp_path, GRID))
    b = sw.load(_write(tmp_path, GRID.replace('[set]\n', '[set]\n"run.output_interval" = "0.002 s"\n'
                                                         '"run.checkpoint_interval" = "50 steps"\n'), "t.toml"))
    sw.assign_run_dirs(a, tmp_path / "x")
    sw.assign_run_dirs(b, tmp_path / "x")
    assert [p.run_dir for p in a.points] == [p.run_dir for p in b.points]
    assert len({p.run_dir for p in a.points}) == len(a.points)


def test_base_config_file_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "base.toml").write_text('scene = "single-fibre"\n[fibres]\nlength = "0.5 mm"\n')
    s = sw.load(_write(tmp_path, 'base = "cfg/base.toml"\n[grid]\n"fibres.initial_angle" = ["30 deg", "60 deg"]\n'))
    assert {p.cfg.values["scene"] for p in s.points} == {"single-fibre"}
    assert {p.cfg.raw["fibres.length"] for p in s.points} == {"0.5 mm"}


BAD = [
    ("unknown sweep key", 'base = "couette"\nrepeats = 2\n[grid]\n"contact.A" = ["1 mN"]\n', "repeats"),
    ("unknown config key", 'base = "couette"\n[grid]\n"contact.AA" = ["1 mN"]\n', "contact.AA"),
    ("wrong dimension", 'base = "couette"\n[grid]\n"contact.A" = ["1 mN", "2 mm"]\n', "contact.A"),
    ("value without unit", 'base = "couette"\n[grid]\n"breakage.critical_radius" = [200]\n', "breakage.critical_radius"),
    ("grid value not a list", 'base = "couette"\n[grid]\n"contact.A" = "1 mN"\n', "contact.A"),
    ("grid and points", 'base = "couette"\n[grid]\n"contact.A" = ["1 mN"]\n[[points]]\n"contact.A" = "1 mN"\n',
     "grid/points"),
    ("neither", 'base = "couette"\n', "grid/points"),
    ("no base", '[grid]\n"contact.A" = ["1 mN"]\n', "base"),
    ("unknown scene", 'base = "cuvette"\n[grid]\n"contact.A" = ["1 mN"]\n', "scene"),
    ("missing base file", 'base = "nothere.toml"\n[grid]\n"contact.A" = ["1 mN"]\n', "nothere.toml"),
    ("zero replicates", 'base = "couette"\nreplicates = 0\n[grid]\n"contact.A" = ["1 mN"]\n', "replicates"),
    ("replicates without seed", 'base = "couette"\nreplicates = 2\n[grid]\n"contact.A" = ["1 mN"]\n', "base_seed"),
    ("negative base seed", 'base = "couette"\nbase_seed = -1\n[grid]\n"contact.A" = ["1 mN"]\n', "base_seed"),
    ("seed swept and derived", 'base = "couette"\nbase_seed = 1\n[grid]\n"run.seed" = [1, 2]\n', "run.seed"),
    ("label names no key", 'base = "couette"\nlabel = "x{B}"\n[grid]\n"contact.A" = ["1 mN"]\n', "label"),
    ("same label twice", 'base = "couette"\n[[points]]\nlabel = "a"\n"contact.A" = "1 mN"\n'
                         '[[points]]\nlabel = "a"\n"contact.A" = "2 mN"\n', "label"),
    ("same physics twice", 'base = "couette"\n[grid]\n"run.output_interval" = ["0.01 s", "0.02 s"]\n', "same physics"),
    ("invalid TOML", 'base = "couette"\n[grid\n', "invalid TOML"),
    ("points not tables", 'base = "couette"\npoints = [1, 2]\n', "points"),
    ("missing sweep file", None, "missing.toml"),
]


@pytest.mark.parametrize("text,field", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_sweep_file_is_one_line_exit_2(text, field, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path, text) if text is not None else tmp_path / "missing.toml"
    before = sorted(p.name for p in tmp_path.iterdir())
    status = main(["sweep", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2 and len(lines) == 1, err
    assert lines[0].startswith("fibrelammps: error: ") and field in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


@pytest.mark.parametrize("flag,value,field", [("--jobs", "0", "--jobs"), ("--ranks", "0", "--ranks"),
                                              ("--executor", "pbs", "--executor"), ("--time", "soon", "--time"),
                                              ("--time", "3 mm", "--time")])
def test_bad_sweep_options_are_one_line_exit_2(flag, value, field, tmp_path, capsys):
    path = _write(tmp_path, GRID)
    status = main(["sweep", str(path), "--out", str(tmp_path / "out"), flag, value])
    err = capsys.readouterr().err.strip()
    assert status == 2 and "\n" not in err and field in err, err
    assert not (tmp_path / "out").exists()


def test_slurm_dry_run_script_array_resources_and_commands(tmp_path, capsys):
    path = _write(tmp_path, GRID)
    out = tmp_path / "sw"
    status = main(["sweep", str(path), "--out", str(out), "--executor", "slurm", "--dry-run", "--ranks", "4",
                   "--jobs", "5", "--partition", "compute", "--account", "proj7", "--time", "90 min", "--mem-gb", "3"])
    assert status == 0, capsys.readouterr()
    text = (out / "slurm" / "sweep.sbatch").read_text()
    flags = dict(ln[len("#SBATCH --"):].split("=", 1) for ln in text.splitlines() if ln.startswith("#SBATCH --") and "=" in ln)
    assert flags["array"] == "0-11%5"  # 12 runs, 5 at a time
    assert flags["ntasks-per-node"] == "4" and flags["nodes"] == "1" and flags["cpus-per-task"] == "1"
    assert flags["partition"] == "compute" and flags["account"] == "proj7"
    assert flags["time"] == "90" and flags["mem"] == "3GB"
    # with several ranks the script itself starts mpirun (no srun around the job)
    assert "srun" not in text and "submitit.core._submit" in text and "export OMP_NUM_THREADS=1" in text
    rows = [ln.split("\t") for ln in (out / "slurm" / "commands.txt").read_text().splitlines()]
    s = sw.load(path)
    sw.assign_run_dirs(s, out)
    assert [int(i) for i, _ in rows] == list(range(12))
    # the array runs the first replicate of every point first (the file's order within)
    order = sorted(s.points, key=lambda q: q.replicate)
    assert len(rows) == len(order)
    for (_, cmd), p in zip(rows, order):
        argv = shlex.split(cmd)
        assert argv[1:3] == ["-n", "4"] and argv[0].endswith("mpirun")
        assert argv[3:7] == [sys.executable, "-m", "fibrelammps.cli", "run"]
        assert argv[argv.index("--out") + 1] == str(p.run_dir)
        # the config each command reads is the point's resolved config
        assert Path(argv[7]).read_text() == p.cfg.to_toml()
    man = json.loads((out / "sweep.json").read_text())
    assert [q["run_dir"] for q in man["points"]] == [p.run_dir.name for p in s.points]
    assert {q["status"] for q in man["points"]} == {"pending"}


def test_slurm_single_rank_runs_through_srun(tmp_path):
    from fibrelammps.sweep_exec import slurm_parameters, slurm_script

    text = slurm_script(slurm_parameters(3, 1, 8, 30.0, None, None, None, "x"), tmp_path, 3)
    assert "#SBATCH --array=0-2%3" in text and "#SBATCH --ntasks-per-node=1" in text
    assert "\nsrun --unbuffered" in text


def test_paper_table2_sweep_file_is_the_3x3_grid():
    s = sw.load(ROOT / "studies" / "sweeps" / "table2.toml")
    got = {(p.overrides["breakage.critical_radius"], p.overrides["contact.A"]) for p in s.points}
    assert got == {(f"{rc} um", f"{a} mN") for rc in (200, 250, 300) for a in (250, 500, 750)}
    assert len(s.points) == 27 and s.replicates == 3 and {p.cfg.values["fibres.count"] for p in s.points} == {1000}
