"""Projected wall time of the implicit engine on more ranks than this machine has (not measured).

    .venv/bin/python benchmarks/cluster_projection.py > benchmarks/results/cluster_projection.md

From the per-rank cost measured here on the paper cell (benchmarks/results/engine_speed.md, implicit
2.4e-4 s: 1 rank 25,000 owned beads + 63,150 ghosts, 213 ms/step; 2 ranks 12,500 + 42,224, 118
ms/step), a rank costs a per owned bead and b per ghost bead and step; the two decompositions give
a and b. A cell on P ranks is split as LAMMPS' brick decomposition splits it (the grid Px Py Pz =
P whose subdomains have the least surface), beads spread uniformly; each subdomain's ghosts are the
beads within the ghost shell w around it (the comm cutoff: 3 l_max + d_cut + 2 skin for pair
fibre/contact, 0.4775 mm on the paper cell since 2026-12-25; 0.4275 mm before, with one skin).
Network latency and the CG iterations' growth where rank boundaries cut chains are left out.
"""

from __future__ import annotations

import itertools

# measured (engine_speed.md, 2026-12-15): (owned, ghosts, ms per step)
MEASURED = [(25000, 63150, 213.0), (12500, 42224, 118.0)]
BEADS_PER_FIBRE = 25  # segments (beads) of a 2.5 mm fibre at l = 100 um
PAPER_BOX = (3.0, 1.34100979377392, 1.34100979377392)  # mm, 1000 fibres at 30 wt%
SHELLS = {"0.4275 mm (one skin)": 0.4275, "0.4775 mm (two skins, now)": 0.4775}
DT = 2.4e-4  # s, the step of the measured costs
CASES = [("the paper's, 1000 fibres", 1000, 64), ("10^5 fibres", 100000, 64), ("10^5 fibres", 100000, 640)]


def per_bead_costs():
    """(a, b) in ms from the two measured decompositions: ms = a owned + b ghosts."""
    (n1, g1, t1), (n2, g2, t2) = MEASURED
    det = n1 * g2 - n2 * g1
    return (t1 * g2 - t2 * g1) / det, (n1 * t2 - n2 * t1) / det


def brick_grid(box, ranks):
    """The grid of ``ranks`` subdomains with the least surface (LAMMPS' procs_to_grid criterion)."""
    best = None
    for px, py in itertools.product(range(1, ranks + 1), repeat=2):
        if ranks % (px * py):
            continue
        pz = ranks // (px * py)
        sx, sy, sz = box[0] / px, box[1] / py, box[2] / pz
        area = sx * sy + sy * sz + sx * sz
        if best is None or area < best[0] - 1e-12:
            best = (area, (px, py, pz))
    return best[1]


def ghosts(box, grid, shell, density):
    """Beads within the shell around one subdomain (beyond it), from the uniform density."""
    s = [box[k] / grid[k] for k in range(3)]
    # a dimension split into one piece sees its own periodic images, as LAMMPS' ghosts are
    outer = 1.0
    for k in range(3):
        outer *= s[k] + 2.0 * shell
    return density * (outer - s[0] * s[1] * s[2])


def main():
    a, b = per_bead_costs()
    print("# The implicit engine on more ranks, projected from this machine's per-rank costs (not measured)\n")
    print(f"Per rank and step: {1e3 * a:.2f} us per owned bead, {1e3 * b:.2f} us per ghost bead (from the 1- and "
          f"2-rank runs of `engine_speed.md`, implicit {DT:g} s); before network latency.\n")
    print("| cell | ranks | grid | ghost shell | owned / ghost beads per rank | ms/step | h for 150 s at 2.4e-4 s |")
    print("|---|---|---|---|---|---|---|")
    for label, fibres, ranks in [("the paper's, 1000 fibres (measured: 213 / 118 ms)", 1000, 1),
                                 ("the paper's, 1000 fibres (measured: 213 / 118 ms)", 1000, 2)] + CASES:
        scale = (fibres / 1000.0) ** (1.0 / 3.0)
        box = tuple(scale * x for x in PAPER_BOX)
        n = fibres * BEADS_PER_FIBRE
        density = n / (box[0] * box[1] * box[2])
        grid = brick_grid(box, ranks)
        for shell_label, w in SHELLS.items():
            owned, ghost = n / ranks, ghosts(box, grid, w, density)
            ms = a * owned + b * ghost
            print(f"| {label} | {ranks} | {'x'.join(map(str, grid))} | {shell_label} | {owned:,.0f} / {ghost:,.0f} "
                  f"| {ms:.1f} | {ms * 1e-3 * 150.0 / DT / 3600.0:.1f} |")
    print("\nCommand: `python benchmarks/cluster_projection.py`")


if __name__ == "__main__":
    main()
