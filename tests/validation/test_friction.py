"""Coulomb friction (eq. 15) as the couette scene runs it: the regularisation the explicit update
needs is passed, so a sticking contact creeps without chattering and a steadily sliding pair
carries the Coulomb force mu_f |F_N|."""

import math

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.scenes.base import Topology

L_SEG, D, MU = 0.1, 0.019, 0.3
A = 25000.0  # uN
LOAD = 1000.0  # uN pressing the upper fibre onto the lower one


def _crossing(tmp_path, name, drive, stabilised=True, steps=600):
    """A 4-bead fibre along z lies across a held one-segment fragment along x (two beads: one piece,
    so the contact never passes a joint of the lower body), pressed down by LOAD and pulled along x by
    ``drive`` (uN in all); returns (dt, zeta, per-step x velocity of the upper fibre, mm/s)."""
    e_cut = 1 / 400  # contact.cutoff: the force is shifted by A e_cut
    d0 = D * (1 + math.log(A / (LOAD + A * e_cut)) / 4)  # where the (shifted) eq. 14 balances the load
    lower = np.column_stack([0.4 + L_SEG * np.arange(2), np.full(2, 0.5), np.full(2, 0.5)])
    # the crossing lies mid-segment on both fibres (one segment pair, lever weights 1/2)
    # (the upper fibre is centred on it: no torque)
    upper = np.column_stack([np.full(4, 0.45), np.full(4, 0.5 + d0), 0.35 + L_SEG * np.arange(4)])
    topo = Topology.from_chains([lower, upper], np.array([1.0, 1.0, 1.0]), 1e-7)
    cfg = make_cfg("couette", fibres__length="0.5 mm", flow__shear_rate="0 1/s", hydro__rotational_friction=False,
                   contact__A=f"{A} uN", contact__friction=MU, run__duration="0.1 s", run__output_interval="0.1 s")
    from fibrelammps.engine import scene_model

    dt = scene_model(cfg).dt
    cfg = make_cfg("couette", fibres__length="0.5 mm", flow__shear_rate="0 1/s", hydro__rotational_friction=False,
                   contact__A=f"{A} uN", contact__friction=MU, run__duration=f"{steps * dt!r} s",
                   run__output_interval=f"{steps * dt!r} s", run__timestep=f"{dt!r} s")
    extra = ["group upper id 3:6",
             # the load on the two beads of the contact segment (no bending: |F_N| = LOAD throughout)
             "group upmid id 4 5", f"fix press upmid addforce 0.0 {-LOAD / 2!r} 0.0",
             f"fix pull upper addforce {drive / 4!r} 0.0 0.0",
             "compute vup upper reduce ave vx", "variable vup equal c_vup",
             'fix vlog all print 1 "${vup}" file vx.txt screen no']
    if not stabilised:  # the same contact without the per-contact regularisation (the old template)
        extra += [f"pair_style fibre/contact {A!r} 2.0 {D!r} {MU!r} {D * (1 + math.log(1 / 2.5e-3) / 4)!r} 0.11 ext {0.5 - D / (2 * L_SEG)!r} shift yes",
                  "pair_coeff * *"]
    sim, out, _ = run_sim(cfg, tmp_path / name, topology=topo, extra_commands=extra, clamp=[1, 2])
    v = np.loadtxt(out / "vx.txt", comments="#")
    return dt, sim.model.drag.zeta, v


def _flips(v):
    """Sign changes from step to step."""
    s = np.sign(v)
    return int(np.sum(s[1:] * s[:-1] < 0))


def _chatter(v):
    """Fraction of steps at which the change of v reverses (1 for a period-2 oscillation)."""
    dv = np.diff(v)
    return float(np.mean(np.sign(dv[1:]) * np.sign(dv[:-1]) < 0))


def _regularised(v, zeta):
    """The style's friction law at speed v: mu |F_N| v / sqrt(v^2 + vreg^2), vreg = 2 mu |F_N| (g_i + g_j)/zeta
    with g = (1-w)^2 + w^2 = 1/2 on each fibre at w = 1/2."""
    vreg = 2 * MU * LOAD * 1.0 / zeta
    return MU * LOAD * v / np.sqrt(v**2 + vreg**2)


def test_sticking_contact_creeps_without_chatter(tmp_path):
    """Below the Coulomb limit the explicit update cannot hold the contact still: it creeps at the
    regularised (viscous) friction, steadily, without a sign flip."""
    drive = 0.5 * MU * LOAD  # below the Coulomb limit
    dt, zeta, v = _crossing(tmp_path, "stick", drive)
    assert _flips(v[1:]) == 0 and np.all(v[1:] > 0)
    late = v[200:]
    assert np.std(np.diff(late)) < 1e-4 * late.mean()  # a smooth creep
    f_t = drive - 4 * zeta * late  # the friction that holds the upper fibre back
    assert np.all(f_t > 0) and np.all(f_t < MU * LOAD)
    assert f_t == pytest.approx(_regularised(late, zeta), rel=0.03)
    # the same contact without the regularisation chatters: the velocity first flips sign from step
    # to step, then the friction oscillates with period two
    _, _, v_raw = _crossing(tmp_path, "stick_raw", drive, stabilised=False)
    assert _flips(v_raw[1:20]) > 0
    assert _chatter(v_raw[20:200]) > 0.9 and np.std(np.diff(v_raw[20:200])) > 1e-3 * np.abs(v_raw[20:200]).mean()


def test_steadily_sliding_pair_carries_the_coulomb_force(tmp_path):
    """Pulled hard, the upper fibre slides at v = (F_drive - F_T)/(4 zeta), F_T -> mu_f |F_N|."""
    zeta = 3 * math.pi * 200.0 * L_SEG  # uN s/mm, 200 Pa s
    # vreg_eff = 2 mu |F_N| (g_i + g_j)/zeta <= 3 mu |F_N|/zeta here (g <= 1 on the lower piece, 1/2 on
    # the upper): slide at 10 times that (F_T > 0.995 mu |F_N|)
    v_target = 10 * 3 * MU * LOAD / zeta
    drive = MU * LOAD + 4 * zeta * v_target
    dt, zeta_run, v = _crossing(tmp_path, "slide", drive, steps=100)
    assert zeta_run == pytest.approx(zeta)
    # the crossing point moves from w = 1/2 by v dt ~ 0.9 um per step: steps 10-80 stay on the piece
    assert v_target * dt * 80 < 0.085
    late = v[10:80]
    assert _flips(v[1:]) == 0 and _chatter(late) < 0.1
    f_t = drive - 4 * zeta * late
    assert np.std(f_t) < 0.02 * MU * LOAD
    assert f_t == pytest.approx(MU * LOAD, rel=0.01)
