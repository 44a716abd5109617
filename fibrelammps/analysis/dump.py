"""A small double-precision reader for the run's LAMMPS dump (``traj.lammpsdump``).

MDAnalysis (see :mod:`fibrelammps.analysis.universe`) is the general route; this reader
keeps full float64 precision and needs nothing but numpy, for checks and quick scripts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Dump:
    """Frames of a dump, atoms sorted by id.

    Attributes
    ----------
    steps : (nf,) int
    box : (nf, 6) float
        xprd, yprd, zprd, xy, xz, yz (mm).
    ids, mol : (n,) int
    columns : dict name -> (nf, n) float arrays (e.g. ``xu``, mm)
    """

    steps: np.ndarray
    box: np.ndarray
    ids: np.ndarray
    mol: np.ndarray
    columns: dict

    def positions(self) -> np.ndarray:
        """(nf, n, 3) unwrapped positions, mm."""
        return np.stack([self.columns["xu"], self.columns["yu"], self.columns["zu"]], axis=-1)


def read_dump(path: str | Path) -> Dump:
    text = Path(path).read_text().split("ITEM: TIMESTEP\n")[1:]
    steps, boxes, frames = [], [], []
    names = None
    for block in text:
        lines = block.split("\n")
        steps.append(int(lines[0]))
        n = int(lines[2])
        header = lines[3]
        b = np.array([[float(v) for v in lines[4 + k].split()] for k in range(3)])
        if "xy" in header:
            xy, xz, yz = b[0, 2], b[1, 2], b[2, 2]
            # bounds lines hold the bounding box; recover the box edges
            xlo = b[0, 0] - min(0.0, xy, xz, xy + xz)
            xhi = b[0, 1] - max(0.0, xy, xz, xy + xz)
            ylo = b[1, 0] - min(0.0, yz)
            yhi = b[1, 1] - max(0.0, yz)
            boxes.append([xhi - xlo, yhi - ylo, b[2, 1] - b[2, 0], xy, xz, yz])
        else:
            boxes.append([b[0, 1] - b[0, 0], b[1, 1] - b[1, 0], b[2, 1] - b[2, 0], 0.0, 0.0, 0.0])
        names = lines[7].split()[2:]
        data = np.array([[float(v) for v in lines[8 + k].split()] for k in range(n)])
        frames.append(data[np.argsort(data[:, names.index("id")])])
    arr = np.stack(frames)
    cols = {name: arr[:, :, k] for k, name in enumerate(names)}
    return Dump(
        steps=np.array(steps),
        box=np.array(boxes),
        ids=cols["id"][0].astype(int),
        mol=cols["mol"][0].astype(int) if "mol" in cols else np.zeros(arr.shape[1], int),
        columns=cols,
    )
