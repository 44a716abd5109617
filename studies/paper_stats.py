"""Statistics of the paper study over packing seeds: means with t intervals, seed bands, and
trend verdicts from differences paired by replicate.

The points of one replicate share their packing (the sweep gives replicate r the same seed at
every point), so a trend is judged on the difference between two points *within* each packing,
which removes the packing's own share of the noise; the interval is Student's t over the
replicates that both points have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

#: confidence of every interval the report gives
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Estimate:
    """Mean of ``n`` values with the half-width of its two-sided t interval (nan for n < 2)."""

    mean: float
    half: float
    sd: float
    n: int

    @property
    def lo(self) -> float:
        return self.mean - self.half

    @property
    def hi(self) -> float:
        return self.mean + self.half

    def text(self, digits: int = 3, unit: str = "") -> str:
        u = f" {unit}" if unit else ""
        if self.n == 0:
            return "-"
        if self.n < 2:
            return f"{self.mean:.{digits}f}{u} (1 seed)"
        return f"{self.mean:.{digits}f} ± {self.half:.{digits}f}{u} (n = {self.n})"


def estimate(values) -> Estimate:
    """Mean and t-interval half-width (``CONFIDENCE``) of the finite values given."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    n = len(v)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    if n == 1:
        return Estimate(float(v[0]), math.nan, math.nan, 1)
    sd = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * sd / math.sqrt(n)
    return Estimate(float(v.mean()), half, sd, n)


def paired(a: dict[int, float], b: dict[int, float]) -> Estimate:
    """The difference a - b over the replicates both have ({replicate: value})."""
    common = sorted(set(a) & set(b))
    return estimate([a[r] - b[r] for r in common])


#: a one-seed difference of break counts within this many Poisson standard deviations is noise
COUNT_Z = 2.0


def verdict(diff: Estimate, counts: tuple[float, float] | None = None) -> str:
    """Does the paper's claim 'diff > 0' hold? From the t interval of the paired difference.

    With one seed there is no interval. For a difference of two break counts Na - Nb
    (``counts``), the counting noise sqrt(Na + Nb) still says whether it could be chance: it is
    the least spread two independent counts of those sizes have (breaks of one packing are not
    independent, and seeds spread them more), so a difference within ``COUNT_Z`` of it is
    called noise, and one beyond it a 'yes' or 'no' on 1 seed still."""
    if diff.n == 0:
        return "not run"
    if diff.n == 1:
        sign = "yes" if diff.mean > 0 else "no" if diff.mean < 0 else "tie"
        if counts is not None and sum(counts) > 0:
            z = diff.mean / math.sqrt(sum(counts))
            if abs(z) <= COUNT_Z:
                return f"not resolved on 1 seed: within counting noise (z = {z:.1f})"
            return f"{sign} on 1 seed, beyond counting noise (z = {z:.1f}; no interval: needs 2+)"
        return f"{sign} on 1 seed (no interval: needs 2+)"
    if diff.lo > 0:
        return "**yes**"
    if diff.hi < 0:
        return "**no: the opposite** holds"
    return "not resolved (the interval spans 0)"


def step_value(times: np.ndarray, values: np.ndarray, t) -> np.ndarray:
    """Piecewise-constant value at ``t`` (the last record at or before it), as lengths are written."""
    i = np.searchsorted(np.asarray(times, float), np.asarray(t, float) + 1e-9, side="right") - 1
    return np.asarray(values, float)[np.clip(i, 0, None)]


def band(frames: list[pd.DataFrame], col: str, times: np.ndarray | None = None):
    """Seed band of ``col`` over time: (times, mean, min, max) across the replicates' tables
    (each with ``time_s``), on the first one's times up to the shortest run's end."""
    if times is None:
        end = min(float(f["time_s"].iloc[-1]) for f in frames)
        t0 = frames[0]["time_s"].to_numpy(float)
        times = t0[t0 <= end + 1e-9]
    m = np.vstack([step_value(f["time_s"].to_numpy(float), f[col].to_numpy(float), times) for f in frames])
    return times, m.mean(axis=0), m.min(axis=0), m.max(axis=0)
