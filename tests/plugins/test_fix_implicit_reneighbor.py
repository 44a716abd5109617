"""fix fibre/implicit's shear-aware re-neighbouring (reneighbor shear) against LAMMPS
re-neighbouring at every step, where only the box's shear brings pairs into range.

Beads on their own (no bonds, no contact style) under pair_style soft, placed in pairs just
beyond the list's cutoff + skin along the compressional and extensional axes of the shear and
moved by the box alone until the compressional pairs overlap. Nothing but the fix's strain term
can ask for the rebuild in time: a list built once would miss every pair."""

import shutil

import numpy as np
import pytest

from fibrelammps._lammps import new_lammps

pytestmark = pytest.mark.skipif(not (shutil.which("g++") or shutil.which("c++")), reason="no C++ compiler")

ZETA = 188.5
CUT, SKIN = 0.1, 0.02


@pytest.fixture(scope="module")
def fix_so():
    from fibrelammps.plugins import build_plugin

    return build_plugin("fix_fibre_implicit")


def _data(path, X, box):
    lines = ["beads", "", f"{len(X)} atoms", "1 atom types", "1 bond types", "", f"0 {box[0]} xlo xhi",
             f"0 {box[1]} ylo yhi", f"0 {box[2]} zlo zhi", f"{box[3]} 0 0 xy xz yz", "", "Masses", "", "1 1", "",
             "Atoms # molecular", ""]
    lines += [f"{k + 1} {k + 1} 1 {x[0]:.17g} {x[1]:.17g} {x[2]:.17g}" for k, x in enumerate(X)]
    path.write_text("\n".join(lines) + "\n")


def _run(tmp_path, so, X, box, mode, gamma, steps, dt):
    data = tmp_path / f"{mode}.data"
    _data(data, X, box)
    L = new_lammps()
    reneigh = ("neigh_modify every 1000000000 delay 0 check no" if mode == "shear" else
               "neigh_modify every 1 delay 0 check no")
    for line in ["units lj", "atom_style molecular", "atom_modify map array", "boundary p p p", "newton on",
                 f"read_data {data}", f"plugin load {so}", "bond_style harmonic", "bond_coeff 1 1.0 0.1",
                 f"pair_style soft {CUT}", "pair_coeff * * 50.0", f"neighbor {SKIN} bin", reneigh,
                 f"fix df all deform 1 xy erate {gamma / (steps * dt):.17g} remap x flip no",
                 f"fix drag all fibre/implicit {ZETA} bend 0 tol 1e-12 reneighbor {mode}",
                 f"timestep {dt}", "thermo 0"]:
        L.command(line)
    frames = []
    L.command(f"run 0 start 0 stop {steps} post no")
    for _ in range(steps // 20):
        L.command(f"run 20 start 0 stop {steps} pre no post no")
        nl = L.extract_global("nlocal")
        tag = L.numpy.extract_atom("id")[:nl]
        X_now = np.zeros((len(X), 3))
        X_now[tag - 1] = L.numpy.extract_atom("x")[:nl]
        frames.append(X_now)
    asked = L.extract_fix("drag", 0, 1, 4)  # vector [5]: re-neighbourings this fix asked for
    L.close()
    return np.array(frames), asked


@pytest.mark.parametrize("gamma", [0.6, -0.6])
def test_the_shear_alone_triggers_the_rebuilds_that_the_pairs_need(tmp_path, fix_so, gamma):
    box = (2.0, 2.0, 2.0, -0.3 * np.sign(gamma) * 2.0)
    r0 = 1.02 * (CUT + SKIN)
    X = []
    # pairs along the shear plane's diagonals (one closes, one opens) and at other angles, apart
    # from each other by more than the cutoff
    for k, th in enumerate(np.radians([45.0, 135.0, 120.0, 150.0, 100.0, 0.0, 90.0])):
        c = np.array([0.3 + 0.22 * k, 1.0, 0.3 + 0.22 * k])
        u = 0.5 * r0 * np.array([np.cos(th), np.sin(th), 0.0])
        X += [c - u, c + u]
    X = np.array(X)
    steps, dt = 600, 1e-3
    ref, _ = _run(tmp_path, fix_so, X, box, "lammps", gamma, steps, dt)
    got, asked = _run(tmp_path, fix_so, X, box, "shear", gamma, steps, dt)
    def wrap_x(s):  # small separations: their periodic images differ by multiples of (lx, 0, 0)
        s = s.copy()
        s[..., 0] -= box[0] * np.round(s[..., 0] / box[0])
        return s

    d = np.linalg.norm(wrap_x(ref[:, 0::2] - ref[:, 1::2]), axis=2)
    assert d.min() < CUT, "no pair came within the cutoff"
    assert np.max(np.abs(wrap_x(got - ref))) < 1e-9, np.max(np.abs(wrap_x(got - ref)))
    # distances change by half the strain: about one rebuild per 2 skin / reach of strain
    # (|H - I|_F, the bound before, asked twice as often)
    expect = abs(gamma) * (CUT + SKIN) / (2 * SKIN)
    print(f"strain {gamma}: {asked:.0f} re-neighbourings asked (about {expect:.1f} expected)")
    assert 0.7 * expect <= asked <= 1.3 * expect + 1, asked
