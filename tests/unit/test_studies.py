"""The paper study's points (studies/paper.py) are valid configs of the intended cell."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fibrelammps.config import parse_set, resolve
from fibrelammps.engine import scene_model
from fibrelammps.scenes.couette import cell_box, volume_fraction

ROOT = Path(__file__).resolve().parents[2]


def _studies():
    spec = importlib.util.spec_from_file_location("paper_study", ROOT / "studies" / "paper.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: the shear-cell studies' points (Fig. 12's loop test is a scene of its own)
POINTS = [(s, lab, ov) for s, pts in _studies().STUDIES.items() for lab, ov in pts.items() if s != "fig12_loop_test"]


def test_the_paper_grids_are_all_there():
    labels = {lab for _, lab, _ in POINTS}
    assert {f"rc{rc}_A{a}" for rc in (200, 250, 300) for a in (250, 500, 750)} <= labels  # Fig. 7/8
    assert {"rc200_A1665", "ramp_prob_m15_A500"} | {f"ramp_rc{rc}_A500" for rc in (200, 250, 300)} <= labels


@pytest.mark.parametrize("study,label,overrides", POINTS, ids=[p[1] for p in POINTS])
def test_point_resolves_to_the_paper_cell(study, label, overrides):
    mod = _studies()
    cfg = resolve(file=mod.BASE, overrides=overrides)
    v = cfg.values
    model = scene_model(cfg)
    # the paper's material and flow (Table 1)
    assert model.shear_rate == pytest.approx(16.65)
    assert model.n_segments == 25 and model.diameter == pytest.approx(0.019)
    phi = volume_fraction(0.30, 2.55, 0.90)
    box = cell_box(v["fibres.count"], 25, 0.1, 0.019, phi, v["cell.aspect"], 2.5)
    # Lx = 1.2 fibre lengths as in the paper's cell: aligned fibres clear their own image
    assert box[0] == pytest.approx(3.0, rel=2e-3) and box[1] == pytest.approx(box[2])
    # the paper's cross-section (0.54 L), not a pencil; A in mN; the step within the limits
    assert box[1] == pytest.approx(1.34, rel=0.01) and v["fibres.count"] == 1000
    if v["numerics.integrator"] == "implicit":
        # the Euler step validated against a 6e-5 s reference on this cell (runs/paper/adaptive_step),
        # which needs both of the adaptive rules; BDF2's default step (the 150 s runs) against that
        # Euler step through the driver (benchmarks/results/engine_levers_bdf2.md: the same breaks
        # by 0.5 s within counting noise)
        # (BDF2: 0.008/G, rounded to whole steps per output interval)
        bound = 4.85e-4 if v["numerics.implicit_scheme"] == "bdf2" else 2.4e-4
        assert model.dt <= bound * (1 + 1e-9)
        assert v["numerics.break_substeps"] == "auto" and v["numerics.step_displacement"] == "auto"
    else:
        assert model.dt <= 0.5 * min(model.timestep.limits.values()) * (1 + 1e-9)
    if "contact.A" in overrides:
        assert overrides["contact.A"].endswith(" mN")
    if "flow.ramp_time" in overrides:
        rates = [ph["rate"] for ph in model.phases()]
        assert rates[0] == 0.0 and rates[-1] == pytest.approx(16.65) and np.all(np.diff(rates) > 0)


def test_the_studies_are_the_sweep_files():
    mod = _studies()
    from fibrelammps.sweep import load

    assert set(mod.STUDIES) == set(mod.STUDY_FILES)
    grid = load(mod.STUDY_FILES["fig07_08_grid"])
    assert grid.base == "../paper_scaled.toml" and len(grid.points) == 27 and grid.replicates == 3
    # the points of one replicate share their packing; three different packings
    seeds = {r: {p.cfg.values["run.seed"] for p in grid.points if p.replicate == r} for r in range(3)}
    assert all(len(s) == 1 for s in seeds.values()) and len(set.union(*seeds.values())) == 3
    # the implicit engine for 5 s, and the paper's centre point first
    assert {p.cfg.values["numerics.integrator"] for p in grid.points} == {"implicit"}
    assert {p.cfg.values["run.duration"].to("s").magnitude for p in grid.points} == {5.0}
    assert grid.points[0].label == "rc200_A500"


def test_run_and_report_through_the_sweep_on_a_shrunken_cell(tmp_path):
    """The Table 2 grid (two of its three packing seeds) and Fig. 6 on a 40-fibre cell for 1 ms:
    the study runs through the sweep (hash-named run directories, sweep.json), the report finds
    them from the sweep files, and its tables are the runs' own numbers."""
    import json

    mod = _studies()
    shrink = ["fibres.count=40", "fibres.length=0.3 mm", "run.duration=0.001 s", "run.output_interval=0.0005 s"]
    sets = [a for s in shrink for a in ("--set", s)]
    argv = ["--work", str(tmp_path / "work"), "--out", str(tmp_path / "out")]
    assert mod.main(argv + ["run", "fig07_08_grid", "fig06_empirical_A", "--replicates", "2", *sets]) == 0
    man = json.loads((tmp_path / "work" / "fig07_08_grid" / "sweep.json").read_text())
    grid_labels = sorted(f"rc{rc}_A{a}" for rc in (200, 250, 300) for a in (250, 500, 750))
    assert sorted({p["label"] for p in man["points"]}) == grid_labels
    done = [p for p in man["points"] if p["status"] == "complete"]
    # the first two replicates ran, the third waits
    assert sorted(p["label"] for p in done) == sorted(grid_labels * 2)
    assert all(p["run_dir"].startswith("couette-") for p in done)
    dirs = mod.run_dirs(tmp_path / "work", parse_set(shrink))
    assert {len(dirs[lab]) for lab in grid_labels} == {3} and len(dirs["rc200_A1665"]) == 1
    # where the campaign stands: each study's runs, the grid's third seeds at the complete ones' pace
    assert mod.main(argv + ["status", "--write", *sets]) == 0
    st = (tmp_path / "out" / "STATUS.md").read_text()
    assert "18 complete, 9 pending of 27 runs" in st and "1 complete of 1 run;" in st
    walls = [json.loads((d / "summary.json").read_text())["wall_time_s"] for lab in grid_labels for d in dirs[lab][:2]]
    assert f"left {9 * sum(walls) / 18 / 3600:.2f} h" in st  # 1 ms each at their mean pace
    assert "| rc200_A500 | 2 | pending | - | - |" in st and "the mean of 18 complete" in st
    assert mod.main(argv + ["report", *sets]) == 0
    results = (tmp_path / "out" / "RESULTS.md").read_text()
    assert "## Figs. 7/8" in results and "## Fig. 6" in results and "40 fibres of 0.3 mm" in results
    assert "(n = 2)" in results and "The paper's trends" in results
    trend = pd.read_csv(tmp_path / "out" / "fig07_08_grid" / "trend_table.csv")
    assert len(trend) == 18 and {"critical_radius_um", "A_mN", "replicate", "seed", "breaks_total"} <= set(trend.columns)
    # the report's numbers are the runs' own
    for row in trend.itertuples():
        d = dirs[f"rc{row.critical_radius_um}_A{row.A_mN}"][row.replicate]
        assert row.breaks_total == json.loads((d / "summary.json").read_text())["n_breaks"]
    # Ln at every break (the plots' curve: L_total / fragments) agrees with lengths.csv (the
    # fragments of the topology) at every output
    import sys

    sys.path.insert(0, str(ROOT / "studies"))
    from paper_report import at, ln_by_breaks, load_point

    n_breaks = 0
    for lab in grid_labels:
        for d in dirs[lab][:2]:
            rep = load_point(d)
            n_breaks += len(rep["breaks"])
            fine = ln_by_breaks(rep)
            assert fine["n_fibres"].iloc[-1] == rep["lengths"]["n_fibres"].iloc[-1] == 40 + len(rep["breaks"])
            # (an output shows its step before the step's check: the breaks before it)
            for t, ln in zip(rep["lengths"].time_s, rep["lengths"].Ln_mm):
                assert at(fine, max(t - 1e-8, 0.0), "Ln_mm") == pytest.approx(ln, rel=1e-8)
    assert n_breaks > 0
    # orientation written by each run; a trace-1 tensor
    state = pd.read_csv(tmp_path / "out" / "fig07_08_grid" / "state.csv")
    assert len(state.groupby(["point", "replicate"])) == 18
    assert np.allclose(state.a_xx + state.a_yy + state.a_zz, 1.0, atol=1e-4)
    assert (state.contacts_per_fibre >= 0).all()
    assert all((d[r] / "orientation.csv").exists() for lab, d in dirs.items() if lab in grid_labels for r in (0, 1))
    trends = pd.read_csv(tmp_path / "out" / "trend_table.csv")
    assert any(trends["paper's claim"].str.startswith("larger R_c breaks faster"))
    # with the three radii at an A, each step between them has its own paired row (monotone?)
    steps = trends[trends["paper's claim"].str.startswith("...from R_c")]
    assert sorted(steps["paper's claim"].str.extract(r"from R_c (\d+) to (\d+)").agg(" ".join, axis=1)) == \
        sorted(["200 250", "250 300"] * 3)
    assert steps["difference"].str.endswith("(n = 2)").all()
    # a user's Couette experiment (in its own units) overlaid and compared with every point
    exp = tmp_path / "couette.csv"
    exp.write_text("time [ms], Ln [um], Lw [um]\n0, 300, 300\n0.5, 290, 296\n0.9, 270, 290\n5, 200, 250\n")
    before = (tmp_path / "out" / "RESULTS.md").read_text()
    bad = tmp_path / "bad.csv"
    bad.write_text("time [ms], Ln [kg]\n0, 1\n")
    assert mod.main(argv + ["report", *sets, "--experiment", str(bad)]) == 2
    assert (tmp_path / "out" / "RESULTS.md").read_text() == before  # nothing rewritten
    assert mod.main(argv + ["report", *sets, "--experiment", str(exp)]) == 0
    results = (tmp_path / "out" / "RESULTS.md").read_text()
    assert "## Against the Couette experiment (`couette.csv`)" in results
    errs = pd.read_csv(tmp_path / "out" / "experiment_errors.csv")
    assert sorted(errs.point) == sorted(grid_labels + ["rc200_A1665"])
    assert (errs["times compared"] == 3).all() and np.allclose(errs["up to [s]"], 0.9e-3)  # not the 5 ms row
    row = errs.set_index("point").loc["rc200_A500"]
    t, ln_exp, lw_exp = np.array([0, 0.5e-3, 0.9e-3]), np.array([0.3, 0.29, 0.27]), np.array([0.3, 0.296, 0.29])
    runs = [pd.read_csv(d / "lengths.csv") for d in dirs["rc200_A500"][:2]]
    for q, measured in (("Ln", ln_exp), ("Lw", lw_exp)):
        mean = np.mean([np.interp(t, r.time_s, r[f"{q}_mm"]) for r in runs], axis=0)
        assert row[f"RMSE {q} [mm]"] == pytest.approx(np.sqrt(np.mean((mean - measured) ** 2)), rel=1e-3, abs=1e-6)


def test_park_names_each_interrupted_runs_checkpoint_and_tables_but_not_its_bulk(tmp_path, capsys):
    """``paper.py park`` with nothing running: it lists what a commit must carry (the last
    complete checkpoint and the small tables; not the dump, topology or LAMMPS log) and says
    which interrupted run has no checkpoint to carry."""
    from fibrelammps import checkpoint as ckpt

    mod = _studies()
    grid = tmp_path / "work" / "fig07_08_grid"
    part = grid / ".couette-aaaa.partial"
    (part / ckpt.CURRENT).mkdir(parents=True)
    for name in ("lengths.csv", "summary.json", "config.toml", "traj.lammpsdump", "topology.data", "log.lammps"):
        (part / name).write_text("x\n")
    (part / ckpt.CURRENT / ckpt.RESTART).write_bytes(b"restart")
    (part / ckpt.CURRENT / "COMPLETE").write_text('{"step": 7, "time_s": 0.25}')
    (part / "checkpoint.new").mkdir()  # an unfinished one is not carried
    (part / "checkpoint.new" / ckpt.RESTART).write_bytes(b"half")
    (grid / ".couette-bbbb.partial").mkdir()  # stopped before its first checkpoint
    assert mod.main(["--work", str(tmp_path / "work"), "park"]) == 0
    said = capsys.readouterr().out
    line = next(ln for ln in said.splitlines() if ln.startswith("to carry them:"))
    carried = {Path(p).relative_to(part).as_posix() for p in line.split(" -- ")[1].split()}
    assert carried == {"lengths.csv", "summary.json", "config.toml", "checkpoint/lammps.restart", "checkpoint/COMPLETE"}
    assert "t = 0.25 s" in said and "couette-bbbb.partial: no complete checkpoint to carry" in said


def test_points_go_to_the_studies_that_hold_them(tmp_path, monkeypatch, capsys):
    """``run --points`` hands each study only its own labels, skips a study that holds none of
    them, and stops with a one-line error (exit 2, nothing run) on a label no study named holds."""
    import fibrelammps.sweep_exec as se

    calls = []
    monkeypatch.setattr(se, "execute", lambda path, **kw: calls.append((Path(path).stem, kw["points"])) or 0)
    mod = _studies()
    argv = ["--work", str(tmp_path / "work"), "--out", str(tmp_path / "out"), "run"]
    studies = ["fig07_08_grid", "fig10_11_relaxation", "fig06_empirical_A"]
    assert mod.main(argv + studies + ["--points", "rc300_A250,ramp_rc200_A500,rc200_A500"]) == 0
    assert calls == [("table2", ["rc300_A250", "rc200_A500"]), ("fig10_11_relaxation", ["ramp_rc200_A500"])]
    calls.clear()
    assert mod.main(argv + studies[:1] + ["--points", "ramp_rc200_A500"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert calls == [] and len(err) == 1 and "'ramp_rc200_A500'" in err[0] and "fig07_08_grid" in err[0]
    assert mod.main(argv + studies[:1]) == 0 and calls == [("table2", None)]


def test_park_stops_a_run_that_no_sweep_started_with_its_checkpoint(tmp_path, capsys):
    """A study point run by hand (``fibrelammps run`` on 2 ranks, no sweep above it): ``park``
    signals its ranks through its lock, once, not their launcher; the run checkpoints and
    stops, and park names the checkpoint to carry."""
    import os
    import shutil
    import subprocess
    import sys
    import time

    mod = _studies()
    grid = tmp_path / "work" / "fig07_08_grid"
    grid.mkdir(parents=True)
    run = grid / "couette-lone"
    mpirun = Path(sys.executable).with_name("mpirun")
    if not mpirun.exists() and not shutil.which("mpirun"):
        pytest.skip("no mpirun")
    sets = ["fibres.count=40", "fibres.length=0.3 mm", "contact.A=100 mN", "numerics.safety=0.25",
            "run.duration=0.05 s", "run.output_interval=0.005 s"]
    cmd = [str(mpirun if mpirun.exists() else shutil.which("mpirun")), "-np", "2", sys.executable, "-m",
           "fibrelammps.cli", "run", "couette", "--quiet", "--out", str(run), *[a for s in sets for a in ("--set", s)]]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    lengths = grid / ".couette-lone.partial" / "lengths.csv"
    t0 = time.time()
    while time.time() - t0 < 180 and proc.poll() is None:  # until it is past its start
        if lengths.exists() and len(lengths.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[0][-2000:]
    assert mod.main(["--work", str(tmp_path / "work"), "park", "--wait", "120"]) == 0
    said = capsys.readouterr().out
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 143, out[-2000:]
    assert "asked the run couette-lone to stop" in said and "asked the sweep" not in said
    summary = json.loads((grid / ".couette-lone.partial" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["mpi_ranks"] == 2
    line = next(ln for ln in said.splitlines() if ln.startswith("to carry them:"))
    assert "checkpoint/lammps.restart" in line and "traj.lammpsdump" not in line
    assert not list(grid.glob(".*.lock"))


def test_fig12_loop_test_fits_eq17_both_ways_and_a_users_loop_test(tmp_path, capsys):
    """Fig. 12 on 41 loops per seed: the study runs the loop-test scene through the sweep; the
    report fits eq. 17 per joint (through the loop's weakest link) and per loop, and a user's
    loop test drawn from eq. 17 itself (m = 2.055, the paper's mean) gets its m back within the
    fit's interval; radii outside eq. 17's range are a one-line error."""
    mod = _studies()
    spec = mod.STUDIES["fig12_loop_test"]
    assert {v["breakage.m"] for v in spec.values()} == {15.0, 5.9}
    sets = ["--set", "fibres.count=41"]
    argv = ["--work", str(tmp_path / "work"), "--out", str(tmp_path / "out")]
    assert mod.main(argv + ["run", "fig12_loop_test", "--replicates", "1", *sets]) == 0
    from fibrelammps.analysis.strength_law import Eq17

    r = Eq17().sample(300, 2.055, 119.0, 371.0, np.random.default_rng(12))
    mine = tmp_path / "loops.csv"
    pd.DataFrame({"radius [mm]": r / 1e3}).to_csv(mine, index=False)
    assert mod.main(argv + ["report", *sets, "--loop-radii", str(mine)]) == 0
    results = (tmp_path / "out" / "RESULTS.md").read_text()
    assert "## Fig. 12" in results and (tmp_path / "out" / "fig12_loop_test" / "fig12_weibull.png").exists()
    fits = pd.read_csv(tmp_path / "out" / "fig12_loop_test" / "loop_fits.csv")
    assert sorted(fits.point) == ["loop_m15", "loop_m5.9"] and (fits.broken == fits.loops).all()
    # the virtual loop test recovers the per-joint m it was run with (41 loops: a wide interval),
    # and the per-loop reading of the same radii gives a smaller m (README "Loop test")
    for row in fits.itertuples():
        assert row.m_per_joint_lo <= row.m_in <= row.m_per_joint_hi
        assert row.m_eq17_per_loop < row.m_per_joint
    mean15 = fits.set_index("point").loc["loop_m15", "mean_break_radius_um"]
    assert 135.0 < mean15 < 160.0  # the weakest link at m = 15: 145.6 um (README)
    line = next(ln for ln in results.splitlines() if ln.startswith("| yours (`loops.csv`)"))
    lo, hi = (float(x) for x in line.split("|")[6].split("[")[1].split("]")[0].split(","))
    assert lo < 2.055 < hi
    # 41 loops end above the smallest of these radii: no weakest-link fit, and it says why
    assert "the model's loops end at" in line.split("|")[5]
    # radii within the loops' profile get the weakest-link fit too
    pd.DataFrame({"radius [mm]": r[r > 0.2e3][:60] / 1e3}).to_csv(mine, index=False)
    assert mod.main(argv + ["report", *sets, "--loop-radii", str(mine)]) == 0
    line = next(ln for ln in (tmp_path / "out" / "RESULTS.md").read_text().splitlines() if ln.startswith("| yours"))
    assert "[" in line.split("|")[5]
    paper = next(ln for ln in results.splitlines() if ln.startswith("| the paper's (48 loops)"))
    assert "2.06" in paper and "204.6" in paper
    pd.DataFrame({"radius_um": [100.0, 200.0, 300.0]}).to_csv(mine, index=False)
    capsys.readouterr()
    assert mod.main(argv + ["report", *sets, "--loop-radii", str(mine)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--loop-radii" in err[0] and "119-371 um" in err[0]
