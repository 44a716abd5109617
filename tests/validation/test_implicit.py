"""The implicit overdamped step (numerics.integrator = 'implicit', plugin fix fibre/implicit)
against analytic references, at time steps far beyond the explicit stability limits.

- the lowest bending mode of a near-straight chain decays at the implicit Euler rate
  ln(1 + lambda dt)/dt of the beam-theory eigenvalue lambda (a wrong step Jacobian changes it);
- a loaded cantilever comes to the moment law's large deflection (steady states are exact);
- the tension of a fibre at 45 degrees in shear is the drag sum (the flow term of the step);
- a rigid fibre tumbles with Jeffery's period;
- the dense sheared cell keeps its contacts, breaks, and stays within its bond strain."""

import math

import numpy as np
import pandas as pd
import pytest

from conftest import fibre_angle_xy, make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.analysis.modes import mode_amplitude
from fibrelammps.analysis.rotation import tumbling_period
from fibrelammps.physics.bonds import peak_tension
from fibrelammps.physics.hydro import jeffery_period
from fibrelammps.physics.reference import cantilever_linear_tip, cantilever_tip, lowest_bending_mode
from fibrelammps.scenes.base import Topology

L_SEG = 0.1
D = 0.019
EI = 7.3e10 * math.pi * D**4 / 64
K = EI / L_SEG
ZETA = 3 * math.pi * 200.0 * L_SEG
IMPLICIT = dict(numerics__integrator="implicit")


@pytest.mark.parametrize("n,lam_dt", [(6, 0.5), (12, 4.0), (9, 30.0)])
def test_bending_mode_decays_at_the_implicit_euler_rate(tmp_path, n, lam_dt):
    rate, shape = lowest_bending_mode(n, L_SEG, K, ZETA)
    shape = shape / np.max(np.abs(shape))
    explicit_limit = ZETA * L_SEG**2 / (8 * K)  # the zig-zag mode's explicit-Euler bound
    dt = lam_dt / rate
    x0 = np.column_stack([0.2 + L_SEG * np.arange(n), 0.6 + 1e-4 * L_SEG * shape, np.full(n, 0.6)])
    topo = Topology.from_chains([x0], np.array([2.0, 1.2, 1.2]), 1e-7)
    steps = min(8, max(2, int(3 / math.log10(1 + lam_dt))))  # stay well above the dump's precision
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__timestep=f"{dt} s", run__duration=f"{steps * dt} s",
                   run__output_interval=f"{dt} s", **IMPLICIT)
    sim, out, _ = run_sim(cfg, tmp_path / "relax", topology=topo)
    assert sim.model.dt > 2 * explicit_limit or lam_dt < 1  # the hard cases are beyond explicit reach
    d = read_dump(out / "traj.lammpsdump")
    amp = mode_amplitude(d.positions(), shape)
    per_step = amp[1:] / amp[:-1]
    # implicit Euler on the linear mode: a factor 1/(1 + lambda dt) per step, exactly
    assert per_step == pytest.approx(np.full(steps, 1.0 / (1.0 + lam_dt)), rel=2e-3)


@pytest.mark.parametrize("dt", ["1e-4 s", "1e-3 s"])
def test_cantilever_comes_to_the_moment_law(tmp_path, dt):
    n = 6
    load = 1.0 * L_SEG * n / cantilever_linear_tip(n, L_SEG, EI, 1.0)  # root joint ~0.5 rad
    x0 = np.column_stack([0.3 + L_SEG * np.arange(n), np.full(n, 0.6), np.full(n, 0.6)])
    topo = Topology.from_chains([x0], np.array([2.0, 2.0, 1.2]), 1e-7)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__duration="1 s", run__output_interval="0.25 s",
                   run__timestep=dt, **IMPLICIT)
    # the clamp: beads 1 and 2 outside the implicit fix's group (a zeroed force would not
    # hold them: the step couples them to their loaded neighbours)
    extra = ["group clamp id 1 2", "group mobile subtract all clamp", "unfix drag",
             f"fix drag mobile fibre/implicit {ZETA:.12g} bend {K:.12g} tol 1e-8 reneighbor shear",
             f"group tip id {n}", f"fix load tip addforce 0.0 {load:.12g} 0.0"]
    sim, out, _ = run_sim(cfg, tmp_path / "cant", topology=topo, extra_commands=extra)
    assert np.array_equal(read_dump(out / "traj.lammpsdump").positions()[-1][:2], x0[:2])
    pos = read_dump(out / "traj.lammpsdump").positions()
    assert np.max(np.abs(pos[-1] - pos[-2])) < 1e-6 * L_SEG, "cantilever not at equilibrium"
    tip = (pos[-1] - pos[-1][0])[-1, :2]
    exact = cantilever_tip(n, L_SEG, K, load)[-1]
    cosine = cantilever_tip(n, L_SEG, K, load, moment_law=lambda a: K * math.sin(a))[-1]
    err = np.linalg.norm(tip - exact)
    # the springs stretch by load/k (~1e-3 of a segment): beyond that the deflection is exact
    assert err < 0.01 * exact[1] and np.linalg.norm(tip - cosine) > 2 * err, (tip, exact)


@pytest.mark.parametrize("n_seg,G,dt", [(10, 40.0, "2e-4 s"), (25, 16.65, "5e-4 s")])
def test_tension_at_45_degrees_is_the_drag_sum(tmp_path, n_seg, G, dt):
    """A straight fibre rotating through the extensional quadrant: at 45 deg the middle bond
    carries sum zeta (G/2) x_k over one half, whatever the step (here dt k/zeta >> 1)."""
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n_seg:.1f} mm", flow__shear_rate=f"{G} 1/s",
                   fibres__initial_angle="60 deg", hydro__rotational_friction=False,
                   run__duration=f"{0.8 / G} s", run__output_interval=dt, run__timestep=dt, **IMPLICIT)
    sim, out, _ = run_sim(cfg, tmp_path / "t45")
    assert sim.model.dt * sim.model.bonds.k / ZETA > 10  # far beyond the bonds' explicit limit
    d = read_dump(out / "traj.lammpsdump")
    pos = d.positions()
    ang = np.mod(fibre_angle_xy(pos), math.pi)
    k = int(np.argmin(np.abs(ang - math.pi / 4)))
    assert abs(ang[k] - math.pi / 4) < 0.02
    bonds = np.linalg.norm(np.diff(pos[k], axis=0), axis=1)
    mid = (n_seg - 1) // 2
    tension = sim.model.bonds.k * (bonds[mid] - L_SEG)
    expected = peak_tension(ZETA, G, L_SEG, n_seg) * math.sin(2 * ang[k])
    assert tension == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("n_seg,G,dt", [(12, 40.0, "1e-4 s"), (12, 40.0, "5e-4 s"), (5, 30.0, "1e-3 s")])
def test_jeffery_period(tmp_path, n_seg, G, dt):
    T = jeffery_period(n_seg, 0.1, 0.019, G)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n_seg:.1f} mm", flow__shear_rate=f"{G} 1/s",
                   fibres__initial_angle="90 deg", hydro__rotational_friction_fix="plugin", run__timestep=dt,
                   run__duration=f"{0.56 * T} s", run__output_interval=f"{T / 200} s", **IMPLICIT)
    sim, out, _ = run_sim(cfg, tmp_path / "jeff")
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    ang = fibre_angle_xy(d.positions())
    period = tumbling_period(t, ang)
    assert period == pytest.approx(T, rel=0.03)


@pytest.mark.parametrize("n_fibres,length,G", [(60, "0.6 mm", "16.65 1/s"), (40, "0.5 mm", "100 1/s")])
def test_a_chain_is_solved_exactly_by_its_preconditioner(tmp_path, n_fibres, length, G):
    """With the contacts made negligible, the step's matrix is the chains' own (bonds and joints)
    and the preconditioner solves it exactly: one iteration per step, for fibres packed bent up to
    0.5 rad, across the periodic box (fibres longer than it cross several times), at a step 5x
    the explicit bending limit and far beyond the bonds'. A preconditioner that dropped the joints' couplings or cut the
    chains at the box would take tens (measured: 30-85 in this cell)."""
    # (as packed, unsettled; the contact iterations off: they act on the contacts' own law)
    cfg = make_cfg("couette", fibres__count=n_fibres, fibres__length=length, flow__shear_rate=G,
                   contact__A="1e-9 mN", run__duration="0.01 s", run__timestep="2.5e-4 s",
                   run__output_interval="0.005 s", numerics__settle_time="0 s", numerics__contact_newton=0,
                   numerics__step_displacement="off", **IMPLICIT)  # one solve per step
    sim, out, summary = run_sim(cfg, tmp_path / "free")
    m = sim.model
    assert m.dt > 4 * m.timestep.explicit_limits["bending"] and m.dt > 20 * m.drag.zeta / (2 * m.bonds.k)
    box = sim.topology.box[:3]
    assert float(length.split()[0]) > min(box)  # the chains cross the box
    stats = summary["implicit_solver"]
    assert stats["steps"] == 40 and stats["max_iterations"] == 1, stats


CELL = dict(fibres__count=60, fibres__length="0.6 mm", run__output_interval="0.005 s")


@pytest.mark.parametrize("dt,strain", [("5e-5 s", 0.03), ("1e-4 s", 0.03), ("2.5e-4 s", 0.05)])
def test_dense_cell_holds_its_contacts_and_breaks(tmp_path, dt, strain):
    """The default dense cell at the smallest paper A with critical breakage at 200 um, 25-140x
    beyond the explicit contact limit: no pair closer than 0.8 D at any output, bonds within a
    few per cent (the explicit scheme's test, tests/validation/test_dense_cell.py, holds them
    to 3 %; at G dt = 4e-3 the transient loads are larger: benchmarks/results/speed_error.md)."""
    cfg = make_cfg("couette", contact__A="250 mN", run__duration="0.1 s", run__timestep=dt,
                   breakage__model="critical", breakage__critical_radius="200 um", **CELL, **IMPLICIT)
    sim, out, summary = run_sim(cfg, tmp_path / "cell")
    assert sim.model.dt > 10 * sim.model.timestep.explicit_limits["contacts"]
    c = pd.read_csv(out / "contacts.csv")
    assert len(c) == 21
    assert (c.min_between_D >= 0.8).all() and (c.min_image_D >= 0.8).all()
    assert summary["max_bond_strain"] < strain
    assert summary["status"] == "complete" and summary["n_breaks"] > 0
    # the explicit update's contact bound is no warning here (the step is stable beyond it)
    assert not any("step limit" in m for m in summary["messages"])


def test_ten_times_the_default_A_runs_at_a_shorter_step_or_says_to_take_one(tmp_path):
    """A hard case of issue 9: A at 10x the default (5000 mN). At a fixed 1e-4 s the linearised
    step cannot hold the start's contact loads: the run stops and names run.timestep; at 2e-5 s
    (still 110x the explicit contact limit) it runs, its contacts hold, and joints break. With the
    adaptive step (the default) 1e-4 s runs too: it takes the shorter steps where beads move fast."""
    from fibrelammps.diagnosis import SimulationUnstable

    base = dict(contact__A="5000 mN", run__duration="0.03 s", breakage__model="critical",
                breakage__critical_radius="200 um", **CELL, **IMPLICIT)
    fixed = dict(numerics__step_displacement="off", numerics__break_substeps=1)
    with pytest.raises(SimulationUnstable, match=r"lower run\.timestep"):
        run_sim(make_cfg("couette", run__timestep="1e-4 s", **base, **fixed), tmp_path / "big")
    for name, over in (("small", dict(run__timestep="2e-5 s", **fixed)), ("adaptive", dict(run__timestep="1e-4 s"))):
        sim, out, summary = run_sim(make_cfg("couette", **base, **over), tmp_path / name)
        assert sim.model.dt > 100 * sim.model.timestep.explicit_limits["contacts"]
        c = pd.read_csv(out / "contacts.csv")
        assert (c.min_between_D >= 0.8).all() and (c.min_image_D >= 0.8).all(), name
        assert summary["status"] == "complete" and summary["n_breaks"] > 0, name
    assert summary["substepped_steps"] > 0


def test_a_chunk_that_stretched_a_bond_past_l_max_is_run_again(tmp_path):
    """The contact style's guard against a bond longer than l_max (its cutoffs assume none) stops
    the run on the one rank that meets it, inside a chunk, where the chunk cannot be run again.
    With the adaptive step the implicit fix's ``stretch retry`` has the style record the bond
    instead, reduced over the ranks, and the chunk is run again in more sub-steps. The case: the
    10x-A cell at 1e-4 s with the bound 12.7 um, which stopped at 0.03 s on a bond past l_max
    before (measured), completes. Since the fix's end-of-step contact check, the step that
    carried a pair into its partner (and stretched the bond at the next) is caught itself, as an
    overlap (measured: one chunk run again for it, none for a stretch, bonds below 2 %)."""
    base = dict(contact__A="5000 mN", run__duration="0.03 s", breakage__model="critical",
                breakage__critical_radius="200 um", run__timestep="1e-4 s", numerics__step_displacement="12.7 um",
                **CELL, **IMPLICIT)
    sim, out, summary = run_sim(make_cfg("couette", **base), tmp_path / "r")
    assert summary["status"] == "complete" and summary["n_breaks"] > 0
    assert summary["steps_run_again_stretched"] + summary["steps_run_again_overlap"] >= 1
    assert summary["max_bond_strain"] < 0.25  # the chunk that went wrong was not kept
    assert "stretch retry" in (out / "in.lammps").read_text()
