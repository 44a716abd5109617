"""Breakage at the joints: a joint is a bead and reads R = l/alpha, the right joint breaks at
the load beam theory gives, across periodic boundaries too, length is conserved, probabilistic
strengths follow eq. 17 independently of the time step, and per-check sampling follows its own
prediction (and depends on the check interval)."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.physics.breakage import (Breakage, bead_angles, broken_fraction, per_check_break_cdf,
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


def _kinked_chain(n, k, alpha, second=None):
    """n beads along x, bent by alpha at bead k (and by second=(bead, angle) further on), in the x-y plane."""
    phi, x = 0.0, [np.zeros(3)]
    for j in range(1, n):
        if j - 1 == k:
            phi += alpha
        if second is not None and j - 1 == second[0]:
            phi += second[1]
        x.append(x[-1] + L_SEG * np.array([math.cos(phi), math.sin(phi), 0.0]))
    return np.array(x)


def test_joint_angles_of_a_chain_bent_in_three_dimensions():
    """Every joint of a random 3-D chain, also across the periodic box and a tilted one, against
    the angle of the two bonds from their dot product (away from 0 and pi, where arccos is exact
    enough)."""
    rng = np.random.default_rng(11)
    n = 400
    steps = rng.normal(size=(n - 1, 3))
    steps *= L_SEG / np.linalg.norm(steps, axis=1, keepdims=True)
    x = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    a, b = steps[:-1], steps[1:]
    ref = np.arccos(np.einsum("ij,ij->i", a, b) / L_SEG**2)
    ok = (ref > 0.05) & (ref < np.pi - 0.05)
    box = (0.7, 0.6, 0.5, 0.25, 0.1, -0.15)
    H = np.array([[box[0], box[3], box[4]], [0.0, box[1], box[5]], [0.0, 0.0, box[2]]])
    wrapped = x - np.floor(x @ np.linalg.inv(H).T) @ H.T  # every bead into the box: bonds cross it
    for pos in (x, wrapped):
        got = bead_angles(pos, bonds, box)
        assert got[0] == 0.0 and got[-1] == 0.0
        assert np.allclose(got[1:-1][ok], ref[ok], atol=1e-9), np.abs(got[1:-1][ok] - ref[ok]).max()


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.5, 0.9])
def test_an_isolated_kink_reads_R_equals_l_over_alpha(alpha):
    """A bend concentrated at one bead is the paper's joint at that bead: R = l/alpha (not 2l/alpha)."""
    n, k = 7, 3
    x = _kinked_chain(n, k, alpha)
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    box = (10.0, 10.0, 10.0, 0.0, 0.0, 0.0)
    a = bead_angles(x, bonds, box)
    assert a[k] == pytest.approx(alpha, abs=1e-12) and np.allclose(np.delete(a, k), 0.0, atol=1e-12)
    R = L_SEG / alpha
    # breaks just above its radius, not just below; the cut is a bond of the kinked bead
    for rc, expected in ((1.01 * R, [k]), (0.99 * R, [])):
        crit = Breakage("critical", L_SEG, critical_radius=rc)
        joints, rows = crit.select(a, crit.strengths(n, None), bonds)
        assert list(joints) == expected
        if expected:
            assert k in bonds[rows[0]] and list(bonds[rows[0]]) == [k - 1, k]  # equal neighbours: lower bond


@pytest.mark.parametrize("alpha", [0.25, 0.6])
def test_a_held_kink_breaks_in_a_run_exactly_past_its_radius(tmp_path, alpha):
    """In a run: 7-bead fibres held still with one kink of angle alpha at bead 3 break there at the
    first check when R_c = 1.01 l/alpha, never when R_c = 0.99 l/alpha (R = l/alpha, not 2l/alpha)."""
    n_fib, n, k = 6, 7, 3
    chains = [_kinked_chain(n, k, alpha) + [0.2, 0.2 + 0.2 * f, 0.3] for f in range(n_fib)]
    topo = Topology.from_chains(chains, np.array([1.5, 0.2 + 0.2 * n_fib, 0.6]), 1e-7)
    for factor, expected in ((1.01, n_fib), (0.99, 0)):
        cfg = make_cfg("single-fibre", fibres__length="0.7 mm", flow__shear_rate="0 1/s", hydro__rotational_friction=False,
                       breakage__model="critical", breakage__critical_radius=f"{1e3 * factor * L_SEG / alpha!r} um",
                       run__timestep="1e-5 s", run__duration="0.002 s", run__output_interval="0.001 s")
        _, out, summary = run_sim(cfg, tmp_path / f"k{factor}", topology=topo,
                                  clamp="all")
        breaks = pd.read_csv(out / "breaks.csv")
        assert len(breaks) == expected
        if expected:
            assert np.all((breaks.joint_atom - 1) % n == k) and np.all(breaks.atom_b == breaks.joint_atom)
            assert breaks.radius_um.to_numpy() == pytest.approx(1e3 * L_SEG / alpha, rel=1e-5)  # 6 digits written
            assert breaks.time_s.max() <= 0.001 / 4 + 1e-12  # the first check


def test_the_cut_goes_toward_the_more_bent_neighbour_and_spares_its_neighbours():
    n = 9
    x = _kinked_chain(n, 4, 0.6, second=(5, 0.3))  # bead 4 bent 0.6 rad, bead 5 bent 0.3 rad
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    a = bead_angles(x, bonds, (10.0, 10.0, 10.0, 0.0, 0.0, 0.0))
    crit = Breakage("critical", L_SEG, critical_radius=0.3)  # both beads past l/R_c = 0.33
    joints, rows = crit.select(a, crit.strengths(n, None), bonds)
    assert list(joints) == [4] and list(bonds[rows[0]]) == [4, 5]  # one break, toward bead 5


@pytest.mark.parametrize("tilt", [0.0, 0.35, -0.6])
def test_a_kink_across_the_periodic_boundary_reads_the_same(tilt):
    """Wrapped into a tilted (Lees-Edwards) box, the kinked fibre straddles the boundary: same alpha, same cut."""
    n, k, alpha = 7, 3, 0.45
    x = _kinked_chain(n, k, alpha) + [0.6, 0.25, 0.1]  # crosses x = 1 and y = 0.3
    box = (1.0, 0.3, 0.3, tilt, 0.0, 0.0)
    xy = x.copy()
    ny = np.floor(xy[:, 1] / box[1])
    xy[:, 0] -= ny * tilt
    xy[:, 1] -= ny * box[1]
    xy[:, 0] -= np.floor(xy[:, 0] / box[0]) * box[0]
    assert np.ptp(xy[:, 0]) > 0.5 or np.ptp(xy[:, 1]) > 0.15  # really wrapped
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    a = bead_angles(xy, bonds, box)
    assert a == pytest.approx(bead_angles(x, bonds, (10.0, 10.0, 10.0, 0.0, 0.0, 0.0)), abs=1e-12)
    crit = Breakage("critical", L_SEG, critical_radius=1.01 * L_SEG / alpha)
    joints, rows = crit.select(a, crit.strengths(n, None), bonds)
    assert list(joints) == [k] and list(bonds[rows[0]]) == [k - 1, k]


def _three_point(tmp_path, n_fibres, load_rate, model, extra_cfg=None, name="tp", dt="1e-4 s", duration="0.5 s",
                 n_beads=3, x0=0.2, frozen=False, output="0.01 s"):
    """n_fibres fibres of n_beads (odd) loaded in three-point bending by a force growing linearly in
    time (load on the middle bead, half of it against each end bead); starting at x = x0."""
    chains = []
    for f in range(n_fibres):
        y, z = 0.1 + 0.15 * (f % 20), 0.1 + 0.15 * (f // 20)
        chains.append(np.column_stack([x0 + L_SEG * np.arange(n_beads), np.full(n_beads, y), np.full(n_beads, z)]))
    box = np.array([max(1.0, L_SEG * n_beads + 0.4), 0.15 * 20 + 0.2, 0.15 * (n_fibres // 20 + 1) + 0.2])
    topo = Topology.from_chains(chains, box, 1e-7)
    over = dict(fibres__length=f"{0.1 * n_beads:.1f} mm", fibres__youngs_modulus="1 GPa", flow__shear_rate="0 1/s",
                hydro__rotational_friction=False, breakage__model=model, run__duration=duration,
                run__output_interval=output, **(extra_cfg or {}))
    if dt:
        over["run__timestep"] = dt
    cfg = make_cfg("single-fibre", **over)
    nb, mid = n_beads, n_beads // 2
    mids = " ".join(str(nb * f + mid + 1) for f in range(n_fibres))
    ends = " ".join(f"{nb * f + 1} {nb * f + nb}" for f in range(n_fibres))
    # loads stop on broken fibres: the middle bead while it has both bonds, an end while it has one
    extra = [f"group mids id {mids}", f"group ends id {ends}",
             f"variable pmid atom {load_rate}*time*(i_seg==3)",
             f"variable pend atom -0.5*{load_rate}*time*(i_seg>0)*(i_seg<3)",
             "fix loadm mids addforce 0.0 v_pmid 0.0", "fix loade ends addforce 0.0 v_pend 0.0"]
    return run_sim(cfg, tmp_path / name, topology=topo, extra_commands=extra, clamp="all" if frozen else None)


EI_1GPA = 1e9 * math.pi * 0.019**4 / 64  # g-mm-s: uN mm^2


def _critical_load(Rc, n_beads=3):
    """Euler-Bernoulli three-point bending (an independent reference, not the model's joint
    convention): under the central load P on a span s the bending moment is M = P s/4, so the
    radius of curvature there, EI/M, reaches R_c at P = 4 EI/(R_c s). The span is the end beads'
    distance along x: 2 l cos(alpha/2) with alpha = l/R_c for three straight bonds; for more, the
    beam's s0 = (n-1) l shortened by its slopes theta(xi) = theta_end (1 - xi^2), theta_end = s0/(4 R_c):
    s = s0 (1 - 4 theta_end^2 / 15)."""
    if n_beads == 3:
        span = 2 * L_SEG * math.cos(L_SEG / Rc / 2)
    else:
        s0 = (n_beads - 1) * L_SEG
        span = s0 * (1 - 4 * (s0 / (4 * Rc)) ** 2 / 15)
    return 4 * EI_1GPA / (Rc * span)


@pytest.mark.parametrize("n_beads,Rc,x0", [(5, 0.4, 0.2), (7, 0.6, 0.2), (5, 0.3, 0.95)])
def test_three_point_bending_breaks_at_the_beam_theory_load(tmp_path, n_beads, Rc, x0):
    """Longer fibres, other radii, and fibres across the periodic boundary (x0 = 0.95 in a 1 mm box):
    the middle joint breaks when beam theory's curvature under the load reaches 1/R_c."""
    t_c = 8.0  # slow loading: the viscous lag of the free beads (~0.15 s at 7 beads) is a small part of it
    rate = _critical_load(Rc, n_beads) / t_c
    sim, out, summary = _three_point(tmp_path, 6, rate, "critical", {"breakage__critical_radius": f"{Rc * 1e3} um"},
                                     n_beads=n_beads, x0=x0, duration="8.6 s", output="0.2 s")
    breaks = pd.read_csv(out / "breaks.csv")
    mid = n_beads // 2
    assert len(breaks) == 6 and breaks.fibre.nunique() == 6
    assert np.all((breaks.joint_atom - 1) % n_beads == mid)  # the loaded joint
    assert np.all(breaks.atom_a == breaks.joint_atom - 1)  # equally bent neighbours: the lower bond
    assert np.all(breaks.radius_um <= Rc * 1e3) and np.all(breaks.radius_um > 0.98 * Rc * 1e3)
    assert breaks.time_s.min() == pytest.approx(t_c, rel=0.03)


def test_critical_breaks_exactly_past_the_radius_and_conserves_length(tmp_path):
    """The joint angle reaches l/R_c at the load beam theory gives (quasi-static three-point bending)."""
    Rc = 0.25
    rate = _critical_load(Rc) / 0.3  # reach it at t = 0.3 s
    sim, out, summary = _three_point(tmp_path, 10, rate, "critical", {"breakage__critical_radius": f"{Rc * 1e3} um"})
    breaks = pd.read_csv(out / "breaks.csv")
    assert list(breaks.columns) == ["time_s", "fibre", "atom_a", "atom_b", "joint_atom", "radius_um"]
    assert len(breaks) == 10 and breaks.fibre.nunique() == 10  # one break per fibre, at its one joint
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
    # the threshold l/R_c; not the jump of a joint whose angle a cut removes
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
    """Each 3-bead fibre has one joint and breaks once, at its strength: CDF 1 - P(r)."""
    Rmin, Rmax, m = 0.119, 0.371, 15.0
    breaks, sim = _ks_radii(tmp_path, "ks")
    assert breaks.fibre.nunique() == len(breaks) == 200
    r = breaks.radius_um.to_numpy() * 1e-3

    def cdf(x):
        return 1.0 - broken_fraction(x, Rmin, Rmax, m)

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


def _frozen_kinks(tmp_path, name, output, n=300, radius=0.25, sampling="per_check", seed=5):
    """n 3-bead fibres held still (no flow, forces zeroed) with their joint at ``radius``; without
    flow the joints are checked four times per output interval."""
    Rmin, Rmax, m = 0.119, 0.371, 2.05
    alpha = L_SEG / radius
    chains = []
    for f in range(n):
        y, z = 0.1 + 0.15 * (f % 20), 0.1 + 0.15 * (f // 20)
        chains.append(np.array([[0.2, y, z], [0.2 + L_SEG, y, z],
                                [0.2 + L_SEG * (1 + math.cos(alpha)), y + L_SEG * math.sin(alpha), z]]))
    box = np.array([1.0, 0.15 * 20 + 0.2, 0.15 * (n // 20 + 1) + 0.2])
    cfg = make_cfg("single-fibre", fibres__length="0.3 mm", fibres__youngs_modulus="1 GPa", flow__shear_rate="0 1/s",
                   hydro__rotational_friction=False, breakage__model="probabilistic", breakage__sampling=sampling,
                   breakage__m=m, run__timestep="1e-4 s", run__duration="1.0 s", run__output_interval=output,
                   run__seed=seed)
    sim, out, _ = run_sim(cfg, tmp_path / name, topology=Topology.from_chains(chains, box, 1e-7),
                          clamp="all")
    p = float(broken_fraction(radius, Rmin, Rmax, m))
    return pd.read_csv(out / "breaks.csv"), sim.model.breakage_every * sim.model.dt, p


def test_per_check_breaks_follow_their_prediction_and_the_check_interval(tmp_path):
    """A joint held at R breaks at each check with eq. 17's P(R): after a geometric number of checks
    (per_check_break_cdf), so the time to break scales with the check interval."""
    means = {}
    for out in ("0.04 s", "0.16 s"):
        breaks, every, p = _frozen_kinks(tmp_path, f"pc{out[:4]}", out)
        checks = np.rint(breaks.time_s.to_numpy() / every).astype(int)
        n_checks = int(round(1.0 / every))
        assert every > 0 and checks.min() >= 1
        # observed counts per check against the prediction, pooled into bins of >= 10 expected
        pred = np.diff(np.concatenate([[0.0], per_check_break_cdf(np.full(n_checks, 0.25), 0.119, 0.371, 2.05)]))
        assert pred.sum() > 0.99
        obs = np.bincount(checks - 1, minlength=n_checks)[:n_checks]
        edges = [0]
        acc = 0.0
        for i, e in enumerate(pred * 300):
            acc += e
            if acc >= 10:
                edges.append(i + 1)
                acc = 0.0
        edges[-1] = n_checks
        o = np.add.reduceat(obs, edges[:-1])
        e = np.add.reduceat(pred * 300, edges[:-1])
        chi2 = float(np.sum((o - e) ** 2 / e))
        assert stats.chi2.sf(chi2, len(o) - 1) > 1e-3, (o, e)
        assert len(breaks) == pytest.approx(300 * pred.sum(), abs=4 * math.sqrt(300 * 0.01) + 2)
        means[out] = breaks.time_s.mean()
        assert means[out] == pytest.approx(every / p, rel=0.2)  # geometric mean: every / P
    # four times the interval: four times the time to break (per-joint strengths would not care)
    assert means["0.16 s"] / means["0.04 s"] == pytest.approx(4.0, rel=0.25)


def test_per_joint_strengths_do_not_depend_on_the_check_interval(tmp_path):
    """Held at R, a fraction P(R) breaks at the first check and no more, whatever the interval."""
    counts = []
    for out in ("0.04 s", "0.16 s"):
        breaks, every, p = _frozen_kinks(tmp_path, f"pj{out[:4]}", out, sampling="per_joint")
        assert np.all(breaks.time_s <= every + 1e-9)
        counts.append(len(breaks))
        assert len(breaks) == pytest.approx(300 * p, abs=3.5 * math.sqrt(300 * p * (1 - p)))
    assert counts[0] == counts[1]  # the same strengths (same seed)
