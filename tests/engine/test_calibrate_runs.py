"""calibrate end to end on a small real sweep: the 'experiment' is a held-out run of the model at a
critical radius between the sweep's points, with a packing seed none of the replicates has.

What this shows: the sweep -> table -> calibrate chain recovers a known R_c from a model
realisation, within the uncertainty it states. It is one instance (fixed seeds), in a 40-fibre
cell whose breaks come mostly from the packing's bent joints in the first checks, so the fit
rests on how many joints lie above l/R_c, and the stated uncertainty is wide (tens of um)."""

import json

import numpy as np
import pandas as pd

from fibrelammps.cli import main

CELL = {
    "fibres.count": 40, "fibres.length": "0.3 mm", "contact.A": "100 mN", "numerics.safety": 0.25,
    "breakage.model": "critical", "run.duration": "0.005 s", "run.output_interval": "0.001 s",
    # (the chain is what is tested: on the explicit update, whose many checks per output make the
    # packing's breaks a smooth function of R_c here)
    "numerics.integrator": "explicit",
}
TRUE_RC = 450.0


def test_calibrate_recovers_a_held_out_runs_critical_radius(tmp_path, capsys):
    sets = "".join(f'"{k}" = {json.dumps(v)}\n' for k, v in CELL.items())
    f = tmp_path / "rc.toml"
    f.write_text(f'base = "couette"\nreplicates = 3\nbase_seed = 4\n[set]\n{sets}'
                 '[grid]\n"breakage.critical_radius" = ["300 um", "400 um", "500 um", "600 um"]\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "sweep"), "--jobs", "2"]) == 0
    held = ["run", "couette", "--quiet", "--out", str(tmp_path / "held"), "--set", f"breakage.critical_radius={TRUE_RC} um",
            "--set", "run.seed=99"] + [a for k, v in CELL.items() for a in ("--set", f"{k}={v}")]
    assert main(held) == 0
    ln = pd.read_csv(tmp_path / "held" / "lengths.csv")
    exp = tmp_path / "experiment.csv"
    # the experiment's header in other units than the model's files
    pd.DataFrame({"time [ms]": 1e3 * ln.time_s[1:], "Ln [um]": 1e3 * ln.Ln_mm[1:], "Lw [mm]": ln.Lw_mm[1:]}).to_csv(
        exp, index=False)
    seeds = set(pd.read_csv(tmp_path / "sweep" / "sweep.csv")["seed"])
    assert 99 not in seeds and len(seeds) == 3
    capsys.readouterr()
    assert main(["calibrate", str(tmp_path / "sweep"), "--experiment", str(exp), "--bootstrap", "400"]) == 0
    printed = capsys.readouterr().out
    assert "best breakage.critical_radius [um] = " in printed and "fit quality: chi2 = " in printed
    res = json.loads((tmp_path / "sweep" / "calibration-experiment.json").read_text())
    p = res["parameters"]["breakage.critical_radius [um]"]
    assert p["95%"][0] <= TRUE_RC <= p["95%"][1], p
    assert abs(p["best"] - TRUE_RC) <= 3 * p["sd"], p
    assert p["sd"] < 100.0  # informative: well under the 300 um swept
    assert res["n_values"] == 10 and res["surrogate"].startswith("linear interpolation on the 4-point grid")
    # compare on the same files: the points nearest the held-out R_c fit it best
    assert main(["compare", str(tmp_path / "sweep"), "--experiment", str(exp)]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()[2:]]
    rmse = {r[0]: float(r[4]) for r in rows}  # point, R_c, replicates, n_times, RMSE_Ln_mm
    assert min(rmse, key=rmse.get) in ("critical_radius=400um", "critical_radius=500um"), rmse
    assert np.isfinite(list(rmse.values())).all()
    print(printed)  # shown with pytest -s: what calibrate found
