"""The C++ plugins against small stored references (LAMMPS force-style test pattern)."""

import json
from pathlib import Path

import numpy as np
import pytest

from fibrelammps._lammps import new_lammps
from fibrelammps.plugins import build_plugin
from fibrelammps.scenes.base import Topology
from fibrelammps.templates import data_file

DATA = Path(__file__).resolve().parent.parent / "data"


def _angle_forces(tmp_path, x, K, style="fibre/bend", extra=""):
    topo = Topology.from_chains([x], np.array([2.0, 2.0, 2.0]), 1e-7)
    (tmp_path / "t.data").write_text(data_file(topo, "ref"))
    lmp = new_lammps()
    try:
        lmp.commands_string(f"""
units lj
atom_style molecular
plugin load {build_plugin('angle_fibre_bend')}
fix fprops all property/atom d_rotc i_seg i_frag ghost yes
read_data {tmp_path / 't.data'} fix fprops NULL FibreProps
pair_style none
bond_style zero
bond_coeff 1 0.1
angle_style {style}
angle_coeff 1 {K!r} {extra}
compute ea all pe angle
thermo_style custom step c_ea
thermo_modify norm no
run 0
""")
        e = lmp.last_thermo()["c_ea"]
        f = np.array(lmp.numpy.extract_atom("f")[: len(x)])
        tags = np.array(lmp.numpy.extract_atom("id")[: len(x)])
        return e, f[np.argsort(tags)]
    finally:
        lmp.close()


REF = json.loads((DATA / "angle_fibre_bend.json").read_text())


@pytest.mark.parametrize("case", sorted(REF["cases"]))
def test_angle_fibre_bend_matches_reference(tmp_path, case):
    c = REF["cases"][case]
    x = np.array(c["positions"])
    e, f = _angle_forces(tmp_path, x, REF["K"])
    fref = np.array(c["forces"])
    assert e == pytest.approx(c["energy"], rel=1e-9, abs=1e-18)
    scale = np.abs(fref).max()
    assert np.max(np.abs(f - fref)) < 1e-6 * scale
    assert np.allclose(f.sum(axis=0), 0, atol=1e-10 * scale)


def test_angle_fibre_bend_is_stiff_where_harmonic_is_not(tmp_path):
    """Near straight the exact style gives M = K alpha; LAMMPS' harmonic clamps sin(theta)."""
    x = np.array(REF["cases"]["near_straight"]["positions"])
    _, f_exact = _angle_forces(tmp_path, x, REF["K"])
    _, f_harm = _angle_forces(tmp_path, x, REF["K"] / 2, style="harmonic", extra="180.0")
    assert np.abs(f_exact).max() > 0
    assert np.abs(f_harm).max() < 0.1 * np.abs(f_exact).max()


def test_plain_lammps_import_works_after_importing_the_package(tmp_path):
    import subprocess
    import sys

    code = "import fibrelammps, lammps; L = lammps.lammps(cmdargs=['-log', 'none', '-screen', 'none']); print(L.version())"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=60,
                       env={k: v for k, v in __import__("os").environ.items() if k != "LD_LIBRARY_PATH"})
    assert r.returncode == 0, r.stderr
    assert int(r.stdout.strip()) >= 20250722


@pytest.mark.parametrize("G", [0.0, 16.65])
def test_rotfric_plugin_matches_the_python_fix(tmp_path, G):
    """The C++ fix fibre/rotfric gives the couples of the Python fix (same physics)."""
    from fibrelammps.physics.hydro import RotationalFriction, RotationalFrictionForce, StokesDrag

    rng = np.random.default_rng(4)
    chains = []
    for f in range(3):
        steps = rng.normal(size=(7, 3)) * 0.3 + [1, 0, 0]
        steps *= 0.1 / np.linalg.norm(steps, axis=1, keepdims=True)
        chains.append(np.vstack([[0, 0, 0], np.cumsum(steps, axis=0)]) + rng.uniform(0.2, 1.2, 3))
    topo = Topology.from_chains(chains, np.array([1.4, 1.4, 1.4]), 1e-7)
    drag, rot = StokesDrag(200.0, 0.1, 0.019), RotationalFriction(200.0, 0.1, 0.019)
    (tmp_path / "t.data").write_text(data_file(topo, "ref", c_r=rot.c_r))

    def forces(with_fix):
        lmp = new_lammps()
        try:
            lmp.commands_string(f"""
units lj
atom_style molecular
plugin load {build_plugin('angle_fibre_bend')}
plugin load {build_plugin('fix_fibre_rotfric')}
fix fprops all property/atom d_rotc i_seg i_frag ghost yes
read_data {tmp_path / 't.data'} fix fprops NULL FibreProps
pair_style none
bond_style harmonic
bond_coeff 1 1.0e5 0.1
angle_style fibre/bend
angle_coeff 1 4669.9
comm_modify cutoff 0.3
fix flow all deform 1 xy erate {G} remap x flip yes
{"fix rf all fibre/rotfric " + repr(drag.zeta) + " iterations 30" if with_fix else ""}
timestep 1e-5
run 0 start 0 stop 1000
""")
            f = np.array(lmp.numpy.extract_atom("f")[: topo.n_atoms])
            x = np.array(lmp.numpy.extract_atom("x")[: topo.n_atoms])
            tags = np.array(lmp.numpy.extract_atom("id")[: topo.n_atoms])
            o = np.argsort(tags)
            return f[o], x[o]  # run 0 with start/stop: fix deform's h_rate is the set rate
        finally:
            lmp.close()

    f_plain, x = forces(False)
    f_fix, _ = forces(True)
    ref = RotationalFrictionForce(drag.zeta, topo.bonds, topo.bond_rotational_friction(rot.c_r)[topo.bonds[:, 0]],
                                  tol=1e-14, max_iter=60)
    fr = ref.forces(x, f_plain, (1.4, 1.4, 1.4, 0.0, 0.0, 0.0), G)
    assert np.abs(fr).max() > 1e-3 * np.abs(f_plain).max()
    assert np.allclose(f_fix - f_plain, fr, rtol=1e-8, atol=1e-9 * np.abs(fr).max())


def test_extra_compiler_flags_build_their_own_plugin(tmp_path, monkeypatch):
    """FIBRELAMMPS_PLUGIN_FLAGS is added to the build and to its cache key: a build with flags
    lives beside the plain one (and loads), and no flags keep the plain build's key."""
    monkeypatch.setenv("FIBRELAMMPS_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("FIBRELAMMPS_PLUGIN_FLAGS", raising=False)
    plain = build_plugin("angle_fibre_bend")
    monkeypatch.setenv("FIBRELAMMPS_PLUGIN_FLAGS", "-O2 -DFIBRE_TEST_FLAG=1")
    flagged = build_plugin("angle_fibre_bend")
    assert flagged != plain and flagged.exists() and plain.exists()
    monkeypatch.setenv("FIBRELAMMPS_PLUGIN_FLAGS", "")
    assert build_plugin("angle_fibre_bend") == plain
    lmp = new_lammps()
    try:
        lmp.command(f"plugin load {flagged}")
        assert lmp.has_style("angle", "fibre/bend")
    finally:
        lmp.close()
    # the flags reach the compiler: one it does not know fails the build, with its message
    from fibrelammps.plugins import PluginBuildError

    monkeypatch.setenv("FIBRELAMMPS_PLUGIN_FLAGS", "--no-such-flag-here")
    with pytest.raises(PluginBuildError, match="no-such-flag-here"):
        build_plugin("angle_fibre_bend")
