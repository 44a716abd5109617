"""Bonds between neighbouring segment centres: stiff springs standing in for inextensible rods."""

from __future__ import annotations

from dataclasses import dataclass


def peak_tension(zeta: float, shear_rate: float, segment_length: float, n_beads: int) -> float:
    """Largest tension (uN) in a straight free-draining fibre in simple shear.

    At 45 deg to the flow the stretching rate along the fibre is G/2; the middle bond
    carries the drag of the beads on one side: sum zeta*(G/2)*x_k over x_k > 0.
    """
    half = [(k - (n_beads - 1) / 2.0) * segment_length for k in range(n_beads)]
    return sum(zeta * 0.5 * shear_rate * x for x in half if x > 0)


@dataclass(frozen=True)
class BondSprings:
    """Harmonic bonds of spring constant ``k`` (uN/mm) and rest length ``l`` (mm).

    LAMMPS' bond_style harmonic uses E = K (r - r0)^2, so its K is k/2.
    """

    k: float
    rest_length: float

    def lammps_coeff(self) -> str:
        return f"{0.5 * self.k:.12g} {self.rest_length:.12g}"

    def stable_timestep(self, zeta: float) -> float:
        """Explicit-Euler limit for the alternating stretch mode of a long chain.

        The chain Laplacian's largest eigenvalue is 4, so lambda_max = 4k/zeta and
        dt < zeta/(2k). (For a dimer it is zeta/k.)
        """
        return zeta / (2.0 * self.k)
