"""``loop-test``: the virtual loop test (the paper's ref. 28, Figs. 3-4).

Each fibre is bent into a planar loop -- the elastica loop of apex radius ``loop.start_radius``,
whose two tails cross -- and its two end beads are moved apart along the tails at
``loop.pull_speed`` each (the test's actuator: ``fix move``; the overdamped update moves the
other beads), in a matrix at rest. The loop tightens (it takes up about 8 R of the fibre's
length, so R falls at about a quarter of the pull speed) and its joints' radii of curvature
R = l/alpha fall until one drops below its strength. A loop's test ends at its first break:
the fibre is then stopped (its ends no longer pulled, its beads no longer moved), as the real
test stops; the release of a tight loop is violent and nothing here needs it.

Many fibres run side by side in one LAMMPS run, each in its own plane z = const (the glass
slides of the real test keep a loop planar; here all forces are in-plane, so it stays planar
exactly), 0.1 mm apart and without contact forces: independent tests.

What is recorded (:class:`~fibrelammps.operations.loop.LoopRecorder`): per fibre, the radius of
its loop (its smallest joint radius) at the last breakage check at which it was still intact --
the paper's measurement, "the last frame when the loop was still intact" -- in
``break_radii.csv``; and at every check the joint radii of an intact loop in
``loop_profile.csv``.

**Strength per joint, break at the weakest link.** Strengths are drawn per joint from eq. 17
(``breakage.sampling = "per_joint"``, the law the shear runs use). A loop is intact after a
check while every joint j is still above its strength, with probability
prod_j (1 - P17(rho_j)), rho_j the smallest radius joint j has had; the joints near the apex,
with nearly the apex's radius, each get a chance to break. So a loop's break radius is not
distributed as eq. 17 but as that product (:mod:`fibrelammps.analysis.loop_law`): it is larger,
the maximum of the strengths of the few joints at the apex. A real loop test measures the same
thing of a real fibre, so eq. 17 fitted to loop-test radii (the paper's procedure) is a
per-fibre law; ``fibrelammps fit-strength --profile loop_profile.csv`` fits the per-joint law
through the product instead.

**Quasi-static.** The loop's slowest bending relaxation, c R^4/EI (c the drag per length), is
0.1 s at R = 0.4 mm and falls as R^4; at the default pull (0.8 mm/s each end) R falls by about
0.2 mm/s, a lag of a few per cent of R above 350 um and under 1 % below 250 um. The tension
is not quasi-static (the tails are dragged along their length), but the radii are measured,
not inferred from it. Measured (50 loops, the same strengths): half the pull speed changes a
loop's break radius by 0.17 um (median; at most 2.5 um), four times the time step by 0.1 um
(tested: the speed).
"""

from __future__ import annotations

import numpy as np

from ..config import ConfigError
from ..model import strain_per_step
from ..units import to_model
from .base import Scene, Topology

#: planes of neighbouring loops are this far apart, mm (no contact forces; for viewing only)
PLANE_SPACING = 0.1


def loop_chain(n_beads: int, apex_radius: float, l: float) -> np.ndarray:
    """Bead positions (mm, in the x-y plane) of a fibre bent into the elastica loop.

    The loop under end tension T is the homoclinic solution of EI theta'' = T sin(theta),
    theta(s) = 4 arctan(exp(s/(2R))) (curvature sech(s/(2R))/R, apex radius R, tails along x,
    crossing); bond b points along theta at its centre, s = (b - (n-2)/2) l, so that the middle
    bead is the apex and the chain is mirror-symmetric about it (n odd).
    """
    s = (np.arange(n_beads - 1) - (n_beads - 2) / 2.0) * l
    theta = 4.0 * np.arctan(np.exp(s / (2.0 * apex_radius)))
    steps = l * np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n_beads - 1)])
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


class LoopTest(Scene):
    name = "loop-test"
    description = ("the virtual loop test: planar elastica loops pulled at their ends until they break "
                   "(per-joint strengths of eq. 17); break radius per fibre")
    template = "loop.lammps.j2"
    defaults = {
        "fibres.count": 200,
        "fibres.length": "5.1 mm",
        "flow.shear_rate": "0 1/s",
        # quasi-static: rotational friction only slows the approach to the static shape
        "hydro.rotational_friction": False,
        "breakage.model": "probabilistic",
        "breakage.sampling": "per_joint",
        "breakage.check_tolerance": 0.01,
        "numerics.integrator": "implicit",
        "run.duration": "1.6 s",
        "run.output_interval": "0.05 s",
    }

    def validate(self, cfg):
        v = cfg.values
        if v["breakage.model"] == "none":
            raise ConfigError("breakage.model: the loop-test scene needs 'critical' or 'probabilistic'")
        if v["breakage.sampling"] != "per_joint" and v["breakage.model"] == "probabilistic":
            raise ConfigError("breakage.sampling: the loop-test scene records first breaks of per-joint "
                              "strengths; use 'per_joint'")
        if to_model(v["flow.shear_rate"]) != 0.0:
            raise ConfigError("flow.shear_rate: the loop test is in a matrix at rest; use '0 1/s'")
        if v["numerics.break_substeps"] not in ("auto", 1):
            # a broken loop stops (its test is over); its actuator (fix move) keeps LAMMPS' clock
            raise ConfigError("numerics.break_substeps: the loop test stops a loop at its first break; use 'auto' or 1")

    def geometry(self, cfg, model) -> dict:
        """Beads per fibre, the initial chain, its end separation and the pull (mm, mm/s)."""
        l = model.segment_length
        n = model.n_segments
        r0 = to_model(cfg.values["loop.start_radius"])
        if n % 2 == 0 or n < 11:
            raise ConfigError(f"fibres.length: the loop test needs an odd number of segments (the apex in the middle), "
                              f"at least 11; got {n}")
        chain = loop_chain(n, r0, l)
        speed = to_model(cfg.values["loop.pull_speed"])
        b = model.breakage
        weakest = b.smallest_radius
        # the loop takes up ~8 R of length: stop the ends before an intact loop would be pulled
        # tighter than a quarter of the smallest strength (the ends' tethers lag a little, and
        # every loop breaks at that strength; beyond, the fibre would be pulled straight)
        slack = (n - 1) * l - (chain[-1, 0] - chain[0, 0])
        travel = 2.0 * speed * model.n_steps * model.dt  # the run as stepped (whole output intervals)
        if travel > slack - 2.0 * weakest:
            raise ConfigError(
                f"run.duration: the ends would travel {travel:g} mm, tightening the loop below a quarter of the "
                f"smallest strength ({weakest / 4:g} mm) or pulling the fibre straight (slack {slack:g} mm); use at "
                f"most {(slack - 2.0 * weakest) / (2 * speed):.3g} s at this loop.pull_speed, or a larger "
                f"loop.start_radius")
        return {"n_beads": n, "chain": chain, "r_start": r0, "speed": speed, "slack": slack}

    def build(self, cfg, model, rng):
        g = self.geometry(cfg, model)
        count = cfg.values["fibres.count"]
        chain = g["chain"] - g["chain"].mean(axis=0)
        L = g["n_beads"] * model.segment_length
        box = np.array([L + 2.0, 4.0 * g["r_start"] + 2.0, count * PLANE_SPACING])
        chains = [chain + np.array([box[0] / 2, box[1] / 2, (f + 0.5) * PLANE_SPACING]) for f in range(count)]
        alpha = np.abs(np.diff(np.unwrap(np.arctan2(np.diff(chain[:, 1]), np.diff(chain[:, 0])))))
        info = {"initial_apex_radius_mm": float(model.segment_length / alpha.max()), "slack_mm": g["slack"]}
        return Topology.from_chains(chains, box, model.segment_mass, info=info)

    def model_extras(self, cfg, model) -> dict:
        # the apex radius falls at about speed/4 (two ends, 8 R of length per loop); a joint of
        # radius R = l/alpha then turns at l |dR/dt| / R^2, fastest at the smallest strength:
        # the breakage check interval takes half of that as its rate (it bounds 2G in shear)
        b = model.breakage
        weakest = b.smallest_radius
        rate = to_model(cfg.values["loop.pull_speed"]) / 4.0
        return {"load_rate": model.segment_length * rate / (2.0 * weakest**2), "break_substeps": 1}

    def timestep_limits(self, cfg, model) -> dict:
        # accuracy: the apex radius changes by at most max_strain_per_step of the smallest
        # strength per step (the loop test's G*dt)
        b = model.breakage
        weakest = b.smallest_radius
        rate = to_model(cfg.values["loop.pull_speed"]) / 4.0
        # (BDF2's error is not measured on the loop: its 'auto' is Euler's)
        return {"accuracy: loop radius per step": strain_per_step(cfg.values, scheme_aware=False) * weakest / rate}

    def context(self, cfg, model) -> dict:
        n, count = model.n_segments, cfg.values["fibres.count"]
        speed = to_model(cfg.values["loop.pull_speed"])
        return {"mobile_group": "mobile",
                "loop": {"left": f"1:{n * count}:{n}", "right": f"{n}:{n * count}:{n}", "speed": f"{speed:.12g}"}}

    def operations(self, cfg, model) -> list:
        from ..operations.loop import LoopRecorder

        return [LoopRecorder(model.breakage_every, model.segment_length, model.n_segments,
                             profile_cap=10.0 * model.breakage.largest_radius)]
