"""Bending: the joint moment against discrete beam theory (cantilever, pure bending
relaxation), at small and large amplitude, for the exact style and the cosine style."""

import math

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.analysis.modes import mode_amplitude
from fibrelammps.physics.reference import (cantilever_linear_tip, cantilever_tip, lowest_bending_mode,
                                           relax_chain)
from fibrelammps.scenes.base import Topology

L_SEG = 0.1
D = 0.019
E_GLASS = 7.3e10  # g/(mm s^2) = 73 GPa
EI = E_GLASS * math.pi * D**4 / 64
K = EI / L_SEG


def _cantilever(tmp_path, n, load, style, dt="5e-6 s", duration="3 s"):
    x0 = np.column_stack([0.3 + L_SEG * np.arange(n), np.full(n, 0.6), np.full(n, 0.6)])
    topo = Topology.from_chains([x0], np.array([2.0, 2.0, 1.2]), 1e-7)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, bending__style=style, run__duration=duration,
                   run__output_interval="0.25 s", run__timestep=dt)
    extra = [f"group tip id {n}", f"fix load tip addforce 0.0 {load:.12g} 0.0"]
    sim, out, _ = run_sim(cfg, tmp_path / f"cant-{style}-{load:g}", topology=topo, extra_commands=extra,
                          clamp=[1, 2])
    pos = read_dump(out / "traj.lammpsdump").positions()
    assert np.max(np.abs(pos[-1] - pos[-2])) < 1e-6 * L_SEG, "cantilever not at equilibrium"
    return pos[-1] - pos[-1][0]


@pytest.mark.parametrize("n", [6, 9])
def test_cantilever_small_load_matches_discrete_beam_theory(tmp_path, n):
    delta = 1e-4 * L_SEG * n  # tip deflection 1e-4 of the length: the near-straight regime
    load = delta / cantilever_linear_tip(n, L_SEG, EI, 1.0)
    tip = _cantilever(tmp_path, n, load, "exact")[-1]
    assert tip[1] == pytest.approx(delta, rel=5e-3)


@pytest.mark.parametrize("style", ["exact", "cosine"])
def test_cantilever_large_load_follows_the_moment_law(tmp_path, style):
    n = 6
    load = 1.0 * L_SEG * n / cantilever_linear_tip(n, L_SEG, EI, 1.0)  # large deflection, root joint ~0.5 rad
    # a short step makes the auto bond springs stiff (k = zeta/(4 dt)): stretch ~1e-3
    sim_tip = _cantilever(tmp_path, n, load, style, dt="1e-6 s", duration="1 s")[-1, :2]
    exact = cantilever_tip(n, L_SEG, K, load)[-1] - [0, 0]
    cosine = cantilever_tip(n, L_SEG, K, load, moment_law=lambda a: K * math.sin(a))[-1]
    ref, other = (exact, cosine) if style == "exact" else (cosine, exact)
    err = np.linalg.norm(sim_tip - ref)
    assert err < 0.01 * ref[1], (sim_tip, ref)
    # the two laws differ by more than our error: the test tells them apart
    assert np.linalg.norm(sim_tip - other) > 2 * err


def _bent_chain(n, amplitude):
    zeta = 3 * math.pi * 200.0 * L_SEG
    rate, shape = lowest_bending_mode(n, L_SEG, K, zeta)
    shape = shape / np.max(np.abs(shape))
    x = np.column_stack([0.2 + L_SEG * np.arange(n), 0.6 + amplitude * shape, np.full(n, 0.6)])
    return x, rate, shape, zeta


@pytest.mark.parametrize("n", [6, 12])
def test_small_amplitude_relaxation_rate_is_the_lowest_bending_mode(tmp_path, n):
    x0, rate, shape, _ = _bent_chain(n, 1e-4 * L_SEG)
    topo = Topology.from_chains([x0], np.array([2.0, 1.2, 1.2]), 1e-7)
    t_end = 2.0 / rate
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__duration=f"{t_end} s",
                   run__output_interval=f"{t_end / 20} s")
    sim, out, _ = run_sim(cfg, tmp_path / "relax", topology=topo)
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    amp = mode_amplitude(d.positions(), shape)
    fit = -np.polyfit(t, np.log(amp), 1)[0]
    assert fit == pytest.approx(rate, rel=0.02)


def test_large_amplitude_relaxation_matches_converged_reference(tmp_path):
    n = 10
    _, rate, shape, zeta = _bent_chain(n, 1.0)
    # the mode's shape with bonds of exactly l: bond angles follow its slopes, largest joint 0.5 rad
    phi = np.diff(shape)
    phi *= 0.5 / np.max(np.abs(np.diff(phi)))
    steps = L_SEG * np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    x0 = np.vstack([[0.0, 0.0, 0.0], np.cumsum(steps, axis=0)]) + [0.4, 0.5, 0.6]
    topo = Topology.from_chains([x0], np.array([2.0, 1.6, 1.2]), 1e-7)
    t_end = 1.0 / rate
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__duration=f"{t_end} s",
                   run__output_interval=f"{t_end / 10} s")
    sim, out, _ = run_sim(cfg, tmp_path / "relax", topology=topo)
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    pos = d.positions()
    ref = relax_chain(x0, K, sim.model.bonds.k, L_SEG, zeta, t)
    moved = np.max(np.abs(ref[-1] - ref[0]))
    assert moved > 0.5 * L_SEG  # it relaxed a long way
    assert np.max(np.abs(pos - ref)) < 0.01 * moved


def _lone_joint_rates(alpha, K, zeta, l):
    """A lone joint of two rigid rods (three beads of drag zeta), bent by alpha, straightening
    at rest: (d alpha/dt, the middle bead's speed) at that angle. With the centre of mass fixed,
    the middle bead sits 2h/3 above it and the outer beads h/3 below and c to either side
    (h = l sin(alpha/2), c = l cos(alpha/2)); the drag dissipates
    zeta (l^2/4) [2/3 cos^2(alpha/2) + 2 sin^2(alpha/2)] alpha'^2, the joint releases K alpha alpha'."""
    g = 2.0 / 3.0 * math.cos(alpha / 2) ** 2 + 2.0 * math.sin(alpha / 2) ** 2
    rate = 4.0 * K * alpha / (zeta * l**2 * g)
    return rate, (l / 3.0) * math.cos(alpha / 2) * rate


@pytest.mark.parametrize("alpha", [0.01, 0.2, 0.5])
def test_a_released_joint_moves_and_straightens_as_the_settle_plan_assumes(tmp_path, alpha):
    """A lone joint (three beads) bent by alpha and let go at rest, in LAMMPS at a step far
    below its relaxation time, against the rigid-rod analysis (_lone_joint_rates): the joint's
    rate and the middle bead's speed within 2 % (the bonds are springs); in the small-angle limit
    these are 1/Bending.kink_relaxation_time and Bending.release_speed, the numbers the packed
    cell's settling is planned from, and release_speed bounds the speed at any angle (so the
    settle step is on the safe side)."""
    from fibrelammps.physics.bending import Bending
    from fibrelammps.physics.breakage import bead_angles

    zeta = 3 * math.pi * 200.0 * L_SEG
    bend = Bending(E_GLASS, D, L_SEG)
    tau = bend.kink_relaxation_time(zeta)
    h, c = L_SEG * math.sin(alpha / 2), L_SEG * math.cos(alpha / 2)
    x0 = np.array([[0.5, 0.6, 0.6], [0.5 + c, 0.6 + h, 0.6], [0.5 + 2 * c, 0.6, 0.6]])
    topo = Topology.from_chains([x0], np.array([1.2, 1.2, 1.2]), 1e-7)
    cfg = make_cfg("single-fibre", fibres__length="0.3 mm", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, run__duration=f"{tau / 10} s",
                   run__output_interval=f"{tau / 100} s", run__timestep=f"{tau / 20000} s",
                   # the explicit update: at its short step its bonds are as stiff as it allows
                   # (k = zeta/(4 dt)), near the rigid rods of the reference; the implicit step's
                   # springs (100 K/l^2 here) relax on ~tau/100, within the frames the rates come from
                   numerics__integrator="explicit")
    sim, out, _ = run_sim(cfg, tmp_path / "kink", topology=topo)
    d = read_dump(out / "traj.lammpsdump")
    t = d.steps * sim.model.dt
    pos = d.positions()
    box = (1.2, 1.2, 1.2, 0.0, 0.0, 0.0)
    angle = np.array([bead_angles(p, np.array([[0, 1], [1, 2]]), box)[1] for p in pos])
    assert angle[0] == pytest.approx(alpha, rel=1e-6)
    # rates at the start, from a quadratic through the first frames
    rate = -np.polyfit(t[:6], angle[:6], 2)[1]
    speed = -np.polyfit(t[:6], pos[:6, 1, 1], 2)[1]
    ref_rate, ref_speed = _lone_joint_rates(alpha, bend.K, zeta, L_SEG)
    assert rate == pytest.approx(ref_rate, rel=0.02)
    assert speed == pytest.approx(ref_speed, rel=0.02)
    if alpha < 0.05:
        assert rate / alpha == pytest.approx(1.0 / tau, rel=0.01)
        assert speed == pytest.approx(bend.release_speed(zeta, alpha), rel=0.01)
    assert speed <= bend.release_speed(zeta, alpha) * (1 + 1e-9)
