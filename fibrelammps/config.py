"""Run configuration: schema, the paper's defaults, TOML parsing and validation.

A config is a TOML table of dotted keys (``[fibres] length = "2.5 mm"``). Physical
quantities are strings with units, parsed by pint; every value is checked against the
schema below, and a bad one raises :class:`ConfigError` with a one-line message that
names the key and what is allowed. Defaults are the paper's Table 1 (Chang et al.,
J. Compos. Sci. 2020, 4, 134); scenes override a few of them.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

import pint

from .units import Q_, ureg


class ConfigError(ValueError):
    """Invalid configuration; the message names the key and what is allowed."""


@dataclass(frozen=True)
class Field:
    """One config key.

    kind: ``quantity`` (``dim`` is a unit whose dimension the value must have),
    ``int``, ``float`` (dimensionless number), ``bool``, ``choice``, ``vector``
    (three lengths) or ``str``.
    """

    kind: str
    default: Any
    doc: str
    dim: str | None = None
    positive: bool = False
    nonnegative: bool = False
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()
    auto: bool = False  # the string "auto" is allowed
    off: bool = False  # the string "off" is allowed
    physics: bool = True  # part of the run's identity (hash)
    # a key added after runs were made: the behaviour they had (a saved config without the key
    # reads as this, and at this value the key stays out of the run's identity, so that those
    # runs keep their directories); None: an original key
    legacy: Any = None


SCHEMA: dict[str, Field] = {
    "scene": Field("str", "couette", "built-in scene name", physics=True),
    # fibres
    "fibres.count": Field("int", 1000, "number of fibres", positive=True),
    "fibres.length": Field("quantity", "2.5 mm", "initial fibre length (a whole number of segments)", dim="mm", positive=True),
    "fibres.diameter": Field("quantity", "19 um", "fibre diameter D", dim="mm", positive=True),
    "fibres.segment_length": Field("quantity", "100 um", "rod segment length l (one bead per segment)", dim="mm", positive=True),
    "fibres.youngs_modulus": Field("quantity", "73 GPa", "Young's modulus E", dim="Pa", positive=True),
    "fibres.density": Field("quantity", "2.55 g/cm^3", "fibre (glass) density", dim="g/cm^3", positive=True),
    "fibres.weight_fraction": Field("float", 0.30, "fibre weight fraction (0-1, or a string like '30 %')", lo=0.0, hi=1.0),
    "fibres.initial_angle": Field("quantity", "90 deg", "single-fibre: angle to the flow direction x in the x-y shear plane", dim="deg"),
    "fibres.orientation": Field("choice", "isotropic", "couette: initial orientation state", choices=("isotropic", "aligned", "planar")),
    "fibres.max_joint_angle": Field("quantity", "0.5 rad", "couette: largest joint angle allowed when placing fibres (critical-angle placement)", dim="rad", positive=True),
    "fibres.min_gap": Field("quantity", "0.2 um", "couette: smallest surface gap between placed fibres", dim="mm", nonnegative=True),
    "fibres.position": Field("vector", "centre", "single-fibre: centre of the fibre, three lengths or 'centre'"),
    # matrix
    "matrix.viscosity": Field("quantity", "200 Pa*s", "matrix (melt) viscosity mu", dim="Pa*s", positive=True),
    "matrix.density": Field("quantity", "0.90 g/cm^3", "matrix density", dim="g/cm^3", positive=True),
    # flow
    "flow.shear_rate": Field("quantity", "16.65 1/s", "shear rate G of u = G*y*e_x", dim="1/s", nonnegative=True),
    "flow.ramp_time": Field("quantity", "0 s", "time over which the shear rate is raised stepwise from 0 to G (relaxation, paper sec. 5)", dim="s", nonnegative=True),
    "flow.ramp_steps": Field("int", 10, "number of equal shear-rate steps of the ramp (levels G*k/n, k = 0..n-1)", positive=True),
    # hydrodynamics
    "hydro.rotational_friction": Field("bool", True, "rotational bead friction 8*pi*mu*a^3 (paper eq. 8)"),
    "hydro.rotational_friction_fix": Field("choice", "python", "implementation: 'python' (fix external callback, serial), 'plugin' (C++ fix fibre/rotfric, MPI, fast; explicit in the implicit step) or 'implicit' (in the implicit step's linear system: fix fibre/implicit rotfric yes; numerics.integrator = 'implicit' only)", choices=("python", "plugin", "implicit"), physics=False),
    # bending
    "bending.style": Field("choice", "exact", "joint moment: 'exact' M = alpha*EI/l (plugin) or 'cosine' (LAMMPS, K sin alpha)", choices=("exact", "cosine")),
    # breakage
    "breakage.model": Field("choice", "none", "'none', 'critical' (R < critical_radius) or 'probabilistic' (eq. 16-17)", choices=("none", "critical", "probabilistic")),
    "breakage.critical_radius": Field("quantity", "200 um", "critical radius of curvature R_c of the 'critical' model", dim="mm", positive=True),
    "breakage.min_radius": Field("quantity", "119 um", "'probabilistic': radius below which every joint breaks (loop test minimum)", dim="mm", positive=True),
    "breakage.max_radius": Field("quantity", "371 um", "'probabilistic': radius above which no joint breaks (loop test maximum)", dim="mm", positive=True),
    "breakage.m": Field("float", 15.0, "'probabilistic': shape m of eq. 17", lo=-1e3, hi=1e3),
    "breakage.sampling": Field("choice", "per_joint", "'probabilistic': 'per_joint' (each joint's strength drawn once from eq. 17; independent of the time step) or 'per_check' (eq. 17's probability drawn at every check; depends on the check interval, README)", choices=("per_joint", "per_check")),
    "breakage.start_time": Field("quantity", "0 s", "joints are checked from this time on: the packed cell relaxes at rest first (set with flow.ramp_time, whose first level is rest; paper sec. 5)", dim="s", nonnegative=True),
    "breakage.check_tolerance": Field("float", 0.02, "largest change of a joint angle between checks, as a fraction of the smallest threshold angle (sets the check interval)", lo=0.0, hi=1.0, physics=False),
    # loop test
    "loop.start_radius": Field("quantity", "400 um", "loop-test: apex radius of the initial loop, an elastica loop (above breakage.max_radius)", dim="mm", positive=True),
    "loop.pull_speed": Field("quantity", "0.8 mm/s", "loop-test: speed at which each end of a loop is pulled outward", dim="mm/s", positive=True),
    # cell
    "cell.size": Field("vector", "auto", "periodic cell edge lengths Lx, Ly, Lz, or 'auto'"),
    "cell.aspect": Field("ratios", "auto", "couette: edge ratios [ax, ay, az] of the cell (volume from the fraction), or 'auto' (Lx = 1.2 fibre lengths, Ly = Lz)"),
    # contacts
    "contact.style": Field("choice", "segment", "'segment' (plugin pair fibre/contact: shortest distance between rod segments) or 'bead' (pair_style buck between bead centres: a reference for fine-bead scenes with bead spacing <= D; leaky at l = 5 D)", choices=("segment", "bead")),
    "contact.A": Field("quantity", "500 mN", "excluded-volume force constant A of F = A exp(-B(2d/D - 2)) (a force; the paper's 250-1665 read as mN, README 'The A scale')", dim="uN", nonnegative=True),
    "contact.B": Field("float", 2.0, "excluded-volume decay constant B", lo=0.0, hi=100.0),
    "contact.friction": Field("float", 0.0, "Coulomb friction coefficient mu_f between fibres (eq. 15; the paper gives no value)", nonnegative=True, hi=10.0),
    "contact.cutoff": Field("float", 2.5e-3, "contact force cut off where F/A falls below this (2.5e-3: d_cut = 2.5 D at B = 2)", lo=0.0, hi=0.1),
    # run
    "run.duration": Field("quantity", "1 s", "simulated time", dim="s", positive=True),
    "run.timestep": Field("quantity", "auto", "time step, or 'auto' (derived from the stability limits)", dim="s", positive=True, auto=True),
    "run.output_interval": Field("quantity", "0.05 s", "interval between dump frames and length records", dim="s", positive=True, physics=False),
    "run.checkpoint_interval": Field("interval", "10 min", "checkpoints for resuming: a wall time ('10 min'), a number of steps (5000 or '5000 steps'), or 'off' (only on SIGTERM/SIGINT)", physics=False),
    "run.wall_time_limit": Field("quantity", "off", "refuse a run whose estimated wall time (beads x steps at the serial speed measured here) exceeds this, or 'off'", dim="s", positive=True, off=True, physics=False),
    "run.seed": Field("int", 12345, "random seed (placement, strengths)", nonnegative=True),
    # numerics
    "numerics.safety": Field("float", 0.5, "time step as a fraction of the smallest stability limit", lo=0.0, hi=1.0),
    "numerics.max_bond_strain": Field("float", 0.01, "target bond strain at the estimated peak tension (sets bond stiffness)", lo=0.0, hi=0.2),
    "numerics.max_strain_per_step": Field("float", "auto", "accuracy limit on G*dt (the step is numerics.safety of it), or 'auto': 1e-3 for the explicit update and the implicit Euler step, 1.6e-2 for BDF2 (a fibre buckling in shear then peaks within 0.35 % of its converged angle with either scheme: Euler at 3e-5 s, BDF2 at 4.8e-4 s at G = 16.65 1/s; benchmarks/results/speed_error_bdf2.md); the loop test's auto stays 1e-3", lo=0.0, hi=0.1, auto=True),
    "numerics.integrator": Field("choice", "implicit", "overdamped update: 'implicit' (plugin fix fibre/implicit: one linearised implicit step per time step, numerics.implicit_scheme, solved by conjugate gradients; accuracy sets the step, not the stiff bonds, joints and contacts) or 'explicit' (fix brownian: the stiffness limits the step; on the paper cell 3.85e-6 s, ~400 h for 150 s)", choices=("explicit", "implicit")),
    "numerics.implicit_scheme": Field("choice", "bdf2", "implicit: 'bdf2' (the two-step backward differentiation formula, second order: the bonded forces linearised about the state extrapolated from the last two steps, the contacts about the step's start; the same cost per step as Euler's and fewer solver iterations; the first step of a run, after a break or after sub-steps is Euler's) or 'euler' (the linearised implicit Euler step, first order; the scheme of runs made before this key). Measured: a buckling fibre's peak angle -0.3 % at 4.8e-4 s against Euler's -5.4 %, benchmarks/results/speed_error_bdf2.md", choices=("euler", "bdf2"), legacy="euler"),
    "numerics.implicit_tolerance": Field("float", 1.0e-4, "relative residual at which the implicit step's conjugate-gradient solve stops, or sooner by numerics.solve_error (1e-4 alone: its error is ~1e-4 of the time step's own in the paper cell, benchmarks/results/solver_tolerance.md)", lo=0.0, hi=0.1),
    "numerics.solve_error": Field("quantity", "auto", "implicit: the step's solve also stops once no bead's displacement can be off by more than this, nor by more than numerics.solve_error_fraction of the step's own displacement (the bound: the residual over the drag, |r|/zeta, bounds the error's 2-norm over all beads, as zeta I + dt J >= zeta I); it stops at the first of this and numerics.implicit_tolerance. 'auto': D/(5B), at most D/10 (0.4 of the contact law's decay length; on the paper cell's plateau 1.41-1.44x faster than the relative residual 1e-4 alone, 1.2x while it breaks, with one step's error 1 % of its motion, runs/paper/solve_error); 'off': the relative residual alone", dim="mm", positive=True, auto=True, off=True),
    "numerics.solve_error_fraction": Field("float", 0.03, "implicit: the fraction of the step's displacement (2-norm over all beads) that bounds the solve's error with numerics.solve_error", lo=0.0, hi=0.5),
    "numerics.contact_newton": Field("int", 8, "implicit: most Newton iterations per step on the exponential contact law (0: the plain linearised step, which takes a pair that one step closes by more than D/(2B) past its balance or through its partner: fragment cells and A at 10x then fail; in the sheared full cell at 2.4e-4-4.8e-4 s the iterations cost 14-39 % and change no close-pair count measured, benchmarks/results/contact_accuracy.md)", nonnegative=True),
    "numerics.contact_newton_tolerance": Field("float", 0.2, "implicit: the Newton iterations stop when every contact's force at the end of the step is within this fraction of max(F, A) of its linearisation (0.2: in the paper cell at 2.4e-4 s 18 % more CG iterations and 14 % more time per step than none, benchmarks/results/engine_levers.md; contacts weaker than A keep errors up to 0.2 A)", lo=1e-6, hi=1.0),
    "numerics.settle_time": Field("quantity", "auto", "couette: the packed cell relaxes at rest this long before the clock starts (its joints are bent up to fibres.max_joint_angle), at numerics.settle_timestep; 'auto': 15 single-joint relaxation times with the implicit integrator when its step is larger than the settle step, else 0", dim="s", nonnegative=True, auto=True),
    "numerics.settle_timestep": Field("quantity", "auto", "step of the settling at rest, or 'auto': a joint let go from fibres.max_joint_angle moves its bead by at most D/4 per step", dim="s", positive=True, auto=True),
    "numerics.break_substeps": Field("int", "auto", "implicit: a check that cuts joints is followed by one check interval run in this many sub-steps (a cut joint's arms spring back at 2 K alpha/(l zeta), ~250 mm/s at R_c = 200 um, within a few joint relaxation times: a large step linearises the contacts they run into where they stood); 'auto': enough that the fastest arm moves at most D per sub-step (1 at small steps); 1: never", positive=True, auto=True),
    "numerics.step_displacement": Field("quantity", "auto", "implicit: the step adapts so that no bead moves farther than this relative to the flow in one (sub-)step: after each chunk the next is run in as many sub-steps as the fastest bead's speed then asks (a large step linearises the contacts where they stood, and a pair that one step closes by much more than its decay length is missed); a chunk in which a bead went 3x farther, in which the contact style met a bond past l_max, or in which a step carried a contact pair past D/2 into its partner, is run again in more sub-steps; 'auto': 2D/3 (runs/paper/step_bound: on the paper cell's plateau 1.45-1.51x faster than D/3, with the same breaks within the seed spread while it breaks); 'off': the step stays as set", dim="mm", positive=True, auto=True, off=True),
    "numerics.contact_prune": Field("quantity", "auto", "margin of the contact style's inner pair list, or 'auto' (D/2); 0 visits every listed pair. Speed only: pairs left out are provably beyond the cutoff", dim="mm", nonnegative=True, auto=True, physics=False),
    "numerics.neighbor_skin": Field("quantity", "auto", "neighbour-list skin, or 'auto' (one segment length; half of one in the couette scene). Speed only: lists are rebuilt whenever an atom moves half the skin", dim="mm", positive=True, auto=True, physics=False),
}

SECTIONS = sorted({k.split(".")[0] for k in SCHEMA if "." in k})


def _fmt_allowed(f: Field) -> str:
    if f.kind == "quantity":
        allowed = f"a quantity with units of {ureg(f.dim).dimensionality} such as '{f.default if f.default != 'auto' else '1 ' + f.dim}'"
        if f.auto:
            allowed += " or 'auto'"
        if f.off:
            allowed += " or 'off'"
        return allowed
    if f.kind == "choice":
        return "one of " + ", ".join(repr(c) for c in f.choices)
    if f.kind == "vector":
        return "'auto'/'centre' or a list of three lengths such as ['2 mm', '2 mm', '2 mm']"
    if f.kind == "ratios":
        return "'auto' or three positive numbers"
    if f.kind == "interval":
        return "a wall time such as '10 min', a positive number of steps such as 5000 or '5000 steps', or 'off'"
    return {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string"}[f.kind]


def _parse_quantity(key: str, f: Field, value: Any) -> pint.Quantity | str:
    if f.auto and value == "auto":
        return "auto"
    if f.off and value == "off":
        return "off"
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ConfigError(f"{key}: expected {_fmt_allowed(f)}, got {value!r}")
    if isinstance(value, (int, float)):
        if ureg(f.dim).dimensionless:
            q = Q_(value, "")
        else:
            raise ConfigError(f"{key}: {value!r} has no unit; expected {_fmt_allowed(f)}")
    else:
        try:
            q = ureg(value) if value.strip() else None
        except Exception:
            raise ConfigError(f"{key}: cannot parse {value!r}; expected {_fmt_allowed(f)}") from None
        if q is None:
            raise ConfigError(f"{key}: empty value; expected {_fmt_allowed(f)}")
        if not isinstance(q, pint.Quantity):
            q = Q_(q, "")
        if q.dimensionless and not ureg(f.dim).dimensionless:
            raise ConfigError(f"{key}: {value!r} has no unit; expected {_fmt_allowed(f)}")
    if q.dimensionality != ureg(f.dim).dimensionality:
        raise ConfigError(f"{key}: {value!r} has the wrong dimension ({q.dimensionality}); expected {_fmt_allowed(f)}")
    mag = q.to(f.dim).magnitude
    if not math.isfinite(mag):
        raise ConfigError(f"{key}: {value!r} is not finite")
    if f.positive and mag <= 0:
        raise ConfigError(f"{key}: must be positive, got {value!r}")
    if f.nonnegative and mag < 0:
        raise ConfigError(f"{key}: must not be negative, got {value!r}")
    return q


def _parse_number(key: str, f: Field, value: Any):
    if f.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if f.kind == "int":
        if f.auto and value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, str) and value.strip().lstrip("+-").isdigit():
                value = int(value)
            else:
                also = " or 'auto'" if f.auto else ""
                raise ConfigError(f"{key}: expected an integer{also}, got {value!r}")
        if f.positive and value <= 0:
            raise ConfigError(f"{key}: must be a positive integer, got {value!r}")
        if f.nonnegative and value < 0:
            raise ConfigError(f"{key}: must not be negative, got {value!r}")
        return value
    # dimensionless float: a number, or a string like "30 %"
    if f.auto and value == "auto":
        return value
    also = " or 'auto'" if f.auto else ""
    if isinstance(value, bool):
        raise ConfigError(f"{key}: expected a number{also}, got {value!r}")
    if isinstance(value, str):
        try:
            q = ureg(value)
        except Exception:
            raise ConfigError(f"{key}: cannot parse {value!r}; expected a number{also}") from None
        if isinstance(q, pint.Quantity):
            if not q.dimensionless:
                raise ConfigError(f"{key}: {value!r} must be dimensionless (a number or a percentage)")
            q = q.to("").magnitude
        value = float(q)
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key}: expected a number{also}, got {value!r}")
    value = float(value)
    if f.nonnegative and value < 0:
        raise ConfigError(f"{key}: must not be negative, got {value!r}")
    if f.lo is not None and not (value > f.lo):
        raise ConfigError(f"{key}: must be greater than {f.lo:g}, got {value!r}")
    if f.hi is not None and not (value <= f.hi):
        raise ConfigError(f"{key}: must be at most {f.hi:g}, got {value!r}")
    return value


def _parse_vector(key: str, value: Any):
    if value in ("auto", "centre", "center"):
        return "centre" if value == "center" else value
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"{key}: expected 'auto'/'centre' or a list of three lengths, got {value!r}")
    f = Field("quantity", "1 mm", "", dim="mm", positive=key == "cell.size", nonnegative=False)
    return [_parse_quantity(f"{key}[{i}]", f, v) for i, v in enumerate(value)]


def _parse_interval(key: str, f: Field, value: Any):
    """("steps", n), ("wall", seconds) or None ('off')."""
    if value in ("off", "none"):
        return None
    if isinstance(value, str):
        words = value.split()
        if len(words) == 2 and words[1] in ("step", "steps") or len(words) == 1 and words[0].isdigit():
            if not words[0].lstrip("+-").isdigit():
                raise ConfigError(f"{key}: {value!r} is not a whole number of steps; expected {_fmt_allowed(f)}")
            value = int(words[0])
    if isinstance(value, int) and not isinstance(value, bool):
        if value <= 0:
            raise ConfigError(f"{key}: must be a positive number of steps, got {value!r}")
        return ("steps", value)
    try:
        q = _parse_quantity(key, Field("quantity", "10 min", "", dim="s", positive=True), value)
    except ConfigError:
        raise ConfigError(f"{key}: expected {_fmt_allowed(f)}, got {value!r}") from None
    return ("wall", float(q.to("s").magnitude))


def parse_value(key: str, value: Any):
    """Validate one value; return its parsed form (pint Quantity, number, ...)."""
    f = SCHEMA[key]
    if f.kind == "quantity":
        return _parse_quantity(key, f, value)
    if f.kind == "choice":
        if value not in f.choices:
            raise ConfigError(f"{key}: expected {_fmt_allowed(f)}, got {value!r}")
        return value
    if f.kind == "vector":
        return _parse_vector(key, value)
    if f.kind == "ratios":
        if value == "auto":
            return value
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(a, (int, float)) and not isinstance(a, bool) and a > 0 for a in value)):
            raise ConfigError(f"{key}: expected 'auto' or three positive numbers like [2, 1, 1], got {value!r}")
        return [float(a) for a in value]
    if f.kind == "interval":
        return _parse_interval(key, f, value)
    if f.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return _parse_number(key, f, value)


def flatten(table: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _unknown(key: str) -> ConfigError:
    import difflib

    near = difflib.get_close_matches(key, list(SCHEMA), n=1, cutoff=0.75)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    return ConfigError(f"{key}: unknown config key{hint}; see 'fibrelammps config' for all keys")


def parse_set(items: list[str]) -> dict:
    """Parse ``--set KEY=VALUE`` items; VALUE is read as TOML when it parses, else as a string."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        key = key.strip()
        raw = raw.strip()
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out[key] = value
    return out


@dataclass
class Config:
    """A validated configuration.

    ``raw`` holds the user-facing values (strings with units), ``values`` the parsed ones.
    """

    raw: dict
    values: dict = field(default_factory=dict)
    source: str = "<defaults>"

    def __getitem__(self, key):
        return self.values[key]

    def as_toml_dict(self) -> dict:
        nested: dict = {}
        for key in SCHEMA:
            v = self.raw[key]
            parts = key.split(".")
            d = nested
            for p in parts[:-1]:
                d = d.setdefault(p, {})
            d[parts[-1]] = v
        return nested

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.as_toml_dict())

    def physics_hash(self) -> str:
        ident = {k: self.raw[k] for k, f in SCHEMA.items()
                 if f.physics and (f.legacy is None or self.raw[k] != f.legacy)}
        return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:12]


def same_settings(text: str, cfg: "Config") -> bool:
    """Whether a saved config (TOML text) is ``cfg``: the same text, or the same once read
    through this version's schema (:func:`canonical_toml`)."""
    now = cfg.to_toml()
    return text == now or canonical_toml(text) == now


def canonical_toml(text: str) -> str | None:
    """A saved config (its TOML text) as this version writes it: keys added since it was saved
    take their defaults, so that a run interrupted before a new setting existed still matches
    its own command; a key with a ``legacy`` value takes that (the behaviour the run had). None
    when the text no longer resolves (a key this version lacks)."""
    try:
        saved = flatten(tomllib.loads(text))
        saved.update({k: f.legacy for k, f in SCHEMA.items() if f.legacy is not None and k not in saved})
        return resolve(overrides=saved).to_toml()
    except (ConfigError, tomllib.TOMLDecodeError):
        return None


def resolve(scene: str | None = None, file: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Build a validated config: schema defaults < scene defaults < file < overrides."""
    from .scenes import SCENES  # scene defaults

    user: dict = {}
    source = "<defaults>"
    if file is not None:
        path = Path(file)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"config file {str(path)!r}: {exc.strerror}") from None
        try:
            user = flatten(tomllib.loads(text))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {str(path)!r}: invalid TOML ({exc})") from None
        source = str(path)
    overrides = dict(overrides or {})
    for key in list(user) + list(overrides):
        if key not in SCHEMA:
            raise _unknown(key)
    name = overrides.get("scene", user.get("scene", scene or SCHEMA["scene"].default))
    if name not in SCENES:
        raise ConfigError(f"scene: unknown scene {name!r}; built-in scenes: {', '.join(sorted(SCENES))}")
    raw = {k: copy.deepcopy(f.default) for k, f in SCHEMA.items()}
    raw.update(SCENES[name].defaults)
    raw.update(user)
    raw.update(overrides)
    raw["scene"] = name
    values = {k: parse_value(k, v) for k, v in raw.items()}
    cfg = Config(raw=raw, values=values, source=source)
    SCENES[name].validate(cfg)
    return cfg
