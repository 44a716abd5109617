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



# Run on each of two ranks: beads moved by the box (no forces, or negligible ones: the motion is
# affine) in a long box split in x, where the tilted rank boundary brings beads towards the owned
# ones at first order in the strain. After every step each rank checks LAMMPS' promise of the
# ghost shell: every bead within (comm cutoff - skin) of an owned bead is there (owned or ghost,
# at its minimum image).
_GHOST_PROBE = r"""
import json, sys
import numpy as np
from fibrelammps._lammps import new_lammps
data, out, comm, skin, zeta, rate, dt, steps = sys.argv[1:9]
setup = sys.argv[9].split(";")
skin, comm, steps = float(skin), float(comm), int(steps)
L = new_lammps()
for line in ["units lj", "atom_style molecular", "atom_modify map array", "boundary p p p", "newton on",
             "processors 2 1 1", *setup, f"neighbor {skin} bin", "neigh_modify every 1000000000 delay 0 check no",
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
    # the copies (owned or ghost) of each bead on this rank, padded with NaN
    order = np.argsort(tag, kind="stable")
    first = np.searchsorted(tag[order], np.arange(1, len(X) + 1))
    count = np.bincount(tag - 1, minlength=len(X))
    copies = np.full((len(X), max(1, count.max()), 3), np.nan)
    slot = np.arange(len(tag)) - first[tag[order] - 1]
    copies[tag[order] - 1, slot] = x[order]
    for i in range(nl):
        d = X - x[i]
        lam = d @ Hinv.T
        d = (lam - np.round(lam)) @ H.T
        r = np.linalg.norm(d, axis=1)
        ks = np.flatnonzero((r < need) & (np.arange(len(X)) + 1 != tag[i]))
        checked += len(ks)
        # the bead at its minimum image from the owned one: some copy there
        gap = np.linalg.norm(copies[ks] - (x[i] + d[ks])[:, None, :], axis=2)
        missing += int(np.sum(~np.any(gap < 1e-9, axis=1)))
asked = L.extract_fix("drag", 0, 1, 4)
L.close()
with open(f"{out}.{rank}.json", "w") as f:
    json.dump(dict(missing=missing, checked=checked, asked=asked, tilt_max=max(map(abs, tilts))), f)
"""

# the contact style's lengths (mm): its ghost shell reaches beyond its list by a bond and a skin
D_C, DCUT_C, LMAX_C = 0.019, 0.0475, 0.12


@pytest.mark.parametrize("shell", ["user", "contact"])
def test_the_ghost_shell_holds_between_the_rebuilds_of_a_sheared_box(tmp_path, fix_so, shell):
    """The rebuilds must keep LAMMPS' ghost shell, not only the pair lists. A rank boundary that
    the shear tilts approaches the beads beyond it by up to half the shell per unit strain (at a
    tilt of one box height), which the criterion must bound like any pair:
    - user: a comm cutoff beyond the list's reach (pair_style zero): the fix's reach must cover
      the shell less a skin (with the list's reach alone, 9 beads went missing here);
    - contact: pair_style fibre/contact (single beads: sphere pieces) at its own smallest comm
      cutoff, 3 l_max + d_cut + 2 skin, with the rebuilds it asks for (its list reaches 4 l_max +
      d_cut + skin, beyond the shell less a skin, so here the list's reach bounds the shell: ~40
      rebuilds in 3 strain units). What the second skin is for (a ghost's bonded partner, which the
      R_c 200 um ramp run of the paper cell lost at t = 7.8 s with one) needs chains, not checked
      here: the style refuses a smaller comm cutoff at init."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from fibrelammps.plugins import build_plugin

    mpirun = Path(sys.executable).parent / "mpirun"
    if not mpirun.exists():
        pytest.skip("no mpirun next to the Python executable")
    rng = np.random.default_rng(5)
    # a box three heights long: its tilt runs to 1.5 heights before each flip
    box = (3.0, 1.0, 1.0, 0.9)
    X = rng.uniform(0.0, 1.0, (900, 3)) @ np.array([[box[0], box[3], 0.0], [0.0, box[1], 0.0], [0.0, 0.0, box[2]]]).T
    data = tmp_path / "beads.data"
    _data(data, X, box)
    if shell == "user":
        comm = CUT + SKIN + 0.15  # beyond the list by more than a bond
        setup = [f"read_data {data}", f"plugin load {fix_so}", f"pair_style zero {CUT}", "pair_coeff * *"]
    else:
        text = data.read_text() + "\nSeg\n\n" + "\n".join(f"{k + 1} 0" for k in range(len(X))) + "\n"
        data.write_text(text)  # single beads (i_seg 0): sphere pieces
        comm = 3 * LMAX_C + DCUT_C + 2 * SKIN + 1e-9  # the style's smallest
        setup = ["fix segflags all property/atom i_seg ghost yes", f"read_data {data} fix segflags NULL Seg",
                 f"plugin load {fix_so}", f"plugin load {build_plugin('pair_fibre_contact')}",
                 f"pair_style fibre/contact 1e-6 2 {D_C} 0 {DCUT_C} {LMAX_C}", "pair_coeff * *"]
    steps, dt, rate = 300, 1e-3, 10.0  # 0.01 strain per step, 3 strain units, two flips
    script = tmp_path / "probe.py"
    script.write_text(_GHOST_PROBE)
    out = tmp_path / "probe"
    proc = subprocess.run([str(mpirun), "-np", "2", sys.executable, str(script), str(data), str(out), repr(comm),
                           str(SKIN), str(ZETA), str(rate), str(dt), str(steps), ";".join(setup)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert all(Path(f"{out}.{r}.json").exists() for r in (0, 1)), proc.stdout[-3000:] + proc.stderr[-3000:]
    res = [json.loads(Path(f"{out}.{r}.json").read_text()) for r in (0, 1)]
    print(shell, res)
    assert all(r["tilt_max"] > 1.2 for r in res)  # through the large tilts, and flipped
    assert sum(r["checked"] for r in res) > 10000
    # rebuilds rare: the hard regime (every step would keep the shell trivially)
    assert res[0]["asked"] < steps / 4, res[0]["asked"]
    assert sum(r["missing"] for r in res) == 0, res
