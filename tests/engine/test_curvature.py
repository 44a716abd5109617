"""JointCurvature on a run: the joint radii of a circular arc, with and without a cut."""

import math

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis import JointCurvature, open_run
from fibrelammps.scenes.base import Topology

L = 0.1


@pytest.mark.parametrize("R0", [0.25, 0.6])
def test_arc_radii(tmp_path, R0):
    n = 10
    theta = 2 * math.asin(L / (2 * R0))  # bead angle of chords of length l on a circle of radius R0
    arc = np.array([[R0 * math.sin(k * theta), R0 * (1 - math.cos(k * theta)), 0.0] for k in range(n)]) + [1.0, 1.0, 1.0]
    straight = np.column_stack([1.0 + L * np.arange(n), np.full(n, 2.5), np.full(n, 1.0)])
    topo = Topology.from_chains([arc, straight], np.array([3.0, 3.0, 2.0]), 1e-7)
    cfg = make_cfg("single-fibre", fibres__length="1.0 mm", flow__shear_rate="0 1/s", run__duration="0.002 s",
                   run__output_interval="0.001 s", hydro__rotational_friction=False)
    _, out, _ = run_sim(cfg, tmp_path / "arc", topology=topo)
    r_inner = 1e3 * L / theta
    thr = (0.999 * r_inner, 1.001 * r_inner, 1.001 * 2 * r_inner)
    res = JointCurvature.from_run(out, thresholds_um=thr).run().results
    # joints are the beads with two bonds: n - 2 per fibre
    assert res.times[0] == 0.0 and res.n_joints[0] == 2 * (n - 2)
    # chords of a circle: every joint of the arc at l/theta = R0 (1 - O(l^2/R0^2)); none on the straight fibre
    assert res.min_radius_um[0] == pytest.approx(r_inner, rel=1e-4)  # float32 positions
    assert r_inner == pytest.approx(1e3 * R0, rel=(L / R0) ** 2 / 20)
    assert list(res.count_below[0]) == [0, n - 2, n - 2]
    in_range = lambda r: 100.0 <= r < 1000.0  # noqa: E731 (the default histogram edges)
    assert res.histogram[0].sum() == (n - 2) * in_range(r_inner)
    # a cut in the middle of the arc (fragments 1 | 2): the two beads at the cut lose their joint
    frag = np.repeat([[1] * 5 + [2] * 5 + [3] * n], len(res.times), axis=0)
    cut = JointCurvature(open_run(out), fragments=frag, segment_length=L, thresholds_um=thr).run().results
    assert cut.n_joints[0] == 2 * (n - 2) - 2
    assert list(cut.count_below[0]) == [0, n - 4, n - 4]
