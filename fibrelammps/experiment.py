"""Experimental fibre lengths over time, and how far a run or a sweep is from them.

An experiment file is a CSV whose header names each column with its unit, in any pint unit::

    time [s], Ln [mm], Lw [mm]
    0, 2.5, 2.5
    10, 1.92, 2.21

(``time_s``-style names, as in a run's ``lengths.csv``, are read too). ``time`` and at least
one of ``Ln`` and ``Lw`` are required; ``Ln_sd`` and ``Lw_sd`` give the measurement's standard
deviation where known. Units are converted once, by :func:`fibrelammps.units.to_model`.
Model curves are interpolated linearly between a run's output times onto the experiment's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError

#: column name (lower case) -> (our name, a unit of the dimension it must have)
COLUMNS = {"time": ("time", "s"), "t": ("time", "s"), "ln": ("Ln", "mm"), "lw": ("Lw", "mm"),
           "ln_sd": ("Ln_sd", "mm"), "lw_sd": ("Lw_sd", "mm")}
BRACKET = re.compile(r"^(?P<name>[^\[\]()]+?)\s*[\[(](?P<unit>[^\[\]()]*)[\])]$")
ALLOWED = "'time [s]', 'Ln [mm]', 'Lw [mm]' (any units of time and length; optional 'Ln_sd', 'Lw_sd')"


@dataclass
class Experiment:
    """Measured lengths (model units: s, mm); absent columns are None."""

    time_s: np.ndarray
    values: dict  # "Ln" / "Lw" -> array (mm)
    sd: dict = field(default_factory=dict)  # "Ln" / "Lw" -> array (mm), where given
    source: str = ""

    @property
    def quantities(self) -> list[str]:
        return [q for q in ("Ln", "Lw") if q in self.values]


def _split_header(col: str) -> tuple[str, str | None]:
    col = col.strip()
    m = BRACKET.match(col)
    if m:
        return m.group("name").strip(), m.group("unit").strip()
    low = col.lower()
    for name in sorted(COLUMNS, key=len, reverse=True):  # 'Ln_sd_mm' before 'Ln_...'
        if low.startswith(name + "_"):
            return col[:len(name)], col[len(name) + 1:]
    return col, None


def _factor(path: str, col: str, unit: str | None, want: str) -> float:
    """The factor from the column's unit to the model unit of ``want``'s dimension."""
    from .units import Q_, to_model, ureg

    if not unit:
        raise ConfigError(f"experiment {path!r}: column {col!r} has no unit; name columns like {ALLOWED}")
    try:
        parsed = ureg(unit)
    except Exception:
        parsed = None
    if not hasattr(parsed, "units"):  # unparseable, or a bare number
        raise ConfigError(f"experiment {path!r}: column {col!r}: cannot read the unit {unit!r}")
    q = Q_(1.0, parsed.units)
    if q.dimensionality != ureg(want).dimensionality:
        raise ConfigError(f"experiment {path!r}: column {col!r}: {unit!r} is not a unit of "
                          f"{'time' if want == 's' else 'length'}")
    return to_model(q)


def load_experiment(path: str | Path) -> Experiment:
    """Read an experiment CSV (see the module docstring); a bad file raises ConfigError."""
    import pandas as pd

    p = str(path)
    try:
        df = pd.read_csv(path, skipinitialspace=True, comment="#")
    except FileNotFoundError:
        raise ConfigError(f"experiment {p!r}: no such file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"experiment {p!r}: cannot read it as CSV ({str(exc).splitlines()[0]})") from None
    cols = {}
    for col in df.columns:
        name, unit = _split_header(str(col))
        key = COLUMNS.get(name.lower())
        if key is None:
            raise ConfigError(f"experiment {p!r}: unknown column {str(col).strip()!r}; expected {ALLOWED}")
        if key[0] in cols:
            raise ConfigError(f"experiment {p!r}: column {str(col).strip()!r}: {key[0]} is given twice")
        cols[key[0]] = (col, _factor(p, str(col).strip(), unit, key[1]))
    if "time" not in cols:
        raise ConfigError(f"experiment {p!r}: no time column; expected {ALLOWED}")
    if "Ln" not in cols and "Lw" not in cols:
        raise ConfigError(f"experiment {p!r}: neither Ln nor Lw is given; expected {ALLOWED}")
    if not len(df):
        raise ConfigError(f"experiment {p!r}: has no rows")
    arrays = {}
    for key, (col, factor) in cols.items():
        v = pd.to_numeric(df[col], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(v))
        if len(bad):
            raise ConfigError(f"experiment {p!r}: column {str(col).strip()!r}, row {bad[0] + 1}: "
                              f"{df[col].iloc[bad[0]]!r} is not a finite number")
        arrays[key] = v * factor
        if key in ("Ln", "Lw") and np.any(arrays[key] <= 0) or key.endswith("_sd") and np.any(arrays[key] < 0):
            raise ConfigError(f"experiment {p!r}: column {str(col).strip()!r}: "
                              f"{'standard deviations must not be negative' if key.endswith('_sd') else 'lengths must be positive'}")
    if np.any(np.diff(arrays["time"]) <= 0):
        raise ConfigError(f"experiment {p!r}: column {str(cols['time'][0]).strip()!r}: times must increase")
    return Experiment(arrays["time"], {q: arrays[q] for q in ("Ln", "Lw") if q in arrays},
                      {q: arrays[f"{q}_sd"] for q in ("Ln", "Lw") if f"{q}_sd" in arrays and q in arrays}, p)


def overlap(exp: Experiment, t_model: np.ndarray) -> np.ndarray:
    """Mask of the experiment's times inside the model's recorded time span."""
    return (exp.time_s >= t_model.min() - 1e-12) & (exp.time_s <= t_model.max() + 1e-12)


def model_at(lengths, times: np.ndarray, quantity: str) -> np.ndarray:
    """A run's ``Ln``/``Lw`` (mm), linear between its output times, at ``times`` (s)."""
    return np.interp(times, lengths["time_s"].to_numpy(float), lengths[f"{quantity}_mm"].to_numpy(float))


def errors(model: np.ndarray, measured: np.ndarray) -> tuple[float, float]:
    """(RMSE in the values' unit, mean relative error) of ``model`` against ``measured``."""
    d = model - measured
    return float(np.sqrt(np.mean(d**2))), float(np.mean(np.abs(d) / measured))


def _row(exp: Experiment, mask: np.ndarray, curves: dict) -> dict:
    row = {"n_times": int(mask.sum())}
    for q in exp.quantities:
        rmse, mre = errors(curves[q][mask], exp.values[q][mask])
        row[f"RMSE_{q}_mm"], row[f"MRE_{q}_%"] = rmse, 100.0 * mre
    return row


def compare_run(run_dir: str | Path, exp: Experiment) -> dict:
    """Error metrics of one run against the experiment, on the experiment's times within the run."""
    import pandas as pd

    d = Path(run_dir)
    try:
        ln = pd.read_csv(d / "lengths.csv")
    except OSError:
        raise ConfigError(f"{d}: no lengths.csv here; not a run directory (nor a sweep: no sweep.csv)") from None
    mask = _mask(exp, ln["time_s"].to_numpy(float), str(d))
    curves = {q: model_at(ln, exp.time_s, q) for q in exp.quantities}
    return {"run": d.name, **_row(exp, mask, curves)}


def _mask(exp: Experiment, t: np.ndarray, what: str) -> np.ndarray:
    mask = overlap(exp, t)
    if not mask.any():
        raise ConfigError(f"experiment {exp.source!r}: its times ({exp.time_s.min():g}-{exp.time_s.max():g} s) "
                          f"lie outside {what}'s ({t.min():g}-{t.max():g} s)")
    return mask


def sweep_curves(table, exp: Experiment) -> dict:
    """Per point label: (the parameters row, per-replicate model curves at the experiment's times
    {quantity: array (replicates, times)}, the common time mask)."""
    out = {}
    params = [c for c in table.columns if c not in ("point", "replicate", "seed", "run_dir", "time_s", "n_fibres",
                                                      "Ln_mm", "Lw_mm", "n_breaks")]
    for label, g in table.groupby("point", sort=False):
        reps = [r for _, r in g.groupby("replicate")]
        t_end = min(float(r["time_s"].max()) for r in reps)
        curves = {q: np.array([model_at(r, exp.time_s, q) for r in reps]) for q in exp.quantities}
        out[label] = (g.iloc[0][params].to_dict(), curves,
                      (exp.time_s >= g["time_s"].min() - 1e-12) & (exp.time_s <= t_end + 1e-12))
    return out


def compare_sweep(sweep_dir: str | Path, exp: Experiment):
    """Per point: metrics of the replicate mean against the experiment, and the replicates' range."""
    import pandas as pd

    from .sweep import read_table

    table = read_table(sweep_dir)
    if table.empty:
        raise ConfigError(f"{sweep_dir}: the sweep has no complete run yet")
    rows = []
    for label, (params, curves, mask) in sweep_curves(table, exp).items():
        if not mask.any():
            raise ConfigError(f"experiment {exp.source!r}: its times lie outside the runs of point {label!r}")
        rows.append({"point": label, **params, "replicates": len(next(iter(curves.values()))),
                     **point_errors(exp, curves, mask)})
    return pd.DataFrame(rows)


def point_errors(exp: Experiment, curves: dict, mask: np.ndarray) -> dict:
    """Metrics of a point's replicate mean against the experiment on ``mask`` (its times within
    the runs), and the range of the replicates' own RMSE. ``curves``: {quantity: (replicates,
    experiment times) array}."""
    row = _row(exp, mask, {q: c.mean(axis=0) for q, c in curves.items()})
    for q, c in curves.items():
        per = [errors(ci[mask], exp.values[q][mask])[0] for ci in c]
        row[f"RMSE_{q}_replicates_mm"] = f"{min(per):.4g}-{max(per):.4g}"
    return row


def plot(target: Path, exp: Experiment, png: Path) -> Path:
    """Ln and Lw over time of a run or of a sweep's replicate means, with the experiment on top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    fig, axs = plt.subplots(1, len(exp.quantities), figsize=(5.5 * len(exp.quantities), 4), squeeze=False)
    if (target / "sweep.csv").exists() or (target / "sweep.parquet").exists():
        from .sweep import read_table

        table = read_table(target)
        series = [(lab, g.groupby("time_s")[["Ln_mm", "Lw_mm"]].mean().reset_index())
                  for lab, g in table.groupby("point", sort=False)]
    else:
        series = [(target.name, pd.read_csv(target / "lengths.csv"))]
    for ax, q in zip(axs[0], exp.quantities):
        for lab, df in series:
            ax.plot(df["time_s"], df[f"{q}_mm"], label=lab)
        ax.errorbar(exp.time_s, exp.values[q], yerr=exp.sd.get(q), fmt="ko", ms=4, label="experiment")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel({"Ln": "number-average length $L_n$ [mm]", "Lw": "weight-average length $L_w$ [mm]"}[q])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
