"""The couette generator: requested fraction, no overlaps, no joint past the placement angle."""

import math

import numpy as np
import pytest

from conftest import make_cfg
from fibrelammps.engine import scene_model
from fibrelammps.scenes import SCENES
from fibrelammps.config import ConfigError
from fibrelammps.scenes.couette import cell_box, min_fibres_for_cross_section, volume_fraction
from fibrelammps.scenes.packing import min_surface_gap


def test_weight_to_volume_fraction_of_glass_in_pp():
    assert volume_fraction(0.30, 2.55, 0.90) == pytest.approx(0.1314, abs=5e-4)  # ~13 vol%
    assert volume_fraction(0.0, 2.55, 0.90) == 0.0


def test_paper_cell_volume():
    box = cell_box(1000, 25, 0.1, 0.019, volume_fraction(0.3, 2.55, 0.9), "auto", 2.5)
    assert np.prod(box) == pytest.approx(5.39, rel=0.01)
    assert box[0] == pytest.approx(3.0) and box[1] == pytest.approx(box[2])


@pytest.mark.parametrize("orientation,angle,wf", [("isotropic", "0.5 rad", 0.30), ("aligned", "0.3 rad", 0.30),
                                                  ("planar", "0.4 rad", 0.15)])
def test_generated_cell(orientation, angle, wf):
    cfg = make_cfg("couette", fibres__count=40, fibres__length="0.5 mm", fibres__orientation=orientation,
                   fibres__max_joint_angle=angle, fibres__weight_fraction=wf, run__seed=3)
    model = scene_model(cfg)
    topo = SCENES["couette"].build(cfg, model, np.random.default_rng(3))
    info = topo.info
    phi = volume_fraction(wf, 2.55e-3, 0.9e-3)
    assert info["volume_fraction"] == pytest.approx(phi, rel=1e-6)
    assert topo.n_atoms == 40 * 5 and len(topo.bonds) == 40 * 4
    pos = topo.positions.reshape(40, 5, 3)
    gap = min_surface_gap(pos, topo.box, 0.1, 0.019)
    assert gap >= 0.2e-3 - 1e-9
    b = np.diff(pos, axis=1)
    assert np.allclose(np.linalg.norm(b, axis=-1), 0.1, atol=1e-9)
    t = b / np.linalg.norm(b, axis=-1, keepdims=True)
    ang = np.arccos(np.clip(np.einsum("fki,fki->fk", t[:, 1:], t[:, :-1]), -1, 1))
    assert ang.max() <= float(angle.split()[0]) + 1e-9
    a = np.array(info["orientation_tensor"])
    assert np.trace(a) == pytest.approx(1.0)
    if orientation == "aligned":
        assert a[0, 0] > 0.6
    if orientation == "planar":
        assert a[1, 1] < 0.1


def test_bead_contact_reference_is_the_exponential_law(tmp_path):
    """contact.style = 'bead': LAMMPS' buck with our coefficients gives F = A exp(-B(2r/D - 2))."""
    from fibrelammps._lammps import new_lammps
    from fibrelammps.scenes.couette import Couette

    A, B, D = 500.0, 2.0, 0.019
    a_b, rho = Couette.buck_coefficients(A, B, D)
    lmp = new_lammps()
    try:
        lmp.commands_string(f"""
units lj
atom_style atomic
region b block 0 1 0 1 0 1
create_box 1 b
mass 1 1.0
create_atoms 1 single 0.3 0.5 0.5
create_atoms 1 single 0.3 0.5 0.5
pair_style buck 0.1
pair_coeff * * {a_b!r} {rho!r} 0.0
""")
        for r in (0.8 * D, D, 1.5 * D, 2.5 * D):
            lmp.command(f"set atom 2 x {0.3 + r!r}")
            lmp.command("run 0")
            f = lmp.numpy.extract_atom("f")
            assert abs(f[1, 0]) == pytest.approx(A * math.exp(-B * (2 * r / D - 2)), rel=1e-10)
    finally:
        lmp.close()
    cfg = make_cfg("couette", fibres__count=40, fibres__length="0.5 mm", contact__style="bead")
    from fibrelammps.engine import Simulation

    text = Simulation(cfg, run_dir=tmp_path / "x", progress=False).render_input()
    assert "pair_style      buck" in text and "fibre/contact" not in text


@pytest.mark.parametrize("length,segments", [("2.5 mm", 25), ("0.8 mm", 8), ("0.5 mm", 5)])
def test_pencil_cells_are_refused(length, segments):
    """A cross-section under L/2 makes fibres meet their own images: refused, naming the keys."""
    phi = volume_fraction(0.3, 2.55, 0.9)
    n_min = min_fibres_for_cross_section(segments, 0.1, 0.019, phi)
    L = segments * 0.1
    # the fewest fibres give a cross-section of L/2 (to rounding), one fewer does not
    box = cell_box(n_min, segments, 0.1, 0.019, phi, "auto", L)
    assert box[1] >= 0.5 * L * (1 - 1e-9) and cell_box(n_min - 1, segments, 0.1, 0.019, phi, "auto", L)[1] < 0.5 * L
    cfg = make_cfg("couette", fibres__count=n_min - 1, fibres__length=length)
    with pytest.raises(ConfigError, match=r"fibres\.count.*cell\.aspect"):
        SCENES["couette"].build(cfg, scene_model(cfg), np.random.default_rng(0))
    assert min_fibres_for_cross_section(25, 0.1, 0.019, phi) <= 1000  # the paper's cell passes


def test_the_old_study_pencil_is_refused():
    cfg = make_cfg("couette", fibres__count=40, fibres__length="2.5 mm", cell__aspect=[11.19, 1, 1])
    with pytest.raises(ConfigError, match="0.11 fibre lengths across"):
        SCENES["couette"].build(cfg, scene_model(cfg), np.random.default_rng(0))
