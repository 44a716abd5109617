"""The contact census against a brute-force sum over periodic images, built from the known
unwrapped chains (not from the census's own unwrapping), and its step limit against the exact
two-body stability limit of the explicit overdamped update."""

import itertools
import math

import numpy as np
import pytest

from fibrelammps.physics.contacts import box_matrix, contact_census
from fibrelammps.physics.geometry import segment_distance

D, L_SEG, B, ZETA = 0.019, 0.1, 2.0, 188.5
EXT = 0.5 - D / (2 * L_SEG)
D_CUT = D * (1 + math.log(400) / 4)


def _chains(rng, n_fib, box, max_beads=6, bend=0.4):
    chains = []
    H = box_matrix(box)
    for _ in range(n_fib):
        nb = int(rng.integers(1, max_beads + 1))
        t = rng.normal(size=3)
        t /= np.linalg.norm(t)
        x = [H @ rng.uniform(0, 1, 3)]
        for _ in range(nb - 1):
            t = t + bend * rng.normal(size=3)
            t /= np.linalg.norm(t)
            x.append(x[-1] + L_SEG * t)
        chains.append(np.array(x))
    return chains


def _brute(chains, box):
    """Every piece pair at every image shift in -2..2 (more than enough for these boxes)."""
    H = box_matrix(box)
    p0, p1, body, rank = [], [], [], []
    for f, x in enumerate(chains):
        if len(x) == 1:
            p0.append(x[0]), p1.append(x[0]), body.append(f), rank.append(0)
            continue
        for k in range(len(x) - 1):
            v = x[k + 1] - x[k]
            lo = -EXT if k == 0 else 0.0
            hi = 1 + EXT if k == len(x) - 2 else 1.0
            p0.append(x[k] + lo * v), p1.append(x[k] + hi * v), body.append(f), rank.append(k)
    p0, p1, body, rank = map(np.array, (p0, p1, body, rank))
    shifts = np.array(list(itertools.product(range(-2, 3), repeat=3)))
    a, b, s = np.meshgrid(np.arange(len(p0)), np.arange(len(p0)), np.arange(len(shifts)), indexing="ij")
    a, b, s = a.ravel(), b.ravel(), s.ravel()
    sh = shifts[s]
    nonzero = np.any(sh != 0, axis=1)
    # each unordered pair once: a < b at any shift, and a == b (a piece and its image) for one sign of the shift
    first = np.array([tuple(v) > tuple(-v) for v in shifts])[s]
    keep = (a < b) | ((a == b) & nonzero & first)
    same = body[a] == body[b]
    keep &= ~(same & ~nonzero & (np.abs(rank[a] - rank[b]) <= 2))  # chain neighbours
    a, b, sh, same, nonzero = a[keep], b[keep], sh[keep], same[keep], nonzero[keep]
    off = sh @ H.T
    d = segment_distance(p0[a], p1[a], p0[b] + off, p1[b] + off)[0]
    near = d < D_CUT
    own = same & nonzero
    return d[near & ~own], d[near & own], d[near]


def _wrap(x, box):
    H = box_matrix(box)
    f = x @ np.linalg.inv(H).T
    return (f - np.floor(f)) @ H.T


@pytest.mark.parametrize("seed,box", [(1, (0.5, 0.4, 0.45, 0.0, 0.0, 0.0)), (2, (0.5, 0.4, 0.45, 0.2, 0.0, 0.0)),
                                      (3, (0.45, 0.4, 0.4, -0.22, 0.05, -0.1)), (4, (0.3, 0.35, 0.3, 0.14, 0.0, 0.0))])
def test_census_matches_brute_force_over_images(seed, box):
    rng = np.random.default_rng(seed)
    chains = _chains(rng, 40, box)
    between, image, dists = _brute(chains, box)
    x = _wrap(np.concatenate(chains), box)  # the census sees wrapped positions
    bonds, start = [], 0
    for c in chains:
        bonds += [[start + k, start + k + 1] for k in range(len(c) - 1)]
        start += len(c)
    c = contact_census(x, np.array(bonds).reshape(-1, 2), box, diameter=D, A=250.0, B=B, d_cut=D_CUT, zeta=ZETA, ext=EXT)
    assert len(dists) > 20  # a crowded cell: the test sees many pairs
    assert c.n_contacts == len(dists)
    assert c.n_below_0p9 == int(np.sum(dists < 0.9 * D)) and c.n_below_0p5 == int(np.sum(dists < 0.5 * D))
    assert c.min_between_D == pytest.approx(between.min() / D, rel=1e-9)
    if len(image):
        assert c.min_image_D == pytest.approx(image.min() / D, rel=1e-9)
    else:
        assert c.min_image_D == math.inf
    assert c.max_pair_force_uN == pytest.approx(250.0 * math.exp(-B * (2 * dists.min() / D - 2)), rel=1e-9)


def test_a_fibre_longer_than_the_cell_meets_its_own_image():
    box = (0.40, 0.6, 0.6, 0.1, 0.0, 0.0)
    x = np.column_stack([0.05 + L_SEG * np.arange(4), np.full(4, 0.3), np.full(4, 0.3)])  # 4 beads in 0.4 mm
    c = contact_census(x, np.array([[0, 1], [1, 2], [2, 3]]), box, diameter=D, A=250.0, B=B, d_cut=D_CUT, zeta=ZETA,
                       ext=EXT)
    # the capsule is N l = 0.4 mm long, its centre line N l - D: it touches its own image (d = D)
    assert c.min_image_D == pytest.approx(1.0, rel=1e-9)
    assert c.min_between_D == math.inf  # chain neighbours never count; nothing else is near


def test_a_one_segment_fragment_meets_its_own_image():
    """A single piece (two beads) whose body nearly spans the cell along x touches its own image."""
    body = L_SEG * (1 + 2 * EXT)  # centre-line length of a one-segment fragment: l + 2 ext l
    lx = 2.05 * L_SEG  # the bond must stay under half the cell for its minimum image
    box = (lx, 0.6, 0.6, 0.13, 0.0, 0.0)
    x = np.array([[0.05, 0.3, 0.3], [0.05 + L_SEG, 0.3, 0.3]])
    c = contact_census(x, np.array([[0, 1]]), box, diameter=D, A=250.0, B=B, d_cut=D_CUT, zeta=ZETA, ext=EXT)
    assert c.min_image_D == pytest.approx((lx - body) / D, rel=1e-9) and c.n_contacts == 1
    assert c.min_between_D == math.inf


def test_shifted_force_is_reported_shifted_with_the_same_stiffness():
    x = np.array([[0.2, 0.2, 0.2], [0.2 + 1.2 * D, 0.2, 0.2]])
    kw = dict(diameter=D, A=5e4, B=B, d_cut=D_CUT, zeta=ZETA, ext=EXT)
    box = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    plain = contact_census(x, np.zeros((0, 2), int), box, **kw)
    shifted = contact_census(x, np.zeros((0, 2), int), box, shift=True, **kw)
    e_cut = math.exp(-B * (2 * D_CUT / D - 2))
    assert shifted.max_pair_force_uN == pytest.approx(plain.max_pair_force_uN - 5e4 * e_cut, rel=1e-12)
    assert shifted.contact_dt_limit_s == pytest.approx(plain.contact_dt_limit_s, rel=1e-12)


@pytest.mark.parametrize("d_over_D", [0.7, 1.0, 1.6])
def test_step_limit_of_one_pair_is_the_exact_two_body_limit(d_over_D):
    """Two free spheres (one-bead fragments): the relative coordinate obeys zeta r' = -2 k r near
    the contact, so explicit Euler is stable for dt < zeta/k, k = dF/dd = 2B F/D."""
    A = 5e4
    x = np.array([[0.2, 0.2, 0.2], [0.2 + d_over_D * D, 0.2, 0.2]])
    c = contact_census(x, np.zeros((0, 2), int), (1.0, 1.0, 1.0, 0.0, 0.0, 0.0), diameter=D, A=A, B=B, d_cut=D_CUT,
                       zeta=ZETA, ext=EXT)
    F = A * math.exp(-B * (2 * d_over_D - 2))
    assert c.contact_dt_limit_s == pytest.approx(ZETA / (2 * B * F / D), rel=1e-12)
    # and it is the real limit: iterate the two-sphere update at 0.95 and 1.05 of it near the rest distance
    for factor, stable in ((0.95, True), (1.05, False)):
        dt = factor * c.contact_dt_limit_s
        r0 = d_over_D * D
        # linearise about r0 with a restoring spring (hold the pair there with an opposing load F)
        r = r0 + 1e-6 * D
        for _ in range(400):
            f = A * math.exp(-B * (2 * r / D - 2)) - F  # contact minus the load holding them at r0
            r += 2 * dt * f / ZETA
        assert (abs(r - r0) < 1e-6 * D) == stable
