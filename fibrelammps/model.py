"""The model's numbers: every physical input converted once to g-mm-s model units, and the
derived coefficients (drag, bending, bonds, time step) the LAMMPS input needs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .config import Config, ConfigError
from .physics.bending import Bending
from .physics.breakage import Breakage
from .physics.bonds import BondSprings, peak_tension
from .physics.hydro import RotationalFriction, StokesDrag
from .physics.timestep import TimestepPlan, plan_timestep
from .units import to_model


def segments_per_fibre(length: float, segment_length: float, key: str = "fibres.length") -> int:
    n = length / segment_length
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ConfigError(
            f"{key}: {length:g} mm is not a whole number of segments of {segment_length:g} mm"
            f" (fibres.segment_length); use a multiple of it"
        )
    return int(round(n))


@dataclass
class Model:
    """Model parameters in g-mm-s units (see :mod:`fibrelammps.units`)."""

    viscosity: float  # Pa*s
    shear_rate: float  # 1/s
    diameter: float  # mm
    segment_length: float  # mm
    youngs_modulus: float  # g/(mm s^2)
    fibre_density: float  # g/mm^3
    matrix_density: float  # g/mm^3
    n_segments: int
    drag: StokesDrag
    bending: Bending
    rotational: RotationalFriction | None
    bonds: BondSprings
    timestep: TimestepPlan
    breakage: Breakage
    duration: float  # s
    output_interval: float  # s
    seed: int
    extras: dict = field(default_factory=dict)

    def neighbor_skin(self, auto: float) -> float:
        """Neighbour-list skin in mm: the user's ``numerics.neighbor_skin``, else ``auto``."""
        skin = self.extras.get("neighbor_skin")
        return auto if skin is None else skin

    @property
    def dt(self) -> float:
        return self.timestep.dt

    @property
    def output_every(self) -> int:
        """Steps between outputs (dump frames and length records)."""
        return max(1, int(round(self.output_interval / self.dt)))

    @property
    def n_steps(self) -> int:
        """Steps of the run: the whole output intervals, of the length they have in whole steps
        (``output_every``), that come nearest the duration: a step that does not divide the
        requested interval makes every interval a little longer or shorter, and counting the
        requested intervals would then end the run short or long by that much times their number."""
        every = self.output_every
        return every * max(1, int(round(self.duration / (every * self.dt))))

    @property
    def break_substeps(self) -> int:
        """Sub-steps of the check interval after a check that cut joints (1: none)."""
        return int(self.extras.get("break_substeps", 1))

    @property
    def step_displacement(self) -> float | None:
        """Largest bead displacement relative to the flow per (sub-)step the step adapts to, mm (None: off)."""
        return self.extras.get("step_displacement")

    @property
    def segment_mass(self) -> float:
        """Mass of one rod segment, g (not used by the overdamped update; kept physical)."""
        return self.fibre_density * math.pi * self.diameter**2 / 4.0 * self.segment_length

    def phases(self) -> list[dict]:
        """Shear-rate schedule: [{"rate": 1/s, "start": step, "stop": step}, ...].

        With ``flow.ramp_time`` > 0 the rate is raised stepwise, G*k/n for k = 0..n-1 during
        the ramp (each level ramp_time/n long; the first is rest, a relaxation), then held at G.
        """
        total = self.n_steps
        ramp = self.extras.get("ramp_time", 0.0)
        n = self.extras.get("ramp_steps", 1)
        bounds, rates = [0], []
        if ramp > 0 and self.shear_rate > 0:
            for k in range(n):
                end = min(total, int(round((k + 1) * ramp / n / self.dt)))
                if end > bounds[-1]:
                    bounds.append(end)
                    rates.append(self.shear_rate * k / n)
        if bounds[-1] < total:
            bounds.append(total)
            rates.append(self.shear_rate)
        return [{"rate": r, "start": a, "stop": b, "steps": b - a} for r, a, b in zip(rates, bounds[:-1], bounds[1:])]

    @property
    def breakage_every(self) -> int:
        """Steps between breakage checks: the flow bound of :meth:`Breakage.check_interval` (at
        the scene's ``load_rate`` where its loads turn joints faster than the flow), and at least
        four checks per output interval (loads other than the flow)."""
        rate = max(self.shear_rate, self.extras.get("load_rate", 0.0))
        k = self.breakage.check_interval(self.dt, rate, self.extras.get("check_tolerance", 0.02))
        return max(1, min(k, self.output_every // 4))

    def describe(self) -> dict:
        """Derived numbers, for provenance and the CLI."""
        return {
            "zeta_per_segment_uN_s_per_mm": self.drag.zeta,
            "rotational_friction_c_r_uN_mm_s": self.rotational.c_r if self.rotational else 0.0,
            "EI_uN_mm2": self.bending.EI,
            "joint_stiffness_K_nJ_per_rad2": self.bending.K,
            "bending_style": self.bending.style,
            "bond_spring_k_uN_per_mm": self.bonds.k,
            "timestep_s": self.dt,
            "timestep_limits_s": self.timestep.limits,
            "integrator": self.extras.get("integrator", "explicit"),
            "explicit_stability_limits_s": self.timestep.explicit_limits or None,
            "timestep_limiting": self.timestep.limiting,
            "timestep_safety": self.timestep.safety,
            "n_steps": self.n_steps,
            "output_every_steps": self.output_every,
            "shear_rate_phases": self.phases(),
            "breakage_model": self.breakage.model,
            "breakage_check_every_steps": self.breakage_every if self.breakage.active else None,
            "break_substeps": self.break_substeps,
            "step_displacement_mm": self.step_displacement,
        }


def build_model(cfg: Config, extra_limits: dict | None = None, tension_beads: int | None = None) -> Model:
    """Convert a config to model units and derive the coefficients and time step."""
    v = cfg.values
    mu = to_model(v["matrix.viscosity"])
    G = to_model(v["flow.shear_rate"])
    D = to_model(v["fibres.diameter"])
    l = to_model(v["fibres.segment_length"])
    E = to_model(v["fibres.youngs_modulus"])
    L = to_model(v["fibres.length"])
    if D >= l:
        # one bead per segment of l/D hydrodynamic beads needs l > D
        raise ConfigError(f"fibres.segment_length: must exceed fibres.diameter ({l:g} mm <= {D:g} mm)")
    n_seg = segments_per_fibre(L, l)
    drag = StokesDrag(mu, l, D)
    bending = Bending(E, D, l, style=v["bending.style"])
    rot = RotationalFriction(mu, l, D) if v["hydro.rotational_friction"] else None
    if rot and v["hydro.rotational_friction_fix"] == "implicit" and v["numerics.integrator"] != "implicit":
        raise ConfigError("hydro.rotational_friction_fix: 'implicit' is part of the implicit step; with "
                          "numerics.integrator = 'explicit' use 'plugin' or 'python'")
    if rot and v["hydro.rotational_friction_fix"] != "implicit":
        # the explicit couples are found by Jacobi sweeps that contract by 2 c_b / (zeta l^2) per
        # sweep, largest on a fragment of one segment (c_b = 2 c_r): from 1 on they diverge
        kappa = 4.0 * rot.c_r / (drag.zeta * l * l)
        if kappa >= 1.0:
            raise ConfigError(
                f"hydro.rotational_friction_fix: segments of {l * 1e3:g} um at D = {D * 1e3:g} um make the explicit "
                f"couples diverge (kappa = {kappa:.2f} >= 1 on a one-segment fragment); use 'implicit' (with "
                "numerics.integrator = 'implicit') or longer fibres.segment_length")

    zeta = drag.zeta
    safety = v["numerics.safety"]
    limits = {"bending": bending.stable_timestep(zeta, l)}
    # bonds: stiff enough for the target strain at the peak shear tension
    n_t = tension_beads or n_seg
    t_peak = peak_tension(zeta, max(G, 1e-300), l, n_t)
    k_strain = t_peak / (v["numerics.max_bond_strain"] * l) if t_peak > 0 else 0.0
    if k_strain > 0:
        limits["bonds"] = zeta / (2.0 * k_strain)
    if G > 0:
        limits["accuracy: G*dt"] = strain_per_step(v) / G
    limits.update(extra_limits or {})
    user_dt = None if v["run.timestep"] == "auto" else to_model(v["run.timestep"])
    interval = to_model(v["run.output_interval"])
    if v["numerics.integrator"] == "implicit":
        # stable for any stiffness: accuracy sets the step. The bond springs are at least
        # those of the explicit scheme at its own step (so that both integrate the same
        # equations where that is stiff enough), and at least 100 K/l^2: a joint's bending load
        # K alpha/l then stretches its bonds by at most alpha/100 (they stand in for rods)
        stiff = {name: lim for name, lim in limits.items() if not name.startswith("accuracy")}
        plan = _whole_steps(plan_timestep({n: lim for n, lim in limits.items() if n not in stiff}, safety, user_dt),
                            interval, user_dt)
        plan.explicit_limits = stiff
        k_explicit = zeta * safety / (2.0 * _whole_steps(plan_timestep(limits, safety), interval, None).dt)
        k = max(k_strain, k_explicit, 100.0 * bending.K / l**2)
    else:
        plan = _whole_steps(plan_timestep(limits, safety, user_dt), interval, user_dt)
        # bonds as stiff as the chosen margin allows (at least k_strain): stiffer is free
        if user_dt is None:
            k = max(k_strain, zeta * safety / (2.0 * plan.dt))
        else:
            k = max(k_strain, zeta / (4.0 * plan.dt))
    bonds = BondSprings(k=k, rest_length=l)
    breakage = _breakage(v, l)
    substeps = _break_substeps(v["numerics.break_substeps"], v["numerics.integrator"], plan.dt, bending, zeta, D,
                               breakage)
    return Model(
        viscosity=mu,
        shear_rate=G,
        diameter=D,
        segment_length=l,
        youngs_modulus=E,
        fibre_density=to_model(v["fibres.density"]),
        matrix_density=to_model(v["matrix.density"]),
        n_segments=n_seg,
        drag=drag,
        bending=bending,
        rotational=rot,
        bonds=bonds,
        timestep=plan,
        breakage=breakage,
        duration=to_model(v["run.duration"]),
        output_interval=to_model(v["run.output_interval"]),
        seed=int(v["run.seed"]),
        extras={"ramp_time": to_model(v["flow.ramp_time"]), "ramp_steps": int(v["flow.ramp_steps"]),
                "check_tolerance": v["breakage.check_tolerance"],
                "integrator": v["numerics.integrator"], "implicit_tolerance": v["numerics.implicit_tolerance"],
                "implicit_scheme": v["numerics.implicit_scheme"],
                "contact_newton": int(v["numerics.contact_newton"]),
                "contact_newton_tolerance": v["numerics.contact_newton_tolerance"],
                "contact_prune": None if v["numerics.contact_prune"] == "auto" else to_model(v["numerics.contact_prune"]),
                "breakage_start": to_model(v["breakage.start_time"]), "break_substeps": substeps,
                "solve_error": _solve_error(v["numerics.solve_error"], v["numerics.solve_error_fraction"],
                                            v["numerics.integrator"], D, v["contact.B"]),
                "step_displacement": _step_displacement(v["numerics.step_displacement"], v["numerics.integrator"], D),
                "neighbor_skin": None if v["numerics.neighbor_skin"] == "auto" else to_model(v["numerics.neighbor_skin"])},
    )


def _whole_steps(plan: TimestepPlan, interval: float, user_dt: float | None) -> TimestepPlan:
    """A whole number of steps per output interval, without exceeding the derived step. A step
    the user set is kept, and the interval becomes the nearest whole number of steps: said where
    that moves it by more than 1 %."""
    if user_dt is None and interval > plan.dt:
        plan.dt = interval / math.ceil(interval / plan.dt - 1e-9)
    elif user_dt is not None:
        every = max(1, int(round(interval / user_dt)))
        if abs(every * user_dt - interval) > 0.01 * interval:
            plan.warnings.append(
                f"run.output_interval = {interval:.4g} s is {interval / user_dt:.3g} steps of run.timestep ="
                f" {user_dt:.4g} s: outputs come every {every} steps ({every * user_dt:.4g} s); choose an interval"
                f" of whole steps to have it as asked")
    return plan


def _break_substeps(value, integrator: str, dt: float, bending: Bending, zeta: float, D: float,
                    breakage: Breakage) -> int:
    """Sub-steps after a check that cut joints: 'auto' bounds the spring-back of a joint cut at
    the smallest breaking radius to one fibre diameter per sub-step (the implicit step; the
    explicit one is already far below it)."""
    if value != "auto":
        return int(value)
    if integrator != "implicit" or not breakage.active:
        return 1
    alpha = breakage.segment_length / breakage.smallest_radius
    return max(1, int(math.ceil(dt / bending.settle_timestep(zeta, alpha, D) - 1e-9)))


#: numerics.max_strain_per_step = 'auto' per scheme: the G*dt limit at which a fibre buckling in
#: the compressional quadrant of shear peaks within 0.35 % of its converged angle (with the
#: default safety 0.5: Euler at 3e-5 s, -0.34 %; BDF2 at 4.8e-4 s, -0.31 %; at G = 16.65 1/s,
#: benchmarks/results/speed_error_bdf2.md). The explicit update shares Euler's.
AUTO_STRAIN_PER_STEP = {"explicit": 1.0e-3, "euler": 1.0e-3, "bdf2": 1.6e-2}


def strain_per_step(v: dict, scheme_aware: bool = True) -> float:
    """numerics.max_strain_per_step resolved: 'auto' gives the scheme's bound
    (:data:`AUTO_STRAIN_PER_STEP`); ``scheme_aware=False`` gives the first-order schemes' bound
    whatever the scheme (for limits that BDF2's error was not measured on)."""
    value = v["numerics.max_strain_per_step"]
    if value != "auto":
        return value
    scheme = v["numerics.implicit_scheme"] if v["numerics.integrator"] == "implicit" else "explicit"
    return AUTO_STRAIN_PER_STEP[scheme if scheme_aware else "euler"]


def _step_displacement(value, integrator: str, D: float) -> float | None:
    """The adaptive step's bound on a bead's displacement per step, mm: 'auto' 2D/3 for the
    implicit step (the explicit one is far below it at its own stability limits). On the paper
    cell's plateau the fastest bead, a short fragment's end, moves 6-9 um per 2.4e-4 s: D/3 split
    nearly every step in two, 2D/3 runs there 1.45-1.51x faster with the same breaks while the
    cell breaks (runs/paper/step_bound)."""
    if value == "off" or (value == "auto" and integrator != "implicit"):
        return None
    return 2.0 * D / 3.0 if value == "auto" else to_model(value)


def _solve_error(value, fraction: float, integrator: str, D: float, B: float) -> tuple[float, float] | None:
    """The implicit solve's displacement-error stop: (fraction of the step's displacement, cap in
    mm), or None. The rule holds |r|/zeta, which bounds the error of every bead at once. 'auto'
    caps it at D/(5B), at most D/10: 0.4 of the contact law's decay length D/(2B), so that a
    contact force at the worst bead is off by at most a factor e^0.4 (the errors measured on the
    paper cell's plateau are ~15x below the bound)."""
    if value == "off" or integrator != "implicit":
        return None
    return float(fraction), (D / (5.0 * max(B, 2.0)) if value == "auto" else to_model(value))


def _breakage(v: dict, l: float) -> Breakage:
    b = Breakage(
        model=v["breakage.model"],
        segment_length=l,
        critical_radius=to_model(v["breakage.critical_radius"]),
        min_radius=to_model(v["breakage.min_radius"]),
        max_radius=to_model(v["breakage.max_radius"]),
        m=v["breakage.m"],
        sampling=v["breakage.sampling"],
    )
    if b.model == "probabilistic" and not b.min_radius < b.max_radius:
        raise ConfigError(
            f"breakage.max_radius: must exceed breakage.min_radius ({b.max_radius:g} mm <= {b.min_radius:g} mm)"
        )
    return b
