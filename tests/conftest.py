import json
import shutil

import numpy as np
import pytest

from fibrelammps.config import resolve


def _have_compiler():
    return shutil.which("g++") or shutil.which("c++")


@pytest.fixture(scope="session", autouse=True)
def _plugin_cache(tmp_path_factory):
    """Build plugins once per test session into the user's cache (reused if unchanged)."""
    if _have_compiler():
        from fibrelammps.plugins import build_all

        build_all()
    yield


def make_cfg(scene, **overrides):
    """Resolve a config with dotted-key overrides written with double underscores."""
    return resolve(scene=scene, overrides={"scene": scene, **{k.replace("__", "."): v for k, v in overrides.items()}})


def run_sim(cfg, path, **kwargs):
    from fibrelammps.engine import Simulation

    sim = Simulation(cfg, run_dir=path, progress=False, **kwargs)
    out = sim.run()
    return sim, out, json.loads((out / "summary.json").read_text())


from fibrelammps.analysis.rotation import angle_in_shear_plane as fibre_angle_xy  # noqa: E402,F401
