"""Breakage at the joints: the right joint breaks, length is conserved, probabilistic
strengths follow eq. 17, and the statistics do not depend on the time step."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.physics.breakage import (Breakage, bead_angles, broken_fraction, joint_angles,
                                          sample_strengths)
from fibrelammps.scenes.base import Topology

L_SEG = 0.1


def test_sampled_strengths_follow_eq17():
    rng = np.random.default_rng(0)
    for m in (15.0, 2.05, 0.0):
        s = sample_strengths(20000, 0.119, 0.371, m, rng)
        assert s.min() >= 0.119 and s.max() <= 0.371
        # P(S >= R) is eq. 17's broken fraction
        res = stats.kstest(s, lambda r: 1.0 - broken_fraction(r, 0.119, 0.371, m))
        assert res.pvalue > 1e-3
    # the design numbers: m = 15 -> mean 136 um; m = 2.05 -> the loop test's 204.6 um
    assert sample_strengths(200000, 0.119, 0.371, 15.0, rng).mean() == pytest.approx(0.136, abs=2e-3)
    assert sample_strengths(200000, 0.119, 0.371, 2.05, rng).mean() == pytest.approx(0.2046, abs=2e-3)


def test_joint_angle_is_the_mean_of_the_bead_angles():
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2 + math.cos(0.4), math.sin(0.4), 0]]) * L_SEG
    bonds = np.array([[0, 1], [1, 2], [2, 3]])
    box = (10.0, 10.0, 10.0, 0.0, 0.0, 0.0)
    assert bead_angles(x, bonds, box) == pytest.approx([0, 0, 0.4, 0])
    assert joint_angles(x, bonds, box) == pytest.approx([0, 0.2, 0.2])
    crit = Breakage("critical", L_SEG, critical_radius=0.3)  # alpha_c = 1/3
    assert list(crit.select(joint_angles(x, bonds, box), np.full(3, 0.3))) == []
    assert list(crit.select(np.array([0.0, 0.34, 0.2]), np.full(3, 0.3))) == [1]


def _three_point(tmp_path, n_fibres, load_rate, model, extra_cfg=None, name="tp", dt="1e-4 s", duration="0.5 s"):
    """n_fibres 3-bead fibres loaded in three-point bending by a force growing linearly in time."""
    chains = []
    for f in range(n_fibres):
        y, z = 0.1 + 0.15 * (f % 20), 0.1 + 0.15 * (f // 20)
        chains.append(np.column_stack([0.2 + L_SEG * np.arange(3), np.full(3, y), np.full(3, z)]))
    box = np.array([1.0, 0.15 * 20 + 0.2, 0.15 * (n_fibres // 20 + 1) + 0.2])
    topo = Topology.from_chains(chains, box, 1e-7)
    over = dict(fibres__length="0.3 mm", fibres__youngs_modulus="1 GPa", flow__shear_rate="0 1/s",
                hydro__rotational_friction=False, breakage__model=model, run__duration=duration,
                run__output_interval="0.01 s", **(extra_cfg or {}))
    if dt:
        over["run__timestep"] = dt
    cfg = make_cfg("single-fibre", **over)
    mids = " ".join(str(3 * f + 2) for f in range(n_fibres))
    ends = " ".join(f"{3 * f + 1} {3 * f + 3}" for f in range(n_fibres))
    # loads stop on broken fibres: the middle bead while it has both bonds, an end while it has one
    extra = [f"group mids id {mids}", f"group ends id {ends}",
             f"variable pmid atom {load_rate}*time*(i_seg==3)",
             f"variable pend atom -0.5*{load_rate}*time*(i_seg>0)*(i_seg<3)",
             "fix loadm mids addforce 0.0 v_pmid 0.0", "fix loade ends addforce 0.0 v_pend 0.0"]
    return run_sim(cfg, tmp_path / name, topology=topo, extra_commands=extra)


def _critical_load(Rc):
    """Three-point load (uN) that bends the middle bead of a 3-bead fibre (E = 1 GPa) to
    joint radius R_c: K alpha = M = (F/2) l cos(alpha/2) at the middle bead (end loads F/2
    on lever arms l cos(alpha/2)); the bead angle needed is 2 l/R_c (the joint's is half)."""
    K = 1e9 * math.pi * 0.019**4 / 64 / L_SEG
    alpha_c = 2 * L_SEG / Rc
    return 2 * K * alpha_c / (L_SEG * math.cos(alpha_c / 2))


def test_critical_breaks_exactly_past_the_radius_and_conserves_length(tmp_path):
    """The joint angle reaches l/R_c at a known load (quasi-static three-point bending)."""
    Rc = 0.25
    rate = _critical_load(Rc) / 0.3  # reach it at t = 0.3 s
    sim, out, summary = _three_point(tmp_path, 10, rate, "critical", {"breakage__critical_radius": f"{Rc * 1e3} um"})
    breaks = pd.read_csv(out / "breaks.csv")
    assert list(breaks.columns) == ["time_s", "fibre", "atom_a", "atom_b", "radius_um"]
    assert len(breaks) == 10 and breaks.fibre.nunique() == 10  # one break per fibre, the other joint unloads
    assert np.all(breaks.radius_um <= Rc * 1e3) and np.all(breaks.radius_um > 0.98 * Rc * 1e3)
    # the moment law puts the break at t = 0.3 s (small lag of the viscous response)
    assert breaks.time_s.min() == pytest.approx(0.3, rel=0.03)
    lengths = pd.read_csv(out / "lengths.csv")
    assert np.allclose(lengths.n_fibres * lengths.Ln_mm, 10 * 0.3)  # total length through every break
    assert lengths.n_fibres.iloc[0] == 10 and lengths.n_fibres.iloc[-1] == 20
    assert summary["n_breaks"] == 10
    frag = read_dump(out / "traj.lammpsdump").columns["i_frag"]
    assert len(np.unique(frag[0])) == 10 and len(np.unique(frag[-1])) == 20
    # the reported largest joint-angle change between checks is the loading's, a small part of
    # the threshold l/R_c; not the jump of the other joint, whose bead angle a cut removes
    assert summary["breakage_max_joint_angle_change_per_check_rad"] < 0.1 * L_SEG / Rc


def test_no_break_before_the_start_time(tmp_path):
    """breakage.start_time: a joint past R_c at t = 0.3 s is cut at the first check from 0.4 s."""
    Rc = 0.25
    sim, out, summary = _three_point(tmp_path, 4, _critical_load(Rc) / 0.3, "critical", {"breakage__critical_radius": f"{Rc * 1e3} um",
                                                                         "breakage__start_time": "0.4 s"})
    breaks = pd.read_csv(out / "breaks.csv")
    every = sim.model.breakage_every * sim.model.dt
    assert len(breaks) == 4
    assert breaks.time_s.min() >= 0.4 - 1e-9 and breaks.time_s.max() <= 0.4 + every + 1e-9
    assert np.all(breaks.radius_um < 0.9 * Rc * 1e3)  # bent further while not checked


def test_a_joint_short_of_the_radius_does_not_break(tmp_path):
    Rc = 0.25
    F_c = _critical_load(Rc)
    # hold at 97 % of the breaking load: ramp to 0.97 F_c in 0.2 s, then run on (the load keeps growing
    # only slowly past the end): choose a rate reaching 0.97 F_c at the end of the run
    sim, out, summary = _three_point(tmp_path, 5, 0.97 * F_c / 0.5, "critical",
                                     {"breakage__critical_radius": f"{Rc * 1e3} um"})
    assert summary["n_breaks"] == 0
    assert pd.read_csv(out / "breaks.csv").empty


def _ks_radii(tmp_path, name, dt="2e-5 s", n=200, seed=7):
    Rmin, Rmax, m = 0.119, 0.371, 15.0
    F_max = _critical_load(0.85 * Rmin)  # joints bent past R_min at the end of the ramp
    sim, out, summary = _three_point(tmp_path, n, F_max / 0.5, "probabilistic",
                                     {"run__seed": seed, "breakage__m": m}, name=name, dt=dt)
    return pd.read_csv(out / "breaks.csv"), sim


def test_break_radii_follow_eq17_ks(tmp_path):
    """Each 3-bead fibre breaks once, at the larger of its two joints' strengths: CDF F_S(r)^2."""
    Rmin, Rmax, m = 0.119, 0.371, 15.0
    breaks, sim = _ks_radii(tmp_path, "ks")
    assert breaks.fibre.nunique() == len(breaks) == 200
    r = breaks.radius_um.to_numpy() * 1e-3

    def cdf(x):
        return (1.0 - broken_fraction(x, Rmin, Rmax, m)) ** 2

    res = stats.kstest(r, cdf)
    print(f"KS statistic {res.statistic:.4f}, p = {res.pvalue:.3f}, n = {len(r)}")
    assert res.pvalue > 0.01


def test_halving_the_time_step_leaves_break_statistics_unchanged(tmp_path):
    a, sim = _ks_radii(tmp_path, "dt1", dt="2e-5 s", n=100, seed=11)
    b, _ = _ks_radii(tmp_path, "dt2", dt="1e-5 s", n=100, seed=11)
    assert len(a) == len(b) == 100
    # same strengths (drawn once per joint, independent of dt): radii agree joint by joint
    ra = a.sort_values("fibre").radius_um.to_numpy()
    rb = b.sort_values("fibre").radius_um.to_numpy()
    assert np.max(np.abs(ra - rb) / ra) < 0.02
    assert stats.ks_2samp(ra, rb).pvalue > 0.5
