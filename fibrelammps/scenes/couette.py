"""``couette``: the paper's shear cell — a dense suspension of bent-placed fibres in a
periodic Lees-Edwards cell, with segment-segment contacts (eq. 13-15).

The fibre volume fraction follows from the weight fraction and the two densities; the
cell volume from the fibre volume. Straight random fibres cannot be packed at 13 vol%, so
fibres are grown segment by segment with joints up to ``fibres.max_joint_angle`` (the
paper's "critical angle" placement, :mod:`fibrelammps.scenes.packing`).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ConfigError
from ..units import to_model
from .base import Scene, Topology
from .packing import PackingError, pack_fibres

PAPER_CELL = "1000 fibres of 2.5 mm at 30 wt% (configs/paper_cell.toml)"


def volume_fraction(weight_fraction: float, rho_fibre: float, rho_matrix: float) -> float:
    """Fibre volume fraction of a suspension with the given fibre weight fraction."""
    vf = weight_fraction / rho_fibre
    vm = (1.0 - weight_fraction) / rho_matrix
    return vf / (vf + vm)


def cell_box(n_fibres: int, n_beads: int, l: float, D: float, phi: float, aspect, fibre_length: float) -> np.ndarray:
    """Box edges (mm) holding ``n_fibres`` at volume fraction ``phi``.

    ``aspect`` = (ax, ay, az) edge ratios, or "auto": Lx = 1.2 fibre lengths along the flow
    (an aligned fibre stays clear of its own image), Ly = Lz (a cube when that is longer).
    """
    volume = n_fibres * n_beads * l * math.pi * D**2 / 4.0 / phi
    if aspect == "auto":
        lx = 1.2 * fibre_length
        ly = math.sqrt(volume / lx)
        if ly > lx:  # many short fibres: a cube
            return np.full(3, volume ** (1 / 3))
        return np.array([lx, ly, ly])
    a = np.asarray(aspect, dtype=float)
    scale = (volume / np.prod(a)) ** (1.0 / 3.0)
    return a * scale


#: smallest cross-section edge of a couette cell, in fibre lengths: an isotropic fibre spans L/2
#: across on average, so a thinner cell makes fibres meet their own Lees-Edwards images routinely
MIN_CROSS_SECTION = 0.5


def min_fibres_for_cross_section(n_beads: int, l: float, D: float, phi: float) -> int:
    """Fewest fibres for which the auto cell (Lx = 1.2 L) is at least L/2 across."""
    L = n_beads * l
    volume = 1.2 * L * (MIN_CROSS_SECTION * L) ** 2
    return int(math.ceil(volume * phi / (L * math.pi * D**2 / 4.0) - 1e-9))


def check_cross_section(box: np.ndarray, fibre_length: float, n_min: int) -> None:
    """Refuse a pencil cell: Ly or Lz below half a fibre length."""
    thin = min(box[1], box[2])
    if thin < MIN_CROSS_SECTION * fibre_length * (1.0 - 1e-9):
        raise ConfigError(
            f"fibres.count: the cell {np.round(box, 3).tolist()} mm is {thin / fibre_length:.2f} fibre lengths across "
            f"(at least {MIN_CROSS_SECTION:g} needed, else fibres meet their own periodic images); use at least "
            f"{n_min} fibres of this length at this fraction, shorter fibres, or a cell.aspect with Ly, Lz >= L/2")


def settle_plan(cfg, model) -> dict | None:
    """How the packed cell relaxes at rest before the clock starts (``numerics.settle_*``):
    ``{"time_s", "dt_s", "steps"}``, or None when it does not.

    The packing bends joints up to ``fibres.max_joint_angle``; let go, such a joint moves its
    middle bead at 2 K alpha/(l zeta) (:meth:`~fibrelammps.physics.bending.Bending.release_speed`).
    A large implicit step follows the joint to its relaxed shape in one step (exactly, it is
    linear), but the contacts it runs into are linearised where they stood: measured in the
    paper cell, the first step of 2.4e-4 s moved beads by 1.3 D and pushed pairs to 0.70 D
    (3.3 A). Settling at a step where that bead moves at most D/4, for 15 times the relaxation
    time of one joint, removes it (benchmarks/results/settle.md).
    """
    v = cfg.values
    D, zeta = model.diameter, model.drag.zeta
    alpha = to_model(v["fibres.max_joint_angle"])
    dt_s = (model.bending.settle_timestep(zeta, alpha, D / 4.0) if v["numerics.settle_timestep"] == "auto"
            else to_model(v["numerics.settle_timestep"]))
    python_fix = v["hydro.rotational_friction"] and v["hydro.rotational_friction_fix"] == "python"
    if v["numerics.settle_time"] == "auto":
        # (fibres of one or two segments have no joint to let go)
        jointed = model.n_segments >= 3
        implicit = v["numerics.integrator"] == "implicit"  # the explicit step stays as it was
        time = (15.0 * model.bending.kink_relaxation_time(zeta)
                if implicit and model.dt > dt_s and jointed and not python_fix else 0.0)
    else:
        time = to_model(v["numerics.settle_time"])
        if time > 0 and python_fix:
            # its callback is attached after the set-up, where the settling runs
            raise ConfigError("numerics.settle_time: settling needs hydro.rotational_friction_fix = 'plugin' "
                              "(or hydro.rotational_friction = false)")
    if time <= 0:
        return None
    steps = int(math.ceil(time / dt_s - 1e-9))
    return {"time_s": steps * dt_s, "dt_s": dt_s, "steps": steps}


class Couette(Scene):
    name = "couette"
    description = ("the paper's shear cell, scaled: dense fibres (30 wt%) with contacts; "
                   f"the full cell is {PAPER_CELL}")
    template = "couette.lammps.j2"
    defaults = {
        "fibres.count": 60,
        "fibres.length": "0.6 mm",
        "run.duration": "0.1 s",
        "run.output_interval": "0.01 s",
        "hydro.rotational_friction_fix": "plugin",
    }

    def validate(self, cfg):
        v = cfg.values
        if v["fibres.orientation"] not in ("isotropic", "aligned", "planar"):
            raise ConfigError("fibres.orientation: expected 'isotropic', 'aligned' or 'planar'")

    def scale_note(self, cfg) -> str:
        v = cfg.values
        return (f"couette cell: {v['fibres.count']} fibres of {cfg.raw['fibres.length']}"
                f" at {100 * v['fibres.weight_fraction']:g} wt% (the paper's cell is {PAPER_CELL})")

    def contact_parameters(self, cfg, model) -> dict:
        v = cfg.values
        D = model.diameter
        A, B = to_model(v["contact.A"]), v["contact.B"]
        # F/A = exp(-B(2d/D - 2)) falls to contact.cutoff at d_cut
        d_cut = D * (1.0 + math.log(1.0 / v["contact.cutoff"]) / (2.0 * B))
        l_max = 1.1 * model.segment_length  # bonds stretch well under 10 %
        # end extensions so that the capsule (hemispherical caps of radius D/2) is N l long:
        # the tips of a freshly broken fibre then just touch (d = D) instead of overlapping
        ext = 0.5 - D / (2.0 * model.segment_length)
        # the segment style's force is shifted to vanish at d_cut (no force step there); the
        # bead reference (pair_style buck) is not
        shift = v["contact.style"] == "segment"
        return {"A": A, "B": B, "D": D, "mu": v["contact.friction"], "d_cut": d_cut, "l_max": l_max, "ext": ext,
                "shift": shift}

    @staticmethod
    def buck_coefficients(A: float, B: float, D: float) -> tuple[float, float]:
        """pair_style buck E = A_b exp(-r/rho) reproducing F = A exp(-B(2r/D - 2)) between bead
        centres: rho = D/(2B), A_b = A rho e^(2B) (C = 0)."""
        rho = D / (2.0 * B)
        return A * rho * math.exp(2.0 * B), rho

    def timestep_limits(self, cfg, model) -> dict:
        """Contact limit zeta/k at the stiffness k = 2B F/D of the force F a contact carries.

        F: the larger of A (the packing starts every close pair at d ~ D) and the peak tension
        the flow puts on a fibre. The run measures the forces it really carries at every output
        (contacts.csv: contact_dt_limit_s) and warns when the step exceeds that limit.
        """
        from ..physics.bonds import peak_tension

        c = self.contact_parameters(cfg, model)
        force = max(c["A"], peak_tension(model.drag.zeta, model.shear_rate, model.segment_length, model.n_segments))
        k_c = 2.0 * c["B"] * force / c["D"]
        return {"contacts": model.drag.zeta / k_c} if k_c > 0 else {}

    def context(self, cfg, model) -> dict:
        c = self.contact_parameters(cfg, model)
        skin = model.neighbor_skin(0.5 * model.segment_length)
        style = cfg.values["contact.style"]
        if style == "bead":
            a_b, rho = self.buck_coefficients(c["A"], c["B"], c["D"])
            return {
                "contact_style": "bead",
                "buck": {"A": f"{a_b:.12g}", "rho": f"{rho:.12g}", "cut": f"{c['d_cut']:.10g}"},
                "skin": f"{skin:.10g}",
                "comm_cutoff": f"{max(2.5 * model.segment_length, c['d_cut'] + skin):.10g}",
            }
        return {
            "contact_style": "segment",
            "contact": {k: f"{val:.10g}" for k, val in c.items() if k != "shift"},
            "contact_shift": "yes" if c["shift"] else "no",
            # inner pair list margin (speed only; README of the plugin, Pair lists)
            "contact_prune": f"{model.extras.get('contact_prune') if model.extras.get('contact_prune') is not None else 0.5 * c['D']:.10g}",
            # with friction: the per-contact regularisation that keeps the explicit Coulomb
            # force from flipping sign step by step (plugin README, Friction)
            "contact_zeta": f"{model.drag.zeta:.10g}" if c["mu"] > 0 else None,
            "skin": f"{skin:.10g}",
            # the partner bead of every ghost segment owner must be present (plugin README)
            # the partners of ghosts within the list (+ skin), one bond on, + a skin of motion
            "comm_cutoff": f"{3.0 * c['l_max'] + c['d_cut'] + 2.0 * skin + 1e-6:.10g}",
        }

    def plugins(self, cfg) -> list:
        return ["pair_fibre_contact"] if cfg.values["contact.style"] == "segment" else []

    def model_extras(self, cfg, model) -> dict:
        return {"settle": settle_plan(cfg, model)}

    def build(self, cfg, model, rng):
        v = cfg.values
        l, D = model.segment_length, model.diameter
        n = model.n_segments
        phi = volume_fraction(v["fibres.weight_fraction"], model.fibre_density, model.matrix_density)
        box = cell_box(v["fibres.count"], n, l, D, phi, v["cell.aspect"], n * l)
        if v["cell.size"] != "auto":
            raise ConfigError("cell.size: the couette cell is sized by fibres.weight_fraction; set cell.aspect instead")
        check_cross_section(box, n * l, min_fibres_for_cross_section(n, l, D, phi))
        thin = 2.0 * (l + D + to_model(v["fibres.min_gap"]))
        if box.min() <= thin:
            raise ConfigError(f"fibres.count: {v['fibres.count']} fibres make a cell {box.round(3).tolist()} mm, "
                              f"thinner than {thin:.3g} mm; use more fibres or another cell.aspect")
        try:
            pk = pack_fibres(v["fibres.count"], n, l, D, box, max_joint_angle=to_model(v["fibres.max_joint_angle"]),
                             orientation=v["fibres.orientation"], min_gap=to_model(v["fibres.min_gap"]), rng=rng)
        except PackingError as exc:
            raise ConfigError(f"fibres.max_joint_angle: {exc}") from None
        a = pk.orientation_tensor
        hist, edges = np.histogram(pk.joint_angles, bins=10, range=(0.0, max(pk.max_joint_angle, 1e-9)))
        info = {
            "volume_fraction": pk.volume_fraction,
            "weight_fraction": v["fibres.weight_fraction"],
            "box_mm": box.tolist(),
            "orientation_tensor": a.tolist(),
            "min_surface_gap_mm": pk.min_gap,
            "max_joint_angle_rad": pk.max_joint_angle,
            "n_bent_joints": int(pk.n_bent_joints),
            "n_joints": int(len(pk.joint_angles)),
            "joint_angle_histogram": {"edges_rad": edges.tolist(), "counts": hist.tolist()},
            "packing_seconds": pk.seconds,
            "packing_attempts": int(pk.attempts),
        }
        return Topology.from_chains(list(pk.positions), box, model.segment_mass, info=info)
