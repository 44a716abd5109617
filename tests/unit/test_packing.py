"""Tests for fibrelammps.scenes.packing: segment distances, the overlap check, the packer."""

from __future__ import annotations

import math
from itertools import product

import numpy as np
import pytest

from fibrelammps.scenes.packing import (
    Packing,
    PackingError,
    min_surface_gap,
    pack_fibres,
    segment_distance,
)

L_SEG = 0.1  # mm, bond length of the paper's fibres
DIAM = 0.019  # mm


def fibre_volume(n_beads, length=L_SEG, diam=DIAM):
    return n_beads * length * math.pi * diam**2 / 4.0


def cubic_box(n_fibres, n_beads, fraction, length=L_SEG, diam=DIAM):
    side = (n_fibres * fibre_volume(n_beads, length, diam) / fraction) ** (1.0 / 3.0)
    return np.array([side, side, side])


def check_packing(p: Packing, n_fibres, n_beads, length, diam, alpha, gap=0.0):
    """Geometric invariants every packing must satisfy."""
    assert p.positions.shape == (n_fibres, n_beads, 3)
    assert p.positions.dtype == np.float64
    assert np.all(np.isfinite(p.positions))
    # first beads inside the box, chains unwrapped (continuous)
    assert np.all(p.positions[:, 0, :] >= 0.0) and np.all(p.positions[:, 0, :] < p.box)
    assert np.allclose(np.linalg.norm(p.directions, axis=1), 1.0, atol=1e-12)
    if n_beads >= 2:
        bonds = np.diff(p.positions, axis=1)
        lengths = np.linalg.norm(bonds, axis=2)
        assert np.max(np.abs(lengths - length)) < 1e-9
        assert np.allclose(p.directions, bonds[:, 0] / lengths[:, :1], atol=1e-9)
    if n_beads >= 3:
        assert p.joint_angles.shape == (n_fibres * (n_beads - 2),)
        assert p.max_joint_angle <= alpha + 1e-9
        assert np.all(p.joint_angles <= alpha + 1e-9)
        assert p.n_bent_joints == int(np.count_nonzero(p.joint_angles > 1e-6))
    # independent re-check of the overlap rule, and the reported value
    gap_found = min_surface_gap(p.positions, p.box, length, diam, directions=p.directions)
    assert gap_found >= gap - 1e-9, f"overlap: min surface gap {gap_found}"
    assert p.min_gap == pytest.approx(gap_found, abs=1e-12)
    a = p.orientation_tensor
    assert a.shape == (3, 3)
    assert np.allclose(a, a.T)
    assert np.trace(a) == pytest.approx(1.0, abs=1e-9)
    expected_fraction = n_fibres * fibre_volume(n_beads, length, diam) / np.prod(p.box)
    assert p.volume_fraction == pytest.approx(expected_fraction, rel=1e-12)
    assert p.attempts >= n_fibres
    assert p.seconds > 0.0


# --------------------------------------------------------------------------------------
# segment_distance
# --------------------------------------------------------------------------------------


def brute_segment_distance(p0, p1, q0, q1, n=401):
    s = np.linspace(0.0, 1.0, n)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return d.min()


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(7)
    for _ in range(60):
        p0, p1, q0, q1 = rng.uniform(-1.0, 1.0, (4, 3))
        if rng.random() < 0.2:  # nearly parallel pairs as well
            q1 = q0 + (p1 - p0) * rng.uniform(0.3, 2.0) + rng.normal(0, 1e-7, 3)
        d, s, t = segment_distance(p0, p1, q0, q1)
        brute = brute_segment_distance(p0, p1, q0, q1)
        # the sampled minimum can exceed the true one by at most half a grid step
        # along each segment
        slack = 0.5 * (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 400
        assert d <= brute + 1e-12
        assert brute - d <= slack
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        at = np.linalg.norm(p0 + s * (p1 - p0) - q0 - t * (q1 - q0))
        assert at == pytest.approx(float(d), abs=1e-12)


def test_segment_distance_vectorised_matches_scalar():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (4, 5, 7, 3))
    d, s, t = segment_distance(*pts)
    assert d.shape == s.shape == t.shape == (5, 7)
    for i, j in product(range(5), range(7)):
        di, _, _ = segment_distance(pts[0, i, j], pts[1, i, j], pts[2, i, j], pts[3, i, j])
        assert d[i, j] == pytest.approx(float(di), abs=1e-14)
    # broadcasting one segment against many
    d2, _, _ = segment_distance(pts[0, 0, 0], pts[1, 0, 0], pts[2, 0], pts[3, 0])
    assert d2.shape == (7,)
    for j in range(7):
        dj, _, _ = segment_distance(pts[0, 0, 0], pts[1, 0, 0], pts[2, 0, j], pts[3, 0, j])
        assert d2[j] == pytest.approx(float(dj), abs=1e-14)


@pytest.mark.parametrize(
    "p0, p1, q0, q1, d_exp, s_exp, t_exp",
    [
        # parallel, offset by 1 in y, overlapping in x
        ((0, 0, 0), (1, 0, 0), (0.5, 1, 0), (1.5, 1, 0), 1.0, None, None),
        # parallel, disjoint in x: end to end corner distance
        ((0, 0, 0), (1, 0, 0), (2, 1, 0), (3, 1, 0), math.sqrt(2.0), 1.0, 0.0),
        # antiparallel, offset
        ((0, 0, 0), (1, 0, 0), (1.5, 0, 2), (0.5, 0, 2), 2.0, None, None),
        # crossing at 90 degrees with a vertical offset
        ((-1, 0, 0), (1, 0, 0), (0, -1, 0.5), (0, 1, 0.5), 0.5, 0.5, 0.5),
        # crossing at 90 degrees, closest point beyond one end (clamped)
        ((-1, 0, 0), (1, 0, 0), (2, -1, 0), (2, 1, 0), 1.0, 1.0, 0.5),
        # touching (intersecting) segments
        ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), 0.0, 0.5, 0.5),
        # collinear, end to end with a gap
        ((0, 0, 0), (1, 0, 0), (1.5, 0, 0), (3, 0, 0), 0.5, 1.0, 0.0),
        # collinear, reversed second segment
        ((0, 0, 0), (1, 0, 0), (3, 0, 0), (1.25, 0, 0), 0.25, 1.0, 1.0),
        # collinear, overlapping
        ((0, 0, 0), (2, 0, 0), (1, 0, 0), (3, 0, 0), 0.0, None, None),
        # point vs point
        ((1, 2, 3), (1, 2, 3), (1, 2, 5), (1, 2, 5), 2.0, 0.0, 0.0),
        # point vs segment (projection inside)
        ((0.5, 1, 0), (0.5, 1, 0), (0, 0, 0), (1, 0, 0), 1.0, 0.0, 0.5),
        # segment vs point (projection beyond the end)
        ((0, 0, 0), (1, 0, 0), (3, 0, 0), (3, 0, 0), 2.0, 1.0, 0.0),
    ],
)
def test_segment_distance_known_cases(p0, p1, q0, q1, d_exp, s_exp, t_exp):
    d, s, t = segment_distance(p0, p1, q0, q1)
    assert float(d) == pytest.approx(d_exp, abs=1e-12)
    if s_exp is not None:
        assert float(s) == pytest.approx(s_exp, abs=1e-12)
    if t_exp is not None:
        assert float(t) == pytest.approx(t_exp, abs=1e-12)
    # symmetric in the two segments
    d_sw, _, _ = segment_distance(q0, q1, p0, p1)
    assert float(d_sw) == pytest.approx(d_exp, abs=1e-12)
    # closest points returned are consistent with the distance
    p0, p1, q0, q1 = (np.asarray(x, float) for x in (p0, p1, q0, q1))
    at = np.linalg.norm(p0 + s * (p1 - p0) - q0 - t * (q1 - q0))
    assert at == pytest.approx(d_exp, abs=1e-12)


def test_segment_distance_bad_shape():
    with pytest.raises(ValueError):
        segment_distance([0, 0], [1, 0], [0, 1], [1, 1])


# --------------------------------------------------------------------------------------
# min_surface_gap (independent check)
# --------------------------------------------------------------------------------------


def straight_fibre(start, direction, n_beads, length=L_SEG):
    direction = np.asarray(direction, float)
    direction = direction / np.linalg.norm(direction)
    return np.asarray(start, float) + length * np.arange(n_beads)[:, None] * direction


def brute_min_gap(positions, box, length, diam, directions=None):
    """Every pair of pieces by the stated rule, each at all 27 nearest images."""
    pos = np.asarray(positions, float)
    box = np.asarray(box, float)
    n_f, n_b, _ = pos.shape
    starts, ends, owner, index = [], [], [], []
    for f in range(n_f):
        if n_b == 1:
            d = np.asarray(directions[f], float)
            d = d / np.linalg.norm(d)
            pts = [pos[f, 0] - 0.5 * length * d, pos[f, 0] + 0.5 * length * d]
        else:
            t = np.diff(pos[f], axis=0)
            t /= np.linalg.norm(t, axis=1)[:, None]
            pts = [pos[f, 0] - 0.5 * length * t[0], *pos[f], pos[f, -1] + 0.5 * length * t[-1]]
        for j in range(len(pts) - 1):
            starts.append(pts[j])
            ends.append(pts[j + 1])
            owner.append(f)
            index.append(j)
    a0, a1 = np.array(starts), np.array(ends)
    owner, index = np.array(owner), np.array(index)
    images = np.array(list(product((-1, 0, 1), repeat=3))) * box
    best = np.inf
    for i in range(len(a0) - 1):
        k = np.arange(i + 1, len(a0))
        k = k[(owner[k] != owner[i]) | (np.abs(index[k] - index[i]) >= 2)]
        if not len(k):
            continue
        mid = 0.5 * (a0[k] + a1[k] - a0[i] - a1[i])
        shift = (-box * np.round(mid / box))[:, None, :] + images[None]
        d, _, _ = segment_distance(a0[i], a1[i], a0[k][:, None] + shift, a1[k][:, None] + shift)
        best = min(best, float(d.min()))
    return best - diam


def test_min_surface_gap_parallel_fibres_across_boundary():
    box = np.array([2.0, 1.0, 1.0])
    f1 = straight_fibre((0.2, 0.01, 0.5), (1, 0, 0), 10)
    f2 = straight_fibre((0.3, 0.98, 0.5), (1, 0, 0), 10)  # 0.03 away through y = 0
    gap = min_surface_gap(np.stack([f1, f2]), box, L_SEG, DIAM)
    assert gap == pytest.approx(0.03 - DIAM, abs=1e-12)


def test_min_surface_gap_single_straight_fibre():
    # pieces two apart on a straight chain are exactly one bond length apart
    pos = straight_fibre((0.1, 0.5, 0.5), (1, 1, 0), 6)[None]
    gap = min_surface_gap(pos, (3.0, 3.0, 3.0), L_SEG, DIAM)
    assert gap == pytest.approx(L_SEG - DIAM, abs=1e-12)


def test_min_surface_gap_end_pieces_count():
    # fibre 2 lies just beyond the half segment behind the last bead of fibre 1
    f1 = straight_fibre((0.4, 0.5, 0.5), (1, 0, 0), 5)  # body ends at x = 0.85
    f2 = straight_fibre((0.86, 0.3, 0.5), (0, 1, 0), 5)  # vertical rod at x = 0.86
    gap = min_surface_gap(np.stack([f1, f2]), (3.0, 3.0, 3.0), L_SEG, DIAM)
    assert gap == pytest.approx(0.01 - DIAM, abs=1e-12)


def test_min_surface_gap_self_image():
    # a fibre longer than the box meets its own periodic images
    box = np.array([0.5, 0.5, 0.5])
    along_x = straight_fibre((0.0, 0.2, 0.25), (1.0, 0.0, 0.0), 20)[None]
    # exactly along x it lies on top of its image one box length further on
    assert min_surface_gap(along_x, box, L_SEG, DIAM) == pytest.approx(-DIAM, abs=1e-12)
    # tilted by s in z per unit x, its image (shifted by Lx) is 0.5 s / sqrt(1 + s^2) away
    for s in (0.03, 0.06):
        tilted = straight_fibre((0.0, 0.2, 0.1), (1.0, 0.0, s), 20)[None]
        gap = min_surface_gap(tilted, box, L_SEG, DIAM)
        assert gap == pytest.approx(0.5 * s / math.sqrt(1 + s * s) - DIAM, abs=1e-12)
        assert gap == pytest.approx(brute_min_gap(tilted, box, L_SEG, DIAM), abs=1e-12)


def test_min_surface_gap_bent_fibre_touches_itself():
    # a tight helix: consecutive turns are 0.03 mm apart, far closer than one bond
    pitch, dphi = 0.03, 0.5
    c = pitch / (2 * math.pi)
    radius = math.sqrt(L_SEG**2 - (c * dphi) ** 2) / (2 * math.sin(dphi / 2))
    phi = dphi * np.arange(30)
    pos = np.stack([radius * np.cos(phi), radius * np.sin(phi), c * phi], axis=1)[None] + 1.0
    assert np.allclose(np.linalg.norm(np.diff(pos[0], axis=0), axis=1), L_SEG)
    box = (3.0, 3.0, 3.0)
    gap = min_surface_gap(pos, box, L_SEG, DIAM)
    assert gap == pytest.approx(brute_min_gap(pos, box, L_SEG, DIAM), abs=1e-12)
    assert gap < pitch - DIAM + 1e-3  # the turns, not the chain neighbours, set the gap


def test_min_surface_gap_matches_brute_force_on_random_chains():
    rng = np.random.default_rng(11)
    box = np.array([0.7, 0.6, 0.5])
    for n_b in (1, 2, 5):
        n_f = 6
        start = rng.uniform(0, 1, (n_f, 1, 3)) * box
        steps = rng.normal(size=(n_f, max(n_b - 1, 0), 3))
        steps = L_SEG * steps / np.linalg.norm(steps, axis=2, keepdims=True)
        pos = np.concatenate([start, start + np.cumsum(steps, axis=1)], axis=1)
        dirs = rng.normal(size=(n_f, 3))
        got = min_surface_gap(pos, box, L_SEG, DIAM, directions=dirs)
        want = brute_min_gap(pos, box, L_SEG, DIAM, directions=dirs)
        assert got == pytest.approx(want, abs=1e-12)
        # invariant under wrapping whole fibres by lattice vectors
        shifted = pos + box * rng.integers(-2, 3, (n_f, 1, 3))
        got2 = min_surface_gap(shifted, box, L_SEG, DIAM, directions=dirs)
        assert got2 == pytest.approx(want, abs=1e-9)


def test_min_surface_gap_sparse_system_uses_far_pairs():
    # two single-bead rods further apart than half the box: the all-pairs fallback
    box = np.array([1.0, 1.0, 1.0])
    pos = np.array([[[0.1, 0.1, 0.1]], [[0.1, 0.55, 0.65]]])
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    got = min_surface_gap(pos, box, L_SEG, DIAM, directions=dirs)
    want = brute_min_gap(pos, box, L_SEG, DIAM, directions=dirs)
    assert got == pytest.approx(want, abs=1e-12)
    assert got == pytest.approx(math.hypot(0.45, 0.4) - DIAM, abs=1e-12)
    assert min_surface_gap(pos[:1], box, L_SEG, DIAM, directions=dirs[:1]) == math.inf


def test_min_surface_gap_needs_directions_for_single_beads():
    pos = np.zeros((2, 1, 3))
    pos[1, 0] = (0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="directions"):
        min_surface_gap(pos, (1.0, 1.0, 1.0), L_SEG, DIAM)
    gap = min_surface_gap(pos, (1.0, 1.0, 1.0), L_SEG, DIAM, directions=[[1, 0, 0], [0, 1, 0]])
    assert gap > 0.0


# --------------------------------------------------------------------------------------
# pack_fibres
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "orientation, alpha, seed",
    [
        ("isotropic", 0.5, 1),
        ("isotropic", 0.5, 2),
        ("aligned", 0.3, 3),
        ("aligned", 0.3, 4),
        ("planar", 0.5, 5),
    ],
)
def test_pack_small_cell_no_overlap(orientation, alpha, seed):
    n_f, n_b = 80, 20
    box = cubic_box(n_f, n_b, 0.13)
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, box, max_joint_angle=alpha,
                    orientation=orientation, rng=seed, max_seconds=60)
    check_packing(p, n_f, n_b, L_SEG, DIAM, alpha)
    assert p.volume_fraction == pytest.approx(0.13, rel=1e-9)


def test_pack_with_min_gap():
    n_f, n_b, gap = 60, 12, 0.004
    box = cubic_box(n_f, n_b, 0.08)
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, box, min_gap=gap, rng=9, max_seconds=60)
    check_packing(p, n_f, n_b, L_SEG, DIAM, 0.5, gap=gap)
    assert p.min_gap >= gap - 1e-9


def test_orientation_statistics():
    n_f, n_b = 300, 10
    box = cubic_box(n_f, n_b, 0.05)
    iso = pack_fibres(n_f, n_b, L_SEG, DIAM, box, orientation="isotropic", rng=21)
    for i in range(3):
        assert abs(iso.orientation_tensor[i, i] - 1.0 / 3.0) < 0.1, iso.orientation_tensor
    ali = pack_fibres(n_f, n_b, L_SEG, DIAM, box, max_joint_angle=0.3,
                      orientation="aligned", rng=22)
    assert ali.orientation_tensor[0, 0] > 0.7, ali.orientation_tensor
    pla = pack_fibres(n_f, n_b, L_SEG, DIAM, box, orientation="planar", rng=23)
    assert pla.orientation_tensor[1, 1] < 0.1, pla.orientation_tensor
    assert abs(pla.orientation_tensor[0, 0] - 0.5) < 0.1
    assert abs(pla.orientation_tensor[2, 2] - 0.5) < 0.1


def test_reproducible_with_seed():
    n_f, n_b = 50, 15
    box = cubic_box(n_f, n_b, 0.1)
    a = pack_fibres(n_f, n_b, L_SEG, DIAM, box, rng=5)
    b = pack_fibres(n_f, n_b, L_SEG, DIAM, box, rng=np.random.default_rng(5))
    c = pack_fibres(n_f, n_b, L_SEG, DIAM, box, rng=6)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.directions, b.directions)
    assert a.attempts == b.attempts
    assert not np.allclose(a.positions, c.positions)


def test_fibre_longer_than_box():
    # 2.5 mm fibres in a box 0.8 mm long in x: fibres wrap and meet their own images
    n_f, n_b = 24, 25
    box = np.array([0.8, 0.6, 0.6])
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, box, max_joint_angle=0.3,
                    orientation="aligned", rng=8, max_seconds=60)
    check_packing(p, n_f, n_b, L_SEG, DIAM, 0.3)
    extent = np.ptp(p.positions[:, :, 0], axis=1)
    assert np.all(extent > box[0])
    assert p.min_gap == pytest.approx(brute_min_gap(p.positions, box, L_SEG, DIAM), abs=1e-12)


def test_single_long_fibre_avoids_its_own_images():
    box = np.array([0.45, 0.45, 0.45])
    n_b = 60  # 6 mm in a 0.45 mm box: winds through many images of itself
    p = pack_fibres(1, n_b, L_SEG, DIAM, box, orientation="isotropic", rng=2, max_seconds=60)
    check_packing(p, 1, n_b, L_SEG, DIAM, 0.5)
    assert p.min_gap == pytest.approx(brute_min_gap(p.positions, box, L_SEG, DIAM), abs=1e-12)


def test_packing_matches_brute_force_check():
    n_f, n_b = 20, 8
    box = cubic_box(n_f, n_b, 0.1)
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, box, rng=12)
    assert p.min_gap >= -1e-9
    assert p.min_gap == pytest.approx(brute_min_gap(p.positions, box, L_SEG, DIAM), abs=1e-12)


@pytest.mark.parametrize("n_b", [1, 2, 3])
def test_short_fibres(n_b):
    n_f = 150
    box = cubic_box(n_f, n_b, 0.05, length=0.1, diam=0.05)
    box = np.maximum(box, 0.35)
    p = pack_fibres(n_f, n_b, 0.1, 0.05, box, rng=4)
    check_packing(p, n_f, n_b, 0.1, 0.05, 0.5)
    if n_b == 1:
        assert p.joint_angles.size == 0 and p.max_joint_angle == 0.0
        assert np.allclose(np.trace(p.orientation_tensor), 1.0)


def test_impossible_requests_raise_packing_error():
    # denser than parallel cylinders can ever pack: refused at once
    with pytest.raises(PackingError, match="0 of 100"):
        pack_fibres(100, 20, L_SEG, DIAM, cubic_box(100, 20, 0.95))
    # far too dense for random growth: gives up at the time limit
    with pytest.raises(PackingError) as err:
        pack_fibres(40, 20, L_SEG, DIAM, cubic_box(40, 20, 0.45), rng=1, max_seconds=1.5)
    msg = str(err.value)
    assert "of 40 fibres" in msg and "max_joint_angle" in msg and "box" in msg
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n_fibres=0), "n_fibres"),
        (dict(n_fibres=2.5), "n_fibres"),
        (dict(n_beads=0), "n_beads"),
        (dict(segment_length=0.0), "segment_length"),
        (dict(segment_length=-0.1), "segment_length"),
        (dict(segment_length=0.01), "segment_length"),  # shorter than the diameter
        (dict(diameter=0.0), "diameter"),
        (dict(diameter=float("nan")), "diameter"),
        (dict(box=(1.0, 1.0)), "box"),
        (dict(box=(1.0, -1.0, 1.0)), "box"),
        (dict(box=(1.0, 1.0, 0.03)), "box"),  # shorter than 2 diameters
        (dict(box=(1.0, 1.0, 0.2)), "box"),  # nearest image not unique
        (dict(max_joint_angle=0.0), "max_joint_angle"),
        (dict(max_joint_angle=2.0), "max_joint_angle"),
        (dict(orientation="random"), "orientation"),
        (dict(min_gap=-0.001), "min_gap"),
        (dict(max_seconds=0.0), "max_seconds"),
        (dict(rng="seed"), "rng"),
    ],
)
def test_bad_arguments(kwargs, name):
    args = dict(n_fibres=5, n_beads=5, segment_length=L_SEG, diameter=DIAM, box=(1.0, 1.0, 1.0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=name) as err:
        pack_fibres(**args)
    assert not isinstance(err.value, PackingError)


def test_max_joint_angle_pi_over_two_allowed():
    n_f, n_b = 30, 10
    box = cubic_box(n_f, n_b, 0.08)
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, box, max_joint_angle=math.pi / 2, rng=3)
    check_packing(p, n_f, n_b, L_SEG, DIAM, math.pi / 2)


@pytest.mark.slow
def test_paper_cell_isotropic():
    """The paper's cell: 1000 fibres x 25 beads, 13.1 vol%, isotropic, alpha = 0.5."""
    n_f, n_b, fraction = 1000, 25, 0.131
    volume = n_f * fibre_volume(n_b) / fraction
    lx = 3.0  # longer than a fibre (2.5 mm) along the flow
    side = math.sqrt(volume / lx)
    p = pack_fibres(n_f, n_b, L_SEG, DIAM, (lx, side, side), max_joint_angle=0.5,
                    orientation="isotropic", rng=2024, max_seconds=600)
    a = np.round(p.orientation_tensor, 3).tolist()
    info = (f"seconds={p.seconds:.1f} attempts={p.attempts} min_gap={p.min_gap:.3g} mm "
            f"bent={p.n_bent_joints}/{p.joint_angles.size} a_ij={a}")
    assert p.min_gap >= -1e-9, info
    assert p.volume_fraction == pytest.approx(fraction, rel=1e-9), info
    for i in range(3):
        assert abs(p.orientation_tensor[i, i] - 1.0 / 3.0) < 0.1, info
    check_packing(p, n_f, n_b, L_SEG, DIAM, 0.5)
    print(info)
