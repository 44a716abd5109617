"""fix fibre/implicit rotfric yes: the rotational bead friction (paper eq. 8) in the step's linear
system, against the closed-form rotation of a dumbbell in simple shear.

Two beads of drag zeta on a stiff bond of length l, with the couple of friction c against the
bond's rotation relative to the fluid's (Omega = -G/2 e_z). Perpendicular to the bond the relative
velocity is w = M r + 2 F / zeta with F = -(c / l^2) (w - Omega x r)_perp, so the bond turns at

    dphi/dt = -G (sin^2 phi + kappa / 2) / (1 + kappa),    kappa = 2 c / (zeta l^2),

an independent reference (with c = 0 the bond would only align; c = infinity: it turns with the
fluid). The scheme's order shows on it: implicit Euler's error halves with the step, BDF2's falls
by four."""

import math
import shutil

import numpy as np
import pytest

from fibrelammps._lammps import new_lammps

pytestmark = pytest.mark.skipif(not (shutil.which("g++") or shutil.which("c++")), reason="no C++ compiler")

ZETA, L, G = 188.5, 0.1, 10.0


@pytest.fixture(scope="module")
def fix_so():
    from fibrelammps.plugins import build_plugin

    return build_plugin("fix_fibre_implicit")


def _orbit(kappa):
    """The closed form: tan(phi) = s tan(theta), theta = theta0 - w t, with s = sqrt(a / (1 + a)),
    w = sqrt(a (1 + a)) G / (1 + kappa), a = kappa / 2. Returns s, w."""
    a = kappa / 2.0
    return math.sqrt(a / (1.0 + a)), math.sqrt(a * (1.0 + a)) * G / (1.0 + kappa)


def _theta(phi, s):
    """theta of phi, in phi's quadrant (tan(theta) = tan(phi) / s): followed through tan's branches."""
    return math.atan2(math.sin(phi), s * math.cos(phi))


def _phi_exact(phi0, kappa, t):
    s, w = _orbit(kappa)
    theta = _theta(phi0, s) - w * np.asarray(t)
    return np.arctan2(s * np.sin(theta), np.cos(theta))


def _time_between(phi0, phi1, kappa):
    """The closed form's time from phi0 down to phi1 (within one half-turn)."""
    s, w = _orbit(kappa)
    return (_theta(phi0, s) - _theta(phi1, s)) / w


def _run(tmp_path, so, kappa, dt, steps, scheme, phi0=math.radians(80.0), extra=(), explicit_fix=None):
    """The dumbbell's angle from the flow and its length at the end; ``explicit_fix``: the path of
    fix fibre/rotfric's plugin, which then carries the friction instead of rotfric yes."""
    c = 0.5 * kappa * ZETA * L * L
    data = tmp_path / f"db-{scheme}-{dt:.3g}-{kappa}.data"
    x0 = np.array([0.5, 0.5, 0.5])
    u = 0.5 * L * np.array([math.cos(phi0), math.sin(phi0), 0.0])
    X = [x0 - u, x0 + u]
    lines = ["dumbbell", "", "2 atoms", "1 bonds", "1 atom types", "1 bond types", "", "0 1 xlo xhi", "0 1 ylo yhi",
             "0 1 zlo zhi", "0 0 0 xy xz yz", "", "Masses", "", "1 1", "", "Atoms # molecular", ""]
    lines += [f"{k + 1} 1 1 {x[0]:.17g} {x[1]:.17g} {x[2]:.17g}" for k, x in enumerate(X)]
    lines += ["", "Bonds", "", "1 1 1 2", "", "Rotc", "", f"1 {c:.17g}", "2 0"]
    data.write_text("\n".join(lines) + "\n")
    lmp = new_lammps()
    for line in ["units lj", "atom_style molecular", "atom_modify map array", "boundary p p p", "newton on",
                 "fix props all property/atom d_rotc ghost yes", f"read_data {data} fix props NULL Rotc",
                 f"plugin load {so}", "bond_style harmonic", f"bond_coeff 1 1.0e7 {L}", "pair_style zero 0.2",
                 "pair_coeff * *", "neighbor 0.1 bin", "neigh_modify every 1 delay 0 check yes",
                 f"fix flow all deform 1 xy erate {G} remap x flip yes",
                 *([f"plugin load {explicit_fix}", f"fix rf all fibre/rotfric {ZETA}"] if explicit_fix else []),
                 f"fix drag all fibre/implicit {ZETA} bend 0 tol 1e-12 scheme {scheme}"
                 + ("" if explicit_fix else " rotfric yes"), *extra,
                 f"timestep {dt!r}", "thermo 0"]:
        lmp.command(line)
    lmp.command(f"run {steps}")
    x = lmp.numpy.extract_atom("x")[:2]
    tag = lmp.numpy.extract_atom("id")[:2]
    r = x[np.argsort(tag)]
    d = r[1] - r[0]
    lmp.close()
    d[0] -= round(d[0])  # (x periodic, unit box; the bond is far shorter than it)
    return math.atan2(d[1], d[0]), float(np.linalg.norm(d))


@pytest.mark.parametrize("kappa", [0.3, 2.0])
def test_a_dumbbell_turns_at_the_closed_form_rate(tmp_path, fix_so, kappa):
    """Through the slow part of the orbit (80 deg to -20 deg from the flow, G t = 7-12) at G dt =
    4.5e-3 down to 1.1e-3 (the default step has G dt = 8e-3): the step converges to the closed
    form, Euler at first order and BDF2 at (at least) second. BDF2 needs the friction's geometry
    at its extrapolated state for that: taken at the step's start it was first order (measured
    at kappa = 2: -0.046, -0.029, -0.015, -0.0077 deg from G dt = 9e-3 down). At kappa = 2 the
    explicit couples of fix fibre/rotfric diverge (its Jacobi sweeps contract by kappa; measured:
    65 deg off), which the linear system does not care about."""
    t_end = _time_between(math.radians(80.0), math.radians(-20.0), kappa)
    exact = float(_phi_exact(math.radians(80.0), kappa, t_end))
    assert exact == pytest.approx(math.radians(-20.0))  # it turns through the flow direction
    err = {}
    for scheme in ("euler", "bdf2"):
        for n in (1600, 3200, 6400):
            phi, length = _run(tmp_path, fix_so, kappa, t_end / n, n, scheme)
            assert abs(length / L - 1) < 1e-4
            err[scheme, n] = phi - exact
    print(kappa, {k: f"{v:.2e}" for k, v in err.items()})
    # (without the friction the rod would only align: phi stays above 0; turning with the fluid
    # it would be at 80 deg - G t / 2)
    assert abs(err["bdf2", 6400]) < 2e-5 and abs(err["euler", 6400]) < 5e-4
    for n in (1600, 3200):
        assert 1.7 < err["euler", n] / err["euler", 2 * n] < 2.3, err
        assert err["bdf2", n] / err["bdf2", 2 * n] > 3.2, err
    if kappa > 1.0:
        # the explicit couples' Jacobi sweeps contract by kappa: past 1 they diverge (measured 65 deg)
        from fibrelammps.plugins import build_plugin

        phi, _ = _run(tmp_path, fix_so, kappa, t_end / 1600, 1600, "bdf2", explicit_fix=build_plugin("fix_fibre_rotfric"))
        assert abs(phi - exact) > math.radians(10.0), math.degrees(phi - exact)


def test_with_fix_fibre_rotfric_it_would_count_twice(tmp_path, fix_so):
    from fibrelammps.plugins import build_plugin

    with pytest.raises(Exception, match="twice"):
        _run(tmp_path, fix_so, 0.3, 1e-3, 1, "euler",
             extra=(f"plugin load {build_plugin('fix_fibre_rotfric')}", f"fix rf2 all fibre/rotfric {ZETA}"))
