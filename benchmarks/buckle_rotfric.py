"""How much of the implicit step's error on the buckling case is the rotational friction's.

    .venv/bin/python benchmarks/buckle_rotfric.py > benchmarks/results/buckle_rotfric.md

The buckling case of ``speed_error.py`` (a 2.5 mm fibre at 170 deg to the flow, buckled by the
compressional quadrant at G = 16.65 1/s), with the rotational friction on (plugin fix
fibre/rotfric, as in every cell) and off, each against its own explicit reference (the explicit
scheme with the implicit model's springs). The implicit step treats bonds, joints and contacts in
its linear system; the rotational friction enters its right-hand side explicitly with fix
fibre/rotfric (hydro.rotational_friction_fix = 'plugin'), so that part of the step stays first
order whatever the scheme, or the linear system too (rotfric yes: 'implicit'). The table says how
much of the peak angle's error each carries.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import speed_error as se  # noqa: E402

from fibrelammps.analysis.dump import read_dump  # noqa: E402
from fibrelammps.physics.bonds import peak_tension  # noqa: E402
from fibrelammps.scenes.single_fibre import compressed_start  # noqa: E402

VARIANT = {"plugin": "on, explicit in the step (fix fibre/rotfric)", "implicit": "on, in the step's matrix (rotfric yes)",
           "on": "on", "off": "off"}
STEPS = [("BDF2", "bdf2", "4.8e-4 s"), ("BDF2", "bdf2", "7.2e-4 s"), ("BDF2", "bdf2", "9.6e-4 s"), ("Euler", "euler", "4.8e-4 s")]


def main() -> None:
    n = 25
    topo = compressed_start(n, se.L_SEG, 170.0, seed=4)
    duration = 10.0 / se.G
    k_implicit = se.resolve_model(scene="single-fibre", fibres__length="2.5 mm", flow__shear_rate=f"{se.G} 1/s",
                                  numerics__integrator="implicit").bonds.k
    matched = peak_tension(se.ZETA, se.G, se.L_SEG, n) / (k_implicit * se.L_SEG)
    rows = []
    # the rotational friction: explicit in the step's right-hand side (plugin fix fibre/rotfric),
    # in its linear system (fix fibre/implicit rotfric yes), or off; "on" has one reference
    refs = {}
    for variant in ("plugin", "implicit", "off"):
        hydro = (dict(hydro__rotational_friction=False) if variant == "off"
                 else dict(hydro__rotational_friction_fix=variant))
        ref_key = "off" if variant == "off" else "on"
        cases = [] if ref_key in refs else [("explicit (reference)", "explicit", "auto",
                                              dict(numerics__max_bond_strain=matched,
                                                   **(dict(hydro__rotational_friction_fix="plugin")
                                                      if ref_key == "on" else {})))]
        cases += [(lab, "implicit", dt, dict(numerics__implicit_scheme=sch)) for lab, sch, dt in STEPS]
        for label, integ, dt, extra in cases:
            kw = {**hydro, **extra}
            sim, out, _ = se.run("single-fibre", f"rf-{variant}-{label.split()[0]}-{dt}", topology=topo,
                                 fibres__length="2.5 mm", flow__shear_rate=f"{se.G} 1/s", numerics__integrator=integ,
                                 run__timestep=dt, run__duration=f"{duration} s",
                                 run__output_interval=f"{duration / 600} s", **kw)
            d = read_dump(out / "traj.lammpsdump")
            a = se.joint_angles(d.positions()).max(axis=1)
            peak = float(a.max())
            refs.setdefault(ref_key, peak)
            rows.append({"rotational friction": VARIANT[variant] if integ == "implicit" else VARIANT[ref_key],
                         "scheme": label, "dt (s)": f"{sim.model.dt:.3g}", "peak joint angle (rad)": f"{peak:.5f}",
                         "error vs its reference": f"{100 * (peak / refs[ref_key] - 1):+.2f} %"})
    print("# The buckling case with and without the rotational friction (serial, one after the other)\n")
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(r[c] for c in cols) + " |")
    print("\nCommand: `python benchmarks/buckle_rotfric.py`")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
