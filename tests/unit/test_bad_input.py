"""Bad input through the command line: exit 2, one line on stderr naming the field, no
traceback, nothing written. One case per row, of many kinds."""

import pytest

from fibrelammps.cli import main

BAD_TOML = 'scene = "couette"\n[fibres\nlength = "1 mm"\n'

# (id, argv after 'fibrelammps', the text the one line must contain, files to create first)
CASES = [
    ("unknown key", ["run", "--set", "fibres.lenght=1 mm"], "fibres.lenght", {}),
    ("unknown key near none", ["run", "--set", "colour=red"], "colour", {}),
    ("number without unit", ["run", "--set", "fibres.length=2.5"], "fibres.length", {}),
    ("wrong dimension", ["run", "--set", "fibres.length=2 s"], "fibres.length", {}),
    ("wrong dimension, rate", ["run", "--set", "flow.shear_rate=16 m/s"], "flow.shear_rate", {}),
    ("negative viscosity", ["run", "--set", "matrix.viscosity=-200 Pa*s"], "matrix.viscosity", {}),
    ("zero modulus", ["run", "--set", "fibres.youngs_modulus=0 GPa"], "fibres.youngs_modulus", {}),
    ("NaN quantity", ["run", "--set", "fibres.diameter=nan um"], "fibres.diameter", {}),
    ("infinite duration", ["run", "--set", "run.duration=inf s"], "run.duration", {}),
    ("NaN number", ["run", "--set", "contact.B=nan"], "contact.B", {}),
    ("infinite number", ["run", "--set", "breakage.m=inf"], "breakage.m", {}),
    ("empty value", ["run", "--set", "fibres.length="], "fibres.length", {}),
    ("bool for an integer", ["run", "--set", "fibres.count=true"], "fibres.count", {}),
    ("float for an integer", ["run", "--set", "fibres.count=2.5"], "fibres.count", {}),
    ("negative count", ["run", "--set", "fibres.count=-3"], "fibres.count", {}),
    ("huge count (memory)", ["run", "--set", "fibres.count=100000000"], "fibres.count", {}),
    ("huge duration (disk)", ["run", "--set", "run.duration=1e9 s"], "run.output_interval", {}),
    ("fraction above one", ["run", "--set", "fibres.weight_fraction=1.5"], "fibres.weight_fraction", {}),
    ("fraction with a length unit", ["run", "--set", "fibres.weight_fraction=30 mm"], "fibres.weight_fraction", {}),
    ("unknown choice", ["run", "--set", "breakage.model=sometimes"], "breakage.model", {}),
    ("explicit friction, short segments", ["run", "--set", "fibres.segment_length=20 um"],
     "hydro.rotational_friction_fix", {}),
    ("implicit friction, explicit step", ["run", "--set", "hydro.rotational_friction_fix=implicit", "--set",
                                          "numerics.integrator=explicit"], "hydro.rotational_friction_fix", {}),
    ("min radius above max radius", ["run", "--set", "breakage.model=probabilistic", "--set",
                                     "breakage.min_radius=400 um"], "breakage.max_radius", {}),
    ("segment shorter than diameter", ["run", "--set", "fibres.segment_length=10 um"], "fibres.segment_length", {}),
    ("length not whole segments", ["run", "--set", "fibres.length=0.65 mm"], "fibres.length", {}),
    ("unparseable quantity", ["run", "--set", "flow.shear_rate=fast"], "flow.shear_rate", {}),
    ("unknown scene", ["run", "nosuchscene"], "scene", {}),
    ("missing config file", ["run", "missing.toml"], "missing.toml", {}),
    ("config file is a folder", ["run", "folder.toml"], "folder.toml", {"folder.toml/": ""}),
    ("invalid TOML", ["run", "bad.toml"], "bad.toml", {"bad.toml": BAD_TOML}),
    ("unknown key in a file", ["run", "c.toml"], "fibres.colour", {"c.toml": '[fibres]\ncolour = "red"\n'}),
    ("wrong type in a file", ["run", "c.toml"], "run.seed", {"c.toml": '[run]\nseed = "twelve"\n'}),
    ("--set without =", ["run", "--set", "fibres.length"], "--set", {}),
    ("vector of two", ["run", "shear-cell", "--set", 'cell.size=["1 mm", "1 mm"]'], "cell.size", {}),
    ("negative ratio", ["run", "--set", "cell.aspect=[1, -1, 1]"], "cell.aspect", {}),
    ("checkpoint interval in words", ["run", "--set", "run.checkpoint_interval=soon"], "run.checkpoint_interval", {}),
    ("checkpoint interval of 0 steps", ["run", "--set", "run.checkpoint_interval=0"], "run.checkpoint_interval", {}),
    ("negative checkpoint time", ["run", "--set", "run.checkpoint_interval=-5 min"], "run.checkpoint_interval", {}),
    ("checkpoint interval in metres", ["run", "--set", "run.checkpoint_interval=3 m"], "run.checkpoint_interval", {}),
    ("negative time step", ["run", "--set", "run.timestep=-1e-6 s"], "run.timestep", {}),
    ("zero safety", ["run", "--set", "numerics.safety=0"], "numerics.safety", {}),
    ("friction too high", ["run", "--set", "contact.friction=100"], "contact.friction", {}),
    ("string for a bool", ["run", "--set", "hydro.rotational_friction=yes"], "hydro.rotational_friction", {}),
    ("output interval as a length", ["run", "--set", "run.output_interval=5 mm"], "run.output_interval", {}),
    ("two fibres in single-fibre", ["run", "single-fibre", "--set", "fibres.count=2"], "fibres.count", {}),
    ("too many for shear-cell", ["run", "shear-cell", "--set", "fibres.count=500"], "fibres.count", {}),
    ("negative seed", ["run", "--set", "run.seed=-1"], "run.seed", {}),
    ("zero ramp steps", ["run", "--set", "flow.ramp_steps=0"], "flow.ramp_steps", {}),
    ("position of one length", ["run", "single-fibre", "--set", 'fibres.position=["1 mm"]'], "fibres.position", {}),
    ("pencil cell", ["run", "--set", "fibres.count=20"], "fibres.count", {}),
    ("resume of nothing", ["resume", "nowhere"], "nowhere", {}),
    ("wall limit below the estimate", ["run", "--set", "run.wall_time_limit=1 s"], "run.wall_time_limit", {}),
    ("report of nothing", ["report", "nowhere"], "nowhere", {}),
    ("report of an empty folder", ["report", "empty"], "no run directory", {"empty/": ""}),
    ("report of a run without its dump", ["report", "r"], "traj.lammpsdump",
     {"r/": "", "r/summary.json": "{}", "r/config.toml": "", "r/lengths.csv": "time_s\n"}),
    ("experiment without Ln", ["report", "empty", "--experiment", "e.csv"], "Ln [unit]",
     {"empty/": "", "e.csv": "time [s], L [mm]\n0, 1\n"}),
    ("fit of a non-run", ["fit-attrition", "empty"], "not a run directory", {"empty/": ""}),
    ("negative bootstrap", ["fit-attrition", "r", "--bootstrap", "-1"], "--bootstrap",
     {"r/": "", "r/summary.json": "{}", "r/config.toml": "", "r/topology.data": "", "r/traj.lammpsdump": ""}),
]


@pytest.mark.parametrize("argv,field,files", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(argv, field, files, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        if name.endswith("/"):
            (tmp_path / name).mkdir()
        else:
            (tmp_path / name).write_text(text)
    before = sorted(p.name for p in tmp_path.iterdir())
    status = main(argv + ["--quiet"] if argv[0] == "run" else argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("fibrelammps: error: ") and field in lines[0], lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no run directory, no lock


def test_the_corpus_is_large_and_varied():
    assert len(CASES) >= 30
    assert len({c[2] for c in CASES}) >= 25  # many different fields
