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


def compressed_start(n: int, l: float, angle_deg: float = 170.0, bend: float = 1e-3, seed: int = 4,
                     box=(4.0, 4.0, 1.0)):
    """A near-straight n-bead chain (segments ``l``, mm) at ``angle_deg`` to the flow in the
    shear plane, in the compressional quadrant when between 90 and 180 deg, with a small seeded
    bend (a half-wave of ``bend`` * l plus 30 % noise, normal to it in the plane) that the flow's
    compression buckles: the buckling case of the speed-against-error benchmark and its test.
    Returns its Topology, centred in ``box`` (mm)."""
    rng = np.random.default_rng(seed)
    phi = math.radians(angle_deg)
    t_hat = np.array([math.cos(phi), math.sin(phi), 0.0])
    n_hat = np.array([-math.sin(phi), math.cos(phi), 0.0])
    s = (np.arange(n) - (n - 1) / 2) * l
    offset = bend * l * (np.cos(math.pi * s / s[-1]) + 0.3 * rng.normal(size=n))
    box = np.asarray(box, float)
    x0 = box / 2 + s[:, None] * t_hat + offset[:, None] * n_hat
    return Topology.from_chains([x0], box, 1e-7)
