"""Config parsing and validation, and the CLI's handling of bad input."""

import json
import subprocess
import sys

import pytest

from fibrelammps.config import SCHEMA, ConfigError, parse_set, resolve
from fibrelammps.model import build_model
from fibrelammps.units import Q_, to_model

REQUIRED = ["fibres.count", "fibres.length", "fibres.diameter", "fibres.segment_length",
            "fibres.youngs_modulus", "fibres.density", "fibres.weight_fraction", "fibres.initial_angle",
            "matrix.viscosity", "matrix.density", "flow.shear_rate", "hydro.rotational_friction",
            "run.duration", "run.timestep", "run.output_interval", "run.seed"]


def test_required_keys_exist_with_paper_defaults():
    for key in REQUIRED:
        assert key in SCHEMA
    cfg = resolve("single-fibre")
    assert to_model(cfg["matrix.viscosity"]) == 200.0
    assert to_model(cfg["flow.shear_rate"]) == pytest.approx(16.65)
    assert to_model(cfg["fibres.diameter"]) == pytest.approx(0.019)
    assert to_model(cfg["fibres.youngs_modulus"]) == pytest.approx(7.3e10)
    assert cfg["fibres.weight_fraction"] == pytest.approx(0.30)


def test_units_convert_once_to_g_mm_s():
    assert to_model(Q_("0.2 kPa*s")) == pytest.approx(200.0)
    assert to_model(Q_("1 N")) == pytest.approx(1e6)  # uN
    assert to_model(Q_("4.67e-10 N*m^2")) == pytest.approx(467.0)
    assert to_model(Q_("2.55 g/cm^3")) == pytest.approx(2.55e-3)


def test_overrides_and_percent():
    cfg = resolve("single-fibre", overrides=parse_set(['fibres.weight_fraction="20 %"', "run.seed=7",
                                                       "matrix.viscosity=300 Pa*s"]))
    assert cfg["fibres.weight_fraction"] == pytest.approx(0.2)
    assert cfg["run.seed"] == 7
    assert to_model(cfg["matrix.viscosity"]) == 300.0


@pytest.mark.parametrize("key,value,fragment", [
    ("matrix.viscosity", 200, "has no unit"),
    ("matrix.viscosity", "200", "has no unit"),
    ("fibres.length", "2 s", "wrong dimension"),
    ("fibres.youngs_modulus", "-73 GPa", "must be positive"),
    ("matrix.viscosity", "0 Pa*s", "must be positive"),
    ("fibres.diameter", "0 um", "must be positive"),
    ("fibres.count", 0, "positive integer"),
    ("fibres.count", 2.5, "integer"),
    ("run.timestep", "fast", "cannot parse"),
    ("hydro.rotational_friction", "yes", "true or false"),
    ("fibres.weight_fraction", 1.5, "at most 1"),
    ("bending.style", "harmonic", "one of"),
    ("fibres.lenght", "2 mm", "unknown config key"),
])
def test_bad_values_name_the_key(key, value, fragment):
    with pytest.raises(ConfigError) as exc:
        cfg = resolve("single-fibre", overrides={key: value})
        build_model(cfg)
    msg = str(exc.value)
    assert msg.startswith(key) and fragment in msg and "\n" not in msg


def test_length_must_be_whole_segments():
    with pytest.raises(ConfigError, match="fibres.length.*whole number"):
        build_model(resolve("single-fibre", overrides={"fibres.length": "0.75 mm"}))


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fibrelammps.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


@pytest.mark.parametrize("args,fragment", [
    (["--set", "matrix.viscosity=200"], "matrix.viscosity"),
    (["--set", "fibres.length=2 s"], "fibres.length"),
    (["--set", "nonsense.key=1"], "nonsense.key"),
    (["--set", "flow.shear_rate=-1 1/s"], "flow.shear_rate"),
    (["no-such-scene"], "scene"),
    (["missing.toml"], "missing.toml"),
])
def test_cli_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, args, fragment):
    out = tmp_path / "out"
    for cmd in (["config"], ["run", "--out", str(out)]):
        r = _cli(*cmd, *args, cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in r.stderr
        assert not out.exists()
    assert not (tmp_path / "runs").exists()


def test_cli_bad_toml_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[matrix]\nviscosity = "200 Pa*s"\n[fibres]\nlength = 3\n')
    r = _cli("config", str(f), cwd=tmp_path)
    assert r.returncode == 2 and "fibres.length" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_config_prints_the_resolved_toml(tmp_path):
    r = _cli("config", "single-fibre", "--set", "fibres.length=0.5 mm", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    import tomllib

    data = tomllib.loads(r.stdout)
    assert data["fibres"]["length"] == "0.5 mm" and data["scene"] == "single-fibre"
    assert "timestep_s" in r.stdout


def test_bad_input_leaves_an_existing_run_untouched(tmp_path):
    """A finished run directory is not touched by a later run with bad input."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"status": "complete"}))
    r = _cli("run", "single-fibre", "--out", str(out), "--force", "--set", "run.duration=1", cwd=tmp_path)
    assert r.returncode == 2
    assert json.loads((out / "summary.json").read_text()) == {"status": "complete"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("dt, interval", [("2.4e-4 s", "0.002 s"), ("2.4e-4 s", "0.1 s"), ("2.4e-4 s", "0.5 s"),
                                          ("1e-4 s", "0.03 s"), ("3.7e-5 s", "0.01 s"), ("auto", "0.05 s")])
@pytest.mark.parametrize("duration", ["0.1 s", "1 s", "5 s", "150 s"])
def test_the_run_lasts_its_duration_within_half_an_output_interval(dt, interval, duration):
    """Outputs come every whole number of steps; the run is whole intervals of that length, and
    it must end as near the asked duration as whole intervals allow (not the requested
    interval's count times the rounded one: 2500 intervals of 8 steps of 2.4e-4 s end at 4.8 s)."""
    over = {"run.timestep": dt, "run.output_interval": interval, "run.duration": duration}
    m = build_model(resolve("shear-cell", overrides=parse_set([f'{k}="{v}"' for k, v in over.items()])))
    every = m.output_every
    assert m.n_steps % every == 0 and m.n_steps >= every
    assert abs(every * m.dt - m.output_interval) <= 0.5 * m.dt + 1e-15  # the nearest whole steps
    if m.duration >= every * m.dt:
        assert abs(m.n_steps * m.dt - m.duration) <= 0.5 * every * m.dt * (1 + 1e-9)
    off = abs(every * m.dt - m.output_interval) > 0.01 * m.output_interval
    said = [w for w in m.timestep.warnings if w.startswith("run.output_interval")]
    assert bool(said) == off, said  # a user step that moves the interval by > 1 % is said
    if off:
        assert f"every {every} steps" in said[0]


def test_a_key_added_after_runs_were_made_keeps_their_directories_and_settings():
    """numerics.implicit_scheme came after the paper study's first runs, whose saved configs lack
    it and whose directories are named by the hash of their physics: at its legacy value
    ('euler', what those runs did) the key is left out of the hash, and a saved config without it
    reads as that value, so the study's sweep (which pins 'euler') finds its committed runs
    complete and a resumed run matches its own checkpoint. At the default ('bdf2') the identity
    differs, as the physics does."""
    from pathlib import Path

    from fibrelammps.config import same_settings
    from fibrelammps.sweep import load

    root = Path(__file__).resolve().parents[2]
    run = root / "runs/paper/work/fig07_08_grid/couette-ecaab6ebfbca"  # made before the key
    saved = (run / "config.toml").read_text()
    assert "implicit_scheme" not in saved
    point = next(p for p in load(root / "studies/sweeps/table2.toml").points
                 if p.label == "rc200_A500" and p.replicate == 0)
    assert point.cfg["numerics.implicit_scheme"] == "euler"
    assert point.cfg.physics_hash() == "ecaab6ebfbca" and same_settings(saved, point.cfg)
    bdf2 = resolve(file=str(run / "config.toml"), overrides={"numerics.implicit_scheme": "bdf2"})
    assert bdf2.physics_hash() != "ecaab6ebfbca" and not same_settings(saved, bdf2)
    assert resolve(scene="couette")["numerics.implicit_scheme"] == "bdf2"  # the default for new runs
