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


# Run on each of two ranks: beads moved by the box alone (no forces: the motion is exactly
# affine) in a long box split in x, where the tilted rank boundary brings beads towards the
# owned ones at first order in the strain. After every step each rank checks LAMMPS' promise of
# the ghost shell: every bead within (comm cutoff - skin) of an owned bead is there (owned or
# ghost, at its minimum image).
_GHOST_PROBE = r"""
import json, sys
import numpy as np
from fibrelammps._lammps import new_lammps
data, so, out, comm, skin, cut, zeta, rate, dt, steps = sys.argv[1:11]
skin, comm, steps = float(skin), float(comm), int(steps)
L = new_lammps()
for line in ["units lj", "atom_style molecular", "atom_modify map array", "boundary p p p", "newton on",
             "processors 2 1 1", f"read_data {data}", f"plugin load {so}", f"pair_style zero {cut}",
             "pair_coeff * *", f"neighbor {skin} bin", "neigh_modify every 1000000000 delay 0 check no",
             f"comm_modify cutoff {comm}", f"fix df all deform 1 xy erate {rate} remap x flip yes",
             f"fix drag all fibre/implicit {zeta} bend 0 tol 1e-12 reneighbor shear", f"timestep {dt}",
             "thermo 0"]:
    L.command(line)
need = comm - skin
rank = L.extract_setting("world_rank")
missing, checked, tilts = 0, 0, []
L.command(f"run 0 start 0 stop {steps} post no")
for step in range(steps):
    L.command(f"run 1 start 0 stop {steps} pre no post no")
    boxlo, boxhi, xy, yz, xz, _, _ = L.extract_box()
    H = np.array([[boxhi[0] - boxlo[0], xy, xz], [0.0, boxhi[1] - boxlo[1], yz], [0.0, 0.0, boxhi[2] - boxlo[2]]])
    Hinv = np.linalg.inv(H)
    tilts.append(xy / H[1, 1])
    X = np.array(L.gather_atoms("x", 1, 3)).reshape(-1, 3)  # every bead, by tag (a collective call)
    nl, ng = L.extract_setting("nlocal"), L.extract_setting("nghost")
    tag = L.numpy.extract_atom("id", nelem=nl + ng).copy()
    x = L.numpy.extract_atom("x", nelem=nl + ng).copy()
    for i in range(nl):
        d = X - x[i]
        lam = d @ Hinv.T
        d = (lam - np.round(lam)) @ H.T
        r = np.linalg.norm(d, axis=1)
        for k in np.flatnonzero((r < need) & (np.arange(len(X)) + 1 != tag[i])):
            checked += 1
            copies = x[tag == k + 1]
            if not (np.linalg.norm(copies - (x[i] + d[k]), axis=1) < 1e-9).any():
                missing += 1
asked = L.extract_fix("drag", 0, 1, 4)
L.close()
with open(f"{out}.{rank}.json", "w") as f:
    json.dump(dict(missing=missing, checked=checked, asked=asked, tilt_max=max(map(abs, tilts)),
                   tilt_min=min(tilts), tilt_last=tilts[-1]), f)
"""


def test_the_ghost_shell_holds_between_the_rebuilds_of_a_sheared_box(tmp_path, fix_so):
    """The rebuild criterion must keep LAMMPS' ghost shell, not only the pair lists: the
    contact style needs the bonded partners of ghosts up to the comm cutoff less a skin, which
    reaches beyond its list. A tilted boundary between the ranks approaches the beads beyond it
    by up to half the comm cutoff per unit strain (at a tilt of one box height), so a criterion
    that bounds only the pairs within the list's reach lets beads within (comm cutoff - skin) of
    an owned bead be absent. The case of the crashed R_c 200 um ramp run at t = 7.8 s."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    mpirun = Path(sys.executable).parent / "mpirun"
    if not mpirun.exists():
        pytest.skip("no mpirun next to the Python executable")
    rng = np.random.default_rng(5)
    # a box three heights long: its tilt runs to 1.5 heights before each flip
    box = (3.0, 1.0, 0.6, 0.9)
    X = rng.uniform(0.0, 1.0, (700, 3)) @ np.array([[box[0], box[3], 0.0], [0.0, box[1], 0.0], [0.0, 0.0, box[2]]]).T
    data = tmp_path / "beads.data"
    _data(data, X, box)
    comm = CUT + SKIN + 0.15  # the contact style's shell: beyond its list by more than a bond
    steps, dt, rate = 300, 1e-3, 10.0  # 0.01 strain per step, 3 strain units, two flips
    script = tmp_path / "probe.py"
    script.write_text(_GHOST_PROBE)
    out = tmp_path / "probe"
    proc = subprocess.run([str(mpirun), "-np", "2", sys.executable, str(script), str(data), str(fix_so), str(out),
                           str(comm), str(SKIN), str(CUT), str(ZETA), str(rate), str(dt), str(steps)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = [json.loads(Path(f"{out}.{r}.json").read_text()) for r in (0, 1)]
    print(res)
    assert all(r["tilt_max"] > 1.2 for r in res)  # through the large tilts, and flipped
    assert sum(r["checked"] for r in res) > 10000
    # rebuilds rare: the hard regime (every step would keep the shell trivially)
    assert res[0]["asked"] < steps / 4, res[0]["asked"]
    assert sum(r["missing"] for r in res) == 0, res
