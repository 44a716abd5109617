"""The paper study's statistics (studies/paper_stats.py): t intervals, paired verdicts, bands."""

import importlib
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ps():
    sys.path.insert(0, str(ROOT / "studies"))
    return importlib.import_module("paper_stats")


def test_interval_matches_the_t_table(ps):
    # t_{0.975} with 2 and 4 degrees of freedom from a printed table: 4.303, 2.776
    e = ps.estimate([1.0, 2.0, 3.0])
    assert e.mean == 2.0 and e.sd == pytest.approx(1.0) and e.n == 3
    assert e.half == pytest.approx(4.303 / math.sqrt(3), rel=1e-3)
    e5 = ps.estimate([2.0, 4.0, 4.0, 4.0, 6.0])
    assert e5.half == pytest.approx(2.776 * math.sqrt(2.0) / math.sqrt(5), rel=1e-3)
    assert ps.estimate([7.0]).n == 1 and math.isnan(ps.estimate([7.0]).half)
    assert ps.estimate([]).n == 0 and ps.estimate([float("nan"), 1.0]).n == 1


def test_interval_covers_the_mean_at_its_confidence(ps):
    """Over many seeded samples of 3 normal values, the 95 % interval holds the true mean
    in 95 % of them (binomial 3-sigma bounds over 4000 trials: 0.940-0.960)."""
    rng = np.random.default_rng(11)
    hits = 0
    n = 4000
    for _ in range(n):
        e = ps.estimate(rng.normal(2.5, 0.3, 3))
        hits += e.lo <= 2.5 <= e.hi
    sigma = math.sqrt(0.95 * 0.05 / n)
    assert abs(hits / n - 0.95) < 3 * sigma


def test_paired_difference_uses_common_replicates_and_cancels_the_packing(ps):
    # a shift of 0.1 on top of a packing effect of +-0.5: the pairing sees the shift, unpaired would not
    pack = {0: 0.5, 1: -0.5, 2: 0.0, 3: 0.3}
    a = {r: 2.0 + v + 0.1 + 0.01 * r for r, v in pack.items()}
    b = {r: 2.0 + v for r, v in pack.items() if r != 3}
    d = ps.paired(a, b)
    assert d.n == 3 and d.mean == pytest.approx(0.11)
    assert ps.verdict(d) == "**yes**"
    assert ps.verdict(ps.paired(b, a)).startswith("**no")
    unpaired = ps.estimate(list(a.values())[:3]).mean - ps.estimate(list(b.values())).mean
    assert unpaired == pytest.approx(0.11)  # same mean, but its spread would hide the shift:
    assert ps.estimate(list(a.values())).half > 0.5


def test_one_seed_break_counts_are_judged_against_counting_noise(ps):
    """Two independent Poisson counts of the same mean (~2200, the ramp's first second) are called
    noise in ~95 % of seeded draws (|z| <= 2: 95.4 % for a normal z; binomial 3-sigma bounds over
    2000 draws: 0.94-0.97), and a 15 % lower rate is told apart in nearly all of them (z ~ 5)."""
    rng = np.random.default_rng(5)
    same = [ps.verdict(ps.paired({0: float(a)}, {0: float(b)}), (float(a), float(b)))
            for a, b in rng.poisson(2200, (2000, 2))]
    noise = np.mean([v.startswith("not resolved on 1 seed") for v in same])
    assert 0.94 <= noise <= 0.97, noise
    fewer = [ps.verdict(ps.paired({0: float(a)}, {0: float(b)}), (float(a), float(b)))
             for a, b in zip(rng.poisson(2200, 500), rng.poisson(1870, 500))]
    assert np.mean([v.startswith("yes on 1 seed, beyond counting noise") for v in fewer]) > 0.99
    # the ramp's 14 fewer breaks of 2238 (runs/paper): noise, not a 'yes'
    assert ps.verdict(ps.paired({0: 2238.0}, {0: 2224.0}), (2238.0, 2224.0)).startswith("not resolved")
    # with 2+ seeds the t interval decides, the counts aside
    assert ps.verdict(ps.paired({0: 30.0, 1: 31.0}, {0: 10.0, 1: 11.0}), (30.0, 10.0)) == "**yes**"


def test_verdict_without_enough_seeds(ps):
    assert "not resolved" in ps.verdict(ps.paired({0: 1.0, 1: 2.0}, {0: 1.5, 1: 1.4}))
    assert "1 seed" in ps.verdict(ps.paired({0: 1.0}, {0: 0.5}))
    assert ps.verdict(ps.paired({0: 1.0}, {1: 0.5})) == "not run"


def test_band_is_stepwise_and_ends_with_the_shortest_run(ps):
    a = pd.DataFrame({"time_s": [0.0, 0.1, 0.2, 0.3], "Ln_mm": [2.5, 2.0, 1.8, 1.7]})
    b = pd.DataFrame({"time_s": [0.0, 0.1, 0.2], "Ln_mm": [2.5, 2.2, 1.6]})
    t, mean, lo, hi = ps.band([a, b], "Ln_mm")
    assert list(t) == [0.0, 0.1, 0.2]
    assert mean == pytest.approx([2.5, 2.1, 1.7]) and lo == pytest.approx([2.5, 2.0, 1.6]) and hi == pytest.approx([2.5, 2.2, 1.8])
    # a record just after an output time counts from then on (piecewise constant, as lengths.csv)
    assert ps.step_value(np.array([0.0, 0.10008]), np.array([2.5, 0.9]), [0.05, 0.1, 0.1001, 0.2]) == pytest.approx([2.5, 2.5, 0.9, 0.9])


def test_the_ramp_section_judges_the_rest_level_against_no_ramp(tmp_path):
    """Figs. 10/11's trend rows from fabricated points (one replicate): the ramp at R_c 200 against
    no ramp, and the ramp whose joints are checked only after the rest level against no ramp at
    R_c 300 (the paper's reading of its relaxation), each a difference of breaks in the first 1 s."""
    sys.path.insert(0, str(ROOT / "studies"))
    from paper_report import _fig10_11

    def point(n_early, n_late):
        t = np.concatenate([np.full(n_early, 1e-3), np.full(n_late, 2.0)])
        lengths = pd.DataFrame({"time_s": [0.0, 1.0, 5.0], "Ln_mm": [2.5, 1.0, 0.9], "Lw_mm": [2.5, 1.5, 1.4]})
        return {"replicate": 0, "lengths": lengths, "breaks": pd.DataFrame({"time_s": t, "radius_um": 300.0})}

    reps = {"rc200_A500": [point(2238, 20)], "ramp_rc200_A500": [point(2224, 41)],
            "rc300_A500": [point(5431, 5)], "ramp_rest_rc300_A500": [point(1200, 300)]}
    md, trends = [], []
    _fig10_11(reps, md, trends, None, tmp_path)
    rows = {t["paper's claim"]: t for t in trends}
    assert rows["the ramp reduces the early breakage (Fig. 10, R_c = 200 um)"]["verdict"].startswith("not resolved")
    rest = rows["...the ramp with its rest level relaxing the packing first (R_c = 300 um)"]
    assert rest["difference"].startswith("4231.0 breaks") and "beyond counting noise" in rest["verdict"]
    early = pd.read_csv(tmp_path / "fig10_11_relaxation" / "early_burst.csv")
    assert len(early) == 4  # ramp and no ramp at 200, no ramp at 300, the rest-first ramp
