"""Hard cases for the implicit step (issue 9), at time steps far beyond the explicit stability
limits: each case runs stably and keeps its physics, or stops with a message that says what to
change.

- every joint of a fibre bent to the packing limit (0.5 rad), then released in shear;
- two fibres driven head-on at 10x the paper's shear rate;
- cells of one- and two-segment fragments (spheres and the two-bead special case);
- a fibre spanning five box heights, which meets its own periodic images as it turns;
- a thousand strain units of shear, through a thousand box flips;
- a user time step 2x above the implicit scheme's accuracy bound (warned, still accurate)."""

import math

import numpy as np
import pandas as pd
import pytest

from conftest import fibre_angle_xy, make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump
from fibrelammps.analysis.rotation import tumbling_period
from fibrelammps.physics.breakage import bead_angles
from fibrelammps.physics.hydro import jeffery_period
from fibrelammps.scenes.base import Topology

L_SEG = 0.1
D = 0.019
IMPLICIT = dict(numerics__integrator="implicit")


def zigzag(n, alpha, start):
    """A planar chain (x-y plane) whose joints all bend by ``alpha``, alternately left and right."""
    x = [np.asarray(start, dtype=float)]
    heading = alpha / 2
    for k in range(n - 1):
        x.append(x[-1] + L_SEG * np.array([math.cos(heading), math.sin(heading), 0.0]))
        heading += -alpha if k % 2 == 0 else alpha
    return np.array(x)


@pytest.mark.parametrize("dt,strain", [("2.5e-4 s", 0.02), ("1e-3 s", 0.05)])
def test_every_joint_at_the_packing_limit_relaxes_in_shear(tmp_path, dt, strain):
    """A 12-segment fibre with all 10 joints bent to 0.5 rad (the packing limit), released in shear
    at 5-20x the explicit bending limit: the largest joint angle falls at every output and the fibre
    comes straight as the explicit reference does (within 0.01 rad per joint at 0.01 s, where the
    reference's joints are still a few hundredths of a radian bent). The bonds stretch under the
    release (the explicit run: below 2 %); at 20x the limit the first linearised step overshoots to
    a few per cent (measured 3.3 %), which the next steps take back."""
    n = 12
    x0 = zigzag(n, 0.5, [0.5, 0.6, 0.6])
    topo = Topology.from_chains([x0], np.array([2.0, 1.2, 1.2]), 1e-7)
    base = dict(fibres__length=f"{0.1 * n:.1f} mm", run__duration="0.01 s", run__output_interval="0.001 s")
    runs = {}
    for name, over in [("explicit", dict(numerics__integrator="explicit")), ("implicit", dict(run__timestep=dt, **IMPLICIT))]:
        cfg = make_cfg("single-fibre", **base, **over)
        sim, out, summary = run_sim(cfg, tmp_path / name, topology=topo)
        assert summary["status"] == "complete" and summary["max_bond_strain"] < (strain if over else 0.02)
        pos = read_dump(out / "traj.lammpsdump").positions()
        bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
        runs[name] = np.array([bead_angles(p, bonds, (10.0, 10.0, 10.0, 0.0, 0.0, 0.0))[1:-1] for p in pos])
        if name == "implicit":
            assert sim.model.dt > 4 * sim.model.timestep.explicit_limits["bending"]
    a = runs["implicit"]
    assert np.all(np.diff(a.max(axis=1)) < 0), a.max(axis=1)
    assert a[0].min() == pytest.approx(0.5, abs=1e-6)
    assert np.max(np.abs(a[-1] - runs["explicit"][-1])) < 0.01
    assert a[-1].max() < 0.1


def test_head_on_at_ten_times_the_shear_rate(tmp_path):
    """Two 1 mm fibres crossing at right angles (one along the flow, one along the vorticity) are
    driven head-on by 50 mN (about the largest pair loads of the dense cell at A = 250 mN) on their
    crossing segments, in a shear of 166.5 1/s (10x the paper's), at A = 500 mN and G dt = 4e-3 (13x
    the explicit contact limit). The contact takes up the push (a pair force above half of it) and
    holds: never below 0.8 D. (The pressed crossing then rolls off sideways as the shear slides it:
    no steady balance to compare with.)"""
    n, push = 10, 5.0e4  # uN
    s = L_SEG * (np.arange(n) - (n - 1) / 2)  # the crossing is mid-segment on both fibres
    up = np.column_stack([np.full(n, 0.7), np.full(n, 0.6 + 1.5 * D), 0.6 + s])
    lo = np.column_stack([0.7 + s, np.full(n, 0.6 - 1.5 * D), np.full(n, 0.6)])
    topo = Topology.from_chains([up, lo], np.array([2.0, 1.5, 1.5]), 1e-7)
    G = 166.5
    dt = 4e-3 / G
    cfg = make_cfg("couette", fibres__length="1 mm", flow__shear_rate=f"{G} 1/s", contact__A="500 mN",
                   run__timestep=f"{dt!r} s", run__duration=f"{400 * dt!r} s", run__output_interval=f"{20 * dt!r} s",
                   **IMPLICIT)
    extra = ["group upmid id 5 6", "group lomid id 15 16",
             f"fix pushdown upmid addforce 0.0 {-push / 2!r} 0.0", f"fix pushup lomid addforce 0.0 {push / 2!r} 0.0"]
    sim, out, summary = run_sim(cfg, tmp_path / "head_on", topology=topo, extra_commands=extra)
    assert sim.model.dt > 10 * sim.model.timestep.explicit_limits["contacts"]
    c = pd.read_csv(out / "contacts.csv")
    assert (c.min_between_D >= 0.8).all(), c.min_between_D.min()
    assert c.max_pair_force_uN.max() > push / 2
    assert summary["status"] == "complete" and summary["max_bond_strain"] < 0.05


@pytest.mark.parametrize("length,count", [("0.1 mm", 400), ("0.2 mm", 200)])
def test_cells_of_one_and_two_segment_fragments(tmp_path, length, count):
    """Spheres (one-segment fragments: a bead without bonds) and two-bead fragments (one segment
    owned by both beads) packed at 30 wt% and sheared at G dt = 4e-3: contacts hold."""
    cfg = make_cfg("couette", fibres__count=count, fibres__length=length, contact__A="500 mN",
                   run__timestep="2.4e-4 s", run__duration="0.05 s", run__output_interval="0.01 s", **IMPLICIT)
    sim, out, summary = run_sim(cfg, tmp_path / "frag")
    c = pd.read_csv(out / "contacts.csv")
    assert (c.min_between_D >= 0.8).all() and (c.min_image_D >= 0.8).all(), c
    assert summary["status"] == "complete"



def _fragment_cell(tmp_path, name, dt, seed, step_checks="auto"):
    """200 two-bead fragments (0.2 mm) at 30 wt%, A = 500 mN, sheared 0.3 s: the end state of a
    cell that broke down to its shortest pieces, where pairs turn and rock on each other fastest."""
    cfg = make_cfg("couette", fibres__count=200, fibres__length="0.2 mm", contact__A="500 mN", run__seed=seed,
                   run__timestep=dt, run__duration="0.3 s", run__output_interval="0.01 s",
                   numerics__step_displacement=step_checks, **IMPLICIT)
    return run_sim(cfg, tmp_path / name)


@pytest.mark.parametrize("dt", ["2.4e-4 s", "4.8e-4 s"])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_sheared_cell_of_fragments_never_lets_a_pair_through(tmp_path, dt, seed):
    """The many-body case of the test below: 200 two-bead fragments packed at 30 wt% and sheared
    for 0.3 s (1250 or 625 steps) at 2.4e-4 and 4.8e-4 s. With the step's checks (the adaptive
    step and its end-of-step contact check, the default) every output keeps every pair above 0.6 D
    and none below D/2, and the run completes. Without them (``numerics.step_displacement =
    off``, the next test) the same cell at 4.8e-4 s stops: a pair went into its partner, the law
    threw it apart, and a bond stretched past l_max (measured: 3 of 4 such runs over both steps
    and seeds stopped)."""
    sim, out, summary = _fragment_cell(tmp_path, "checked", dt, seed)
    assert summary["status"] == "complete"
    c = pd.read_csv(out / "contacts.csv")
    assert (c.min_between_D >= 0.6).all() and (c["n_pairs_below_0.5D"] == 0).all(), c.min_between_D.min()
    assert c.n_contacts.min() > 200  # a dense cell: every fragment in contact, on average


def test_without_the_step_checks_the_fragment_cell_breaks_down(tmp_path):
    """The control of the test above (so that it keeps testing a case that needs the checks): the
    same cell at 4.8e-4 s, seed 1, with the step as set and no end-of-step check, does not hold its
    contacts. The run stops with LAMMPS' message and the advice of the diagnosis."""
    from fibrelammps.diagnosis import SimulationUnstable

    with pytest.raises(SimulationUnstable, match="LAMMPS stopped|past l_max|D/2"):
        _fragment_cell(tmp_path, "unchecked", "4.8e-4 s", 1, step_checks="off")


@pytest.mark.parametrize("push", [2.5e4, 5.0e4])
def test_a_two_bead_fragment_pushed_onto_another_never_passes_through(tmp_path, push):
    """Two two-bead fragments side by side in one plane (the upper tilted: its far end 1.6 D
    above the lower's centre line, its near end 1.2 D), the upper's far bead pushed down at
    5-10 % of A, no flow, at 2.4e-4 s. The pieces come within the contact range and the upper
    one turns and slides off: never closer than 0.9 D, the contact carrying it at every output.

    Two failures this case found in the paper cell's fragments (a run stopped at 0.18 s and
    another at 0.22 s with a bond 1.1 mm long): (i) the contact style's cell list lost every pair
    once the pieces' centres spread over a round-off width along one axis (here: all at x = 0.6
    mm; the cell index overflowed an int), and the fragments went through each other (distance
    4e-16 D at 5 % of A); (ii) within one step the linearised contact holds the closest points
    where they stood, so a piece that turns on its partner can go past D/2 into it, where the law
    pushes with up to A e^(2B) = 27 N. The fix's end-of-step check now finds such a step and the
    adaptive step runs it again in sub-steps (at 10 % of A it does: counted in summary.json)."""
    lo = np.array([[0.55, 0.6, 0.6], [0.65, 0.6, 0.6]])
    up = np.array([[0.55, 0.6 + 1.2 * D, 0.6], [0.65, 0.6 + 1.6 * D, 0.6]])
    topo = Topology.from_chains([up, lo], np.array([1.2, 1.2, 1.2]), 1e-7)
    dt = 2.4e-4
    cfg = make_cfg("couette", fibres__length="0.2 mm", flow__shear_rate="0 1/s", contact__A="500 mN",
                   run__timestep=f"{dt!r} s", run__duration=f"{10 * dt!r} s", run__output_interval=f"{dt!r} s",
                   **IMPLICIT)
    sim, out, summary = run_sim(cfg, tmp_path / "dumbbells", topology=topo,
                                extra_commands=["group upfar id 2", f"fix push upfar addforce 0.0 {-push!r} 0.0"])
    c = pd.read_csv(out / "contacts.csv")
    assert summary["status"] == "complete"
    assert (c.min_between_D >= 0.9).all(), c.min_between_D.tolist()
    assert (c.n_contacts.iloc[:4] > 0).all(), c.n_contacts.tolist()  # in contact while it slides off
    if push > 4e4:
        assert summary["steps_run_again_overlap"] >= 1

def test_a_fibre_spanning_five_box_heights_meets_its_images(tmp_path):
    """A 2.5 mm fibre in the shear plane at 26 deg to the gradient, in a cell 0.45 mm high: it spans
    five heights, its periodic images are parallel lines 0.2 mm away, and the shear (Lees-Edwards)
    brings them in as it turns (after ~0.25 s). At G dt = 4e-3 the fibre meets its images (within
    the contact cutoff, 2.5 D; at this light load the soft tail of eq. 14 holds them there) and
    never comes within 0.8 D of them."""
    n = 25
    th = math.acos(5 * 0.45 / (n * L_SEG))
    s = L_SEG * (np.arange(n) - (n - 1) / 2)
    x0 = np.column_stack([1.5 + s * math.sin(th), 0.225 + s * math.cos(th), np.full(n, 0.25)])
    topo = Topology.from_chains([x0], np.array([3.0, 0.45, 0.5]), 1e-7)
    cfg = make_cfg("couette", fibres__length="2.5 mm", contact__A="500 mN", run__timestep="2.4e-4 s",
                   run__duration="0.4 s", run__output_interval="0.01 s", **IMPLICIT)
    sim, out, summary = run_sim(cfg, tmp_path / "span", topology=topo)
    c = pd.read_csv(out / "contacts.csv")
    assert c.min_image_D.min() < 2.5 and c.n_contacts.max() > 0, "the fibre never met its images"
    assert (c.min_image_D >= 0.8).all(), c.min_image_D.min()
    assert summary["status"] == "complete" and summary["max_bond_strain"] < 0.05


def test_a_thousand_strain_units_through_box_flips(tmp_path):
    """A rigid 6-segment fibre in the shear plane for 1000 strain units at G dt = 0.02 (50,000
    steps, ~1000 box flips): its tumbling period stays Jeffery's (within 3 %, the first and the last
    periods alike) and it stays in the shear plane (a numerical drift out of the orbit would show)."""
    n, G = 6, 16.65
    dt = 0.02 / G
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", fibres__initial_angle="80 deg",
                   run__timestep=f"{dt!r} s", run__duration=f"{1000 / G!r} s", run__output_interval=f"{5 * dt!r} s",
                   **IMPLICIT)
    sim, out, summary = run_sim(cfg, tmp_path / "long")
    assert summary["status"] == "complete"
    d = read_dump(out / "traj.lammpsdump")
    pos = d.positions()
    t = np.arange(len(pos)) * 5 * dt
    phi = fibre_angle_xy(pos)
    expected = jeffery_period(n, L_SEG, D, G)
    half = len(t) // 2
    first = tumbling_period(t[:half], phi[:half])
    last = tumbling_period(t[half:], phi[half:])
    assert first == pytest.approx(expected, rel=0.03) and last == pytest.approx(expected, rel=0.03)
    ends = pos[:, -1] - pos[:, 0]
    assert np.max(np.abs(ends[:, 2])) < 1e-3 * n * L_SEG


def test_a_step_twice_the_accuracy_bound_is_warned_and_stays_accurate(tmp_path):
    """run.timestep at 2x the implicit scheme's accuracy bound (numerics.max_strain_per_step / G):
    the run says so (naming run.timestep and the bound) and goes on; its Jeffery period is within
    1 % (the bound is conservative: test_implicit.py holds 3 % up to 30x)."""
    n, G = 6, 16.65
    cfg0 = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", **IMPLICIT)
    from fibrelammps.engine import scene_model

    bound = scene_model(cfg0).timestep.limits["accuracy: G*dt"]
    dt = 2 * bound
    T = jeffery_period(n, L_SEG, D, G)
    cfg = make_cfg("single-fibre", fibres__length=f"{0.1 * n:.1f} mm", fibres__initial_angle="90 deg",
                   run__timestep=f"{dt!r} s", run__duration=f"{0.6 * T!r} s", run__output_interval=f"{20 * dt!r} s",
                   **IMPLICIT)
    with pytest.warns(UserWarning, match=r"run\.timestep = .* exceeds the accuracy limit"):
        sim, out, summary = run_sim(cfg, tmp_path / "warned")
    assert any("accuracy limit" in m and "run.timestep" in m for m in summary["messages"])
    assert summary["status"] == "complete"
    pos = read_dump(out / "traj.lammpsdump").positions()
    t = np.arange(len(pos)) * 20 * dt
    assert tumbling_period(t, fibre_angle_xy(pos)) == pytest.approx(T, rel=0.01)


def _pressed_crossing(tmp_path, dt, newton, push, name):
    """Two 0.6 mm fibres crossing at right angles 2 D apart at rest (within the contact cutoff), pressed together by
    ``push`` (uN, on the two beads of each fibre's crossing segment, so that the contact takes
    it without bending either fibre): the centre-line distance at every step."""
    n = 6
    s = L_SEG * (np.arange(n) - (n - 1) / 2)
    up = np.column_stack([np.full(n, 0.6), np.full(n, 0.6 + D), 0.6 + s])
    lo = np.column_stack([0.6 + s, np.full(n, 0.6 - D), np.full(n, 0.6)])
    topo = Topology.from_chains([up, lo], np.array([1.2, 1.2, 1.2]), 1e-7)
    cfg = make_cfg("couette", fibres__length="0.6 mm", flow__shear_rate="0 1/s", contact__A="500 mN",
                   hydro__rotational_friction=False, run__timestep=f"{dt!r} s", run__duration=f"{10 * dt!r} s",
                   run__output_interval=f"{dt!r} s", numerics__contact_newton=newton,
                   numerics__step_displacement="off", **IMPLICIT)  # the one large step itself
    extra = ["group upmid id 3 4", "group lomid id 9 10",
             f"fix pushdown upmid addforce 0.0 {-push / 2!r} 0.0", f"fix pushup lomid addforce 0.0 {push / 2!r} 0.0"]
    sim, out, summary = run_sim(cfg, tmp_path / name, topology=topo, extra_commands=extra)
    c = pd.read_csv(out / "contacts.csv")
    return c.min_between_D.to_numpy(), summary


@pytest.mark.parametrize("push_over_A", [0.1, 0.4, 1.2])
def test_a_large_step_presses_a_contact_to_its_balance_without_overshoot(tmp_path, push_over_A):
    """A crossing pressed shut by a steady push comes to rest where the contact force balances it,
    F(d_eq) = push (eq. 14, shifted at d_cut: an independent root here). A step of 1e-3 s would
    carry the fibres 5-60 D towards each other (the explicit contact limit is ~1e-6 s). With the
    contact iterations (the default) the first step lands on d_eq from above and stays there.
    The control, the linearised step alone, takes the pair past its balance, where the
    exponential law pushes far harder than its tangent said: it overshoots, or the fibres pass
    through each other, or the run stops."""
    from scipy.optimize import brentq

    from fibrelammps.diagnosis import SimulationUnstable

    A, B = 5.0e5, 2.0
    d_cut = D * (1.0 + math.log(1.0 / 2.5e-3) / (2.0 * B))
    law = lambda d: A * (math.exp(-B * (2 * d / D - 2)) - math.exp(-B * (2 * d_cut / D - 2)))
    push = push_over_A * A
    d_eq = brentq(lambda d: law(d) - push, 0.2 * D, d_cut) / D
    dist, summary = _pressed_crossing(tmp_path, 1e-3, 8, push, "newton")
    assert summary["implicit_solver"]["contact_newton_iterations"] > 0
    # the iterations stop when the force is within 0.2 max(F, A) of its line
    # (numerics.contact_newton_tolerance): ln(1 + 0.2 max(F, A)/F)/(2B) D of the balance at most
    # (0.27 D at 0.1 A, 0.05 D at 1.2 A); the next steps settle on it
    slack = math.log(1.0 + 0.2 * max(push, A) / push) / (2 * B)
    assert dist[1:].min() > d_eq - slack - 0.005, (dist[:6], d_eq)
    assert np.abs(dist[3:] - d_eq).max() < 0.005, (dist[:6], d_eq)
    try:
        plain, _ = _pressed_crossing(tmp_path, 1e-3, 0, push, "plain")
    except SimulationUnstable:
        return
    assert plain[1:].min() < d_eq - 0.4 or np.isinf(plain[1:]).any(), (plain[:6], d_eq)
