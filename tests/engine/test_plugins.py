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
read_data {tmp_path / 't.data'}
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
