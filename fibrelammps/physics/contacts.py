"""Contacts as the model sees them: the fibre bodies' centre-line pieces and a census of how
close they come (the run's check that fibres never pass through each other).

Bodies. A bead is the centre of a rod segment and a bond joins two centres; the centre line of
a fibre is the polyline through its beads, extended by ``ext`` bond lengths beyond each end bead
(the same body as ``pair_style fibre/contact``), and a bead without bonds is a point. Pieces are
the bonds with those extensions. Two pieces of one fibre that share a bead or have one bond
between them are chain neighbours and never count.

Census. Every pair of pieces closer than the search distance is measured exactly (shortest
distance between segments, minimum image in the deformed triclinic box). A pair of pieces of one
body whose relative image differs from the one along its own chain is a contact with the body's
own periodic image (a Lees-Edwards image); all others are contacts between bodies (different
fibres or fragments, or a fibre bent onto itself).

Contact step limit. Eq. 14 has the stiffness dF/dd = 2B F/D at the force F it carries. Bead b
takes the weight w_bc of contact c by the lever rule, so by Gershgorin the explicit overdamped
update (mobility 1/zeta per bead) is stable for dt < zeta / max_b sum_c |w_bc| 2B F_c / D; for one
pair of free beads that is the exact two-body limit zeta/k.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .geometry import segment_distance
from .hydro import minimum_image


def box_matrix(box: tuple) -> np.ndarray:
    """Columns are the lattice vectors a, b, c of a LAMMPS box (xprd, yprd, zprd, xy, xz, yz)."""
    xprd, yprd, zprd, xy, xz, yz = box
    return np.array([[xprd, xy, xz], [0.0, yprd, yz], [0.0, 0.0, zprd]])


@dataclass
class Pieces:
    """Centre-line pieces of all bodies, each in the frame of its own chain (unwrapped).

    Attributes
    ----------
    p0, p1 : (n, 3) float
        End points, mm.
    bead : (n, 2) int
        The piece's two beads (equal for a point piece).
    wlo, whi : (n,) float
        Bond parameters of p0 and p1 (-ext .. 1 + ext; 0 for a point piece).
    body : (n,) int
        Body (bonded chain) label.
    rank : (n,) int
        Position along the body's chain (the lower bead id).
    """

    p0: np.ndarray
    p1: np.ndarray
    bead: np.ndarray
    wlo: np.ndarray
    whi: np.ndarray
    body: np.ndarray
    rank: np.ndarray


def body_pieces(x: np.ndarray, bonds: np.ndarray, box: tuple, ext: float) -> Pieces:
    """The pieces of every body from bead positions (by bead id) and the bonds (k, k+1)."""
    from ..scenes.base import chain_labels

    n = len(x)
    H = box_matrix(box)
    Hinv = np.linalg.inv(H)
    b = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
    b = np.sort(b, axis=1)
    if np.any(b[:, 1] - b[:, 0] != 1):
        raise ValueError("bonds must join consecutive beads (tags along each fibre)")
    raw = x[b[:, 1]] - x[b[:, 0]]
    # minimum image of each bond (as the breakage check sees it) and the lattice jump it makes:
    # v = raw + H m
    v = minimum_image(raw, box)
    m = np.rint((v - raw) @ Hinv.T)
    # image offsets along each chain: bead k+1 sits at x + H n in its chain's frame
    step = np.zeros((n, 3))
    step[b[:, 1]] = m
    labels = chain_labels(n, b)
    csum = np.cumsum(step, axis=0)
    first = np.full(labels.max() + 1, n)
    np.minimum.at(first, labels, np.arange(n))
    img = csum - csum[first[labels]]
    xu = x + img @ H.T
    has_back = np.zeros(n, bool)
    has_back[b[:, 1]] = True
    has_fwd = np.zeros(n, bool)
    has_fwd[b[:, 0]] = True
    wlo = np.where(has_back[b[:, 0]], 0.0, -ext)
    whi = np.where(has_fwd[b[:, 1]], 1.0, 1.0 + ext)
    start = xu[b[:, 0]]
    p0 = start + wlo[:, None] * v
    p1 = start + whi[:, None] * v
    lone = np.nonzero(~has_back & ~has_fwd)[0]
    return Pieces(
        p0=np.concatenate([p0, xu[lone]]),
        p1=np.concatenate([p1, xu[lone]]),
        bead=np.concatenate([b, np.column_stack([lone, lone])]),
        wlo=np.concatenate([wlo, np.zeros(len(lone))]),
        whi=np.concatenate([whi, np.zeros(len(lone))]),
        body=np.concatenate([labels[b[:, 0]], labels[lone]]),
        rank=np.concatenate([b[:, 0], lone]),
    )


@dataclass
class ContactCensus:
    """How close the bodies came at one instant (distances in units of D).

    Attributes
    ----------
    min_between_D : float
        Smallest centre-line distance between bodies (inf if none within the contact cutoff).
    min_image_D : float
        Smallest centre-line distance of a body to its own periodic images.
    n_below_0p9 : int
        Piece pairs (both kinds) closer than 0.9 D.
    n_below_0p5 : int
        Piece pairs closer than 0.5 D.
    n_below_1p2 : int
        Piece pairs closer than 1.2 D (pressed harder than A e^(-0.4 B)).
    n_contacts : int
        Piece pairs within the contact cutoff.
    max_pair_force_uN : float
        Largest eq. 14 force of one pair, uN.
    contact_dt_limit_s : float
        Stability limit of the explicit update from the forces carried (module docstring), s.
    """

    min_between_D: float
    min_image_D: float
    n_below_0p9: int
    n_below_0p5: int
    n_contacts: int
    max_pair_force_uN: float
    contact_dt_limit_s: float
    n_below_1p2: int = 0

    @property
    def min_D(self) -> float:
        return min(self.min_between_D, self.min_image_D)


def _image_shifts(reach: float, H: np.ndarray) -> tuple[list, list]:
    """Integer lattice shifts needed to see every image within ``reach`` of the cell, and the
    cell's widths (distances between opposite faces)."""
    vol = abs(np.linalg.det(H))
    a, b, c = H.T
    widths = [vol / np.linalg.norm(np.cross(b, c)), vol / np.linalg.norm(np.cross(c, a)),
              vol / np.linalg.norm(np.cross(a, b))]
    n = [int(math.ceil(reach / w)) for w in widths]
    return [s for s in itertools.product(*(range(-k, k + 1) for k in n))], widths


def contact_census(x: np.ndarray, bonds: np.ndarray, box: tuple, *, diameter: float, A: float, B: float,
                   d_cut: float, zeta: float, ext: float, shift: bool = False) -> ContactCensus:
    """Census of the closest approaches (see the module docstring).

    Parameters
    ----------
    x : (n, 3) float
        Bead positions by bead id (wrapped or not), mm.
    bonds : (nb, 2) int
        Bonds between consecutive bead ids.
    box : tuple
        (xprd, yprd, zprd, xy, xz, yz), mm.
    diameter, A, B, d_cut : float
        D (mm), eq. 14's A (uN) and B, the contact cutoff (mm).
    shift : bool
        The force is shifted by F(d_cut) to vanish there (``pair_style fibre/contact ... shift yes``).
    zeta : float
        Drag per bead, uN s/mm.
    ext : float
        End extensions, in bond lengths.
    """
    from scipy.spatial import cKDTree

    pc = body_pieces(np.asarray(x, float), bonds, box, ext)
    H = box_matrix(box)
    Hinv = np.linalg.inv(H)
    mid = 0.5 * (pc.p0 + pc.p1)
    half = 0.5 * np.linalg.norm(pc.p1 - pc.p0, axis=1)
    wrap = np.floor(mid @ Hinv.T)  # the lattice shift that brings each midpoint into the cell
    mid_w = mid - wrap @ H.T
    search = max(d_cut, diameter)
    reach = 2.0 * float(half.max(initial=0.0)) + search
    shifts, widths = _image_shifts(reach, H)
    frac = mid_w @ Hinv.T
    margin = np.array([reach / w for w in widths])
    pts, owner, shift_of, positive = [], [], [], []
    for s in shifts:
        first = s > tuple(-v for v in s)  # one of each pair of opposite shifts
        s = np.array(s, dtype=float)
        f = frac + s
        keep = np.all((f > -margin) & (f < 1.0 + margin), axis=1)
        pts.append(mid_w[keep] + s @ H.T)
        owner.append(np.nonzero(keep)[0])
        shift_of.append(np.repeat(s[None], keep.sum(), axis=0))
        positive.append(np.full(keep.sum(), first))
    pts, owner, shift_of, positive = (np.concatenate(a) for a in (pts, owner, shift_of, positive))
    pairs = cKDTree(mid_w).sparse_distance_matrix(cKDTree(pts), reach, output_type="ndarray")
    i, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    p, s = owner[j], shift_of[j]
    # each unordered pair once; a piece and its own image (i == p) once, for one sign of the shift
    keep = ((i < p) | ((i == p) & positive[j])) & (pairs["v"] <= half[i] + half[p] + search)
    i, p, s = i[keep], p[keep], s[keep]
    # the relative lattice shift of p as seen from i, in the frame of their chain(s)
    rel = s - wrap[p] + wrap[i]
    same = pc.body[i] == pc.body[p]
    own_image = same & np.any(rel != 0.0, axis=1)
    neighbours = same & ~own_image & (np.abs(pc.rank[i] - pc.rank[p]) <= 2)
    i, p, rel, own_image = i[~neighbours], p[~neighbours], rel[~neighbours], own_image[~neighbours]
    off = rel @ H.T
    d, sa, sb = segment_distance(pc.p0[i], pc.p1[i], pc.p0[p] + off, pc.p1[p] + off)
    dD = d / diameter
    inf = math.inf
    seen = d < search  # the prefilter lets some farther pairs through: report a fixed range
    between = dD[~own_image & seen]
    image = dD[own_image & seen]
    close = d < d_cut
    ex = np.exp(-B * (2.0 * d[close] / diameter - 2.0))
    ex_cut = math.exp(-B * (2.0 * d_cut / diameter - 2.0)) if shift else 0.0
    force = A * (ex - ex_cut)
    k = 2.0 * B * A * ex / diameter  # dF/dd, the same with or without the shift
    stiff = np.zeros(len(x))
    for piece, par in ((i[close], sa[close]), (p[close], sb[close])):
        w = pc.wlo[piece] + par * (pc.whi[piece] - pc.wlo[piece])
        np.add.at(stiff, pc.bead[piece, 0], np.abs(1.0 - w) * k)
        np.add.at(stiff, pc.bead[piece, 1], np.abs(w) * k)
    top = float(stiff.max(initial=0.0))
    return ContactCensus(
        min_between_D=float(between.min()) if len(between) else inf,
        min_image_D=float(image.min()) if len(image) else inf,
        n_below_0p9=int(np.sum(dD < 0.9)),
        n_below_0p5=int(np.sum(dD < 0.5)),
        n_contacts=int(close.sum()),
        max_pair_force_uN=float(force.max(initial=0.0)),
        contact_dt_limit_s=zeta / top if top > 0 else inf,
        n_below_1p2=int(np.sum(dD < 1.2)),
    )
