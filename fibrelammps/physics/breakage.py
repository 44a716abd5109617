"""Fibre breakage at the joints (paper sec. 3 and 6).

Representation. Beads are segment centres, so the joint between segments k and k+1 is
crossed by the bond (k, k+1); the bending angle potential acts at the beads. The bend of
a joint is taken as the mean of the bead angles on its two sides,
alpha_joint = (alpha_k + alpha_{k+1})/2 (alpha = 0 beyond a free end), which is the angle
between the two segments' directions for a smoothly bent fibre, and its radius of
curvature is R = l/alpha_joint. A joint breaks when R drops below its strength R_c; cutting
its bond conserves length (fragments are whole segments).

Strengths. ``critical``: R_c is the same for every joint. ``probabilistic`` (eq. 16-17): the
fraction of joints broken once R has come down to R is
P = (exp(m x) - 1)/(exp(m) - 1), x = (R_max - R)/(R_max - R_min). Each joint draws its
strength once, x_c = ln(1 + u (e^m - 1))/m with u ~ U(0, 1), R_c = R_max - x_c (R_max - R_min),
so P is reproduced exactly whatever the time step or the check interval.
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


def bead_angles(x: np.ndarray, bonds: np.ndarray, box: tuple) -> np.ndarray:
    """Bend angle (rad) at every bead between its backward and forward bond (0 at ends).

    ``bonds`` are (k, k+1) pairs of 0-based bead ids; ``x`` positions by bead id.
    """
    from .hydro import minimum_image

    n = len(x)
    fwd = np.full(n, -1)
    fwd[bonds[:, 0]] = np.arange(len(bonds))
    vec = minimum_image(x[bonds[:, 1]] - x[bonds[:, 0]], box) if len(bonds) else np.zeros((0, 3))
    alpha = np.zeros(n)
    k = np.nonzero((fwd[:-1] >= 0) & (fwd[1:] >= 0))[0] + 1  # beads with both bonds
    if len(k):
        a, b = vec[fwd[k - 1]], vec[fwd[k]]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        alpha[k] = np.arctan2(cross, np.einsum("ij,ij->i", a, b))
    return alpha


def joint_angles(x: np.ndarray, bonds: np.ndarray, box: tuple) -> np.ndarray:
    """Bend (rad) of each bond's joint: the mean of the bead angles at its two ends."""
    alpha = bead_angles(x, bonds, box)
    return 0.5 * (alpha[bonds[:, 0]] + alpha[bonds[:, 1]])


@dataclass
class Breakage:
    """A breakage criterion.

    Parameters
    ----------
    model : str
        ``"none"``, ``"critical"`` or ``"probabilistic"``.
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

    @property
    def active(self) -> bool:
        return self.model != "none"

    @property
    def largest_radius(self) -> float:
        """The largest strength any joint can have, mm."""
        return self.critical_radius if self.model == "critical" else self.max_radius

    def strengths(self, n_joints: int, rng: np.random.Generator) -> np.ndarray:
        if self.model == "critical":
            return np.full(n_joints, self.critical_radius)
        if self.model == "probabilistic":
            return sample_strengths(n_joints, self.min_radius, self.max_radius, self.m, rng)
        return np.zeros(n_joints)

    def select(self, alpha_joint: np.ndarray, strength: np.ndarray, bonds: np.ndarray | None = None) -> np.ndarray:
        """Indices of the joints to cut: R = l/alpha below the joint's strength.

        With ``bonds`` given, of two critical joints that share a bead only the more
        critical one (largest alpha*R_c/l; ties to the lower index) is cut in this check:
        the break relieves the moment across its neighbour, which the next check sees.
        """
        # R < R_c  <=>  alpha > l/R_c (no division by a zero angle)
        excess = alpha_joint * strength / self.segment_length
        cand = np.nonzero(excess > 1.0)[0]
        if bonds is None or len(cand) < 2:
            return cand
        order = cand[np.argsort(-excess[cand], kind="stable")]
        used: set = set()
        keep = []
        for k in order:
            a, b = int(bonds[k, 0]), int(bonds[k, 1])
            if a in used or b in used:
                continue
            used.update((a, b))
            keep.append(k)
        return np.array(sorted(keep), dtype=int)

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
