"""The analyses on a real run (fragment lengths against lengths.csv, the orientation tensor),
``fibrelammps fit-attrition`` and ``fibrelammps report`` on a run and on a sweep, and the page
opened in a real headless browser (Chromium): every image loaded, no console errors."""

import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fibrelammps.analysis import FragmentLengths, OrientationTensor, read_lengths
from fibrelammps.cli import main
from fibrelammps.report import read_experiment

# a small packed couette cell whose joints break from the start, 7 frames (about 4 s)
CELL = ["run", "couette", "--quiet", "--set", "fibres.count=40", "--set", "fibres.length=0.5 mm",
        "--set", "run.duration=0.006 s", "--set", "run.output_interval=0.001 s",
        "--set", "breakage.model=probabilistic", "--set", "breakage.sampling=per_check",
        "--set", "breakage.max_radius=600 um"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    assert main([*CELL, "--out", str(out)]) == 0
    return out


def test_fragment_lengths_from_the_dump_match_lengths_csv(run_dir):
    r = FragmentLengths.from_run(run_dir).run().results
    table = read_lengths(run_dir)
    assert len(r.times) == len(table) and r.n_fragments[-1] > r.n_fragments[0]  # there were breaks
    assert np.allclose(r.times, table.time_s, rtol=1e-9, atol=1e-12)
    assert list(r.n_fragments) == list(table.n_fibres)
    assert np.allclose(r.Ln_mm, table.Ln_mm, rtol=1e-8) and np.allclose(r.Lw_mm, table.Lw_mm, rtol=1e-8)
    assert np.all(r.counts.sum(axis=1) == r.n_fragments)
    assert np.allclose(r.counts @ r.lengths_mm, 40 * 0.5)  # breaks conserve length


def test_orientation_tensor_of_the_run(run_dir):
    r = OrientationTensor.from_run(run_dir).run().results
    f = FragmentLengths.from_run(run_dir).run().results
    assert np.allclose(np.trace(r.tensor, axis1=1, axis2=2), 1.0, atol=1e-12)
    assert np.allclose(r.tensor, np.transpose(r.tensor, (0, 2, 1)))
    # bonds = beads - fragments: 200 beads in 40 fibres
    assert list(r.n_bonds) == list(200 - f.n_fragments)
    # the packing's own orientation tensor (from the bead chains it placed, before any motion)
    import json

    a0 = np.array(json.loads((run_dir / "summary.json").read_text())["scene_info"]["orientation_tensor"])
    assert np.allclose(r.tensor[0], a0, atol=0.05)


def test_the_runs_own_orientation_csv_matches_the_dump_analysis(run_dir):
    """orientation.csv (written in the run from LAMMPS' positions and the bonds left) against
    the analysis of the dump (MDAnalysis frames, bonds from the fragment labels): same times,
    same tensor at every output, through the breaks."""
    import pandas as pd

    r = OrientationTensor.from_run(run_dir).run().results
    own = pd.read_csv(run_dir / "orientation.csv")
    assert np.allclose(own["time_s"], r.times, rtol=1e-9, atol=1e-12)
    for name, (j, k) in {"a_xx": (0, 0), "a_yy": (1, 1), "a_zz": (2, 2), "a_xy": (0, 1), "a_xz": (0, 2),
                         "a_yz": (1, 2)}.items():
        assert np.allclose(own[name], r.tensor[:, j, k], atol=1e-7), name
    assert np.allclose(own[["a_xx", "a_yy", "a_zz"]].sum(axis=1), 1.0, atol=1e-7)


def test_fit_attrition_prints_the_moulding_parameters(run_dir, capsys):
    assert main(["fit-attrition", str(run_dir), "--bootstrap", "3"]) == 0
    out = capsys.readouterr().out
    for name in ("C_B", "C_zeta", "S"):
        assert re.search(rf"^\s+{name}\s+= [0-9.e+-]+ \+- [0-9.e+-]+ \[-\]", out, re.M), out


def test_fit_attrition_bad_input(tmp_path, capsys):
    assert main(["fit-attrition", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a run directory" in err


def test_experiment_csv_with_units(tmp_path):
    p = tmp_path / "exp.csv"
    p.write_text("time [ms], Ln [um], Lw [mm]\n0, 500, 0.5\n3, 450, 0.48\n")
    e = read_experiment(p)
    assert list(e.time_s) == pytest.approx([0.0, 0.003]) and list(e.Ln_mm) == pytest.approx([0.5, 0.45])
    assert list(e.Lw_mm) == pytest.approx([0.5, 0.48])
    p.write_text("time [ms], Ln [kg]\n0, 1\n")
    assert main(["report", str(tmp_path), "--experiment", str(p)]) == 2


def _images(html: str) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', html)


def test_run_report_is_one_self_contained_page(run_dir, tmp_path, capsys):
    exp = tmp_path / "exp.csv"
    exp.write_text("time [s], Ln [mm], Lw [mm]\n0, 0.5, 0.5\n0.003, 0.47, 0.49\n0.006, 0.45, 0.48\n")
    out = tmp_path / "page.html"
    assert main(["report", str(run_dir), "--experiment", str(exp), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    html = out.read_text()
    imgs = _images(html)
    assert len(imgs) == 6  # lengths, histograms, break radii, orientation, contacts, snapshot
    assert all(src.startswith("data:image/png;base64,") for src in imgs)
    assert not re.search(r'(src|href)="(?!data:)', html)  # nothing fetched from elsewhere
    for title in ("Fibre length over time", "Length distributions", "Break radii against the strength law",
                  "Orientation tensor", "Contact diagnostics", "Snapshot of the cell", "Phelps-Tucker"):
        assert title in html
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.fixture(scope="module")
def sweep_dir(run_dir, tmp_path_factory):
    """A sweep of three points: two replicates (seeds) of one parameter set and one other point,
    made from the run with its lengths shifted so that the groups differ."""
    top = tmp_path_factory.mktemp("sweep")
    for name, seed, count, shift in (("a1", 1, 40, 0.0), ("a2", 2, 40, -0.02), ("b1", 1, 41, -0.1)):
        d = top / name
        shutil.copytree(run_dir, d)
        cfg = (d / "config.toml").read_text()
        cfg = re.sub(r"(?m)^seed = .*$", f"seed = {seed}", cfg)
        cfg = re.sub(r"(?m)^count = .*$", f"count = {count}", cfg)
        (d / "config.toml").write_text(cfg)
        t = pd.read_csv(d / "lengths.csv")
        t["Ln_mm"] += shift
        t.to_csv(d / "lengths.csv", index=False)
    return top


def test_sweep_report_groups_replicates(sweep_dir, tmp_path):
    out = tmp_path / "sweep.html"
    assert main(["report", str(sweep_dir), "--out", str(out)]) == 0
    html = out.read_text()
    assert len(_images(html)) == 1 and "varying fibres.count, run.seed" in html
    rows = re.findall(r"<tr><td>(count = \d+)</td><td>(\d+)</td>", html)
    assert rows == [("count = 40", "2"), ("count = 41", "1")]


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def test_report_renders_in_headless_chromium(run_dir, sweep_dir, tmp_path):
    browser, driver_bin = _chromium(), shutil.which("chromedriver")
    if not browser or not driver_bin:
        pytest.skip("Chromium or chromedriver not installed (apt-get install -y chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium not installed (pip install -e '.[test]')")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={tempfile.mkdtemp(dir=tmp_path)}", "--window-size=1200,900"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    pages = {"run": tmp_path / "run.html", "sweep": tmp_path / "sweep.html"}
    assert main(["report", str(run_dir), "--out", str(pages["run"])]) == 0
    assert main(["report", str(sweep_dir), "--out", str(pages["sweep"])]) == 0
    driver = webdriver.Chrome(service=Service(driver_bin), options=opts)
    try:
        for kind, page in pages.items():
            driver.get(page.resolve().as_uri())
            images = driver.execute_script(
                "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight, i.alt])")
            assert images and all(done and w > 0 and h > 0 for done, w, h, _ in images), (kind, images)
            errors = [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
            assert not errors, (kind, errors)
            assert driver.title.startswith("fibrelammps")
    finally:
        driver.quit()
