"""Blow-ups stop the run with a diagnosis that fits the cause: the limit crossed, the step,
what to change; the outputs written so far are kept in <run>.unstable."""

import json
import warnings

import numpy as np
import pytest

from conftest import make_cfg
from fibrelammps.diagnosis import SimulationUnstable
from fibrelammps.engine import Simulation, scene_model
from fibrelammps.operations import Operation

# the explicit update's diagnoses (its stability limits, its contact bound, its margin): the
# implicit step's own blow-ups are tests/validation/test_hard_cases.py (and the last test here)
EXPLICIT = dict(numerics__integrator="explicit")
SINGLE = dict(fibres__length="1 mm", run__duration="0.2 s", run__output_interval="0.01 s", **EXPLICIT)
CELL = dict(fibres__count=40, fibres__length="0.5 mm", run__duration="0.004 s", run__output_interval="0.001 s",
            **EXPLICIT)


class Sabotage(Operation):
    """Does something to the LAMMPS state at one step, before the stability check looks."""

    name = "sabotage"
    order = 5

    def __init__(self, at, action):
        self.every = at
        self.at = at
        self.action = action

    def __call__(self, ctx):
        if ctx.step == self.at:
            self.action(ctx.sim.lmp)


def _stop(tmp_path, cfg, **kwargs):
    warnings.simplefilter("ignore")
    sim = Simulation(cfg, run_dir=tmp_path / "run", progress=False, **kwargs)
    with pytest.raises(SimulationUnstable) as info:
        sim.run()
    kept = tmp_path / "run.unstable"
    summary = json.loads((kept / "summary.json").read_text())
    assert summary["status"] == "unstable" and not (tmp_path / "run").exists()
    assert len((kept / "lengths.csv").read_text().splitlines()) >= 2  # the rows so far are kept
    msg = str(info.value)
    assert "at step" in msg and "outputs so far are kept" in msg
    return sim, msg


def test_user_timestep_above_the_contact_limit_is_named_not_the_bond_strain(tmp_path):
    # the issue's case: LAMMPS' contact style stops on a stretched bond, the cause is the step
    cfg = make_cfg("couette", run__timestep="1e-5 s", **CELL)
    sim, msg = _stop(tmp_path, cfg)
    limit = sim.model.timestep.limits["contacts"]
    assert "run.timestep = 1e-05 s exceeds the 'contacts' stability limit" in msg and f"{limit:.3g} s" in msg
    assert "max_bond_strain" not in msg


def test_user_timestep_above_the_bond_limit_is_named(tmp_path):
    cfg = make_cfg("single-fibre", run__timestep="4e-4 s", **SINGLE)
    _, msg = _stop(tmp_path, cfg)
    assert "exceeds the 'bonds' stability limit" in msg and "set run.timestep below" in msg


def test_an_overload_at_a_stable_step_is_a_stretched_bond_with_bond_advice(tmp_path):
    # a pull far beyond what the bonds are set for: not the time step's fault
    cfg = make_cfg("single-fibre", **SINGLE)
    sim, msg = _stop(tmp_path, cfg, extra_commands=["group fl_end id 1", "fix pull fl_end addforce 1e7 0 0"])
    assert "a bond stretched by" in msg and "(bound 25 %)" in msg
    assert "numerics.max_bond_strain" in msg and "run.timestep =" not in msg


def test_the_contact_style_bound_at_a_stable_step_names_the_bonds(tmp_path):
    cfg = make_cfg("couette", **CELL)
    _, msg = _stop(tmp_path, cfg, extra_commands=["group fl_end id 1", "fix pull fl_end addforce 3e6 0 0"])
    assert "l_max" in msg and "numerics.max_bond_strain" in msg and "run.timestep =" not in msg


def _poison(lmp):
    x = lmp.numpy.extract_atom("x")
    x[0, 0] = np.nan


def _fling(lmp):
    x = lmp.numpy.extract_atom("x")
    lo, hi = lmp.extract_box()[:2]
    x[0, 0] += 100.0 * (hi[0] - lo[0])


def _lose(lmp):
    lmp.commands_list(["group fl_gone id 3", "delete_atoms group fl_gone bond yes"])


@pytest.mark.parametrize("action,symptom", [(_poison, "positions of 1 beads became non-finite"),
                                            (_fling, "beads ran away"),
                                            (_lose, "1 atoms were lost")])
def test_broken_states_are_named_with_the_step(tmp_path, action, symptom):
    cfg = make_cfg("single-fibre", **SINGLE)
    every = scene_model(cfg).output_every
    _, msg = _stop(tmp_path, cfg, operations=[Sabotage(2 * every, action)])
    assert symptom in msg and f"at step {2 * every} " in msg
    assert "numerics.safety" in msg  # the derived step: advice on its margin


@pytest.mark.parametrize("action,symptom", [(_poison, "positions of 1 beads became non-finite"),
                                            (_fling, "beads ran away"),
                                            (_lose, "1 atoms were lost")])
def test_broken_states_of_the_implicit_step_are_named_with_its_advice(tmp_path, action, symptom):
    """The same sabotage under the implicit step (the default integrator): the symptom and step,
    and the implicit step's advice (its own step, not the explicit margin)."""
    cfg = make_cfg("single-fibre", **{**SINGLE, "numerics__integrator": "implicit"})
    every = scene_model(cfg).output_every
    _, msg = _stop(tmp_path, cfg, operations=[Sabotage(2 * every, action)])
    assert symptom in msg and f"at step {2 * every} " in msg
    assert "lower run.timestep" in msg and "numerics.safety" not in msg


def test_contact_forces_above_the_step_are_named_when_the_step_is_the_users_choice_or_derived():
    from fibrelammps.diagnosis import diagnose

    cfg = make_cfg("couette", **CELL)
    model = scene_model(cfg)
    msg = str(diagnose("a bond stretched by 40 % (bound 25 %)", 120, model, cfg, contact_dt_limit=model.dt / 3))
    assert "the contact forces carried at the last output set a step limit" in msg and "at step 120 " in msg
    calm = str(diagnose("a bond stretched by 40 % (bound 25 %)", 120, model, cfg, contact_dt_limit=model.dt))
    assert "contact forces" not in calm and "numerics.safety" in calm
    user = make_cfg("couette", run__timestep="1e-5 s", **CELL)
    first = str(diagnose("x", 1, scene_model(user), user, contact_dt_limit=1e-9))
    assert "run.timestep = 1e-05 s exceeds" in first and "contact forces" not in first  # the user's step first
