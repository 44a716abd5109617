"""Dense, non-overlapping packings of bead-chain fibres in a periodic orthogonal box.

Fibre model
-----------
A fibre is a chain of ``n_beads`` bead centres ``p_0 .. p_{N-1}`` (mm); consecutive
beads are exactly ``segment_length`` ``l`` apart and the bend angle at each interior
bead (the angle between bond ``k-1`` and bond ``k``; 0 = straight) is at most
``max_joint_angle`` (rad).  Each bead sits at the centre of a rod segment of length
``l``, so the solid body of a fibre is the capsule of radius ``D/2`` around the
polyline ``p_0 - (l/2) t_0, p_0, p_1, ..., p_{N-1}, p_{N-1} + (l/2) t_{N-2}`` (the
``t_k`` are the unit bond vectors).  That polyline is made of ``N + 1`` *pieces*:
piece 0 is the half segment in front of ``p_0``, piece ``k + 1`` is bond ``k`` and
piece ``N`` is the half segment behind ``p_{N-1}``.  A single-bead fibre is one
straight rod piece of length ``l`` centred on its bead.

Two pieces do not overlap when the shortest distance between their centre lines,
under the periodic minimum image, is at least ``D + min_gap``.  The rule applies to
pieces of different fibres and to pieces of one fibre that are two or more pieces
apart along the chain (a bent fibre can touch itself, or its own periodic image).

Method
------
:func:`pack_fibres` grows all fibres together, bond by bond: every fibre starts at a
random point along its own target direction (drawn from the requested orientation
distribution), then in each round every unfinished fibre, in random order, adds one
bond.  The new bond is chosen among candidate directions inside the cone of
half-angle ``max_joint_angle`` around the previous bond.  A fibre goes straight on
while it stays within one joint angle of its target and turns back toward it
otherwise; it bends away only where another piece is in the way.  Candidates are
ranked by a straight look-ahead probe one bond long (a free probe makes a dead end
at the next step unlikely), then by room to spare, then by the smallest turn.  All
candidates of a step are tested together, with matrix algebra, against the pieces
that a cell list finds near the cone.  A fibre that meets a dead end backs up a few
bonds; after repeated dead ends without progress it is removed and started again
elsewhere.  Growing all fibres together means no fibre has to thread its whole
length through an almost full box, which is what makes sequential placement stall.

:func:`min_surface_gap` is an independent check: it builds the pieces again from the
bead positions, prunes pairs with a periodic KD-tree and measures every remaining
pair with :func:`segment_distance`.  It shares no code with the placer's test.
"""

from __future__ import annotations

import math
import operator
import time
from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.spatial import cKDTree

from ..physics.geometry import segment_distance

__all__ = [
    "Packing",
    "PackingError",
    "pack_fibres",
    "min_surface_gap",
    "segment_distance",
]

#: Densest packing of parallel cylinders; no request above it can succeed.
_MAX_CYLINDER_FRACTION = math.pi / (2.0 * math.sqrt(3.0))

#: Spread of the "aligned" target directions about +/-x: the transverse components of
#: the direction are Gaussian with this standard deviation before normalising, which
#: gives a_xx = 0.85 for the targets (0.86-0.87 measured on the bonds of a 13 vol% packing).
_ALIGNED_SPREAD = 0.32

#: Joints are bent to at most ``max_joint_angle * (1 - _ANGLE_MARGIN)`` so that the
#: limit holds after the angles are measured again from rounded positions.
_ANGLE_MARGIN = 1e-9

#: Distances are accepted only above ``D + min_gap + _DIST_MARGIN`` (mm) so that the
#: independent check, which rounds differently, cannot see an overlap.
_DIST_MARGIN = 1e-12

_ORIENTATIONS = ("isotropic", "aligned", "planar")


class PackingError(ValueError):
    """The requested packing could not be built (too dense, or out of time)."""


@dataclass
class Packing:
    """A packing of bead-chain fibres in a periodic orthogonal box.

    Attributes
    ----------
    positions : numpy.ndarray
        ``(n_fibres, n_beads, 3)`` bead centres, mm, float64.  Unwrapped: the beads of
        one fibre are continuous (not folded into the box); the first bead of each
        fibre lies inside the box.
    box : numpy.ndarray
        ``(3,)`` box sides ``Lx, Ly, Lz``, mm.  The box spans ``[0, L)`` on each axis
        and is periodic.
    directions : numpy.ndarray
        ``(n_fibres, 3)`` unit direction of the first bond (for a single-bead fibre the
        direction of its rod).
    min_gap : float
        Smallest surface gap present, mm: the smallest centre-line distance over all
        piece pairs covered by the non-overlap rule, minus the diameter.  Measured by
        :func:`min_surface_gap` (``inf`` if no such pair exists).
    orientation_tensor : numpy.ndarray
        ``(3, 3)`` second-order orientation tensor ``a_ij = <t_i t_j>`` averaged over
        all bonds with equal weight (dimensionless, trace 1).
    max_joint_angle : float
        Largest joint angle present, rad (0 for fibres without interior beads).
    joint_angles : numpy.ndarray
        All interior joint angles, rad, ``(n_fibres * (n_beads - 2),)``.
    n_bent_joints : int
        Number of joints whose angle exceeds 1e-6 rad.
    volume_fraction : float
        Fibre volume fraction, ``n_fibres * n_beads * l * pi * D**2 / 4`` over the box
        volume (dimensionless).
    attempts : int
        Number of candidate directions tested, at start points and at growing ends.
    seconds : float
        Wall-clock time spent in :func:`pack_fibres`, s.
    """

    positions: np.ndarray
    box: np.ndarray
    directions: np.ndarray
    min_gap: float
    orientation_tensor: np.ndarray
    max_joint_angle: float
    joint_angles: np.ndarray
    n_bent_joints: int
    volume_fraction: float
    attempts: int
    seconds: float


# --------------------------------------------------------------------------------------
# Independent overlap check
# --------------------------------------------------------------------------------------


def _wrap(x, box):
    """Fold coordinates into ``[0, L)`` on each axis (robust at the upper edge)."""
    w = x - box * np.floor(x / box)
    return np.where(w >= box, w - box, w)


def _body_pieces(positions, segment_length, directions):
    """End points ``(a, b)``, each ``(n_fibres, n_pieces, 3)``, of all body pieces."""
    n_f, n_b, _ = positions.shape
    half = 0.5 * segment_length
    if n_b == 1:
        if directions is None:
            raise ValueError(
                "directions: required for single-bead fibres (their rod direction "
                "cannot be read from the positions)"
            )
        dirs = np.asarray(directions, dtype=np.float64).reshape(n_f, 3)
        norm = np.linalg.norm(dirs, axis=1, keepdims=True)
        if np.any(norm <= 0.0):
            raise ValueError("directions: must be non-zero vectors")
        dirs = dirs / norm
        p = positions[:, 0, :]
        return (p - half * dirs)[:, None, :], (p + half * dirs)[:, None, :]
    bonds = np.diff(positions, axis=1)
    lengths = np.linalg.norm(bonds, axis=2, keepdims=True)
    if np.any(lengths <= 0.0):
        raise ValueError("positions: consecutive beads coincide")
    t = bonds / lengths
    start = positions[:, :1, :] - half * t[:, :1, :]
    end = positions[:, -1:, :] + half * t[:, -1:, :]
    a = np.concatenate([start, positions], axis=1)
    b = np.concatenate([positions, end], axis=1)
    return a, b


def min_surface_gap(positions, box, segment_length, diameter, *, directions=None):
    """Smallest surface gap between fibre bodies (independent all-pairs check).

    Parameters
    ----------
    positions : array_like
        ``(n_fibres, n_beads, 3)`` bead centres, mm (wrapped or unwrapped).
    box : array_like
        ``(3,)`` periodic box sides ``Lx, Ly, Lz``, mm.
    segment_length : float
        Rod segment length ``l``, mm: the end pieces extend ``l/2`` beyond the end
        beads; a single-bead fibre is a rod of length ``l``.
    diameter : float
        Fibre diameter ``D``, mm.
    directions : array_like, optional
        ``(n_fibres, 3)`` rod directions; required only when ``n_beads == 1``.

    Returns
    -------
    float
        ``min(distance) - D``, mm, where the minimum runs over all pairs of pieces of
        different fibres and all pairs of pieces of one fibre that are at least two
        pieces apart, each at its nearest periodic image.  Negative means overlap;
        ``inf`` if there is no such pair.

    Notes
    -----
    Pairs are pruned with a periodic KD-tree on the piece midpoints with a search
    radius that is doubled until the minimum found is provably the global minimum;
    every surviving pair is measured with :func:`segment_distance`.  If the radius
    would exceed half the box, all pairs are measured over the 27 nearest images.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[0] < 1 or pos.shape[1] < 1:
        raise ValueError("positions: expected an array of shape (n_fibres, n_beads, 3)")
    box = _check_box(box, "box")
    length = _check_positive(segment_length, "segment_length")
    diam = _check_positive(diameter, "diameter")

    a, b = _body_pieces(pos, length, directions)
    n_f, n_p, _ = a.shape
    a = a.reshape(-1, 3)
    b = b.reshape(-1, 3)
    fibre = np.repeat(np.arange(n_f), n_p)
    index = np.tile(np.arange(n_p), n_f)
    n_total = a.shape[0]
    if n_total < 2:
        return math.inf

    mid = 0.5 * (a + b)
    reach = np.linalg.norm(b - a, axis=1).max()  # >= h_i + h_j for any pair
    tree = cKDTree(_wrap(mid, box), boxsize=box)
    extra = 0.5 * diam
    while True:
        radius = reach + diam + extra
        if radius >= 0.5 * box.min():
            break
        pairs = tree.query_pairs(radius, output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            keep = (fibre[i] != fibre[j]) | (np.abs(index[i] - index[j]) >= 2)
            i, j = i[keep], j[keep]
            if len(i):
                delta = mid[j] - mid[i]
                shift = -box * np.round(delta / box)
                d, _, _ = segment_distance(a[i], b[i], a[j] + shift, b[j] + shift)
                best = float(d.min())
                if best < diam + extra:
                    return best - diam
        extra *= 2.0

    # Sparse system: every pair at the 27 images around the nearest midpoint image.
    images = np.array(list(product((-1.0, 0.0, 1.0), repeat=3))) * box
    best = math.inf
    for i in range(n_total - 1):
        j = np.arange(i + 1, n_total)
        j = j[(fibre[j] != fibre[i]) | (np.abs(index[j] - index[i]) >= 2)]
        if not len(j):
            continue
        delta = mid[j] - mid[i]
        shift = -box * np.round(delta / box)
        sh = shift[:, None, :] + images[None, :, :]
        d, _, _ = segment_distance(a[i], b[i], a[j][:, None, :] + sh, b[j][:, None, :] + sh)
        best = min(best, float(d.min()))
    return best - diam if math.isfinite(best) else math.inf


# --------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------


def _check_positive(value, name):
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive number, got {value!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name}: must be positive and finite, got {value!r}")
    return x


def _check_count(value, name):
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}") from None
    if n < 1:
        raise ValueError(f"{name}: must be at least 1, got {n}")
    return n


def _check_box(box, name):
    try:
        arr = np.asarray(box, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected three side lengths (mm), got {box!r}") from None
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected three side lengths (Lx, Ly, Lz), got {box!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{name}: side lengths must be positive and finite, got {box!r}")
    return arr


# --------------------------------------------------------------------------------------
# Placer
# --------------------------------------------------------------------------------------


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp_basis(axis):
    """Two unit vectors completing ``axis`` (unit, shape (3,)) to an orthonormal basis."""
    x, y, z = float(axis[0]), float(axis[1]), float(axis[2])
    if abs(x) <= abs(y) and abs(x) <= abs(z):  # axis x (1, 0, 0)
        e1 = (0.0, z, -y)
    elif abs(y) <= abs(z):  # axis x (0, 1, 0)
        e1 = (-z, 0.0, x)
    else:  # axis x (0, 0, 1)
        e1 = (y, -x, 0.0)
    n = math.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
    e1 = (e1[0] / n, e1[1] / n, e1[2] / n)
    e2 = (y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0])
    return np.array(e1), np.array(e2)


def _candidate_clearance_sq(ca, T, half, nb_c, nb_h):
    """Squared centre-line distance from each candidate piece to its nearest neighbour.

    This is the placer's own overlap test (the public :func:`segment_distance`
    serves the independent check).

    Parameters
    ----------
    ca : numpy.ndarray
        ``(R, 3)`` candidate piece centres, mm.
    T : numpy.ndarray
        ``(R, 3)`` unit candidate directions; piece ``i`` is ``ca[i] + sigma T[i]``
        for ``|sigma| <= half[i]``.
    half : numpy.ndarray
        ``(R, 1)`` candidate half-lengths, mm (> 0).
    nb_c, nb_h : numpy.ndarray
        ``(M, 3)`` neighbour piece centres and half-vectors (non-zero), mm; the
        piece is ``nb_c + t nb_h`` for ``t`` in ``[-1, 1]``.

    Returns
    -------
    numpy.ndarray
        ``(R,)`` smallest squared distance, mm^2.

    Notes
    -----
    The closest points follow Ericson's clamping order (``sigma`` from the
    unconstrained minimum, then ``t`` from ``sigma``, then ``sigma`` again where
    ``t`` was clamped).  For parallel pieces the unconstrained ``sigma`` is pushed to
    an end of the piece, which the clamping then corrects.  All dot products come
    from four small matrix products; no ``(R, M, 3)`` array is formed.
    """
    TV = T @ nb_h.T
    TB = T @ nb_c.T
    CV = ca @ nb_h.T
    CB = ca @ nb_c.T
    vv = np.einsum("ij,ij->i", nb_h, nb_h)
    # r = c - b:  r.T = c.T - b.T,  r.V = c.V - b.V,  |r|^2 = |c|^2 + |b|^2 - 2 c.b
    rT = np.einsum("ij,ij->i", ca, T)[:, None] - TB
    rv = CV - np.einsum("ij,ij->i", nb_c, nb_h)
    rr = np.einsum("ij,ij->i", ca, ca)[:, None] + np.einsum("ij,ij->i", nb_c, nb_c)
    rr -= 2.0 * CB
    den = TV * TV
    np.subtract(vv, den, out=den)
    np.maximum(den, 1e-12 * vv, out=den)
    sg = TV * rv
    sg -= rT * vv
    sg /= den
    lo = -half
    np.clip(sg, lo, half, out=sg)
    t = sg * TV
    t += rv
    t *= 1.0 / vv
    t_c = np.clip(t, -1.0, 1.0)
    moved = t_c != t
    if moved.any():
        alt = t_c * TV
        alt -= rT
        np.clip(alt, lo, half, out=alt)
        sg = np.where(moved, alt, sg)
    # |r + sigma T - t V|^2
    d2 = 2.0 * rT
    d2 += sg
    d2 -= 2.0 * t_c * TV
    d2 *= sg
    e = t_c * vv
    e -= 2.0 * rv
    e *= t_c
    d2 += e
    d2 += rr
    return d2.min(axis=1)


class _CellList:
    """Periodic cell list of piece ids with O(1) insertion and removal."""

    def __init__(self, box, cell_min, n_ids):
        n_ids = max(int(n_ids), 1)
        while True:
            n = np.maximum(1, np.floor(box / cell_min).astype(np.int64))
            if np.prod(n) <= max(4096, 2 * n_ids):
                break
            cell_min *= 1.25
        self.shape = n
        self.width = box / n
        n_cells = int(np.prod(n))
        self.empty = n_cells  # index of a cell that is always empty
        self.cap = 16
        self.items = np.full((n_cells + 1, self.cap), -1, dtype=np.int64)
        self.count = np.zeros(n_cells + 1, dtype=np.int64)
        self.cell_of = np.full(n_ids, -1, dtype=np.int64)
        self.slot_of = np.full(n_ids, -1, dtype=np.int64)
        idx = np.indices(tuple(n)).reshape(3, -1).T
        offs = np.array(list(product((-1, 0, 1), repeat=3)))
        nb = (idx[:, None, :] + offs[None, :, :]) % n
        table = np.ravel_multi_index(tuple(nb.transpose(2, 0, 1)), tuple(n))
        if np.any(n < 3):
            table = np.sort(table, axis=1)
            dup = np.zeros_like(table, dtype=bool)
            dup[:, 1:] = table[:, 1:] == table[:, :-1]
            table[dup] = self.empty
        self.table = table

    def cell(self, x):
        ijk = np.minimum((x / self.width).astype(np.int64), self.shape - 1)
        return int((ijk[0] * self.shape[1] + ijk[1]) * self.shape[2] + ijk[2])

    def insert(self, pid, x):
        c = self.cell(x)
        k = int(self.count[c])
        if k == self.cap:
            grown = np.full((self.items.shape[0], 2 * self.cap), -1, dtype=np.int64)
            grown[:, : self.cap] = self.items
            self.items = grown
            self.cap *= 2
        self.items[c, k] = pid
        self.count[c] = k + 1
        self.cell_of[pid] = c
        self.slot_of[pid] = k

    def remove(self, pid):
        c = int(self.cell_of[pid])
        k = int(self.slot_of[pid])
        last = int(self.count[c]) - 1
        moved = int(self.items[c, last])
        self.items[c, k] = moved
        self.slot_of[moved] = k
        self.items[c, last] = -1
        self.count[c] = last
        self.cell_of[pid] = -1
        self.slot_of[pid] = -1

    def near(self, x):
        rows = self.table[self.cell(x)]
        m = int(self.count[rows].max())
        if m == 0:
            return np.empty(0, dtype=np.int64)
        ids = self.items[rows, :m].ravel()
        return ids[ids >= 0]


class _Placer:
    """Bond-by-bond growth of all fibres together (see module docstring)."""

    #: candidate directions tested together when the preferred one is blocked
    n_candidates = 48
    #: directions tried at each random start centre, and centres tried per round
    n_start_dirs = 24
    start_tries = 20
    #: dead ends (without new progress) before a fibre is removed and started again
    max_dead_ends = 15
    #: restarts before a fibre draws a new target direction
    restarts_per_target = 2
    #: room to spare (in diameters) that makes a candidate "comfortable"
    comfort = 0.25
    #: most bonds removed after a dead end
    max_back = 5
    #: a fibre goes straight on while within this many joint angles of its target
    drift = 1.0
    #: length of the straight look-ahead probe beyond a new bond, in bond lengths
    probe = 1.0

    def __init__(self, n_fibres, n_beads, length, diam, box, alpha, orientation, gap,
                 rng, max_seconds, t_start):
        self.n_f = n_fibres
        self.N = n_beads
        self.l = length
        self.D = diam
        self.box = box
        self.alpha = alpha * (1.0 - _ANGLE_MARGIN)
        self.cos_alpha = math.cos(self.alpha)
        self.drift_tol = self.drift * self.alpha
        self.orientation = orientation
        self.rng = rng
        self.deadline = t_start + max_seconds
        self.max_seconds = max_seconds
        self.clear = diam + gap + _DIST_MARGIN
        self.clear_sq = self.clear * self.clear
        self.comfort_sq = (self.clear + self.comfort * diam) ** 2
        self.P = 1 if n_beads == 1 else n_beads + 1
        n_ids = n_fibres * self.P
        self.centre = np.zeros((n_ids, 3))
        self.half = np.zeros((n_ids, 3))
        self.h_max = 0.5 * length
        self.attempts = 0
        self.positions = np.zeros((n_fibres, n_beads, 3))
        self.bonds = np.zeros((n_fibres, max(n_beads - 1, 1), 3))
        self.directions = np.zeros((n_fibres, 3))
        hl = 0.5 * length
        # First placement: piece spans along t relative to p_0, centred on the start point.
        if n_beads == 1:
            spans = [(-hl, hl)]
        elif n_beads == 2:
            spans = [(-hl, 0.0), (0.0, length), (length, length + hl)]
        else:
            spans = [(-hl, 0.0), (0.0, length)]
        self.start_mid = 0.5 * (spans[0][0] + spans[-1][1])
        self.start_spans = spans
        self.start_rel = [(a - self.start_mid, b - self.start_mid) for a, b in spans]
        self.start_reach = 0.5 * (spans[-1][1] - spans[0][0])
        # Later bonds: the bond piece, and for the last bond also the end half piece.
        self.mid_spans = [(0.0, length)]
        if self.probe > 0.0:
            self.mid_spans.append((length, length + self.probe * length))
        self.end_spans = [(0.0, length), (length, length + hl)]
        # Candidates of a step lie in the cone around the previous bond; bound them by a
        # sphere around the point half-way along the cone axis when that is smaller.
        self.axis_centred = self.cos_alpha > 0.25
        f = math.sqrt(1.25 - self.cos_alpha) if self.axis_centred else 1.0
        self.mid_reach = f * self.mid_spans[-1][1]
        self.end_reach = f * 1.5 * length
        reach = max(self.start_reach, self.mid_reach, self.end_reach)
        self.cells = _CellList(box, reach + self.h_max + self.clear + 1e-9, n_ids)

    # -- orientation ---------------------------------------------------------------

    def _target(self):
        rng = self.rng
        if self.orientation == "isotropic":
            v = rng.standard_normal(3)
            while np.linalg.norm(v) < 1e-6:
                v = rng.standard_normal(3)
        elif self.orientation == "aligned":
            g = rng.standard_normal(2) * _ALIGNED_SPREAD
            v = np.array([1.0 if rng.random() < 0.5 else -1.0, g[0], g[1]])
        else:  # planar, in the x-z plane
            phi = rng.uniform(0.0, 2.0 * math.pi)
            v = np.array([math.cos(phi), 0.0, math.sin(phi)])
        return v / np.linalg.norm(v)

    def _cone(self, axis, k):
        """``k`` directions uniform on the joint cone around ``axis`` (unit)."""
        u = self.rng.random((2, k))
        cos_t = 1.0 - u[0] * (1.0 - self.cos_alpha)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
        phi = u[1] * (2.0 * math.pi)
        e1, e2 = _perp_basis(axis)
        d = (np.outer(cos_t, axis)
             + np.outer(sin_t * np.cos(phi), e1)
             + np.outer(sin_t * np.sin(phi), e2))
        d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        return d

    def _preferred(self, t_prev, target):
        """Straight on while within ``drift * alpha`` of the target, else turn toward it."""
        if self.drift_tol > 0.0:
            c = float(t_prev @ target)
            w = target - c * t_prev
            if math.atan2(math.sqrt(float(w @ w)), c) <= self.drift_tol:
                return t_prev.copy()
        return self._toward(t_prev, target)

    def _toward(self, t_prev, target):
        """Direction closest to ``target`` within the joint cone around ``t_prev``."""
        c = float(t_prev @ target)
        w = target - c * t_prev
        sw = math.sqrt(float(w @ w))
        if math.atan2(sw, c) <= self.alpha:
            return target.copy()
        if sw < 1e-12:
            w, _ = _perp_basis(t_prev)
        else:
            w = w / sw
        d = self.cos_alpha * t_prev + math.sin(self.alpha) * w
        return d / math.sqrt(float(d @ d))

    # -- geometry queries ----------------------------------------------------------

    def _neighbours(self, centre, reach, fibre, j_excl):
        """Pieces near the sphere (``centre`` (wrapped), ``reach``), own near ones excluded.

        Returns their centres relative to ``centre`` (nearest image) and half-vectors.
        """
        ids = self.cells.near(centre)
        if len(ids):
            if j_excl is not None:
                own = ids // self.P == fibre
                if own.any():
                    ids = ids[~own | (ids % self.P < j_excl)]
            rel = self.centre[ids] - centre
            rel -= self.box * np.round(rel / self.box)
            lim = reach + self.h_max + self.clear
            keep = np.einsum("ij,ij->i", rel, rel) < lim * lim
            return rel[keep], self.half[ids[keep]]
        return np.empty((0, 3)), np.empty((0, 3))

    def _clearance_sq(self, dirs, spans, base, axis, nb_c, nb_h):
        """Smallest squared distance of each candidate piece to the neighbour pieces.

        Candidate ``i`` is made of the pieces ``base + [a, b] * dirs[i]`` for each
        ``(a, b)`` in ``spans``; ``base`` is its origin relative to the query centre
        and every candidate direction lies within the joint cone around ``axis``.
        Returns ``(K, len(spans))``, mm^2.

        Few candidates are tested in one call against all neighbours (call overhead
        dominates); many are tested span by span, each against the neighbours near
        the sphere that bounds that span over the whole cone.
        """
        k = dirs.shape[0]
        self.attempts += k
        n = len(spans)
        if nb_c.shape[0] == 0:
            return np.full((k, n), np.inf)
        if k <= 4:
            mids = np.repeat([0.5 * (a + b) for a, b in spans], k)[:, None]
            halves = np.repeat([0.5 * (b - a) for a, b in spans], k)[:, None]
            T = np.tile(dirs, (n, 1)) if n > 1 else dirs
            d2 = _candidate_clearance_sq(base + mids * T, T, halves, nb_c, nb_h)
            return d2.reshape(n, k).T
        out = np.full((k, n), np.inf)
        ca = self.cos_alpha
        slack = self.h_max + self.clear
        for j, (a, b) in enumerate(spans):
            m = 0.5 * (a + b)
            # farthest point of the piece from m*axis over the cone: an end point
            radius = math.sqrt(max(e * e + m * m - 2.0 * e * m * (ca if e * m > 0.0 else 1.0)
                                   for e in (a, b)))
            o = base + m * axis
            rel = nb_c - o
            lim = radius + slack
            sel = np.einsum("ij,ij->i", rel, rel) < lim * lim
            if sel.any():
                half = np.full((k, 1), 0.5 * (b - a))
                out[:, j] = _candidate_clearance_sq((base - o) + m * dirs, dirs, half,
                                                    rel[sel], nb_h[sel])
        return out

    def _choose(self, dirs, cl, n_real, pref):
        """Index of the chosen candidate, or -1 if all are blocked.

        ``cl`` holds the squared clearances of the real pieces (first ``n_real``
        columns) and of the look-ahead probe (the rest).  Preference goes to free
        probes, then to room to spare, then to the smallest turn away from ``pref``.
        """
        real = cl[:, :n_real].min(axis=1)
        ok = real >= self.clear_sq
        if not ok.any():
            return -1
        comfy = ok & (real >= self.comfort_sq)
        if cl.shape[1] > n_real:
            safe = ok & (cl[:, n_real:].min(axis=1) >= self.clear_sq)
            masks = (safe & comfy, safe, comfy)
        else:
            masks = (comfy,)
        score = dirs @ pref
        for mask in masks:
            if mask.any():
                return int(np.argmax(np.where(mask, score, -np.inf)))
        return int(np.argmax(real))

    # -- bookkeeping -----------------------------------------------------------------

    def _add(self, fibre, j, centre, half):
        pid = fibre * self.P + j
        cw = _wrap(centre, self.box)
        self.centre[pid] = cw
        self.half[pid] = half
        self.cells.insert(pid, cw)

    def _drop(self, fibre, j):
        self.cells.remove(fibre * self.P + j)

    # -- growth ----------------------------------------------------------------------

    def _start(self, fibre, target):
        """Place the first piece(s) of a fibre; True on success."""
        for _ in range(self.start_tries):
            c = _wrap(self.rng.random(3) * self.box, self.box)
            nb_c, nb_h = self._neighbours(c, self.start_reach, fibre, None)
            dirs = np.vstack([target, self._cone(target, self.n_start_dirs - 1)])
            cl = self._clearance_sq(dirs, self.start_rel, np.zeros(3), target, nb_c, nb_h)
            i = self._choose(dirs, cl, len(self.start_rel), target)
            if i < 0:
                continue
            t0 = dirs[i].copy()
            p0 = c - self.start_mid * t0
            for j, (a, b) in enumerate(self.start_spans):
                self._add(fibre, j, p0 + 0.5 * (a + b) * t0, 0.5 * (b - a) * t0)
            self.positions[fibre, 0] = p0
            if self.N >= 2:
                self.positions[fibre, 1] = p0 + self.l * t0
                self.bonds[fibre, 0] = t0
            self.directions[fibre] = t0
            return True
        return False

    def _step(self, fibre, k, target):
        """Try to place bond ``k`` of ``fibre`` (from bead ``k``); True on success."""
        l = self.l
        last = k == self.N - 2
        spans = self.end_spans if last else self.mid_spans
        n_real = 2 if last else 1
        reach = self.end_reach if last else self.mid_reach
        origin = self.positions[fibre, k]
        t_prev = self.bonds[fibre, k - 1]
        if self.axis_centred:
            base = (-0.5 * (spans[-1][1])) * t_prev  # origin relative to the query centre
        else:
            base = np.zeros(3)
        centre = _wrap(origin - base, self.box)
        nb_c, nb_h = self._neighbours(centre, reach, fibre, k)
        pref = self._preferred(t_prev, target)
        cl = self._clearance_sq(pref[None, :], spans, base, t_prev, nb_c, nb_h)
        if cl.min() >= self.clear_sq:
            t = pref
        else:
            dirs = np.vstack([pref, self._cone(t_prev, self.n_candidates - 1)])
            cl = self._clearance_sq(dirs, spans, base, t_prev, nb_c, nb_h)
            i = self._choose(dirs, cl, n_real, pref)
            if i < 0:
                return False
            t = dirs[i]
        hl = 0.5 * l
        self.bonds[fibre, k] = t
        self.positions[fibre, k + 1] = origin + l * t
        self._add(fibre, k + 1, origin + hl * t, hl * t)
        if last:
            self._add(fibre, k + 2, origin + (l + 0.5 * hl) * t, (0.5 * hl) * t)
        return True

    def run(self):
        n_f, N, rng = self.n_f, self.N, self.rng
        done_k = max(N - 1, 1)  # next-bond index of a finished fibre
        k = np.zeros(n_f, dtype=np.int64)  # next bond to place; 0 = not started
        best = np.zeros(n_f, dtype=np.int64)
        dead = np.zeros(n_f, dtype=np.int64)
        restarts = np.zeros(n_f, dtype=np.int64)
        targets = np.array([self._target() for _ in range(n_f)])
        active = np.arange(n_f)
        while active.size:
            if time.perf_counter() > self.deadline:
                n_done = int(np.count_nonzero(k >= done_k))
                raise PackingError(
                    f"pack_fibres: completed only {n_done} of {n_f} fibres within "
                    f"max_seconds={self.max_seconds:g} s; try a larger max_joint_angle, "
                    f"a larger box (lower volume fraction) or a larger max_seconds"
                )
            for f in rng.permutation(active):
                kf = int(k[f])
                if kf == 0:
                    if self._start(f, targets[f]):
                        k[f] = done_k if N <= 2 else 1
                    continue
                if self._step(f, kf, targets[f]):
                    k[f] = kf + 1
                    if kf + 1 > best[f]:
                        best[f] = kf + 1
                        dead[f] = 0
                    continue
                dead[f] += 1
                if dead[f] > self.max_dead_ends:
                    for j in range(kf + 1):
                        self._drop(f, j)
                    k[f] = best[f] = dead[f] = 0
                    restarts[f] += 1
                    if restarts[f] % self.restarts_per_target == 0:
                        targets[f] = self._target()
                    continue
                back = min(kf - 1, int(rng.integers(1, self.max_back + 1)))
                for j in range(kf - back + 1, kf + 1):
                    self._drop(f, j)
                k[f] = kf - back
            active = np.flatnonzero(k < done_k)
        # Move each fibre by a lattice vector so that its first bead lies in the box.
        pos = self.positions
        cells = np.floor(pos[:, :1, :] / self.box)
        cells += (pos[:, :1, :] - cells * self.box) >= self.box  # rounding at the top
        pos -= cells * self.box
        return pos, self.directions


# --------------------------------------------------------------------------------------
# Public entry point
# --------------------------------------------------------------------------------------


def _statistics(positions, directions):
    n_f, n_b, _ = positions.shape
    if n_b == 1:
        t = directions.reshape(-1, 3)
        angles = np.zeros(0)
    else:
        bonds = np.diff(positions, axis=1)
        t = bonds / np.linalg.norm(bonds, axis=2, keepdims=True)
        if n_b >= 3:
            cross = np.linalg.norm(np.cross(t[:, :-1], t[:, 1:]), axis=2)
            dot = np.einsum("fki,fki->fk", t[:, :-1], t[:, 1:])
            angles = np.arctan2(cross, dot).ravel()
        else:
            angles = np.zeros(0)
        t = t.reshape(-1, 3)
    a = t.T @ t / t.shape[0]
    return a, angles


def pack_fibres(n_fibres, n_beads, segment_length, diameter, box, *, max_joint_angle=0.5,
                orientation="isotropic", min_gap=0.0, rng=None, max_seconds=600.0):
    """Pack bead-chain fibres densely and without overlap into a periodic box.

    Parameters
    ----------
    n_fibres : int
        Number of fibres.
    n_beads : int
        Beads per fibre, ``N``; a fibre is ``N * segment_length`` long (mm).
    segment_length : float
        Bond length ``l`` between consecutive bead centres, mm.  For ``N >= 2`` it must
        be at least ``diameter + min_gap`` (pieces two apart on a straight fibre are
        ``l`` apart).
    diameter : float
        Fibre diameter ``D``, mm.
    box : array_like
        ``(3,)`` box sides ``Lx, Ly, Lz``, mm; the box spans ``[0, L)`` and is periodic.
        Each side must exceed ``2 * (segment_length + diameter + min_gap)`` (which also
        makes it longer than ``2 * diameter``), so that the nearest image of a piece is
        unique.  A fibre may be longer than the box.
    max_joint_angle : float, optional
        Largest bend angle allowed at an interior bead (between consecutive bonds),
        rad, in ``(0, pi/2]``.
    orientation : {"isotropic", "aligned", "planar"}, optional
        Distribution of each fibre's target direction: uniform on the sphere; near
        +/-x (``a_xx`` about 0.85); or uniform in the x-z plane (normal to the shear
        gradient y).  Fibres start along their target and bend away from it only
        where blocked.
    min_gap : float, optional
        Smallest surface gap required between bodies, mm (>= 0).
    rng : numpy.random.Generator or int or None, optional
        Random generator or seed; a given seed reproduces the packing exactly.
    max_seconds : float, optional
        Wall-clock budget, s.

    Returns
    -------
    Packing
        Positions and the measured properties of the packing.

    Raises
    ------
    ValueError
        For invalid arguments (the message names the argument).
    PackingError
        If not all fibres could be placed within ``max_seconds`` (or the volume
        fraction exceeds the densest packing of parallel cylinders).
    """
    t_start = time.perf_counter()
    n_f = _check_count(n_fibres, "n_fibres")
    n_b = _check_count(n_beads, "n_beads")
    length = _check_positive(segment_length, "segment_length")
    diam = _check_positive(diameter, "diameter")
    box = _check_box(box, "box")
    try:
        alpha = float(max_joint_angle)
    except (TypeError, ValueError):
        raise ValueError(
            f"max_joint_angle: expected an angle in rad, got {max_joint_angle!r}"
        ) from None
    if not (0.0 < alpha <= 0.5 * math.pi):
        raise ValueError(
            f"max_joint_angle: must lie in (0, pi/2] rad, got {max_joint_angle!r}"
        )
    if orientation not in _ORIENTATIONS:
        raise ValueError(f"orientation: must be one of {_ORIENTATIONS}, got {orientation!r}")
    try:
        gap = float(min_gap)
    except (TypeError, ValueError):
        raise ValueError(f"min_gap: expected a length in mm, got {min_gap!r}") from None
    if not math.isfinite(gap) or gap < 0.0:
        raise ValueError(f"min_gap: must be finite and >= 0 mm, got {min_gap!r}")
    budget = _check_positive(max_seconds, "max_seconds")
    if np.any(box < 2.0 * diam):
        raise ValueError(
            f"box: every side must be at least 2*diameter = {2 * diam:g} mm, got {box.tolist()}"
        )
    min_side = 2.0 * (length + diam + gap)
    if np.any(box <= min_side):
        raise ValueError(
            f"box: every side must exceed 2*(segment_length + diameter + min_gap) = "
            f"{min_side:g} mm, got {box.tolist()}"
        )
    if n_b >= 2 and length < diam + gap:
        raise ValueError(
            f"segment_length: must be at least diameter + min_gap = {diam + gap:g} mm for "
            f"chains of two or more beads, got {length:g}"
        )
    if isinstance(rng, np.random.Generator):
        gen = rng
    else:
        try:
            gen = np.random.default_rng(rng)
        except (TypeError, ValueError):
            raise ValueError(
                f"rng: expected a numpy Generator, an int seed or None, got {rng!r}"
            ) from None

    volume = n_f * n_b * length * math.pi * diam * diam / 4.0
    fraction = volume / float(np.prod(box))
    if fraction > _MAX_CYLINDER_FRACTION:
        raise PackingError(
            f"pack_fibres: volume fraction {fraction:.3g} exceeds the densest packing of "
            f"parallel cylinders ({_MAX_CYLINDER_FRACTION:.3f}); placed 0 of {n_f} fibres; "
            f"use a larger box or fewer fibres"
        )

    placer = _Placer(n_f, n_b, length, diam, box, alpha, orientation, gap, gen, budget, t_start)
    positions, directions = placer.run()
    gap_found = min_surface_gap(positions, box, length, diam, directions=directions)
    if gap_found < gap - 1e-9:  # the independent check disagrees with the placer
        raise RuntimeError(
            f"pack_fibres: internal error, the packing has a surface gap of {gap_found:.3g} mm "
            f"below min_gap = {gap:g} mm"
        )
    a_ij, angles = _statistics(positions, directions)
    return Packing(
        positions=positions,
        box=box.copy(),
        directions=directions,
        min_gap=float(gap_found),
        orientation_tensor=a_ij,
        max_joint_angle=float(angles.max()) if angles.size else 0.0,
        joint_angles=angles,
        n_bent_joints=int(np.count_nonzero(angles > 1e-6)),
        volume_fraction=fraction,
        attempts=int(placer.attempts),
        seconds=time.perf_counter() - t_start,
    )
