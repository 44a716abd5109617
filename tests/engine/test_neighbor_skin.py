"""numerics.neighbor_skin is a speed knob only: the trajectory must not depend on it."""

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.engine import Simulation


def _cfg(skin, integrator="explicit", A="500 uN"):
    # a dense couette cell with contacts and breakage: the contact plugin's trimmed neighbour
    # list and the ghost cutoff both depend on the skin. Fibres shorter than the cell, so that
    # none lies (nearly) collinear with its own periodic image: that contact is ill-conditioned
    # and amplifies round-off, which would hide what this test is about. A weak A: eq. 14 is cut
    # off with a force step F(d_cut) = 2.5e-3 A, and at mN A that step turns the round-off of the
    # sum order into a pair crossing the cutoff a step apart (nm differences); the lists do not
    # depend on A.
    return make_cfg("couette", fibres__count=120, fibres__length="0.5 mm", cell__aspect=[1, 1, 1], run__duration="0.02 s",
                    run__output_interval="0.01 s", breakage__model="critical", breakage__critical_radius="400 um",
                    numerics__neighbor_skin=skin, run__seed=7, contact__A=A, numerics__integrator=integrator)


def test_skin_renders_and_is_not_physics(tmp_path):
    text = Simulation(_cfg("12 um"), run_dir=tmp_path / "a", progress=False).render_input()
    assert "neighbor        0.012 bin" in text
    assert _cfg("12 um").physics_hash() == _cfg("auto").physics_hash()


# the explicit update at the weak A above; the implicit step (the default), whose contacts at
# 500 uN do not hold this load (the run stops: raise contact.A), at 50 mN, where the cutoff's step
# is still below the round-off that the sum order changes
@pytest.mark.parametrize("integrator,A", [("explicit", "500 uN"), ("implicit", "50 mN")])
@pytest.mark.parametrize("skin", ["8 um", "120 um"])
def test_trajectory_independent_of_skin(tmp_path, skin, integrator, A):
    _, ref, s_ref = run_sim(_cfg("auto", integrator, A), tmp_path / "ref")
    _, out, s_out = run_sim(_cfg(skin, integrator, A), tmp_path / "alt")
    a, b = read_dump(ref / "traj.lammpsdump"), read_dump(out / "traj.lammpsdump")
    assert len(a.steps) == len(b.steps) >= 3
    # same physics to round-off (the sum order of forces changes with the lists)
    assert np.max(np.abs(a.positions() - b.positions())) < 1e-8
    assert s_ref["n_breaks"] == s_out["n_breaks"] > 0
