"""Why a run went unstable, and what to change: advice that fits the cause.

A blow-up shows as one of a few symptoms (non-finite positions, a bond stretched past its
bound, atoms lost, a LAMMPS error from a style's guard), but the cause is what the advice must
name: a user time step above a stability limit, contact forces above the step the run takes,
bonds too soft for the load, or the margin ``numerics.safety``.
"""

from __future__ import annotations

from .model import strain_per_step


class SimulationUnstable(RuntimeError):
    """The run left the stable regime; the message says what, when, why and what to change."""


def timestep_cause(model) -> str | None:
    """The advice when the user's run.timestep exceeds a stability limit (the first cause)."""
    plan = model.timestep
    if plan.user_dt is None:
        return None
    over = {k: v for k, v in plan.limits.items() if not k.startswith("accuracy") and plan.user_dt > v}
    if not over:
        return None
    name = min(over, key=over.get)
    return (f"run.timestep = {plan.user_dt:.3g} s exceeds the '{name}' stability limit {over[name]:.3g} s: "
            f"set run.timestep below {over[name]:.3g} s, or 'auto' ({plan.safety:g} of the smallest limit)")


def contact_cause(model, contact_dt_limit: float | None) -> str | None:
    """The advice when the contact forces measured at the last output limit the step below dt.

    The measured limit is a Gershgorin bound (exact for an isolated pair), and runs are stable
    somewhat above it: as the run's warning, this counts from twice it on.
    """
    if model.extras.get("integrator") == "implicit":
        return None  # the implicit step is stable beyond the explicit bound
    if contact_dt_limit is None or not model.dt > 2.0 * contact_dt_limit:
        return None
    return (f"the contact forces carried at the last output set a step limit of {contact_dt_limit:.3g} s, below "
            f"half the step {model.dt:.3g} s: lower numerics.safety (now {model.timestep.safety:g}) or contact.A")


def diagnose(symptom: str, step: int, model, cfg, contact_dt_limit: float | None = None,
             substeps: int = 1) -> SimulationUnstable:
    """The exception to raise for a blow-up.

    Parameters
    ----------
    symptom : str
        What was seen, e.g. "a bond stretched by 40 %" (the limit crossed).
    step : int
        The step at which it was seen (the end of the chunk).
    model : Model
        The run's model (limits, time step).
    cfg : Config
        The run's config (current values for the advice).
    contact_dt_limit : float, optional
        The contact step limit measured at the last output, s.
    substeps : int
        Sub-steps per step the failing chunk ran in (the implicit step's adaptive step).
    """
    t = step * model.dt
    cause = timestep_cause(model) or contact_cause(model, contact_dt_limit)
    if cause is None:
        cause = _symptom_advice(symptom, model, cfg, substeps)
    return SimulationUnstable(f"{symptom} at step {step} (t = {t:.6g} s); {cause}; outputs so far are kept")


def _symptom_advice(symptom: str, model, cfg, substeps: int = 1) -> str:
    if model.extras.get("integrator") == "implicit":
        limit = model.timestep.explicit_limits.get("contacts")
        if "past D/2" in symptom and limit is not None and model.dt / substeps < limit:
            # even a step the explicit update could take lets the pair through: the force law is
            # too weak for the load, not the step too long
            return (f"at {model.dt / substeps:.3g} s per sub-step, below the contact law's own explicit limit "
                    f"{limit:.3g} s, the pair still went through: the contact force cannot hold the load and "
                    f"fibres pass through each other; raise contact.A (now {cfg.raw['contact.A']})")
        # a bond past its bound or a ghost's partner lost: the step moved the beads farther
        # than its linearisation of the contact forces holds (e.g. a large contact.A)
        return (f"the implicit step at {model.dt:.3g} s moved beads farther than its linearisation of the "
                f"forces holds (contact.A = {cfg.values['contact.A']}): lower run.timestep, e.g. to "
                f"{0.2 * model.dt:.3g} s")
    if "partner" in symptom:  # (its message names l_max too)
        return ("a bond grew longer than the ghost-atom cutoff (1.5 segment lengths + skin), so the run was already "
                f"unstable: lower numerics.safety (now {model.timestep.safety:g}) or numerics.max_bond_strain")
    if "l_max" in symptom:
        return ("contacts stretched a bond past the contact style's bound (1.1 segment lengths) at a stable step: "
                f"stiffen the bonds with a lower numerics.max_bond_strain (now {cfg.values['numerics.max_bond_strain']:g}) "
                "or lower contact.A")
    if "comm" in symptom or "missing" in symptom:
        return ("a bond grew longer than the ghost-atom cutoff (1.5 segment lengths + skin), so the run was already "
                f"unstable: lower numerics.safety (now {model.timestep.safety:g}) or numerics.max_bond_strain")
    if model.extras.get("integrator") == "implicit":
        return (f"the implicit step went unstable at {model.dt:.3g} s (its linearisation failed over one step): "
                f"lower run.timestep or numerics.max_strain_per_step (now {strain_per_step(cfg.values):g})")
    return (f"the explicit update went unstable at the derived step {model.dt:.3g} s (smallest stability limit "
            f"{model.timestep.stability_limit:.3g} s, '{model.timestep.limiting}'): lower numerics.safety "
            f"(now {model.timestep.safety:g}) or numerics.max_bond_strain")
