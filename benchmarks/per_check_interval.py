"""How the per-check reading of eq. 17 depends on the check interval, against per-joint strengths.

    python benchmarks/per_check_interval.py

A joint bent steadily (its angle alpha rising at a constant rate) passes from R_max = 371 um to
R_min = 119 um in Delta alpha = l/R_min - l/R_max = 0.57 rad; checked n times on the way, at evenly
spaced angles, it breaks by the i-th check with probability 1 - prod_{j<=i} (1 - P(R_j))
(fibrelammps.physics.breakage.per_check_break_cdf; the engine follows it, tests/validation/
test_breakage.py). Per-joint strengths give the break radius distribution 1 - P(R) whatever n.
With the default check interval (check_tolerance 0.02: Delta t = 0.02 (l/R_max)/(2G) = 1.6e-4 s
at G = 16.65 1/s) a joint bending at the rate G is checked ~210 times on the way, at 2G ~105 times.
Writes benchmarks/results/per_check_interval.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fibrelammps.physics.breakage import broken_fraction, per_check_break_cdf

L_SEG, R_MIN, R_MAX = 0.1, 0.119, 0.371


def quantiles(radii, cdf, qs=(0.1, 0.5, 0.9)):
    """Radii (um) at which the broken fraction first reaches each q (radii in the order checked)."""
    return [1e3 * radii[np.searchsorted(cdf, q)] for q in qs]


def main() -> None:
    rows = []
    for m in (15.0, 2.05):
        # per-joint: strengths, fine grid in R
        r = np.linspace(R_MAX, R_MIN, 20001)
        cdf = broken_fraction(r, R_MIN, R_MAX, m)
        pmf = np.diff(np.concatenate([[0.0], cdf]))
        rows.append((m, "per_joint (any n)", *quantiles(r, cdf), 1e3 * float(np.sum(pmf * r))))
        for n in (1, 3, 10, 30, 100, 210, 1000):
            alpha = np.linspace(L_SEG / R_MAX, L_SEG / R_MIN, n + 1)[1:]  # the n checks on the way
            radii = L_SEG / alpha
            c = per_check_break_cdf(radii, R_MIN, R_MAX, m)
            pmf = np.diff(np.concatenate([[0.0], c]))
            rows.append((m, f"per_check, n = {n}", *quantiles(radii, c), 1e3 * float(np.sum(pmf * radii))))
    lines = ["# Per-check sampling of eq. 17 against the number of checks n while a joint bends from R_max to R_min",
             "", "Command: `python benchmarks/per_check_interval.py` (exact, from the formulas the engine follows).", "",
             "| m | sampling | 10 % of breaks above R (um) | median break radius (um) | 90 % | mean break radius (um) |",
             "|---|---|---|---|---|---|"]
    for m, lab, q10, q50, q90, mean in rows:
        lines.append(f"| {m:g} | {lab} | {q10:.0f} | {q50:.0f} | {q90:.0f} | {mean:.0f} |")
    out = Path(__file__).parent / "results" / "per_check_interval.md"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
