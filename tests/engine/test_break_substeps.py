"""The check interval after a check that cut joints, run in sub-steps (numerics.break_substeps):
the run's clock, schedules, outputs and the imposed flow stay those of its own step."""

import json
import re

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.config import ConfigError

# a small packed cell whose joints break from the start, at a step 5x the one at which a cut
# joint's arm moves one diameter (so 'auto' sub-steps)
CELL = dict(fibres__count=40, fibres__length="0.5 mm", run__duration="0.1 s", run__output_interval="0.01 s",
            breakage__model="probabilistic", breakage__sampling="per_check", breakage__max_radius="600 um",
            numerics__integrator="implicit", run__timestep="2e-4 s")


def _thermo_times(log: str) -> dict:
    """step -> LAMMPS' own clock (thermo 'time'), from the log's thermo blocks."""
    out = {}
    for block in re.findall(r"\n\s*Step\s+Time\s+c_maxbond\s*\n(.*?)\nLoop time", log, re.S):
        for line in block.splitlines():
            f = line.split()
            if len(f) == 3 and f[0].isdigit():
                out[int(f[0])] = float(f[1])
    return out


#: the adaptive step's variants: the break rule alone, neither rule, both (the defaults), and a
#: displacement bound so tight that chunks are run again
VARIANTS = {"breaks": dict(numerics__step_displacement="off"),
            "none": dict(numerics__step_displacement="off", numerics__break_substeps=1),
            "adaptive": {},
            "tight": dict(numerics__step_displacement="2 um")}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("substeps")
    return {k: run_sim(make_cfg("couette", **{**CELL, **v}), base / k) for k, v in VARIANTS.items()}


def _model(scene="couette", **over):
    from fibrelammps.engine import scene_model

    return scene_model(make_cfg(scene, **over))


def test_auto_sub_steps_at_a_large_step_and_not_at_a_small_one():
    assert _model(**CELL).break_substeps > 1
    assert _model(**{**CELL, "run__timestep": "2e-5 s"}).break_substeps == 1
    assert _model(**{**CELL, "numerics__integrator": "explicit", "run__timestep": "auto"}).break_substeps == 1


def test_each_check_that_cut_joints_sub_steps_the_next_interval(runs):
    sim, out, summary = runs["breaks"]
    assert summary["status"] == "complete" and summary["n_breaks"] > 3
    times = sorted({float(r.split(",")[0]) for r in (out / "breaks.csv").read_text().splitlines()[1:]})
    end = summary["simulated_time_s"]
    log = (out / "log.lammps").read_text()
    m = sim.model.break_substeps
    expect = sum(1 for t in times if t < end - 1e-12)
    assert len(re.findall(r"^undump traj", log, re.M)) == expect
    assert len(re.findall(rf"^run {m} pre yes post no", log, re.M)) == expect  # one step, in m sub-steps
    assert "undump" not in (runs["none"][1] / "log.lammps").read_text()


def test_sub_steps_keep_the_clock_the_outputs_and_the_flow(runs):
    """Frames at the run's own output steps, LAMMPS' clock at step*dt and the box tilt at the
    imposed flow's G t Ly (wrapped by the flips), with and without sub-steps, and with chunks
    run again from their start."""
    for b, (sim, out, summary) in runs.items():
        assert summary["status"] == "complete", b
        m = sim.model
        d = read_dump(out / "traj.lammpsdump")
        assert list(d.steps) == list(range(0, m.n_steps + 1, m.output_every)), b
        t = d.steps * m.dt
        lx, ly = d.box[:, 0], d.box[:, 1]
        tilt = m.shear_rate * t * ly
        wrapped = tilt - lx * np.round(tilt / lx)
        np.testing.assert_allclose(d.box[:, 3], wrapped, rtol=0, atol=1e-9)
        assert np.max(np.abs(np.diff(d.box[:, 3]))) > 0.5 * lx[0]  # a flip came in
        clock = _thermo_times((out / "log.lammps").read_text())
        assert clock[m.n_steps] == pytest.approx(m.n_steps * m.dt, rel=1e-9), b
        rows = (out / "lengths.csv").read_text().splitlines()[1:]
        np.testing.assert_allclose([float(r.split(",")[0]) for r in rows],
                                   np.arange(len(rows)) * m.output_every * m.dt, rtol=0, atol=1e-12)
    assert json.loads((runs["breaks"][1] / "provenance.json").read_text())["derived"]["break_substeps"] > 1


def test_a_chunk_that_went_too_far_is_run_again_in_more_sub_steps(runs):
    """Each accepted (sub-)step moved no bead farther than REJECT bounds relative to the flow."""
    from fibrelammps.operations.adaptive import REJECT

    tight, adaptive = runs["tight"][2], runs["adaptive"][2]
    assert tight["steps_run_again"] > 0 and tight["substeps_run"] > adaptive["substeps_run"]
    assert tight["implicit_solver"]["largest_step_displacement_um"] <= REJECT * 2.0 + 1e-9
    assert runs["none"][2]["implicit_solver"]["largest_step_displacement_um"] > REJECT * 2.0  # the bound bites


def test_the_loop_test_refuses_sub_steps():
    with pytest.raises(ConfigError, match="numerics.break_substeps"):
        make_cfg("loop-test", numerics__break_substeps=3)
    assert _model("loop-test").break_substeps == 1


def test_chunks_run_again_before_the_first_output_keep_the_t0_frame(tmp_path):
    """A chunk run again goes back to the dump file as it stood at the chunk's start: with one
    output interval for the whole run, every chunk run again comes before the first output (the
    first chunk, whose set-up wrote the t = 0 frame, and later ones), and the t = 0 frame stays,
    once."""
    sim, out, summary = run_sim(make_cfg("couette", **{**CELL, **VARIANTS["tight"], "run__duration": "0.02 s",
                                                      "run__output_interval": "0.02 s"}), tmp_path / "r")
    assert summary["status"] == "complete" and summary["steps_run_again"] >= 2
    d = read_dump(out / "traj.lammpsdump")
    assert list(d.steps) == [0, sim.model.n_steps]
    first = (out / "traj.lammpsdump").read_text().split("ITEM: TIMESTEP\n")[1:]
    assert [int(f.split("\n", 1)[0]) for f in first] == [0, sim.model.n_steps]
