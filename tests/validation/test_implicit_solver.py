"""The implicit step's optional preconditioner (fix fibre/implicit ``precondition sgs``: a
symmetric block Gauss-Seidel sweep over the chains) in a dense cell full of contacts, against
the chains' own solves (``precondition jacobi``, the default) converged far past the
step's tolerance: the same displacement, and fewer iterations.

A preconditioner that is not symmetric positive definite breaks conjugate gradients (no
convergence at 1e-10, or a wrong step); one that does not see the contacts takes as many
iterations as the chains' own solves."""

import re

import numpy as np
import pytest

from conftest import make_cfg, run_sim
from fibrelammps.analysis.dump import read_dump

# the dense cell of test_implicit.py (60 fibres of 0.6 mm) at the smallest paper A, from its
# packed start: contacts everywhere
# (unsettled, and the linearised step alone: the contact iterations' threshold would make the
# compared steps depend on the solve's path)
# (the relative residual alone: numerics.solve_error would stop the tight solves early)
DENSE = dict(fibres__count=60, fibres__length="0.6 mm", contact__A="250 mN", numerics__integrator="implicit",
             run__seed=7, numerics__settle_time="0 s", numerics__contact_newton=0, numerics__solve_error="off")


def _run(tmp_path, name, precondition, tol, steps, dt="2.5e-4 s", **over):
    """Run the dense cell ``steps`` steps with the given preconditioner and CG tolerance; the
    displacement of every bead over the run and the solver's statistics."""
    from fibrelammps.engine import Simulation

    dt_s = float(dt.split()[0])
    cfg = make_cfg("couette", run__timestep=dt, run__duration=f"{steps * dt_s} s",
                   run__output_interval=f"{steps * dt_s} s", numerics__implicit_tolerance=tol, **{**DENSE, **over})
    # the driver's own fix line, with the preconditioner named
    text = Simulation(cfg, run_dir=tmp_path / f"{name}-render", progress=False).render_input()
    line = re.search(r"^fix\s+drag\s.*fibre/implicit.*$", text, flags=re.M).group(0)
    extra = ["unfix drag", f"{line} precondition {precondition}"]
    sim, out, summary = run_sim(cfg, tmp_path / name, extra_commands=extra)
    pos = read_dump(out / "traj.lammpsdump").positions()
    return pos[-1] - pos[0], summary["implicit_solver"]


def test_the_sweep_gives_the_converged_step(tmp_path):
    """One step from the packed start (cold CG): the sweep at the step's tolerance 1e-4 gives the
    displacement of the chains' own solves converged to 1e-10 to the error that tolerance allows
    (measured 5.5e-4 of the step; the chains' own solves at 1e-4: 7.4e-4); converged to 1e-10,
    the two agree to 3.3e-9, in 52 iterations against 98."""
    ref, ref_stats = _run(tmp_path, "ref", "jacobi", 1e-10, 1)
    sgs, sgs_stats = _run(tmp_path, "sgs", "sgs", 1e-4, 1)
    tight, tight_stats = _run(tmp_path, "tight", "sgs", 1e-10, 1)
    scale = np.linalg.norm(ref)
    assert np.max(np.linalg.norm(ref, axis=1)) > 1e-4  # the beads did move (mm)
    err = np.linalg.norm(sgs - ref) / scale
    assert 0 < err < 2e-3, err
    assert np.linalg.norm(tight - ref) / scale < 1e-7
    # and the sweep converged in fewer iterations at 1e-10 too
    assert tight_stats["max_iterations"] < 0.7 * ref_stats["max_iterations"], (tight_stats, ref_stats)


def test_the_sweep_halves_the_iterations_in_a_dense_cell(tmp_path):
    """20 steps of 2.5e-4 s from the packed start (seed 7) at tolerance 1e-4: the sweep's mean
    iterations per step are at most 0.7 of the chains' own solves' (measured: 10.6 against 18.25,
    0.58; seed 11: 10.8 against 19.35)."""
    d_j, jac = _run(tmp_path, "jacobi", "jacobi", 1e-4, 20)
    d_s, sgs = _run(tmp_path, "sgs", "sgs", 1e-4, 20)
    assert jac["steps"] == sgs["steps"] == 20
    assert sgs["mean_iterations"] <= 0.7 * jac["mean_iterations"], (sgs, jac)
    # the same trajectory, to the tolerance (amplified over 20 steps by the contacts)
    assert np.linalg.norm(d_s - d_j) / np.linalg.norm(d_j) < 1e-2


@pytest.mark.parametrize("dt", ["1e-4 s", "5e-4 s"])
def test_the_displacement_error_rule_bounds_the_step_error(tmp_path, dt):
    """numerics.solve_error stops the solve once |r| <= zeta min(ETA |delta|, EPS): the error of
    the step's displacement then is at most that (A = zeta I + dt J >= zeta I, so |A^-1 r| <=
    |r|/zeta), for a cap that binds (EPS) and for a fraction that binds (ETA), at two steps 5x
    apart. One step from the dense cell's packed start at rest (no affine flow: the displacement
    is the solve's delta itself), against the solve converged to a relative residual of 1e-12.
    A rule whose bound used the wrong norm, or the drag of another bead count, or a stop that
    ignored it, breaks the bound or saves no iterations."""
    rest = dict(flow__shear_rate="0 1/s")
    ref, ref_stats = _run(tmp_path, "ref", "jacobi", 1e-12, 1, dt=dt, **rest)
    size = np.linalg.norm(ref)
    assert np.max(np.linalg.norm(ref, axis=1)) > 1e-5  # the packed joints and contacts did move the beads (mm)
    for fraction, cap_mm in ((0.01, 1.0), (0.1, 1.0), (0.49, 3e-3 * size), (0.49, 3e-4 * size)):
        d, stats = _run(tmp_path, f"rule-{fraction}-{cap_mm:.3g}", "jacobi", 1e-12, 1, dt=dt, **rest,
                        numerics__solve_error=f"{cap_mm * 1e3:.6g} um", numerics__solve_error_fraction=fraction)
        err = np.linalg.norm(d - ref)
        # the bound on the iterate: |e| <= min(ETA |d|, EPS) (dump positions carry 1e-9 mm of rounding)
        bound = min(fraction * np.linalg.norm(d), cap_mm)
        assert err <= bound + 1e-8, (fraction, cap_mm, err, bound)
        # and it stopped before the tight solve
        assert stats["max_iterations"] < ref_stats["max_iterations"], (fraction, cap_mm, stats, ref_stats)
