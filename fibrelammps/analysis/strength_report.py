"""``fibrelammps fit-strength``: read break radii from a CSV, fit, print a table, draw a Weibull
probability plot."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..units import Q_, ureg

#: a radius column with its unit: ``break_radius_um``, ``radius_mm``, ``radius [um]``, ``R (µm)``
_COLUMN = re.compile(r"^(?P<name>.*?radius.*?|R)(?:_(?P<suffix>[A-Za-zµ]+)|\s*[\[(](?P<bracket>[^\])]+)[\])])$",
                     re.IGNORECASE)


def _unit(text: str):
    """A pint length unit from a column's unit text, or None."""
    try:
        q = ureg(text.replace("µ", "u"))
    except Exception:
        return None
    if not hasattr(q, "dimensionality") or q.dimensionality != ureg("m").dimensionality:
        return None
    return q


def radius_columns(columns) -> dict:
    """Columns that hold radii with a length unit -> the factor to um (break radii first)."""
    found = {}
    for c in columns:
        hit = _COLUMN.match(str(c).strip())
        if not hit:
            continue
        unit = _unit(hit.group("suffix") or hit.group("bracket"))
        if unit is not None:
            found[c] = float(unit.to("um").magnitude)
    return dict(sorted(found.items(), key=lambda kv: "break" not in kv[0].lower()))


def read_radii(path: str | Path, column: str | None = None) -> tuple[np.ndarray, str]:
    """The radii (um) of a CSV's radius column and the column's name.

    Accepts the loop test's ``break_radii.csv`` (``break_radius_um``), a run's ``breaks.csv``
    (``radius_um``) and any CSV with a column like ``radius_mm`` or ``radius [um]``.
    """
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable CSV ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    found = radius_columns(df.columns)
    allowed = "a column of radii with a length unit in its name, such as break_radius_um, radius_mm or 'radius [um]'"
    if column is not None:
        if column not in df.columns:
            raise ConfigError(f"--column: {path} has no column {column!r}; its columns: {', '.join(map(str, df.columns))}")
        if column not in found:
            raise ConfigError(f"--column: {column!r} names no length unit; expected {allowed}")
    elif not found:
        raise ConfigError(f"{path}: no radius column; expected {allowed}; its columns: "
                          f"{', '.join(map(str, df.columns)) or 'none'}")
    name = column or next(iter(found))
    values = pd.to_numeric(df[name], errors="coerce").to_numpy(float)
    bad = ~np.isfinite(values) | (values <= 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ConfigError(f"{path}: column {name!r} row {k + 1} is {df[name].iloc[k]!r}; every radius must be a "
                          f"positive number")
    if len(values) < 3:
        raise ConfigError(f"{path}: column {name!r} has {len(values)} radii; a fit needs at least 3")
    return values * found[name], name


def length_um(option: str, text: str) -> float:
    """A length option such as ``"119 um"`` in um (one-line error naming the option)."""
    try:
        q = Q_(ureg(text))
    except Exception:
        raise ConfigError(f"{option}: cannot parse {text!r}; expected a length such as '119 um'") from None
    if q.dimensionality != ureg("m").dimensionality:
        raise ConfigError(f"{option}: {text!r} is not a length; expected a length with its unit such as '119 um'")
    value = float(q.to("um").magnitude)
    if not value > 0:
        raise ConfigError(f"{option}: must be positive, got {text!r}")
    return value


def weibull_y(p):
    """The Weibull probability plot's ordinate, ln(-ln(1 - P))."""
    return np.log(-np.log1p(-np.asarray(p, float)))


def weibull_ranks(r_um) -> tuple[np.ndarray, np.ndarray]:
    """Break radii largest first (the first to break) and their ordinates at Bernard's median
    ranks: P = (i - 0.3) / (n + 0.4), the fraction of loops broken above R."""
    r = np.sort(np.asarray(r_um, float))[::-1]
    n = len(r)
    return r, weibull_y((np.arange(1, n + 1) - 0.3) / (n + 0.4))


def weibull_curve(law, m: float, r_min: float, r_max: float, lo: float, n: int = 400):
    """A law's curve on the plot between ``lo`` and ``r_max`` (um): R and ln(-ln(1 - P))."""
    grid = np.geomspace(lo, r_max, n)
    p = 1.0 - law.cdf(grid, m, r_min, r_max)
    ok = (p > 1e-6) & (p < 1 - 1e-9)
    return grid[ok], weibull_y(p[ok])


def weibull_axes(ax, lo: float, hi: float, title: str) -> None:
    """Log radius axis with plain ticks between ``lo`` and ``hi`` (um), labels, grid, legend."""
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    ax.set_xscale("log")
    nice = np.array([1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8])
    ticks = np.concatenate([nice * 10.0**k for k in range(-1, 6)])
    ax.xaxis.set_major_locator(FixedLocator(ticks[(ticks >= lo * 0.95) & (ticks <= hi * 1.05)]))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("radius of curvature at break R (µm)")
    ax.set_ylabel("ln(-ln(1 - P)),  P = fraction broken above R")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)


def weibull_plot(r_um: np.ndarray, fit, law, path: str | Path, title: str) -> Path:
    """Weibull probability plot: ln(-ln(1 - P)) against R on a log axis, P the fraction of
    loops broken before their radius came down to R (eq. 17's P), data at median ranks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r, y = weibull_ranks(r_um)
    lo = min(r.min(), fit.r_min)
    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    ax.plot(r, y, "o", ms=4, label=f"data (n = {len(r)}, median ranks)")
    lo_ci, hi_ci = fit.m_ci
    ax.plot(*weibull_curve(law, fit.m, fit.r_min, fit.r_max, lo), "-",
            label=f"fit: m = {fit.m:.3g} [{lo_ci:.3g}, {hi_ci:.3g}], R = {fit.r_min:.4g}-{fit.r_max:.4g} µm")
    weibull_axes(ax, lo, fit.r_max, title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run(args) -> int:
    """The command: read, fit, print, plot."""
    from .strength_fit import fit_strength
    from .strength_law import Eq17

    r, name = read_radii(args.radii, args.column)
    r_min = length_um("--r-min", args.r_min) if args.r_min is not None else None
    r_max = length_um("--r-max", args.r_max) if args.r_max is not None else None
    if (r_min is None) != (r_max is None):
        raise ConfigError("--r-min/--r-max: give both (the law's support) or neither (then both are fitted)")
    if r_min is not None and not r_min < r_max:
        raise ConfigError(f"--r-max: must exceed --r-min ({r_max:g} um <= {r_min:g} um)")
    if r_min is not None and (r.min() < r_min or r.max() > r_max):
        raise ConfigError(f"--r-min/--r-max: the radii span {r.min():.4g}-{r.max():.4g} um, outside "
                          f"[{r_min:g}, {r_max:g}] um")
    if args.bootstrap < 10:
        raise ConfigError(f"--bootstrap: at least 10 replicates, got {args.bootstrap}")
    if not 0.5 <= args.level < 1.0:
        raise ConfigError(f"--level: a confidence level in [0.5, 1), got {args.level}")
    if args.profile is not None:
        from .loop_law import LoopProfile, WeakestLink

        if r_min is None:
            raise ConfigError("--profile: the weakest-link fit needs --r-min and --r-max")
        try:
            law = WeakestLink(LoopProfile.read(args.profile))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--profile: {exc}") from None
        if r.max() > law.profile.apex[0] or r.min() < law.profile.apex[-1]:
            raise ConfigError(f"--profile: the radii span {r.min():.4g}-{r.max():.4g} um, beyond the profile's apex "
                              f"radii {law.profile.apex[-1]:.4g}-{law.profile.apex[0]:.4g} um")
    else:
        law = Eq17()
    fit = fit_strength(r, law=law, r_min=r_min, r_max=r_max, level=args.level, n_boot=args.bootstrap,
                       rng=np.random.default_rng(args.seed))
    print(f"fit of {law.name} to {fit.n} radii: {args.radii} (column {name})")
    print(fit.table())
    plot = Path(args.plot) if args.plot else Path(args.radii).with_name(Path(args.radii).stem + "_weibull.png")
    try:
        weibull_plot(r, fit, law, plot, f"{Path(args.radii).name}: {law.name}")
    except OSError as exc:
        raise ConfigError(f"--plot: cannot write {plot} ({exc.strerror or exc}); name a writable PNG path") from None
    print(f"Weibull plot: {plot}")
    return 0
