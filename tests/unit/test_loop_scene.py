"""The loop-test scene's geometry and refusals, and the weakest-link law against its closed
form for joints that all share the apex radius."""

import math

import numpy as np
import pytest

from fibrelammps.analysis.loop_law import LoopProfile, WeakestLink
from fibrelammps.analysis.strength_law import Eq17
from fibrelammps.cli import main
from fibrelammps.config import resolve
from fibrelammps.engine import scene_model
from fibrelammps.scenes import SCENES
from fibrelammps.scenes.loop_test import loop_chain


def turning(chain):
    return np.diff(np.unwrap(np.arctan2(np.diff(chain[:, 1]), np.diff(chain[:, 0]))))


def test_the_initial_loop_is_the_elastica_loop():
    l, R = 0.1, 0.4
    chain = loop_chain(51, R, l)
    alpha = turning(chain)
    assert np.allclose(np.linalg.norm(np.diff(chain, axis=0), axis=1), l)  # bonds at rest length
    # the tails turn by 4 arctan(exp(s/2R)) between the end bonds' centres (+-2.45 mm): 94 % of a turn
    s_end = 24.5 * l
    assert alpha.sum() == pytest.approx(4 * (math.atan(math.exp(s_end / (2 * R))) - math.atan(math.exp(-s_end / (2 * R)))))
    assert alpha.sum() > 0.9 * 2 * math.pi
    assert np.argmax(alpha) == 24 and np.allclose(alpha, alpha[::-1])  # apex in the middle, symmetric
    assert l / alpha.max() == pytest.approx(R, rel=0.01)
    # curvature sech(s/2R)/R of the continuous loop, at the joints (s = k l from the apex)
    s = (np.arange(len(alpha)) - 24) * l
    assert np.allclose(alpha / l, 1 / np.cosh(s / (2 * R)) / R, rtol=0.02)


def test_the_scene_builds_planar_independent_loops():
    cfg = resolve(scene="loop-test", overrides={"scene": "loop-test", "fibres.count": 3})
    model = scene_model(cfg)
    topo = SCENES["loop-test"].build(cfg, model, None)
    assert topo.n_atoms == 3 * 51 and len(topo.bonds) == 3 * 50
    z = topo.positions[:, 2].reshape(3, 51)
    assert np.ptp(z, axis=1).max() == 0 and np.diff(z[:, 0]).min() > 5 * model.diameter
    assert model.extras["load_rate"] > 0 and model.breakage_every >= 1
    text = __import__("fibrelammps.engine", fromlist=["Simulation"]).Simulation(cfg, run_dir="/nonexistent/x",
                                                                                  progress=False).render_input()
    assert "fix             drag mobile fibre/implicit" in text and "move linear -0.8" in text


@pytest.mark.parametrize("sets,field", [
    (["run.duration=3 s"], "run.duration"),
    (["flow.shear_rate=1 1/s"], "flow.shear_rate"),
    (["fibres.length=5 mm"], "fibres.length"),
    (["breakage.sampling=per_check"], "breakage.sampling"),
    (["breakage.model=none"], "breakage.model"),
    (["loop.pull_speed=0 mm/s"], "loop.pull_speed"),
    (["loop.start_radius=400"], "loop.start_radius"),
])
def test_bad_loop_tests_are_refused(sets, field, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["run", "loop-test", "--quiet"] + [a for s in sets for a in ("--set", s)]
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and field in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_weakest_link_of_n_joints_at_the_apex_is_one_minus_survival_to_the_n():
    apex = np.linspace(400.0, 110.0, 600)
    n = 3
    law = WeakestLink(LoopProfile.from_checks(np.repeat(apex[:, None], n, axis=1)))
    r = np.array([125.0, 150.0, 200.0, 300.0])
    one = Eq17()
    for m in (15.0, 2.0, -2.0):
        assert np.allclose(law.cdf(r, m, 119, 371), one.cdf(r, m, 119, 371) ** n, rtol=1e-6)
        # the density is d/dR (F^n) = n F^(n-1) f
        dens = n * one.cdf(r, m, 119, 371) ** (n - 1) * np.exp(one.logpdf(r, m, 119, 371))
        assert np.allclose(np.exp(law.logpdf(r, m, 119, 371)), dens, rtol=1e-6)
        mean = law.mean(m, 119, 371)
        assert law.m_for_mean(mean, 119, 371) == pytest.approx(m, abs=1e-6)
    # the largest of n strengths has a larger mean than one
    assert law.mean(15.0, 119, 371) > one.mean(15.0, 119, 371) + 5


def test_a_clamp_is_refused_before_anything_is_built(tmp_path):
    """The loop test moves its ends itself (its own mobile group): Simulation(clamp=...) says so at
    construction, before a run directory exists, as it does for bead IDs that are not IDs."""
    from conftest import make_cfg
    from fibrelammps.engine import Simulation

    out = tmp_path / "run"
    with pytest.raises(ValueError, match="loop-test scene moves some beads itself"):
        Simulation(make_cfg("loop-test"), run_dir=out, progress=False, clamp=[1, 2])
    for bad in ([], [0, 3], "some"):
        with pytest.raises(ValueError, match="clamp: bead IDs"):
            Simulation(make_cfg("single-fibre"), run_dir=out, progress=False, clamp=bad)
    assert not out.exists() and not list(tmp_path.iterdir())
    # the scenes whose beads the update moves all take one
    Simulation(make_cfg("single-fibre"), run_dir=out, progress=False, clamp=[1, 2])
