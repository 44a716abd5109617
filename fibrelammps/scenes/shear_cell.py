"""``shear-cell``: a small, quick periodic shear cell of a few straight fibres placed
without touching (no contact forces: a dilute-limit scene for trying the workflow)."""

from __future__ import annotations

import math

import numpy as np

from ..config import ConfigError
from ..physics.geometry import segment_distance
from ..units import to_model
from .base import Scene, Topology, cell_size


class ShearCell(Scene):
    name = "shear-cell"
    description = "a few non-touching straight fibres, random orientations, periodic shear cell (quick demo)"
    defaults = {
        "fibres.count": 10,
        "fibres.length": "1 mm",
        "run.duration": "2 s",
        "run.output_interval": "0.02 s",
    }

    def validate(self, cfg):
        if cfg.values["fibres.count"] > 200:
            raise ConfigError("fibres.count: the shear-cell scene places at most 200 fibres (no contacts)")

    def build(self, cfg, model, rng):
        l, D = model.segment_length, model.diameter
        n = model.n_segments
        L = n * l
        count = cfg.values["fibres.count"]
        box = cell_size(cfg, [1.5 * L, L, L])
        chains, rods = [], []
        tries = 0
        while len(chains) < count:
            tries += 1
            if tries > 20000 * count:
                raise ConfigError(f"cell.size: could not place {count} non-touching fibres; enlarge the cell")
            t = rng.normal(size=3)
            t /= np.linalg.norm(t)
            c = rng.uniform(0, 1, 3) * box
            s = (np.arange(n) - (n - 1) / 2.0) * l
            chain = c + s[:, None] * t
            a, b = chain[0] - 0.5 * l * t, chain[-1] + 0.5 * l * t
            ok = True
            for (a2, b2) in rods:
                # nearest periodic image of the other rod's centre
                shift = np.round(((a2 + b2) / 2 - c) / box) * box
                if segment_distance(a, b, a2 - shift, b2 - shift)[0] < 2.0 * D:
                    ok = False
                    break
            if ok:
                chains.append(chain)
                rods.append((a, b))
        phi = count * n * math.pi * D**2 / 4 * l / float(np.prod(box))
        return Topology.from_chains(chains, box, model.segment_mass, info={"volume_fraction": phi})
