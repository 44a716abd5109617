"""Fibre breakage at the joints (paper sec. 3 and 6).

Representation. The bonds (length l, between neighbouring segment centres) play the paper's
rods and the beads their connections: the paper's joint is a bead with two bonds, its bend
alpha the angle between those bonds (the angle the bending potential acts on, M = alpha EI/l)
and its radius of curvature R = l/alpha (eq. 11 with 1/rho = M/EI). A joint breaks when R drops
below its strength R_c.

The cut. A bead is a whole segment, so the break goes at one of its two bonds: the one toward
the more bent of its two neighbours (where the curvature peak between the three beads lies, so
the cut is the nearer of the two possible cuts to the peak); with equally bent neighbours (an
isolated kink, a uniform arc) the bond to the lower bead id. Either way the fragments are whole
segments and length is conserved; each new end is within l/2 of the bead's centre.

Strengths. ``critical``: R_c is the same for every joint. ``probabilistic`` (eq. 16-17): the
fraction of joints broken once R has come down to R is
P = (exp(m x) - 1)/(exp(m) - 1), x = (R_max - R)/(R_max - R_min). Each joint draws its
strength once, x_c = ln(1 + u (e^m - 1))/m with u ~ U(0, 1), R_c = R_max - x_c (R_max - R_min),
so P is reproduced exactly whatever the time step or the check interval.

``per_check`` sampling (``breakage.sampling``, the paper's likely reading): at every check a
joint with R in [R_min, R_max] breaks with probability P(R) of eq. 17 (always below R_min). A
joint held at R then survives n checks with probability (1 - P)^n, so its break radii depend on
how often it is checked (:func:`per_check_break_cdf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def sample_strengths(n: int, r_min: float, r_max: float, m: float, rng: np.random.Generator) -> np.ndarray:
    """Per-joint critical radii (mm) whose distribution is eq. 17."""
    u = rng.uniform(0.0, 1.0, n)
    if abs(m) < 1e-12:
        x = u  # the m -> 0 limit of eq. 17 is uniform in x
    else:
        x = np.log1p(u * math.expm1(m)) / m
    return r_max - x * (r_max - r_min)


def broken_fraction(radius, r_min: float, r_max: float, m: float):
    """Eq. 17: fraction of joints broken once the radius has come down to ``radius``."""
    x = np.clip((r_max - np.asarray(radius, dtype=float)) / (r_max - r_min), 0.0, 1.0)
    if abs(m) < 1e-12:
        return x
    return np.expm1(m * x) / math.expm1(m)


def bead_angles(x: np.ndarray, bonds: np.ndarray, box: tuple, vec: np.ndarray | None = None) -> np.ndarray:
    """Bend angle (rad) at every bead between its backward and forward bond (0 at ends).

    ``bonds`` are (k, k+1) pairs of 0-based bead ids; ``x`` positions by bead id; ``vec``, if
    given, the bonds' minimum-image vectors x_b - x_a (computed here otherwise).
    """
    from .hydro import minimum_image

    n = len(x)
    fwd = np.full(n, -1)
    fwd[bonds[:, 0]] = np.arange(len(bonds))
    if vec is None:
        vec = minimum_image(x[bonds[:, 1]] - x[bonds[:, 0]], box) if len(bonds) else np.zeros((0, 3))
    alpha = np.zeros(n)
    k = np.nonzero((fwd[:-1] >= 0) & (fwd[1:] >= 0))[0] + 1  # beads with both bonds
    if len(k):
        a, b = vec[fwd[k - 1]], vec[fwd[k]]
        # |a x b| by components (np.cross is ~1.5x slower here; this runs at every check)
        cx = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
        cy = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
        cz = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        alpha[k] = np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), np.einsum("ij,ij->i", a, b))
    return alpha


def joint_beads(n_beads: int, bonds: np.ndarray) -> np.ndarray:
    """Ids of the beads with two bonds (the joints), ascending."""
    count = np.bincount(np.asarray(bonds).ravel(), minlength=n_beads) if len(bonds) else np.zeros(n_beads, int)
    return np.nonzero(count == 2)[0]


def per_check_break_cdf(radii, r_min: float, r_max: float, m: float) -> np.ndarray:
    """``per_check``: probability that a joint has broken by the time it has been checked at the
    radii ``radii`` in turn (one check each): 1 - prod (1 - P(R_i))."""
    p = broken_fraction(np.asarray(radii, dtype=float), r_min, r_max, m)
    return 1.0 - np.cumprod(1.0 - p)


@dataclass
class Breakage:
    """A breakage criterion.

    Parameters
    ----------
    model : str
        ``"none"``, ``"critical"`` or ``"probabilistic"``.
    sampling : str
        ``probabilistic`` only: ``"per_joint"`` (strengths drawn once) or ``"per_check"``
        (eq. 17 drawn at every check).
    segment_length : float
        l, mm.
    critical_radius : float
        R_c for ``critical``, mm.
    min_radius, max_radius, m : float
        Eq. 16-17 for ``probabilistic`` (mm, mm, dimensionless).
    """

    model: str
    segment_length: float
    critical_radius: float = 0.2
    min_radius: float = 0.119
    max_radius: float = 0.371
    m: float = 15.0
    sampling: str = "per_joint"

    @property
    def per_check(self) -> bool:
        return self.model == "probabilistic" and self.sampling == "per_check"

    @property
    def active(self) -> bool:
        return self.model != "none"

    @property
    def largest_radius(self) -> float:
        """The largest strength any joint can have, mm."""
        return self.critical_radius if self.model == "critical" else self.max_radius

    @property
    def smallest_radius(self) -> float:
        """The smallest radius a joint can have when it breaks (R_c, or r_min), mm."""
        return self.critical_radius if self.model == "critical" else self.min_radius

    def strengths(self, n_beads: int, rng: np.random.Generator) -> np.ndarray:
        """Per-bead strength R_c (mm); ``per_check`` draws at every check instead (zeros)."""
        if self.model == "critical":
            return np.full(n_beads, self.critical_radius)
        if self.model == "probabilistic" and not self.per_check:
            return sample_strengths(n_beads, self.min_radius, self.max_radius, self.m, rng)
        return np.zeros(n_beads)

    def select(self, alpha: np.ndarray, strength: np.ndarray, bonds: np.ndarray,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The joints that break in this check and the bonds cut for them.

        Parameters
        ----------
        alpha : (n_beads,) float
            Bead angles, rad (0 where a bead lacks a bond).
        strength : (n_beads,) float
            Per-joint R_c, mm (ignored by ``per_check``).
        bonds : (nb, 2) int
            The current bonds (k, k+1).
        rng : numpy Generator
            ``per_check`` draws.

        Returns
        -------
        (joint beads, rows of ``bonds`` to cut), both ascending by joint.

        A joint breaks when R = l/alpha < R_c (``per_check``: with probability eq. 17). Joints
        are taken most critical first; a break relieves the moments of the joints next to the
        cut bond's beads, so those are left to the next check (no two cuts in three beads).
        """
        n = len(alpha)
        l = self.segment_length
        if self.per_check:
            with np.errstate(divide="ignore"):
                radius = l / alpha  # inf at straight joints and ends, where eq. 17 gives 0
            p = broken_fraction(radius, self.min_radius, self.max_radius, self.m)
            hit = rng.uniform(0.0, 1.0, n) < p
            excess = alpha * self.max_radius / l
        else:
            # R < R_c  <=>  alpha > l/R_c (no division by a zero angle)
            excess = alpha * strength / l
            hit = excess > 1.0
        cand = np.nonzero(hit & (alpha > 0))[0]
        fwd = np.full(n + 1, -1)
        back = np.full(n + 1, -1)
        if len(bonds):
            fwd[bonds[:, 0]] = np.arange(len(bonds))
            back[bonds[:, 1]] = np.arange(len(bonds))
        padded = np.concatenate([[0.0], alpha, [0.0]])  # padded[k + 1] = alpha[k]
        blocked = np.zeros(n + 3, bool)
        joints, rows = [], []
        for k in cand[np.argsort(-excess[cand], kind="stable")]:
            if blocked[k + 1] or fwd[k] < 0 or back[k] < 0:
                continue
            forward = padded[k + 2] > padded[k] + 1e-9  # alpha[k+1] > alpha[k-1] beyond rounding
            a = k if forward else k - 1  # the cut bond is (a, a+1)
            blocked[a:a + 4] = True  # beads a-1 .. a+2 (shifted by one)
            joints.append(int(k))
            rows.append(int(fwd[k] if forward else back[k]))
        order = np.argsort(joints)
        return np.array(joints, dtype=int)[order], np.array(rows, dtype=int)[order]

    def check_interval(self, dt: float, shear_rate: float, tolerance: float = 0.02) -> int:
        """Steps between checks so that a joint angle cannot move past a threshold by more
        than ``tolerance`` of the smallest threshold angle between checks.

        A joint's bend changes at most at the rate of the relative rotation of its two
        segments; in shear a segment turns at most at G (a material line along y), so 2G
        bounds it: K = tolerance * alpha_min / (2 G dt).
        """
        if not self.active or shear_rate <= 0:
            return 1 << 30
        alpha_min = self.segment_length / self.largest_radius
        return max(1, int(tolerance * alpha_min / (2.0 * shear_rate * dt)))
