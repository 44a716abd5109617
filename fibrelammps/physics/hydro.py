"""Hydrodynamics of a free-draining bead-chain fibre (paper eq. 4-9).

Each rod segment of length l holds m = l/D touching beads of radius a = D/2; the drag of
one segment is the sum over its beads. Overdamped (inertialess) motion:
u = u_inf + F/zeta, with u_inf = G*y*e_x carried by the deforming periodic box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StokesDrag:
    """Translational Stokes drag of one segment.

    Parameters
    ----------
    viscosity : float
        Matrix viscosity mu, Pa*s.
    segment_length : float
        Rod segment length l, mm.
    diameter : float
        Fibre diameter D, mm.
    """

    viscosity: float
    segment_length: float
    diameter: float

    @property
    def beads_per_segment(self) -> float:
        """m = l/D hydrodynamic beads per segment (not rounded, as in the paper)."""
        return self.segment_length / self.diameter

    @property
    def zeta(self) -> float:
        """Drag coefficient per segment m*6*pi*mu*a = 3*pi*mu*l, uN*s/mm."""
        return self.beads_per_segment * 6.0 * math.pi * self.viscosity * (self.diameter / 2.0)


@dataclass(frozen=True)
class RotationalFriction:
    """Rotational bead friction of eq. 8: torque c_r*(Omega - omega) per segment.

    c_r = m*8*pi*mu*a^3 = pi*mu*l*D^2 (uN*mm*s). In the bead-chain representation the
    segment rotation is carried by the bonds: each bond of a fibre of N beads carries
    N/(N-1) * c_r, so that a rigid fibre feels N*c_r in total.

    Parameters
    ----------
    viscosity : float
        Pa*s.
    segment_length, diameter : float
        mm.
    """

    viscosity: float
    segment_length: float
    diameter: float

    @property
    def c_r(self) -> float:
        m = self.segment_length / self.diameter
        a = self.diameter / 2.0
        return m * 8.0 * math.pi * self.viscosity * a**3


def jeffery_aspect_ratio(n_segments: int, segment_length: float, diameter: float) -> float:
    """Equivalent Jeffery aspect ratio of a rigid N-segment model fibre.

    Bead drag resists rotation with zeta*l^2*N(N^2-1)/12 against N*c_r for the
    rotational friction; matching Jeffery's lambda = (r^2-1)/(r^2+1) gives
    r^2 = 1 + l^2 (N^2 - 1) / (2 D^2).
    """
    n = n_segments
    return math.sqrt(1.0 + segment_length**2 * (n * n - 1) / (2.0 * diameter**2))


def jeffery_period(n_segments: int, segment_length: float, diameter: float, shear_rate: float) -> float:
    """Jeffery tumbling period T = 2*pi*(r + 1/r)/G of the rigid model fibre, s."""
    r = jeffery_aspect_ratio(n_segments, segment_length, diameter)
    return 2.0 * math.pi * (r + 1.0 / r) / shear_rate


def minimum_image(d: np.ndarray, box: tuple) -> np.ndarray:
    """Minimum-image vectors in a triclinic box (in place on a copy).

    ``box`` = (xprd, yprd, zprd, xy, xz, yz) in LAMMPS' convention.
    """
    xprd, yprd, zprd, xy, xz, yz = box
    d = np.array(d, dtype=float, copy=True)
    nz = np.rint(d[:, 2] / zprd)
    d[:, 0] -= nz * xz
    d[:, 1] -= nz * yz
    d[:, 2] -= nz * zprd
    ny = np.rint(d[:, 1] / yprd)
    d[:, 0] -= ny * xy
    d[:, 1] -= ny * yprd
    nx = np.rint(d[:, 0] / xprd)
    d[:, 0] -= nx * xprd
    return d


class RotationalFrictionForce:
    """The force couples that realise the rotational friction on each bond.

    For a bond r = x_j - x_i rotating at omega_b = r x (u_j - u_i)/|r|^2 while the fluid
    turns at Omega = -(G/2) e_z, the torque T = c_b (Omega - omega_b), perpendicular to r,
    is applied as the couple F_j = T x r/|r|^2 = -F_i (so that r x F_j = T).

    The bead velocities are those of the overdamped update, u = u_inf + F/zeta, with F
    including the couples themselves: a linear fixed point whose contraction ratio is
    ~(2/3)(D/l)^2 (0.02 at l/D = 5.3). It is iterated from the previous step's couples,
    which are within O(dt) of the answer, so one or two sweeps reach ``tol``.

    Parameters
    ----------
    zeta : float
        Translational drag per bead, uN*s/mm.
    bonds : (nb, 2) int array
        Bead indices (local order) of each bond.
    c_bond : (nb,) array
        Rotational friction carried by each bond, uN*mm*s.
    tol : float
        Relative change of the couples at which the iteration stops.
    max_iter : int
        Sweeps per call at most.
    """

    def __init__(self, zeta: float, bonds: np.ndarray, c_bond: np.ndarray, tol: float = 1e-7, max_iter: int = 25):
        self.zeta = float(zeta)
        self.tol = tol
        self.max_iter = max_iter
        self.last_iterations = 0
        self.set_bonds(bonds, c_bond)

    def set_bonds(self, bonds: np.ndarray, c_bond: np.ndarray) -> None:
        """Replace the bond list (after breakage); forgets the warm start."""
        self.bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
        self.i = np.ascontiguousarray(self.bonds[:, 0])
        self.j = np.ascontiguousarray(self.bonds[:, 1])
        self.c_bond = np.asarray(c_bond, dtype=float).reshape(-1)
        self._previous = None

    def forces(self, x: np.ndarray, f_other: np.ndarray, box: tuple, shear_rate: float) -> np.ndarray:
        """Friction forces (uN) on every bead, shape like ``x`` (beads in bond-index order)."""
        n = len(x)
        if len(self.i) == 0:
            return np.zeros((n, 3))
        i, j = self.i, self.j
        r = minimum_image(x[j] - x[i], box)
        rx, ry, rz = r[:, 0].copy(), r[:, 1].copy(), r[:, 2].copy()
        inv_r2 = 1.0 / (rx * rx + ry * ry + rz * rz)
        # fluid angular velocity (0, 0, -G/2), perpendicular to the bond
        oz = -0.5 * shear_rate
        proj = oz * rz * inv_r2
        wx0, wy0, wz0 = -proj * rx, -proj * ry, oz - proj * rz
        # bond-end velocity difference from the other forces plus the affine flow
        g = f_other / self.zeta
        du0 = g[j] - g[i]
        du0[:, 0] += shear_rate * ry
        c = self.c_bond
        fr = self._previous if self._previous is not None and self._previous.shape == (n, 3) else np.zeros((n, 3))
        for it in range(1, self.max_iter + 1):
            h = fr / self.zeta
            du = du0 + (h[j] - h[i])
            dx, dy, dz = du[:, 0], du[:, 1], du[:, 2]
            # torque = c (Omega_perp - r x du / r^2)
            tx = c * (wx0 - (ry * dz - rz * dy) * inv_r2)
            ty = c * (wy0 - (rz * dx - rx * dz) * inv_r2)
            tz = c * (wz0 - (rx * dy - ry * dx) * inv_r2)
            fjx = (ty * rz - tz * ry) * inv_r2
            fjy = (tz * rx - tx * rz) * inv_r2
            fjz = (tx * ry - ty * rx) * inv_r2
            new = np.empty((n, 3))
            for k, comp in enumerate((fjx, fjy, fjz)):
                new[:, k] = np.bincount(j, comp, n) - np.bincount(i, comp, n)
            diff = new - fr
            fr = new
            if np.abs(diff).max() <= self.tol * (np.abs(new).max() + 1e-300):
                break
        self.last_iterations = it
        self._previous = fr
        return fr
