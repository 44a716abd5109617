"""Fibres never pass through each other in the dense sheared cell (the hard case two-fibre tests
cannot see): the paper-proportioned cell at the smallest A the paper names, read in mN, keeps
every centre-line distance, between fibres and to their own Lees-Edwards images, at >= 0.8 D at
every output; the same cell at the micronewton reading trips the run's warning."""

import json

import pandas as pd
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.engine import CONTACT_COLUMNS

# the default couette cell: 60 fibres of 0.6 mm at 30 wt%, 0.72 x 0.33 x 0.33 mm (cross-section 0.55 L)
CELL = dict(fibres__count=60, fibres__length="0.6 mm", run__output_interval="0.005 s")
# as the paper study uses it: critical breakage at 200 um and a stepwise ramp (scaled to the run)
STUDY = dict(breakage__model="critical", breakage__critical_radius="200 um", flow__ramp_time="0.05 s",
             flow__ramp_steps=5)


def test_paper_cell_proportions():
    from fibrelammps.engine import scene_model
    from fibrelammps.scenes import SCENES
    import numpy as np

    cfg = make_cfg("couette", **CELL)
    box = SCENES["couette"].build(cfg, scene_model(cfg), np.random.default_rng(1)).box
    assert box[0] == pytest.approx(1.2 * 0.6) and 0.5 * 0.6 <= box[1] == box[2] <= 0.6 * 0.6


@pytest.mark.parametrize("study", [False, True], ids=["sheared", "ramp+breakage"])
def test_contacts_hold_at_the_smallest_paper_A(tmp_path, study):
    cfg = make_cfg("couette", contact__A="250 mN", run__duration="0.1 s", **CELL, **(STUDY if study else {}))
    sim, out, summary = run_sim(cfg, tmp_path / "hold")  # 0.1 s: 1.7 strain units at full rate
    c = pd.read_csv(out / "contacts.csv")
    assert list(c.columns) == list(CONTACT_COLUMNS)
    assert len(c) == 21 and c.time_s.iloc[-1] == pytest.approx(0.1)
    assert (c.min_between_D >= 0.8).all() and (c.min_image_D >= 0.8).all()
    assert (c["n_pairs_below_0.9D"] == 0).all()
    assert summary["contacts"]["min_between_D"] == pytest.approx(c.min_between_D.min())
    assert not any("do not hold" in m for m in summary["messages"])
    assert summary["max_bond_strain"] < 0.03  # bonds stay a few per cent at most
    assert summary["status"] == "complete"
    if study:  # joints past 200 um break, and the fragments (new bodies, tips at d = D) hold too
        assert summary["n_breaks"] > 0


def test_a_too_weak_A_stops_the_implicit_run_and_names_contact_A(tmp_path):
    """The default (implicit) step runs a chunk in which a pair went past D/2 again in more
    sub-steps; when even sub-steps below the contact law's explicit limit let it through, the force
    is too weak for the load: the run stops and says to raise contact.A, its outputs kept."""
    from fibrelammps.diagnosis import SimulationUnstable

    cfg = make_cfg("couette", contact__A="250 uN", run__duration="0.05 s", breakage__model="none", **CELL)
    with pytest.raises(SimulationUnstable, match=r"cannot hold the load.*raise contact\.A \(now 250 uN\)"):
        run_sim(cfg, tmp_path / "leak")
    kept = tmp_path / "leak.unstable"
    assert (kept / "contacts.csv").exists() and len(pd.read_csv(kept / "contacts.csv")) >= 1


def test_a_too_weak_A_trips_the_warning(tmp_path):
    """The explicit update runs on and warns at the output that sees pairs below D/2."""
    cfg = make_cfg("couette", contact__A="250 uN", run__duration="0.05 s", breakage__model="none", **CELL,
                   numerics__integrator="explicit")
    with pytest.warns(UserWarning, match=r"contacts do not hold.*raise contact\.A \(now 250 uN\)"):
        sim, out, summary = run_sim(cfg, tmp_path / "leak")
    c = pd.read_csv(out / "contacts.csv")
    assert (c["n_pairs_below_0.5D"] > 0).any() and c.min_between_D.min() < 0.5
    assert summary["contacts"]["max_pairs_below_0.5D"] > 0
    assert any("do not hold" in m for m in json.loads((out / "summary.json").read_text())["messages"])


# a cell whose packing bends joints up to the 0.5 rad limit: 150 fibres of 1 mm at 30 wt%
# (the adaptive step off: what the settling does for the large step itself)
PACKED = dict(fibres__count=150, fibres__length="1.0 mm", numerics__integrator="implicit",
              run__timestep="2.4e-4 s", run__duration="1.2e-3 s", run__output_interval="2.4e-4 s",
              numerics__step_displacement="off")


def test_the_packed_cell_settles_at_rest_before_a_large_step(tmp_path):
    """Started at once with a large implicit step, the packed cell's bent joints snap straight in
    its first steps (bonds strained > 2 %, contacts pressed); settled at rest first (the default
    for a step above the settle step) it starts relaxed: bonds within 1.5 %, every pair >= 1.2 D
    (1.34 D at rest). The plan is recorded in summary.json, its run sits between the input's
    settle markers, and the clock starts after it (t = 0 at the settled state)."""
    from fibrelammps.physics.bending import Bending

    cfg = make_cfg("couette", **PACKED)
    sim, out, summary = run_sim(cfg, tmp_path / "settled")
    plan = summary["settle"]
    bend, zeta = sim.model.bending, sim.model.drag.zeta
    assert plan["dt_s"] == pytest.approx(bend.settle_timestep(zeta, 0.5, sim.model.diameter / 4))
    assert plan["time_s"] == pytest.approx(15 * bend.kink_relaxation_time(zeta), rel=0.05)
    assert plan["steps"] * plan["dt_s"] == pytest.approx(plan["time_s"])
    text = (out / "in.lammps").read_text()
    assert "# settle: begin" in text and f"run             {plan['steps']} post no" in text
    assert summary["steps"] == 5 and summary["simulated_time_s"] == pytest.approx(1.2e-3)
    c = pd.read_csv(out / "contacts.csv")
    assert (c.min_between_D >= 1.2).all(), c.min_between_D.tolist()
    assert summary["max_bond_strain"] < 0.015
    _, _, snapped = run_sim(make_cfg("couette", numerics__settle_time="0 s", **PACKED), tmp_path / "snapped")
    assert snapped["settle"] is None
    assert snapped["max_bond_strain"] > 0.02


def test_no_settling_for_explicit_steps_or_a_resumed_run(tmp_path):
    """The explicit step is already below the settle step: nothing to settle. A run continued from
    a checkpoint starts from its settled state and does not settle again."""
    from fibrelammps.engine import Simulation

    explicit = Simulation(make_cfg("couette", **CELL, numerics__integrator="explicit"), run_dir=tmp_path / "e", progress=False)
    assert explicit.settle is None and "# settle" not in explicit.render_input()
    sim = Simulation(make_cfg("couette", **PACKED), run_dir=tmp_path / "i", progress=False)
    assert sim.settle["steps"] > 0 and "# settle: begin" in sim.render_input()
    assert "# settle" not in sim._resume_setup("ckpt/state.restart")
