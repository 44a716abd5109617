"""The implicit overdamped step (numerics.integrator = 'implicit', plugin fix fibre/implicit)
against analytic references, at time steps far beyond the explicit stability limits.

- the lowest bending mode of a near-straight chain decays at the implicit Euler rate
  ln(1 + lambda dt)/dt of the beam-theory eigenvalue lambda (a wrong step Jacobian changes it),
  or by BDF2's recurrence, which converges to beam theory's rate at second order;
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


def _relax_lowest_mode(tmp_path, n, dt, steps, scheme, outputs_per_step=1):
    """The lowest bending mode of a near-straight n-bead chain, let go at rest: its amplitude at
    every output (``steps`` steps of ``dt``)."""
    rate, shape = lowest_bending_mode(n, L_SEG, K, ZETA)
    shape = shape / np.max(np.abs(shape))
    x0 = np.column_stack([0.2 + L_SEG * np.arange(n), 0.6 + 1e-4 * L_SEG * shape, np.full(n, 0.6)])
    topo = Topology.from_chains([x0], np.array([2.0, 1.2, 1.2]), 1e-7)
    dt = float(dt)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__timestep=f"{dt!r} s", run__duration=f"{steps * dt!r} s",
                   run__output_interval=f"{outputs_per_step * dt!r} s", numerics__implicit_scheme=scheme, **IMPLICIT)
    sim, out, _ = run_sim(cfg, tmp_path / f"relax-{scheme}-{dt:.3g}", topology=topo)
    d = read_dump(out / "traj.lammpsdump")
    return sim, d.steps * sim.model.dt, mode_amplitude(d.positions(), shape)


@pytest.mark.parametrize("scheme", ["euler", "bdf2"])
@pytest.mark.parametrize("n,lam_dt", [(6, 0.5), (12, 4.0), (9, 30.0)])
def test_bending_mode_decays_at_the_scheme_s_rate(tmp_path, n, lam_dt, scheme):
    """On the linear mode (eigenvalue lambda of beam theory, a wrong step Jacobian changes it)
    implicit Euler takes a factor 1/(1 + z) per step, z = lambda dt, exactly; BDF2 takes the
    first step so and then follows a_n+1 = (2 a_n - a_n-1 / 2) / (3/2 + z): both damp the
    stiff mode (z = 30, 60x past the explicit limit)."""
    rate, _ = lowest_bending_mode(n, L_SEG, K, ZETA)
    explicit_limit = ZETA * L_SEG**2 / (8 * K)  # the zig-zag mode's explicit-Euler bound
    dt = lam_dt / rate
    steps = min(8, max(2, int(3 / math.log10(1 + lam_dt))))  # stay well above the dump's precision
    sim, _, amp = _relax_lowest_mode(tmp_path, n, dt, steps, scheme)
    assert sim.model.dt > 2 * explicit_limit or lam_dt < 1  # the hard cases are beyond explicit reach
    expect = [amp[0], amp[0] / (1.0 + lam_dt)]
    while len(expect) <= steps:
        expect.append(expect[-1] / (1.0 + lam_dt) if scheme == "euler" else
                      (2.0 * expect[-1] - 0.5 * expect[-2]) / (1.5 + lam_dt))
    assert amp == pytest.approx(np.array(expect), rel=2e-3, abs=2e-3 * amp[0] / (1.0 + lam_dt) ** steps)
    if scheme == "euler":
        assert np.all(np.abs(amp[1:]) < np.abs(amp[:-1]))
    else:  # (past z = 1/2 its roots are complex: the mode decays as it turns over)
        assert np.all(np.abs(amp[2:]) < np.abs(amp[1])) and abs(amp[-1]) < abs(amp[1]) / 2


def test_bdf2_converges_to_the_beam_theory_rate_at_second_order(tmp_path):
    """The decay rate of the lowest mode, fitted over two decay times, against beam theory's
    eigenvalue (an independent reference): BDF2's error falls ~4x per halving of dt (second
    order) and at lambda dt = 0.06 is within 0.2 % where Euler's is -2.8 %
    (benchmarks/results/speed_error_bdf2.md)."""
    n = 12
    rate, _ = lowest_bending_mode(n, L_SEG, K, ZETA)
    err = {}
    for scheme, lam_dt in [("bdf2", 0.24), ("bdf2", 0.12), ("bdf2", 0.06), ("euler", 0.06)]:
        dt = lam_dt / rate
        steps = int(round(2.0 / lam_dt))
        _, t, amp = _relax_lowest_mode(tmp_path, n, dt, steps, scheme)
        # fit after the first (Euler) step's start-up
        fit = -np.polyfit(t[2:], np.log(amp[2:]), 1)[0]
        err[scheme, lam_dt] = fit / rate - 1
    assert abs(err["bdf2", 0.06]) < 2e-3 and err["euler", 0.06] < -0.02, err
    assert 2.5 < err["bdf2", 0.24] / err["bdf2", 0.12] < 6 and 2.5 < err["bdf2", 0.12] / err["bdf2", 0.06] < 6, err


def test_bdf2_follows_a_buckling_fibre_where_euler_falls_behind(tmp_path):
    """A 2.5 mm fibre at 170 deg to the flow, slightly bent, which the compressional quadrant
    buckles (~16x the Euler load at 135 deg): the peak joint angle of its buckle against the
    explicit scheme at 1e-6 s with the same springs (the converged reference). At 4.8e-4 s (G dt =
    8e-3) BDF2 is within 1 % (measured -0.3 %) and Euler 5 % short (measured -5.4 %): the
    buckle's growth is where the compressed bonds' negative stiffness, which the step's Jacobian
    leaves out, acts, and BDF2 linearises the bonded forces about its extrapolated state
    (linearised about the step's start it stays first order: measured -6.6 %)."""
    from fibrelammps.engine import scene_model
    from fibrelammps.scenes.single_fibre import compressed_start

    n, G = 25, 16.65
    topo = compressed_start(n, L_SEG, 170.0)
    duration = 10.0 / G
    base = dict(fibres__length="2.5 mm", flow__shear_rate=f"{G} 1/s", hydro__rotational_friction_fix="plugin",
                run__duration=f"{duration!r} s", run__output_interval=f"{duration / 600!r} s")
    k_implicit = scene_model(make_cfg("single-fibre", **base, **IMPLICIT)).bonds.k
    matched = peak_tension(ZETA, G, L_SEG, n) / (k_implicit * L_SEG)
    peak = {}
    for name, over in [("explicit", dict(numerics__max_bond_strain=matched, numerics__integrator="explicit")),
                       ("bdf2", dict(run__timestep="4.8e-4 s", numerics__implicit_scheme="bdf2", **IMPLICIT)),
                       ("euler", dict(run__timestep="4.8e-4 s", numerics__implicit_scheme="euler", **IMPLICIT)),
                       # the rotational friction in the linear system: the same buckle (measured -0.36 %)
                       ("bdf2-rotfric", dict(run__timestep="4.8e-4 s", numerics__implicit_scheme="bdf2",
                                             hydro__rotational_friction_fix="implicit", **IMPLICIT))]:
        sim, out, summary = run_sim(make_cfg("single-fibre", **{**base, **over}), tmp_path / name, topology=topo)
        if name == "bdf2":  # every step but the run's first (the outputs' set-ups keep its history)
            assert summary["implicit_solver"]["bdf2_steps"] == summary["implicit_solver"]["steps"] - 1
        pos = read_dump(out / "traj.lammpsdump").positions()
        b = np.diff(pos, axis=1)
        b /= np.linalg.norm(b, axis=2, keepdims=True)
        peak[name] = np.arccos(np.clip(np.einsum("fij,fij->fi", b[:, :-1], b[:, 1:]), -1, 1)).max()
    assert sim.model.bonds.k == pytest.approx(k_implicit)
    err = {k: v / peak["explicit"] - 1 for k, v in peak.items()}
    assert peak["explicit"] > 0.05  # it buckled (from 2e-3 rad)
    assert abs(err["bdf2"]) < 0.01 and abs(err["bdf2-rotfric"]) < 0.01 and err["euler"] < -0.04, err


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
    # hold them: the step couples them to their loaded neighbours), under the default scheme
    extra = [f"group tip id {n}", f"fix load tip addforce 0.0 {load:.12g} 0.0"]
    sim, out, _ = run_sim(cfg, tmp_path / "cant", topology=topo, extra_commands=extra, clamp=[1, 2])
    assert "fix             drag mobile fibre/implicit" in (out / "in.lammps").read_text()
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


@pytest.mark.parametrize("rotfric", ["plugin", "implicit"])
@pytest.mark.parametrize("n_seg,G,dt", [(12, 40.0, "1e-4 s"), (12, 40.0, "5e-4 s"), (5, 30.0, "1e-3 s")])
def test_jeffery_period(tmp_path, n_seg, G, dt, rotfric):
    """The rotational friction explicit (fix fibre/rotfric) or in the step's matrix (rotfric yes)."""
    T = jeffery_period(n_seg, 0.1, 0.019, G)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n_seg:.1f} mm", flow__shear_rate=f"{G} 1/s",
                   fibres__initial_angle="90 deg", hydro__rotational_friction_fix=rotfric, run__timestep=dt,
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
