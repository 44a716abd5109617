"""How much of the implicit step's error on the buckling case is the rotational friction's.

    .venv/bin/python benchmarks/buckle_rotfric.py > benchmarks/results/buckle_rotfric.md

The buckling case of ``speed_error.py`` (a 2.5 mm fibre at 170 deg to the flow, buckled by the
compressional quadrant at G = 16.65 1/s), with the rotational friction on (plugin fix
fibre/rotfric, as in every cell) and off, each against its own explicit reference (the explicit
scheme with the implicit model's springs). The implicit step treats bonds, joints and contacts in
its linear system; the rotational friction enters its right-hand side explicitly (its README), so
that part of the step stays first order whatever the scheme. The table says how much of the peak
angle's error that part carries.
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

STEPS = [("BDF2", "bdf2", "4.8e-4 s"), ("BDF2", "bdf2", "9.6e-4 s"), ("Euler", "euler", "4.8e-4 s")]


def main() -> None:
    n = 25
    topo = compressed_start(n, se.L_SEG, 170.0, seed=4)
    duration = 10.0 / se.G
    k_implicit = se.resolve_model(scene="single-fibre", fibres__length="2.5 mm", flow__shear_rate=f"{se.G} 1/s",
                                  numerics__integrator="implicit").bonds.k
    matched = peak_tension(se.ZETA, se.G, se.L_SEG, n) / (k_implicit * se.L_SEG)
    rows = []
    for rotfric in (True, False):
        hydro = dict(hydro__rotational_friction_fix="plugin") if rotfric else dict(hydro__rotational_friction=False)
        cases = [("explicit (reference)", "explicit", "auto", dict(numerics__max_bond_strain=matched))]
        cases += [(lab, "implicit", dt, dict(numerics__implicit_scheme=sch)) for lab, sch, dt in STEPS]
        ref = None
        for label, integ, dt, extra in cases:
            sim, out, _ = se.run("single-fibre", f"rf-{rotfric}-{label.split()[0]}-{dt}", topology=topo,
                                 fibres__length="2.5 mm", flow__shear_rate=f"{se.G} 1/s", numerics__integrator=integ,
                                 run__timestep=dt, run__duration=f"{duration} s",
                                 run__output_interval=f"{duration / 600} s", **hydro, **extra)
            d = read_dump(out / "traj.lammpsdump")
            a = se.joint_angles(d.positions()).max(axis=1)
            peak = float(a.max())
            ref = peak if ref is None else ref
            rows.append({"rotational friction": "on" if rotfric else "off", "scheme": label,
                         "dt (s)": f"{sim.model.dt:.3g}", "peak joint angle (rad)": f"{peak:.5f}",
                         "error vs its reference": f"{100 * (peak / ref - 1):+.2f} %"})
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
