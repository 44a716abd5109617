"""Affine shear in the deforming box, and a rigid fibre's rotation without and with
rotational friction (Jeffery), against analytic solutions."""

import math

import numpy as np
import pytest

from conftest import fibre_angle_xy, make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.analysis.rotation import tumbling_period
from fibrelammps.physics.hydro import jeffery_period
from fibrelammps.scenes.base import Topology


@pytest.mark.parametrize("G", [16.65, 100.0])
def test_free_beads_follow_affine_shear_through_flips(tmp_path, G):
    """Single-segment fibres (no bonds, no forces) move with u = G*y*e_x exactly."""
    rng = np.random.default_rng(3)
    box = np.array([1.5, 1.0, 0.8])
    pos = rng.uniform(0, 1, (40, 3)) * box
    topo = Topology.from_chains([p[None, :] for p in pos], box, 1e-7)
    strain = 3.0  # flips happen every 0.75 strain in this box (tilt > xprd/2)
    cfg = make_cfg("single-fibre", fibres__length="0.1 mm", flow__shear_rate=f"{G} 1/s",
                   run__duration=f"{strain / G} s", run__output_interval=f"{0.05 / G} s",
                   hydro__rotational_friction=False)
    sim, out, summary = run_sim(cfg, tmp_path / "run", topology=topo)
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    x = d.positions()
    assert np.ptp(d.box[:, 3]) > 0.5 * box[0]  # the tilt went through flips
    expect = x[0][None, :, 0] + G * x[0][None, :, 1] * t[:, None]
    assert np.max(np.abs(x[:, :, 0] - expect)) < 1e-9 * max(1.0, np.max(np.abs(expect)))
    assert np.max(np.abs(x[:, :, 1:] - x[0][None, :, 1:])) < 1e-12


@pytest.mark.parametrize("length,phi0", [("0.5 mm", 90.0), ("0.9 mm", 120.0), ("0.3 mm", 60.0)])
def test_rigid_fibre_without_rotational_friction_is_a_material_line(tmp_path, length, phi0):
    """lambda = 1 Jeffery: cot(phi) = cot(phi0) + G t (first-order error ~ G dt)."""
    G = 16.65
    cfg = make_cfg("single-fibre", fibres__length=length, fibres__initial_angle=f"{phi0} deg",
                   hydro__rotational_friction=False, run__duration="0.6 s", run__output_interval="0.01 s")
    sim, out, _ = run_sim(cfg, tmp_path / "run")
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    phi = np.mod(fibre_angle_xy(d.positions()), math.pi)
    predicted = 1.0 / math.tan(math.radians(phi0)) + G * t
    # compare angles (cot is ill-conditioned near 0): a G*dt ~ 1e-3 scheme reaches ~1e-3 rad
    phi_pred = np.mod(np.arctan2(1.0, predicted), math.pi)
    assert np.max(np.abs(phi - phi_pred)) < 3e-3
    assert phi[-1] < math.radians(20)  # it really rotated a long way


@pytest.mark.parametrize("n_seg,G,fix", [(3, 40.0, "python"), (7, 80.0, "python"), (5, 30.0, "plugin"),
                                         (12, 40.0, "plugin"),
                                         pytest.param(15, 16.65, "python", marks=pytest.mark.slow),
                                         pytest.param(25, 16.65, "plugin", marks=pytest.mark.slow)])
def test_jeffery_period_with_rotational_friction(tmp_path, n_seg, G, fix):
    """With the rotational bead friction a glass fibre below its buckling stress tumbles
    with the rigid model's T = 2 pi (r + 1/r)/G."""
    T = jeffery_period(n_seg, 0.1, 0.019, G)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n_seg:.1f} mm", flow__shear_rate=f"{G} 1/s",
                   fibres__initial_angle="90 deg", hydro__rotational_friction_fix=fix,
                   run__duration=f"{0.56 * T} s", run__output_interval=f"{T / 400} s")
    sim, out, _ = run_sim(cfg, tmp_path / "run")
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    ang = fibre_angle_xy(d.positions())
    period = tumbling_period(t, ang)
    assert period == pytest.approx(T, rel=0.03)
    # and it is not the lambda = 1 material line, which never comes back
    assert ang[-1] < ang[0] - math.pi


def test_fibre_straddling_the_y_boundary_moves_like_one_in_the_middle(tmp_path):
    common = dict(fibres__length="0.7 mm", fibres__initial_angle="70 deg", run__duration="0.5 s",
                  run__output_interval="0.05 s", cell__size=["1.3 mm", "1.3 mm", "1.3 mm"])
    cfg_mid = make_cfg("single-fibre", **common)
    cfg_edge = make_cfg("single-fibre", fibres__position=["0.65 mm", "1.3 mm", "0.65 mm"], **common)
    _, out_mid, _ = run_sim(cfg_mid, tmp_path / "mid")
    _, out_edge, _ = run_sim(cfg_edge, tmp_path / "edge")
    a = read_dump(out_mid / "traj.lammpsdump").positions()
    b = read_dump(out_edge / "traj.lammpsdump").positions()
    # shapes relative to the centre bead agree; the centre moves with its own affine velocity
    rel_a = a - a[:, 3:4, :]
    rel_b = b - b[:, 3:4, :]
    assert np.max(np.abs(rel_a - rel_b)) < 1e-7  # mm; the dump keeps 10 significant digits
    assert np.ptp(fibre_angle_xy(a)) > 0.3


def test_shear_rate_ramp_is_stepwise_and_the_input_replays_it(tmp_path):
    """flow.ramp_time: levels G*k/n for k = 0..n-1, then G; free beads see the integrated strain."""
    rng = np.random.default_rng(5)
    box = np.array([1.5, 1.0, 0.8])
    pos = rng.uniform(0, 1, (20, 3)) * box
    topo = Topology.from_chains([p[None, :] for p in pos], box, 1e-7)
    G, ramp, n = 20.0, 0.1, 4
    cfg = make_cfg("single-fibre", fibres__length="0.1 mm", flow__shear_rate=f"{G} 1/s",
                   flow__ramp_time=f"{ramp} s", flow__ramp_steps=n, run__duration="0.2 s",
                   run__output_interval="0.0025 s", hydro__rotational_friction=False)
    sim, out, _ = run_sim(cfg, tmp_path / "run", topology=topo)
    phases = sim.model.phases()
    assert [p["rate"] for p in phases] == pytest.approx([0, 5, 10, 15, 20])
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    x = d.positions()
    # strain(t): integral of the staircase
    edges = np.array([p["start"] for p in phases] + [phases[-1]["stop"]]) * sim.model.dt
    rates = np.array([p["rate"] for p in phases])
    strain = np.array([np.sum(rates * np.clip(tt - edges[:-1], 0, np.diff(edges))) for tt in t])
    expect = x[0][None, :, 0] + strain[:, None] * x[0][None, :, 1]
    assert np.max(np.abs(x[:, :, 0] - expect)) < 1e-9
    text = (out / "in.lammps").read_text()
    assert text.count("\nrun ") == len(phases) and "erate 15" in text
