"""``single-fibre``: one straight fibre in simple shear, at an angle to the flow."""

from __future__ import annotations

import math

import numpy as np

from ..config import ConfigError
from ..units import to_model
from .base import Scene, Topology, cell_size


class SingleFibre(Scene):
    name = "single-fibre"
    description = "one straight fibre in the x-y shear plane at fibres.initial_angle to the flow"
    defaults = {
        "fibres.count": 1,
        "fibres.length": "0.7 mm",
        "fibres.initial_angle": "90 deg",
        "run.duration": "2 s",
        "run.output_interval": "0.02 s",
    }

    def validate(self, cfg):
        if cfg.values["fibres.count"] != 1:
            raise ConfigError("fibres.count: the single-fibre scene has exactly 1 fibre")

    def build(self, cfg, model, rng):
        l = model.segment_length
        n = model.n_segments
        L = n * l
        box = cell_size(cfg, [L + 6 * l] * 3)
        if np.any(box < 3.0 * l):
            raise ConfigError(f"cell.size: every edge must be at least 3 segment lengths ({3 * l:g} mm)")
        phi = to_model(cfg.values["fibres.initial_angle"])
        t = np.array([math.cos(phi), math.sin(phi), 0.0])
        pos = cfg.values["fibres.position"]
        centre = box / 2 if pos in ("centre", "auto") else np.array([to_model(q) for q in pos])
        s = (np.arange(n) - (n - 1) / 2.0) * l
        chain = centre + s[:, None] * t
        return Topology.from_chains([chain], box, model.segment_mass, info={"initial_angle_rad": phi})
