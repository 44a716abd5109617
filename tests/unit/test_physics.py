"""Model coefficients and the numerics' limits against independent calculations."""

import math

import numpy as np
import pytest

from fibrelammps.physics.bending import Bending, radius_of_curvature
from fibrelammps.physics.bonds import BondSprings, peak_tension
from fibrelammps.physics.hydro import (RotationalFriction, RotationalFrictionForce, StokesDrag,
                                       jeffery_aspect_ratio, jeffery_period, minimum_image)
from fibrelammps.physics.reference import chain_energy_forces
from fibrelammps.physics.timestep import plan_timestep

MU, L, D = 200.0, 0.1, 0.019


def test_drag_is_the_sum_over_touching_beads():
    drag = StokesDrag(MU, L, D)
    assert drag.zeta == pytest.approx(3 * math.pi * MU * L)
    assert drag.zeta == pytest.approx(0.1885 * 1e3, rel=1e-3)  # 0.1885 N s/m in uN s/mm
    assert RotationalFriction(MU, L, D).c_r == pytest.approx(math.pi * MU * L * D**2)


@pytest.mark.parametrize("n", [2, 3, 7, 25])
def test_jeffery_aspect_ratio_from_the_resistances(n):
    zeta = StokesDrag(MU, L, D).zeta
    c_r = RotationalFriction(MU, L, D).c_r
    s = (np.arange(n) - (n - 1) / 2) * L
    r_t = zeta * np.sum(s**2)  # bead drag against rotation
    r_r = n * c_r
    lam = r_t / (r_t + r_r)  # Jeffery's lambda = (r^2-1)/(r^2+1)
    r = jeffery_aspect_ratio(n, L, D)
    assert (r * r - 1) / (r * r + 1) == pytest.approx(lam, rel=1e-12)
    assert jeffery_period(n, L, D, 2.0) == pytest.approx(math.pi * (r + 1 / r))


def test_triclinic_minimum_image():
    box = (2.0, 1.0, 1.5, 0.7, -0.3, 0.2)
    a = np.array([2.0, 0, 0]), np.array([0.7, 1.0, 0]), np.array([-0.3, 0.2, 1.5])
    rng = np.random.default_rng(0)
    d = rng.uniform(-0.2, 0.2, (50, 3))
    shifted = d + np.outer(rng.integers(-3, 4, 50), a[0]) + np.outer(rng.integers(-3, 4, 50), a[1]) \
        + np.outer(rng.integers(-3, 4, 50), a[2])
    assert np.allclose(minimum_image(shifted, box), d, atol=1e-12)


def _bond_setup(n=5, seed=1):
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n - 1, 3))
    steps *= L / np.linalg.norm(steps, axis=1, keepdims=True)
    x = np.vstack([[0, 0, 0], np.cumsum(steps, axis=0)]) + 0.5
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    return x, bonds


def test_rotational_friction_vanishes_for_rotation_with_the_fluid():
    """A fibre turning rigidly with the vorticity and stretched affinely feels no friction
    when its bonds rotate at Omega: here the flow is pure rotation (no other forces) and
    the beads move with it, so omega_b = Omega."""
    x, bonds = _bond_setup()
    G = 3.0
    zeta = StokesDrag(MU, L, D).zeta
    rf = RotationalFrictionForce(zeta, bonds, np.full(len(bonds), 0.02))
    # the non-affine forces that make u = Omega x r overall: u_inf = G y e_x, so u - u_inf
    omega = np.array([0, 0, -G / 2])
    u = np.cross(omega, x)
    u_inf = np.column_stack([G * x[:, 1], np.zeros(len(x)), np.zeros(len(x))])
    f_other = zeta * (u - u_inf)
    fr = rf.forces(x, f_other, (10, 10, 10, 0, 0, 0), G)
    # bonds along z do not see Omega_perp; others rotate exactly with it -> zero
    assert np.max(np.abs(fr)) < 1e-9 * zeta * G * L


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rotational_friction_couples_are_the_self_consistent_torques(seed):
    x, bonds = _bond_setup(seed=seed)
    G = 5.0
    zeta = StokesDrag(MU, L, D).zeta
    c = np.full(len(bonds), RotationalFriction(MU, L, D).c_r * 5 / 4)
    rf = RotationalFrictionForce(zeta, bonds, c, tol=1e-14)
    f_other = np.random.default_rng(seed).normal(size=x.shape) * 100.0
    fr = rf.forces(x, f_other, (10, 10, 10, 0, 0, 0), G)
    assert np.allclose(fr.sum(axis=0), 0, atol=1e-12)  # couples: no net force
    # with the velocities that include the couples, each bond's couple is c (Omega - omega)_perp
    u = np.column_stack([G * x[:, 1], 0 * x[:, 0], 0 * x[:, 0]]) + (f_other + fr) / zeta
    expect = np.zeros_like(x)
    for k, (i, j) in enumerate(bonds):
        r = x[j] - x[i]
        om = np.cross(r, u[j] - u[i]) / (r @ r)
        t = c[k] * (np.array([0, 0, -G / 2]) - om)
        t -= (t @ r) * r / (r @ r)
        fj = np.cross(t, r) / (r @ r)
        assert np.allclose(np.cross(r, fj), t, rtol=1e-10, atol=1e-14)  # the couple's torque is t
        expect[j] += fj
        expect[i] -= fj
    assert np.allclose(fr, expect, rtol=1e-9, atol=1e-12 * np.abs(expect).max())
    assert rf.last_iterations > 1  # it really iterated to self-consistency


def test_bending_moment_and_radius():
    b = Bending(7.3e10, D, L)
    assert b.EI == pytest.approx(7.3e10 * math.pi * D**4 / 64)
    assert b.EI == pytest.approx(4.67e-10 * 1e12, rel=1e-3)  # 4.67e-10 N m^2 in uN mm^2
    assert b.moment(0.5) == pytest.approx(0.5 * b.EI / L)
    assert Bending(7.3e10, D, L, style="cosine").moment(0.5) == pytest.approx(math.sin(0.5) * b.EI / L)
    assert radius_of_curvature(0.5, L) == pytest.approx(0.2)  # R_c = 200 um at alpha = 0.5


def _hessian(x, K, k, l):
    n = x.size
    h = 1e-7
    H = np.zeros((n, n))
    for a in range(n):
        xp, xm = x.copy().ravel(), x.copy().ravel()
        xp[a] += h
        xm[a] -= h
        fp = chain_energy_forces(xp.reshape(x.shape), K, k, l)[1].ravel()
        fm = chain_energy_forces(xm.reshape(x.shape), K, k, l)[1].ravel()
        H[:, a] = -(fp - fm) / (2 * h)
    return 0.5 * (H + H.T)


@pytest.mark.parametrize("n", [8, 20])
def test_time_step_limits_are_two_over_the_largest_eigenvalue(n):
    """dt_bend = zeta l^3/(8 EI) and dt_bond = zeta/(2k) against the chain's real Hessian."""
    zeta = StokesDrag(MU, L, D).zeta
    b = Bending(7.3e10, D, L)
    x = np.column_stack([L * np.arange(n), np.zeros(n), np.zeros(n)])
    lam_bend = np.linalg.eigvalsh(_hessian(x, b.K, 0.0, L)).max() / zeta
    # the discrete operator's top eigenvalue approaches 16 K/l^2 from below for long chains
    assert 2 / lam_bend >= b.stable_timestep(zeta, L) * 0.999
    assert 2 / lam_bend == pytest.approx(b.stable_timestep(zeta, L), rel=0.12 if n < 10 else 0.02)
    springs = BondSprings(k=1e6, rest_length=L)
    lam_bond = np.linalg.eigvalsh(_hessian(x, 0.0, springs.k, L)).max() / zeta
    assert 2 / lam_bond >= springs.stable_timestep(zeta) * 0.999
    assert 2 / lam_bond == pytest.approx(springs.stable_timestep(zeta), rel=0.05 if n < 10 else 0.01)


@pytest.mark.parametrize("n", [2, 5, 25])
def test_peak_tension_is_the_drag_on_half_a_fibre_at_45_degrees(n):
    zeta, G = StokesDrag(MU, L, D).zeta, 16.65
    s = (np.arange(n) - (n - 1) / 2) * L
    assert peak_tension(zeta, G, L, n) == pytest.approx(sum(zeta * G / 2 * v for v in s if v > 0))
    assert peak_tension(zeta, G, L, 25) == pytest.approx(zeta * G * L * 25**2 / 16, rel=0.01)


def test_plan_uses_the_smallest_limit_and_warns_on_a_large_user_step():
    plan = plan_timestep({"bending": 5e-5, "bonds": 2e-5, "accuracy: G*dt": 6e-5}, 0.5)
    assert plan.dt == pytest.approx(1e-5) and plan.limiting == "bonds"
    plan = plan_timestep({"bending": 5e-5, "bonds": 2e-5}, 0.5, user_dt=3e-5)
    assert plan.dt == 3e-5 and len(plan.warnings) == 1 and "bonds" in plan.warnings[0]
