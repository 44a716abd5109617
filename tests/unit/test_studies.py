"""The paper study's points (studies/paper.py) are valid configs of the intended cell."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from fibrelammps.config import resolve
from fibrelammps.engine import scene_model
from fibrelammps.scenes.couette import cell_box, volume_fraction

ROOT = Path(__file__).resolve().parents[2]


def _studies():
    spec = importlib.util.spec_from_file_location("paper_study", ROOT / "studies" / "paper.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


POINTS = [(s, lab, ov) for s, pts in _studies().STUDIES.items() for lab, ov in pts.items()]


def test_the_paper_grids_are_all_there():
    labels = {lab for _, lab, _ in POINTS}
    assert {f"rc{rc}_A{a}" for rc in (200, 250, 300) for a in (250, 500, 750)} <= labels  # Fig. 7/8
    assert {"rc200_A1665", "ramp_prob_m15_A500"} | {f"ramp_rc{rc}_A500" for rc in (200, 250, 300)} <= labels


@pytest.mark.parametrize("study,label,overrides", POINTS, ids=[p[1] for p in POINTS])
def test_point_resolves_to_the_paper_cell(study, label, overrides):
    mod = _studies()
    cfg = resolve(file=mod.BASE, overrides=overrides)
    v = cfg.values
    model = scene_model(cfg)
    # the paper's material and flow (Table 1)
    assert model.shear_rate == pytest.approx(16.65)
    assert model.n_segments == 25 and model.diameter == pytest.approx(0.019)
    phi = volume_fraction(0.30, 2.55, 0.90)
    box = cell_box(v["fibres.count"], 25, 0.1, 0.019, phi, v["cell.aspect"], 2.5)
    # Lx = 1.2 fibre lengths as in the paper's cell: aligned fibres clear their own image
    assert box[0] == pytest.approx(3.0, rel=2e-3) and box[1] == pytest.approx(box[2])
    # the paper's cross-section (0.54 L), not a pencil; A in mN; the step within the limits
    assert box[1] == pytest.approx(1.34, rel=0.01) and v["fibres.count"] == 1000
    assert model.dt <= 0.5 * min(model.timestep.limits.values()) * (1 + 1e-9)
    if "contact.A" in overrides:
        assert overrides["contact.A"].endswith(" mN")
    if "flow.ramp_time" in overrides:
        rates = [ph["rate"] for ph in model.phases()]
        assert rates[0] == 0.0 and rates[-1] == pytest.approx(16.65) and np.all(np.diff(rates) > 0)
