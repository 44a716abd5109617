"""The second-order orientation tensor a_ij = <p_i p_j> of the fibres over a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..physics.geometry import bond_orientation_tensor
from .universe import FibreFrames


class OrientationTensor(FibreFrames):
    """Orientation tensor of the fibre material in every frame.

    Two tensors, both with trace 1 exactly (unit vectors, normalised weights):

    * ``tensor``: per segment, the standard measure for bent fibres (the one a moulding
      simulation's a_ij stands for). p is the unit vector of each bond (the line between
      neighbouring segment centres, minimum image in the frame's triclinic Lees-Edwards box),
      every bond weighted equally. All bonds are l long, so this is the **length-weighted**
      average over the fibre material. A fragment of one segment has no bond and does not count.
    * ``end_to_end``: per fragment, p the unit end-to-end vector (the sum of its bonds), over the
      fragments of two or more segments, **number-weighted** (each fragment counts once).

    Parameters
    ----------
    universe : MDAnalysis.Universe
        From :func:`fibrelammps.analysis.open_run`.
    fragments : (n_frames, n_atoms) array, optional
        Fragment ids by atom id order per frame (default: the dump's ``i_frag``, else molecules).

    Results (``self.results``)
    --------------------------
    times : (nf,) s
    tensor : (nf, 3, 3)
        Per-segment, length-weighted a_ij.
    end_to_end : (nf, 3, 3)
        Per-fragment end-to-end, number-weighted a_ij (zeros if no fragment has a bond).
    n_bonds, n_fragments : (nf,) int
        Bonds and fragments of two or more segments that entered the averages.
    """

    @classmethod
    def from_run(cls, path, **kw) -> "OrientationTensor":
        """From a run directory (its Universe, with the dump's ``i_frag``)."""
        from .universe import open_run

        return cls(open_run(Path(path)), **kw)

    def _prepare(self):
        nf = self.n_frames
        self.results.times = np.zeros(nf)
        self.results.tensor = np.zeros((nf, 3, 3))
        self.results.end_to_end = np.zeros((nf, 3, 3))
        self.results.n_bonds = np.zeros(nf, int)
        self.results.n_fragments = np.zeros(nf, int)

    def _single_frame(self):
        i = self._frame_index
        self.results.times[i] = self._ts.time
        labels = self._labels()
        bonds = self._bonds(labels)
        if not len(bonds):
            return
        self.results.tensor[i], vec = bond_orientation_tensor(self._positions(), bonds, self._box())
        self.results.n_bonds[i] = len(vec)
        # end-to-end = sum of the fragment's (unwrapped) bonds
        _, which = np.unique(labels[bonds[:, 0]], return_inverse=True)
        e = np.zeros((which.max() + 1, 3))
        np.add.at(e, which, vec)
        q = e / np.linalg.norm(e, axis=1, keepdims=True)
        self.results.end_to_end[i] = q.T @ q / len(q)
        self.results.n_fragments[i] = len(q)

    def table(self):
        """Per-segment components over time as a DataFrame: ``time [s]``, ``a_xx`` ... ``a_yz``."""
        import pandas as pd

        a = self.results.tensor
        cols = {"time [s]": self.results.times}
        for name, (j, k) in {"a_xx": (0, 0), "a_yy": (1, 1), "a_zz": (2, 2), "a_xy": (0, 1), "a_xz": (0, 2),
                             "a_yz": (1, 2)}.items():
            cols[name] = a[:, j, k]
        return pd.DataFrame(cols)
