"""Rendering LAMMPS inputs from the packaged Jinja templates (StrictUndefined)."""

from __future__ import annotations

from importlib import resources

import jinja2

from .scenes.base import Topology


def environment() -> jinja2.Environment:
    root = str(resources.files("fibrelammps._templates"))
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(root),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def render(template: str, **context) -> str:
    return environment().get_template(template).render(**context)


def split_run(text: str) -> tuple[str, str]:
    """Split a rendered input into its set-up part (before the first ``run`` of the run itself)
    and the rest. The set-up may hold runs of its own between ``# settle: begin`` and
    ``# settle: end`` (the packed cell settling at rest before the clock starts)."""
    lines = text.rstrip("\n").split("\n")
    inside = False
    for k, line in enumerate(lines):
        if line.startswith("# settle: "):
            inside = line.startswith("# settle: begin")
        if not inside and line.strip().startswith("run "):
            return "\n".join(lines[:k]) + "\n", "\n".join(lines[k:]) + "\n"
    raise ValueError("rendered input has no run command")


def data_file(topo: Topology, title: str, c_r: float = 0.0) -> str:
    """LAMMPS data file (atom_style molecular) with bonds, angles and a triclinic box.

    Its ``FibreProps`` section (read with ``read_data ... fix fprops NULL FibreProps``) holds
    per bead the rotational friction of its forward bond ``rotc`` (uN*mm*s), the segment
    flags ``seg`` (bit 0: bonded to tag+1, bit 1: bonded to tag-1) and its fragment id.
    """
    x, img = topo.wrapped()
    lx, ly, lz = topo.box
    out = [
        f"{title} (units: mm, g)",
        "",
        f"{topo.n_atoms} atoms",
        f"{len(topo.bonds)} bonds",
        f"{len(topo.angles)} angles",
        "1 atom types",
        "1 bond types",
        "1 angle types",
        "",
        f"0 {lx:.15g} xlo xhi",
        f"0 {ly:.15g} ylo yhi",
        f"0 {lz:.15g} zlo zhi",
        "0 0 0 xy xz yz",
        "",
        "Masses",
        "",
        f"1 {topo.bead_mass:.10g}",
        "",
        "Atoms # molecular",
        "",
    ]
    for i in range(topo.n_atoms):
        out.append(
            f"{i + 1} {topo.molecule[i]} 1 {x[i, 0]:.15g} {x[i, 1]:.15g} {x[i, 2]:.15g}"
            f" {img[i, 0]} {img[i, 1]} {img[i, 2]}"
        )
    if len(topo.bonds):
        out += ["", "Bonds", ""]
        out += [f"{k + 1} 1 {a + 1} {b + 1}" for k, (a, b) in enumerate(topo.bonds)]
    if len(topo.angles):
        out += ["", "Angles", ""]
        out += [f"{k + 1} 1 {a + 1} {b + 1} {c + 1}" for k, (a, b, c) in enumerate(topo.angles)]
    rotc = topo.bond_rotational_friction(c_r)
    seg = topo.segment_flags()
    frag = topo.fragment_ids()
    out += ["", "FibreProps", ""]
    out += [f"{i + 1} {rotc[i]:.12g} {seg[i]} {frag[i]}" for i in range(topo.n_atoms)]
    return "\n".join(out) + "\n"
