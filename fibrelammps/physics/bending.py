"""Bending of a segmented fibre (paper eq. 10-12).

Joint moment M = alpha*E*I/l, alpha = pi - theta the bend angle between neighbouring
segments; the local radius of curvature is R = l/alpha.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Bending:
    """Elastic joints of stiffness K = E*I/l.

    Parameters
    ----------
    youngs_modulus : float
        E, model units g/(mm*s^2) (= Pa).
    diameter : float
        D, mm.
    segment_length : float
        l, mm.
    style : str
        ``"exact"`` (angle_style fibre/bend plugin, M = K*alpha) or ``"cosine"``
        (LAMMPS angle_style cosine, M = K*sin(alpha): 4 % low at alpha = 0.5 rad).
    """

    youngs_modulus: float
    diameter: float
    segment_length: float
    style: str = "exact"

    @property
    def EI(self) -> float:
        """Flexural rigidity E*pi*D^4/64, uN*mm^2."""
        return self.youngs_modulus * math.pi * self.diameter**4 / 64.0

    @property
    def K(self) -> float:
        """Joint stiffness EI/l, nJ per rad^2 (uN*mm)."""
        return self.EI / self.segment_length

    def lammps_style(self) -> tuple[str, str]:
        """(angle_style, angle_coeff arguments)."""
        if self.style == "exact":
            return "fibre/bend", f"{self.K:.12g}"
        # cosine: E = K (1 + cos theta), moment K sin(alpha)
        return "cosine", f"{self.K:.12g}"

    def moment(self, alpha: float) -> float:
        """Joint moment at bend angle alpha (rad) for this style, uN*mm."""
        return self.K * (alpha if self.style == "exact" else math.sin(alpha))

    def stable_timestep(self, zeta: float, spacing: float) -> float:
        """Explicit-Euler limit 2/lambda_max of the zig-zag mode, s.

        alpha ~ (second difference of y)/s, so the zig-zag mode has stiffness 16 K/s^2
        per bead: dt < zeta s^2/(8 K) = zeta s^2 l/(8 EI) (= zeta l^3/(8 EI) at s = l).
        """
        return zeta * spacing**2 / (8.0 * self.K)

    def release_speed(self, zeta: float, alpha: float) -> float:
        """Speed of the middle bead of a joint bent by alpha the moment it is let go, mm/s.

        The joint's energy K alpha^2/2 with alpha ~ (y_i-1 - 2 y_i + y_i+1)/l puts 2 M/l on
        the middle bead (and -M/l on each neighbour), which moves at 2 M/(l zeta).
        """
        return 2.0 * self.moment(alpha) / (self.segment_length * zeta)

    def kink_relaxation_time(self, zeta: float) -> float:
        """1/lambda of one joint's own mode (1, -2, 1), s: its stiffness is 6 K/l^2 per bead.

        A lone joint (a three-bead fibre) straightens as alpha(t) = alpha_0 exp(-t/tau) in the
        small-angle limit; in a longer fibre the kink spreads into slower, longer modes.
        """
        return zeta * self.segment_length**2 / (6.0 * self.K)

    def settle_timestep(self, zeta: float, alpha: float, gap: float) -> float:
        """The step at which a joint let go from alpha moves its fastest bead by at most ``gap``, s."""
        return gap / self.release_speed(zeta, alpha)


def radius_of_curvature(alpha, segment_length):
    """R = l/alpha (mm); infinite for a straight joint."""
    import numpy as np

    alpha = np.asarray(alpha, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(alpha > 0, segment_length / np.maximum(alpha, 1e-300), np.inf)
