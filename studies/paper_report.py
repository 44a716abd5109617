"""Tables and plots of the paper study (see ``paper.py``): reads the run directories only.

Every point may have several replicates (packing seeds; the points of one replicate share their
packing). Curves are drawn as the seed mean with a min-max band, numbers are given as the mean
with its 95 % t interval, and each of the paper's trends is judged on the difference between
two points paired by packing (``paper_stats``). Incomplete points and replicates are left out
and listed; a partial grid gives the trends that its points can show.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from fibrelammps.analysis import read_lengths
from fibrelammps.config import tomllib
from fibrelammps.physics.breakage import broken_fraction
from fibrelammps.rundir import write_atomic

from paper_stats import CONFIDENCE, Estimate, band, estimate, paired, step_value, verdict

RCS, AS = (200, 250, 300), (250, 500, 750)


# ---------------------------------------------------------------------------------------- loading
def load_point(d: Path | None, replicate: int = 0) -> dict | None:
    """The outputs of a complete run directory ``d``; None if it is absent or incomplete."""
    if d is None or not (d / "summary.json").exists():
        return None
    summary = json.loads((d / "summary.json").read_text())
    if summary.get("status") != "complete":
        return None
    lengths = read_lengths(d)
    breaks = pd.read_csv(d / "breaks.csv") if (d / "breaks.csv").exists() else pd.DataFrame(columns=["time_s", "radius_um"])
    contacts = pd.read_csv(d / "contacts.csv") if (d / "contacts.csv").exists() else None
    cfg = tomllib.loads((d / "config.toml").read_text()) if (d / "config.toml").exists() else {}  # what the run read
    return {"dir": d, "replicate": replicate, "summary": summary, "lengths": lengths, "breaks": breaks,
            "contacts": contacts, "config": cfg, "seed": cfg.get("run", {}).get("seed")}


def load_replicates(dirs: list[Path] | Path | None) -> list[dict]:
    """The complete replicates among a point's run directories (replicate index = list position)."""
    if dirs is None:
        return []
    if isinstance(dirs, Path):
        dirs = [dirs]
    return [p for r, d in enumerate(dirs) if (p := load_point(d, r)) is not None]


def orientation(rep: dict) -> pd.DataFrame | None:
    """The run's per-segment orientation tensor over time (``orientation.csv``, columns
    ``time_s, a_xx ... a_yz``): the run writes it; for a run older than that it is derived from
    the dump the first time and kept beside it (the dump is not committed). Read once per
    report (kept in ``rep``)."""
    if "orientation" not in rep:
        rep["orientation"] = _orientation_table(rep["dir"])
    return rep["orientation"]


def _orientation_table(d: Path) -> pd.DataFrame | None:
    f = d / "orientation.csv"
    if f.exists():
        return pd.read_csv(f)
    if not (d / "traj.lammpsdump").exists():
        return None
    from fibrelammps.analysis import OrientationTensor

    tab = OrientationTensor.from_run(d).run().table().rename(columns={"time [s]": "time_s"})
    write_atomic(f, tab.to_csv(index=False, float_format="%.6g"))
    return tab


def contacts_per_fibre(rep: dict) -> pd.DataFrame | None:
    """Contacts (segment pairs within the contact force's range) per initial fibre, over time:
    each pair is counted for both of its fibres."""
    c = rep["contacts"]
    if c is None or "n_contacts" not in c:
        return None
    n0 = float(rep["summary"].get("n_fibres_initial") or rep["lengths"]["n_fibres"].iloc[0])
    return pd.DataFrame({"time_s": c["time_s"], "contacts_per_fibre": 2.0 * c["n_contacts"] / n0})


# ------------------------------------------------------------------------------------- per run
def at(lengths: pd.DataFrame, t: float, col: str) -> float:
    """Value of ``col`` at the last record at or before ``t`` (lengths are piecewise constant)."""
    return float(step_value(lengths["time_s"].to_numpy(float), lengths[col].to_numpy(float), t))


def breaks_before(p: dict, t: float) -> int:
    return int((p["breaks"]["time_s"] <= t + 1e-9).sum())


def by_rep(reps: list[dict], fn) -> dict[int, float]:
    """{replicate: fn(replicate's outputs)}."""
    return {p["replicate"]: float(fn(p)) for p in reps}


def est(reps: list[dict], fn) -> Estimate:
    return estimate(list(by_rep(reps, fn).values()))


def end_time(reps: list[dict]) -> float:
    return min(float(p["lengths"]["time_s"].iloc[-1]) for p in reps)


# ------------------------------------------------------------------------------------ output
def md_table(df: pd.DataFrame, digits: int = 3) -> str:
    """A GitHub markdown table (no tabulate dependency)."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            if not np.isfinite(v):
                return "-"
            return f"{v:.{digits}f}" if 1e-2 <= abs(v) < 1e4 or v == 0 else f"{v:.3g}"
        return str(v)
    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # tables are still written
        print("paper_report: matplotlib not installed (pip install -e '.[plot]'): no plots", file=sys.stderr)
        return None
    return plt


def ln_by_breaks(rep: dict) -> pd.DataFrame:
    """Ln(t) at every break rather than at the outputs only: each break adds one fragment and
    the fibre length is conserved, so Ln = L_total / (n_0 + breaks so far), exactly (most
    breaks fall within the first output interval, where lengths.csv has no row). Columns
    ``time_s, n_fibres, Ln_mm``; kept in ``rep``."""
    if "ln_by_breaks" not in rep:
        ln = rep["lengths"]
        n0 = int(ln["n_fibres"].iloc[0])
        total = n0 * float(ln["Ln_mm"].iloc[0])
        bt = np.sort(rep["breaks"]["time_s"].to_numpy(float))
        n = n0 + np.arange(len(bt) + 2)
        n[-1] = n[-2]  # the run's end: no break
        t = np.concatenate([[0.0], bt, [float(ln["time_s"].iloc[-1])]])
        df = pd.DataFrame({"time_s": t, "n_fibres": n, "Ln_mm": total / n})
        rep["ln_by_breaks"] = df.drop_duplicates("time_s", keep="last").reset_index(drop=True)
    return rep["ln_by_breaks"]


def _band(ax, reps: list[dict], col: str, table=None, **kw):
    """Seed mean as a step curve, the seeds' min-max as a shaded band (none for one seed).
    ``table`` (a rep -> DataFrame with ``time_s`` and ``col``): by default Ln at every break
    (:func:`ln_by_breaks`), the other columns at the outputs of lengths.csv."""
    if table is None:
        table = ln_by_breaks if col == "Ln_mm" else (lambda p: p["lengths"])
    frames = [f for f in (table(p) for p in reps) if f is not None]
    if not frames:
        return
    t, mean, lo, hi = band(frames, col)
    n = len(frames)
    if "label" in kw and n > 1:
        kw["label"] += f" ({n} seeds)"
    (line,) = ax.step(t, mean, where="post", **kw)
    if n > 1:
        ax.fill_between(t, lo, hi, step="post", color=line.get_color(), alpha=0.18, lw=0)


def _axes_lengths(ax, col="Ln_mm"):
    ax.set_xlabel("time t [s]")
    ax.set_ylabel({"Ln_mm": "number-average length $L_n$ [mm]", "Lw_mm": "weight-average length $L_w$ [mm]"}[col])
    ax.grid(alpha=0.3)


def _overlay(ax, exp, col: str) -> None:
    """The user's Couette experiment on a length axis, at its times within the curves drawn."""
    q = col.split("_")[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
    if exp is None or q not in exp.values or not lines:
        return
    t_max = max(float(np.max(ln.get_xdata())) for ln in lines)
    m = exp.time_s <= t_max + 1e-9
    if m.any():
        sd = exp.sd.get(q)
        ax.errorbar(exp.time_s[m], exp.values[q][m], yerr=None if sd is None else sd[m], fmt="o" if q == "Ln" else "s",
                    color="k", mfc="none", ms=5, capsize=2, label=f"experiment, ${q[0]}_{q[1]}$")


def _params(overrides: dict) -> dict:
    """The overridden physics of a point as labelled columns."""
    out = {}
    for k, v in overrides.items():
        if k in ("breakage.critical_radius", "breakage.min_radius", "breakage.max_radius"):
            out[k.split(".")[1] + "_um"] = float(v.split()[0])
        elif k == "contact.A":
            out["A_mN"] = float(v.split()[0])
        elif k == "flow.ramp_time":
            out["ramp_time_s"] = float(v.split()[0])
        elif k == "breakage.model":
            out["breakage_model"] = v
        elif k == "breakage.m":
            out["m"] = float(v)
    return out


def write_study_tables(got: dict[str, list[dict]], folder: Path, params: dict) -> None:
    """Per study: ``lengths.csv`` and ``breaks.csv`` of every replicate, ``state.csv`` (orientation
    and contacts per fibre over time), each row labelled with its point, replicate and seed."""
    folder.mkdir(parents=True, exist_ok=True)
    frames, brk, state = [], [], []
    for label, reps in got.items():
        for p in reps:
            tag = {"point": label, "replicate": p["replicate"], "seed": p["seed"], **params[label]}
            frames.append(p["lengths"].assign(**tag))
            if len(p["breaks"]):
                brk.append(p["breaks"].assign(**tag))
            o, c = orientation(p), contacts_per_fibre(p)
            if o is not None or c is not None:
                s = o if c is None else c if o is None else pd.merge_asof(o, c, on="time_s", tolerance=1e-6)
                state.append(s.assign(**tag))
    first = lambda df: df[["point", "replicate", "seed", *[c for c in df.columns if c not in ("point", "replicate", "seed")]]]  # noqa: E731
    first(pd.concat(frames)).to_csv(folder / "lengths.csv", index=False, float_format="%.6g")
    if brk:
        first(pd.concat(brk)).to_csv(folder / "breaks.csv", index=False, float_format="%.6g")
    if state:
        first(pd.concat(state)).to_csv(folder / "state.csv", index=False, float_format="%.5g")


#: the first checks, where the packing's joints bent past l/R_c break (6 checks at 2.4e-4 s)
BURST_S = 1.5e-3


def _trend_line(claim: str, a: dict[int, float], b: dict[int, float], what: str, unit: str = "mm") -> dict:
    """A trend row: the paper's claim a - b > 0, paired by replicate ({replicate: value})."""
    d = paired(a, b)
    counts = None
    if unit == "breaks" and d.n == 1:  # the one replicate both have: its two counts
        r = next(iter(set(a) & set(b)))
        counts = (a[r], b[r])
    return {"paper's claim": claim, "measure (paired by packing)": what,
            "difference": d.text(1 if unit == "breaks" else 3, unit), "verdict": verdict(d, counts)}


# ------------------------------------------------------------------------------------ sections
def _grid(reps, params, out, md, trends, plt, exp=None):
    """Figs. 7/8: the 3 x 3 grid of R_c against A, 5 s each."""
    g = lambda rc, a: reps.get(f"rc{rc}_A{a}", [])  # noqa: E731
    have = [(rc, a) for rc in RCS for a in AS if g(rc, a)]
    if not have:
        return
    folder = out / "fig07_08_grid"
    rows, per_seed = [], []
    for rc, a in have:
        ps = g(rc, a)
        t_end = end_time(ps)
        rows.append({"R_c [um]": rc, "A [mN]": a, "seeds": len(ps),
                     f"breaks in {BURST_S * 1e3:g} ms": est(ps, lambda p: breaks_before(p, BURST_S)).text(1),
                     "breaks in 0.5 s": est(ps, lambda p: breaks_before(p, 0.5)).text(1),
                     "Ln(1 s) [mm]": est(ps, lambda p: at(p["lengths"], 1.0, "Ln_mm")).text(3),
                     f"Ln({t_end:g} s) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Ln_mm")).text(3),
                     f"Lw({t_end:g} s) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Lw_mm")).text(3),
                     "breaks total": est(ps, lambda p: len(p["breaks"])).text(1)})
        for p in ps:
            per_seed.append({"critical_radius_um": rc, "A_mN": a, "replicate": p["replicate"], "seed": p["seed"],
                             f"breaks_first_{BURST_S * 1e3:g}ms": breaks_before(p, BURST_S),
                             "breaks_first_0.5s": breaks_before(p, 0.5),
                             "Ln_1s_mm": at(p["lengths"], 1.0, "Ln_mm"), "Lw_1s_mm": at(p["lengths"], 1.0, "Lw_mm"),
                             "Ln_end_mm": at(p["lengths"], t_end, "Ln_mm"), "Lw_end_mm": at(p["lengths"], t_end, "Lw_mm"),
                             "end_s": t_end, "breaks_total": len(p["breaks"])})
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(per_seed).to_csv(folder / "trend_table.csv", index=False, float_format="%.4g")
    missing = [f"rc{rc}_A{a}" for rc in RCS for a in AS if (rc, a) not in have]
    md.append("## Figs. 7/8: critical radius R_c x excluded-volume constant A\n")
    if missing:
        md.append(f"Points not yet complete: {', '.join(missing)}.\n")
    md.append(f"Mean over the packing seeds ± the {CONFIDENCE:.0%} t interval of the mean.\n")
    md.append(md_table(pd.DataFrame(rows)) + "\n")

    t_end = min(end_time(g(rc, a)) for rc, a in have)
    ln_end = lambda rc, a: by_rep(g(rc, a), lambda p: at(p["lengths"], t_end, "Ln_mm"))  # noqa: E731
    for a in AS:  # a larger R_c breaks faster: Ln(200) - Ln(300) > 0
        lo, hi = next(((x, y) for x, y in ((200, 300), (200, 250), (250, 300)) if g(x, a) and g(y, a)), (None, None))
        if lo:
            trends.append(_trend_line(f"larger R_c breaks faster (Fig. 7, A = {a} mN)", ln_end(lo, a), ln_end(hi, a),
                                      f"Ln(R_c {lo}) - Ln(R_c {hi}) at {t_end:g} s"))
            if all(g(rc, a) for rc in RCS):  # and at each step of the three radii (monotone)
                for x, y in zip(RCS[:-1], RCS[1:]):
                    trends.append(_trend_line(f"...from R_c {x} to {y} um (A = {a} mN)", ln_end(x, a), ln_end(y, a),
                                              f"Ln(R_c {x}) - Ln(R_c {y}) at {t_end:g} s"))
            # the same without the packing's burst (its joints bent past l/R_c go at the first checks)
            late = lambda rc: by_rep(g(rc, a), lambda p: breaks_before(p, t_end) - breaks_before(p, BURST_S))  # noqa: E731
            trends.append(_trend_line(f"...after the packing's burst (A = {a} mN)", late(hi), late(lo),
                                      f"breaks in {BURST_S * 1e3:g} ms - {t_end:g} s, R_c {hi} minus R_c {lo}",
                                      unit="breaks"))
    for rc in RCS:  # a larger A breaks faster
        lo, hi = next(((x, y) for x, y in ((250, 750), (250, 500), (500, 750)) if g(rc, x) and g(rc, y)), (None, None))
        if lo:
            trends.append(_trend_line(f"larger A breaks faster (Fig. 8, R_c = {rc} um)", ln_end(rc, lo), ln_end(rc, hi),
                                      f"Ln(A {lo}) - Ln(A {hi}) at {t_end:g} s"))
    if all(g(rc, a) for rc in (200, 300) for a in (250, 750)):
        eff = {rc: {r: ln_end(rc, 250)[r] - ln_end(rc, 750)[r] for r in set(ln_end(rc, 250)) & set(ln_end(rc, 750))}
               for rc in (200, 300)}
        trends.append(_trend_line("...more so at a larger R_c (Fig. 8)", eff[300], eff[200],
                                  f"[Ln(A 250) - Ln(A 750)] at R_c 300 minus the same at R_c 200, {t_end:g} s"))
    if plt:
        n_fib = g(*have[0])[0]["summary"]["n_fibres_initial"]
        for fig_name, outer, inner, key in (("fig07", AS, RCS, "A"), ("fig08", RCS, AS, "R_c")):
            fig, axs = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
            for ax, o in zip(axs, outer):
                for i in inner:
                    rc, a = (i, o) if key == "A" else (o, i)
                    _band(ax, g(rc, a), "Ln_mm", label=f"$R_c$ = {rc} µm" if key == "A" else f"A = {a} mN")
                ax.set_title(f"A = {o} mN" if key == "A" else f"$R_c$ = {o} µm")
                _overlay(ax, exp, "Ln_mm")
                _axes_lengths(ax)
                if ax.get_legend_handles_labels()[0]:
                    ax.legend(fontsize=8)
            fig.suptitle(f"{'Fig. 7' if key == 'A' else 'Fig. 8'}: $L_n$ at varying "
                         f"{'critical radius' if key == 'A' else 'excluded-volume constant A'} "
                         f"({n_fib} fibres; seed mean, band = min-max over seeds)")
            fig.tight_layout()
            fig.savefig(folder / f"{fig_name}_Ln.png", dpi=110)
            plt.close(fig)
        # what the paper explains the slowdown by: alignment, and the contacts carried
        fig, axs = plt.subplots(1, 3, figsize=(14, 3.8))
        for rc, a in have:
            lab = f"$R_c$ {rc} µm, A {a} mN"
            _band(axs[0], g(rc, a), "a_xx", table=orientation, label=lab)
            _band(axs[1], g(rc, a), "a_xy", table=orientation, label=lab)
            _band(axs[2], g(rc, a), "contacts_per_fibre", table=contacts_per_fibre, label=lab)
        for ax, yl in zip(axs, ("orientation $a_{xx}$ (flow direction) [-]", "orientation $a_{xy}$ (flow-gradient) [-]",
                                "contacts per fibre [-] (segment pairs in force range)")):
            ax.set_xlabel("time t [s]")
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3)
        axs[0].legend(fontsize=7)
        fig.suptitle("Figs. 7/8 cell: fibre alignment and contacts over time (seed mean, band = min-max)")
        fig.tight_layout()
        fig.savefig(folder / "orientation_contacts.png", dpi=110)
        plt.close(fig)
    # end values of the state the paper explains the slowdown by
    srows = []
    for rc, a in have:
        ps = g(rc, a)
        o = [orientation(p) for p in ps]
        c = [contacts_per_fibre(p) for p in ps]
        if all(x is not None for x in o):
            srows.append({"R_c [um]": rc, "A [mN]": a,
                          "a_xx(0)": estimate([f["a_xx"].iloc[0] for f in o]).text(3),
                          "a_xx(end)": estimate([f["a_xx"].iloc[-1] for f in o]).text(3),
                          "contacts per fibre (0)": estimate([f["contacts_per_fibre"].iloc[0] for f in c if f is not None]).text(1),
                          "contacts per fibre (end)": estimate([f["contacts_per_fibre"].iloc[-1] for f in c if f is not None]).text(1)})
    if srows:
        md.append("Alignment and contacts (`state.csv`, plot `orientation_contacts.png`): per-segment a_xx along the "
                  "flow, and segment pairs within the contact force's range per fibre, at the start and end.\n")
        md.append(md_table(pd.DataFrame(srows)) + "\n")


def _fig06(reps, md, trends, plt, out, exp=None):
    p6, p500 = reps.get("rc200_A1665", []), reps.get("rc200_A500", [])
    if not p6:
        return
    md.append("## Fig. 6: empirical A = G mu / 2 = 1665 mN (R_c = 200 um)\n")
    rows = []
    for lab, ps in (("A = 1665 mN", p6), ("A = 500 mN", p500)):
        if ps:
            t_end = end_time(ps)
            rows.append({"case": lab, "seeds": len(ps), "breaks in 0.5 s": est(ps, lambda p: breaks_before(p, 0.5)).text(1),
                         "Ln(1 s) [mm]": est(ps, lambda p: at(p["lengths"], 1, "Ln_mm")).text(3),
                         "Ln(end) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Ln_mm")).text(3),
                         "Lw(end) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Lw_mm")).text(3), "end [s]": t_end})
    md.append(md_table(pd.DataFrame(rows)) + "\n")
    if p500:
        t = min(end_time(p6), end_time(p500))
        ln = lambda ps: by_rep(ps, lambda p: at(p["lengths"], t, "Ln_mm"))  # noqa: E731
        trends.append(_trend_line("A = 1665 breaks too fast (Fig. 6)", ln(p500), ln(p6),
                                  f"Ln(A 500) - Ln(A 1665) at {t:g} s"))
    if plt:
        fig, ax = plt.subplots(figsize=(6, 4))
        for lab, ps, c in (("A = 1665 mN", p6, "C3"), ("A = 500 mN", p500, "C0")):
            _band(ax, ps, "Ln_mm", color=c, label=f"$L_n$, {lab}")
            _band(ax, ps, "Lw_mm", color=c, ls="--", label=f"$L_w$, {lab}")
        _overlay(ax, exp, "Ln_mm")
        _overlay(ax, exp, "Lw_mm")
        _axes_lengths(ax)
        ax.set_ylabel("fibre length [mm]")
        ax.set_title("Fig. 6: empirical A, $R_c$ = 200 µm")
        ax.legend(fontsize=8)
        fig.tight_layout()
        (out / "fig06_empirical_A").mkdir(parents=True, exist_ok=True)
        fig.savefig(out / "fig06_empirical_A" / "fig06_lengths.png", dpi=110)
        plt.close(fig)


def _fig10_11(reps, md, trends, plt, out, exp=None):
    g = lambda rc: reps.get(f"rc{rc}_A500", [])  # noqa: E731
    ramp = {rc: reps.get(f"ramp_rc{rc}_A500", []) for rc in RCS}
    if not any(ramp.values()):
        return
    md.append("## Figs. 10/11: shear-rate ramp 0 -> 16.65 1/s over the first 1 s (A = 500 mN)\n")
    rows = []
    rest = reps.get("ramp_rest_rc300_A500", [])
    cases = [(rc, lab, ps) for rc in RCS for lab, ps in (("ramp", ramp[rc]), ("no ramp (Fig. 7b)", g(rc)))]
    cases.append((300, "ramp, joints checked from 0.1 s (after the rest level)", rest))
    for rc, lab, ps in cases:
        if ps:
            rows.append({"R_c [um]": rc, "case": lab, "seeds": len(ps),
                         "breaks in 1 s": est(ps, lambda p: breaks_before(p, 1.0)).text(1),
                         "Ln(1 s) [mm]": est(ps, lambda p: at(p["lengths"], 1, "Ln_mm")).text(3),
                         "Ln(5 s) [mm]": est(ps, lambda p: at(p["lengths"], 5, "Ln_mm")).text(3),
                         "Lw(5 s) [mm]": est(ps, lambda p: at(p["lengths"], 5, "Lw_mm")).text(3)})
    (out / "fig10_11_relaxation").mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(out / "fig10_11_relaxation" / "early_burst.csv", index=False)
    md.append(md_table(pd.DataFrame(rows)) + "\n")
    for rc in RCS:
        if ramp[rc] and g(rc):
            b1 = lambda ps: by_rep(ps, lambda p: breaks_before(p, 1.0))  # noqa: E731
            trends.append(_trend_line(f"the ramp reduces the early breakage (Fig. 10, R_c = {rc} um)",
                                      b1(g(rc)), b1(ramp[rc]), "breaks in the first 1 s without minus with the ramp",
                                      unit="breaks"))
    if rest and g(300):  # the paper's reading: the rest level relaxes the packing before any joint is checked
        b1 = lambda ps: by_rep(ps, lambda p: breaks_before(p, 1.0))  # noqa: E731
        trends.append(_trend_line("...the ramp with its rest level relaxing the packing first (R_c = 300 um)",
                                  b1(g(300)), b1(rest), "breaks in the first 1 s without the ramp minus with the ramp "
                                  "and the joints checked from 0.1 s", unit="breaks"))
    if plt:
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        _band(axs[0], rest, "Ln_mm", color="C2", ls="--", label="$R_c$ = 300 µm, ramp, checks from 0.1 s")
        for rc, c in zip(RCS, ("C0", "C1", "C2")):
            _band(axs[0], ramp[rc], "Ln_mm", color=c, label=f"$R_c$ = {rc} µm, ramp")
            _band(axs[0], g(rc), "Ln_mm", color=c, ls=":", label=f"$R_c$ = {rc} µm, no ramp")
        _overlay(axs[0], exp, "Ln_mm")
        _axes_lengths(axs[0])
        axs[0].set_title("Fig. 10: A = 500 mN")
        axs[0].legend(fontsize=7)
        for ps, ls, lab in ((reps.get("ramp_rc200_A500_150s", []), "-", "ramp, 150 s"), (ramp[200], "-", "ramp"),
                            (g(200), ":", "no ramp")):
            _band(axs[1], ps, "Ln_mm", color="C0", ls=ls, label=f"$L_n$, {lab}")
            _band(axs[1], ps, "Lw_mm", color="C3", ls=ls, label=f"$L_w$, {lab}")
        _overlay(axs[1], exp, "Ln_mm")
        _overlay(axs[1], exp, "Lw_mm")
        _axes_lengths(axs[1])
        axs[1].set_ylabel("fibre length [mm]")
        axs[1].set_title("Fig. 11: $R_c$ = 200 µm, A = 500 mN")
        axs[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "fig10_11_relaxation" / "fig10_11_lengths.png", dpi=110)
        plt.close(fig)


def _fig14_15(reps, studies, md, trends, plt, out, exp=None):
    """Figs. 14/15: ramp + probabilistic breakage, both readings of eq. 17; the break radii over
    the first 60 s against eq. 17's strength distribution (the loop test's, Fig. 4)."""
    readings = {lab: reps.get(lab, []) for lab in ("ramp_prob_m15_A500", "ramp_prob_m15_A500_per_check")}
    readings = {lab: ps for lab, ps in readings.items() if ps}
    if not readings:
        return
    crit = reps.get("ramp_rc200_A500", [])
    spec = studies["fig14_15_probabilistic"]["ramp_prob_m15_A500"]
    rmin, rmax, m = (float(spec["breakage.min_radius"].split()[0]), float(spec["breakage.max_radius"].split()[0]),
                     float(spec["breakage.m"]))
    name = {"ramp_prob_m15_A500": "per-joint strengths", "ramp_prob_m15_A500_per_check": "per-check sampling"}
    md.append(f"## Figs. 14/15: ramp + probabilistic breakage (m = {m:g}, R between {rmin:g} and {rmax:g} um, A = 500 mN)\n")
    rows = []
    for lab, ps in [*readings.items(), ("ramp_rc200_A500", crit)]:
        if ps:
            t_end = end_time(ps)
            rows.append({"case": name.get(lab, "critical 200 um, ramp"), "seeds": len(ps), "end [s]": t_end,
                         "breaks in 2 s": est(ps, lambda p: breaks_before(p, 2.0)).text(1),
                         "Ln(2 s) [mm]": est(ps, lambda p: at(p["lengths"], 2, "Ln_mm")).text(3),
                         "Ln(end) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Ln_mm")).text(3),
                         "Lw(end) [mm]": est(ps, lambda p: at(p["lengths"], t_end, "Lw_mm")).text(3),
                         "breaks total": est(ps, lambda p: len(p["breaks"])).text(1)})
    md.append(md_table(pd.DataFrame(rows)) + "\n")
    edges = np.arange(100.0, 420.0, 20.0)
    # eq. 17 strength distribution for comparison: P(bin) = F(lo) - F(hi), F = broken_fraction
    f_eq17 = (broken_fraction(edges[:-1] * 1e-3, rmin * 1e-3, rmax * 1e-3, m)
              - broken_fraction(edges[1:] * 1e-3, rmin * 1e-3, rmax * 1e-3, m))
    hist = {"radius_lo_um": edges[:-1], "radius_hi_um": edges[1:], "eq17_strength_fraction": f_eq17}
    radii = {}
    for lab, ps in readings.items():
        if crit:
            b2 = lambda q: by_rep(q, lambda p: breaks_before(p, 2.0))  # noqa: E731
            trends.append(_trend_line(f"probabilistic breakage lowers the initial rate (Fig. 14, {name[lab]})",
                                      b2(crit), b2(ps), "breaks in the first 2 s, critical minus probabilistic",
                                      unit="breaks"))
        r = np.concatenate([p["breaks"].loc[p["breaks"]["time_s"] <= 60.0 + 1e-9, "radius_um"].to_numpy(float) for p in ps])
        radii[lab] = r
        counts, _ = np.histogram(r, edges)
        hist[f"breaks_{lab}"] = counts
        hist[f"fraction_{lab}"] = counts / max(1, len(r))
        if len(r):
            q = np.percentile(r, [10, 50, 90])
            md.append(f"- {name[lab]}: break radii in the first 60 s (n = {len(r)} over {len(ps)} seeds): mean "
                      f"{r.mean():.1f} um, std {r.std(ddof=1) if len(r) > 1 else 0:.1f} um, 10/50/90 % "
                      f"{q[0]:.0f}/{q[1]:.0f}/{q[2]:.0f} um")
    md.append("")
    (out / "fig14_15_probabilistic").mkdir(parents=True, exist_ok=True)
    pd.DataFrame(hist).to_csv(out / "fig14_15_probabilistic" / "break_radius_histogram.csv", index=False, float_format="%.4g")
    if plt:
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        for (lab, ps), c in zip([*readings.items(), ("ramp_rc200_A500", crit)], ("C0", "C1", "C7")):
            _band(axs[0], ps, "Ln_mm", color=c, label=f"$L_n$, {name.get(lab, 'critical 200 µm, ramp')}")
            _band(axs[0], ps, "Lw_mm", color=c, ls="--", label=f"$L_w$, {name.get(lab, 'critical 200 µm, ramp')}")
        _overlay(axs[0], exp, "Ln_mm")
        _overlay(axs[0], exp, "Lw_mm")
        _axes_lengths(axs[0])
        axs[0].set_ylabel("fibre length [mm]")
        axs[0].set_title("Fig. 14")
        axs[0].legend(fontsize=7)
        for k, (lab, r) in enumerate(radii.items()):
            axs[1].bar(edges[:-1] + 10.0 * k, hist[f"fraction_{lab}"], width=10.0, align="edge", edgecolor="k",
                       label=f"{name[lab]} (n = {len(r)})")
        axs[1].step(edges[:-1], f_eq17, where="post", color="C3", label="eq. 17 joint strengths (loop test, Fig. 4)")
        axs[1].set_xlabel("radius of curvature at break [µm]")
        axs[1].set_ylabel("fraction of breaks per 20 µm bin [-]")
        axs[1].set_title("Fig. 15: break radii, first 60 s")
        axs[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "fig14_15_probabilistic" / "fig14_15.png", dpi=110)
        plt.close(fig)


#: the paper's loop test (its ref. 28, Figs. 3-4): 48 loops, break radii 119-371 um, mean 204.6 um
PAPER_LOOP = {"n": 48, "mean_um": 204.6}


def loop_range(studies: dict) -> tuple[float, float]:
    """The loop study's eq. 17 range (R_min, R_max), um."""
    first = next(iter(studies["fig12_loop_test"].values()))
    return tuple(float(first[k].split()[0]) for k in ("breakage.min_radius", "breakage.max_radius"))


def _fig12(reps, studies, md, plt, out, loop_radii=None) -> None:
    """Fig. 12: the virtual loop test's break radii on a Weibull probability plot, with eq. 17 at
    the paper's m = 15 and at the m fitted to the paper's loop test; ``loop_radii`` (radii in um,
    their source) a user's own loop test, fitted the same two ways."""
    from fibrelammps.analysis.loop_law import LoopProfile, WeakestLink
    from fibrelammps.analysis.strength_fit import fit_strength
    from fibrelammps.analysis.strength_law import Eq17, m_from_mean
    from fibrelammps.analysis.strength_report import weibull_axes, weibull_curve, weibull_ranks

    spec = studies.get("fig12_loop_test", {})
    got = {lab: reps[lab] for lab in spec if reps.get(lab)}
    if not got:
        return
    rmin, rmax = loop_range(studies)
    folder = out / "fig12_loop_test"
    folder.mkdir(parents=True, exist_ok=True)

    def fits(r, law):
        f = fit_strength(r, law=law, r_min=rmin, r_max=rmax)
        return f.m, f.m_ci, f.ks_pvalue

    per_seed, rows, radii, profile = [], [], {}, None
    for lab, ps in got.items():
        m_in = float(spec[lab]["breakage.m"])
        for p in ps:
            r = pd.read_csv(p["dir"] / "break_radii.csv")["break_radius_um"].to_numpy(float)
            prof = LoopProfile.read(p["dir"] / "loop_profile.csv")
            # the loops are identical: the profile that reaches the smallest radius serves all
            profile = prof if profile is None or prof.apex[-1] < profile.apex[-1] else profile
            (mj, cj, kj), (mf, cf, kf) = fits(r, WeakestLink(prof)), fits(r, Eq17())
            per_seed.append({"point": lab, "replicate": p["replicate"], "seed": p["seed"], "m_in": m_in,
                             "loops": int(p["summary"]["n_fibres_initial"]), "broken": len(r),
                             "mean_break_radius_um": r.mean(), "sd_break_radius_um": r.std(ddof=1),
                             "m_per_joint": mj, "m_per_joint_lo": cj[0], "m_per_joint_hi": cj[1], "ks_p_per_joint": kj,
                             "m_eq17_per_loop": mf, "m_eq17_per_loop_lo": cf[0], "m_eq17_per_loop_hi": cf[1],
                             "ks_p_eq17_per_loop": kf})
            radii.setdefault(lab, []).append(r)
        mine = [q for q in per_seed if q["point"] == lab]
        col = lambda k: [q[k] for q in mine]  # noqa: E731
        rows.append({"loop test": f"model, m = {m_in:g} per joint", "seeds": len(ps),
                     "loops broken": f"{sum(col('broken'))}/{sum(col('loops'))}",
                     "mean break radius [um]": estimate(col("mean_break_radius_um")).text(1),
                     "m fitted per joint (weakest link)": estimate(col("m_per_joint")).text(2),
                     "m fitted per loop (eq. 17, the paper's reading)": estimate(col("m_eq17_per_loop")).text(2),
                     "KS p per joint / per loop (median)": f"{np.median(col('ks_p_per_joint')):.2g} / "
                                                            f"{np.median(col('ks_p_eq17_per_loop')):.2g}"})
    pd.DataFrame(per_seed).to_csv(folder / "loop_fits.csv", index=False, float_format="%.5g")
    wl = WeakestLink(profile)
    m_loop, m_joint = m_from_mean(PAPER_LOOP["mean_um"], rmin, rmax), wl.m_for_mean(PAPER_LOOP["mean_um"], rmin, rmax)
    rows.append({"loop test": f"the paper's ({PAPER_LOOP['n']} loops)", "seeds": "-", "loops broken": f"{PAPER_LOOP['n']}",
                 "mean break radius [um]": f"{PAPER_LOOP['mean_um']:g}", "m fitted per joint (weakest link)": f"{m_joint:.2f}",
                 "m fitted per loop (eq. 17, the paper's reading)": f"{m_loop:.2f}",
                 "KS p per joint / per loop (median)": "- (radii not given)"})
    if loop_radii is not None:
        r, source = loop_radii
        mf, cf, kf = fits(r, Eq17())
        if r.min() >= profile.apex[-1]:
            mj, cj, kj = fits(r, wl)
            joint = f"{mj:.2f} [{cj[0]:.2f}, {cj[1]:.2f}]"
        else:  # the weakest link needs the joints' radii down to the smallest break radius
            joint, kj = f"- (the model's loops end at {profile.apex[-1]:.1f} um, above your smallest, {r.min():.1f})", np.nan
        rows.append({"loop test": f"yours (`{Path(source).name}`)", "seeds": "-", "loops broken": f"{len(r)}",
                     "mean break radius [um]": f"{r.mean():.1f}",
                     "m fitted per joint (weakest link)": joint,
                     "m fitted per loop (eq. 17, the paper's reading)": f"{mf:.2f} [{cf[0]:.2f}, {cf[1]:.2f}]",
                     "KS p per joint / per loop (median)": f"{kj:.2g} / {kf:.2g}"})
    md.append(f"## Fig. 12: the loop test and eq. 17 (R between {rmin:g} and {rmax:g} um)\n")
    n_loops = sorted({q["loops"] for q in per_seed})
    md.append(f"The virtual loop test (`loop-test`: {'/'.join(map(str, n_loops))} loops per seed pulled until each "
              "breaks; its break radius is the loop's radius at the last check it was intact) against eq. 17 read two ways: as every joint's "
              "strength (the shear runs' law: a loop breaks at the strongest of its few near-apex joints, the weakest "
              "link) and as one strength per loop (the paper's fit to its loop test). m ± 95 % t interval over the "
              "seeds; the paper's row from its mean alone (`loop_fits.csv` per seed).\n")
    md.append(md_table(pd.DataFrame(rows)) + "\n")
    if plt:
        fig, ax = plt.subplots(figsize=(7.0, 5.0))
        lo = rmin
        for (lab, rs), c in zip(radii.items(), ("C0", "C1", "C2")):
            m_in = float(spec[lab]["breakage.m"])
            rr, y = weibull_ranks(np.concatenate(rs))
            ax.plot(rr, y, "o", color=c, ms=2.5, alpha=0.6, label=f"model loops, m = {m_in:g} per joint (n = {len(rr)})")
            ax.plot(*weibull_curve(wl, m_in, rmin, rmax, lo), "-", color=c, label=f"weakest link, m = {m_in:g}")
        ax.plot(*weibull_curve(Eq17(), 15.0, rmin, rmax, lo), "--", color="C7", label="eq. 17 per loop, m = 15 (the paper's)")
        ax.plot(*weibull_curve(Eq17(), m_loop, rmin, rmax, lo), ":", color="k",
                label=f"eq. 17 per loop, m = {m_loop:.2f} (the paper's mean {PAPER_LOOP['mean_um']:g} µm)")
        if loop_radii is not None:
            rr, y = weibull_ranks(loop_radii[0])
            ax.plot(rr, y, "ks", ms=4, mfc="none", label=f"your loop test (n = {len(rr)})")
        ys = [y for ln in ax.get_lines() if ln.get_linestyle() == "None" for y in ln.get_ydata()]
        if ys:  # the data's span: the laws' far tails would squeeze it
            ax.set_ylim(min(ys) - 1.5, max(ys) + 0.8)
        weibull_axes(ax, lo, rmax, "Fig. 12: loop-test break radii, Weibull probability plot")
        fig.tight_layout()
        fig.savefig(folder / "fig12_weibull.png", dpi=110)
        plt.close(fig)


def _study_of(studies: dict) -> dict[str, str]:
    """Point label -> its study."""
    return {lab: name for name, spec in studies.items() for lab in spec}


def _experiment(reps, studies, exp, md, out) -> None:
    """Every complete point against the user's Couette experiment, on the experiment's times
    within its runs: RMSE and mean relative error of the seed-mean curve (lengths.csv, linear
    between outputs, as ``fibrelammps compare``), and the range of the seeds' own RMSE."""
    from fibrelammps.experiment import model_at, point_errors

    names = {"n_times": "times compared"}
    for q in exp.quantities:
        names.update({f"RMSE_{q}_mm": f"RMSE {q} [mm]", f"MRE_{q}_%": f"mean rel. error {q} [%]",
                      f"RMSE_{q}_replicates_mm": f"RMSE {q} of each seed [mm]"})
    study_of = _study_of(studies)
    rows = []
    for lab, ps in reps.items():
        if not ps:
            continue
        mask = exp.time_s <= end_time(ps) + 1e-9
        if not mask.any():
            continue
        curves = {q: np.array([model_at(p["lengths"], exp.time_s, q) for p in ps]) for q in exp.quantities}
        errs = point_errors(exp, curves, mask)
        rows.append({"study": study_of[lab], "point": lab, "seeds": len(ps), "up to [s]": float(exp.time_s[mask][-1]),
                     **{names[k]: v for k, v in errs.items()}})
    md.append(f"## Against the Couette experiment (`{Path(exp.source).name}`)\n")
    if not rows:
        md.append(f"No complete run reaches the experiment's first time ({exp.time_s[0]:g} s).\n")
        return
    tab = pd.DataFrame(rows)
    tab.to_csv(out / "experiment_errors.csv", index=False, float_format="%.4g")
    md.append("Seed-mean curve against the measured lengths at the experiment's times within each point's runs "
              "(`experiment_errors.csv`; the plots overlay the measurements).\n")
    md.append(md_table(tab) + "\n")


def _cost(reps, studies, md, out):
    rows = []
    study_of = _study_of(studies)
    for lab, ps in reps.items():
        for p in ps:
            s = p["summary"]
            rows.append({"study": study_of[lab], "point": lab, "replicate": p["replicate"], "simulated_s": s["simulated_time_s"],
                         "steps": s["steps"], "dt_s": s["dt_s"], "ranks": s.get("mpi_ranks", 1),
                         "wall_s": round(s["wall_time_s"]), "n_breaks": s["n_breaks"]})
    if not rows:
        return
    cost = pd.DataFrame(rows)
    cost.to_csv(out / "wall_times.csv", index=False, float_format="%.4g")
    md.append("## Cost (wall time per run on this 2-core machine, one run at a time)\n")
    md.append(md_table(cost, 4) + "\n")
    per = cost.groupby("study", sort=False)["wall_s"].sum()
    md.append("Wall time per study (sum over its runs): " + ", ".join(f"{k} {v / 3600:.2f} h" for k, v in per.items())
              + f". Total: {cost['wall_s'].sum() / 3600:.2f} h.\n")


def report(studies: dict, dirs: dict, out: Path, experiment=None, loop_radii=None) -> int:
    """Tables and plots of the studies ({study: {label: overrides}}) from the run directories
    ``dirs`` ({label: [run directory of each replicate]}) into ``out``; ``experiment`` (a
    :class:`fibrelammps.experiment.Experiment`, the user's Couette measurements) is overlaid on
    the length plots and compared with every point; ``loop_radii`` ((radii in um, source), a
    user's loop test) is fitted and drawn beside the virtual one (Fig. 12)."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    labels = [lab for s in studies.values() for lab in s]
    reps = {lab: load_replicates(dirs.get(lab)) for lab in labels}
    n_all = {lab: len(dirs.get(lab) or []) for lab in labels}
    short = [f"{lab} ({len(reps[lab])}/{n_all[lab]})" for lab in labels if len(reps[lab]) < n_all[lab]]
    if short:
        print(f"paper_report: not yet complete (seeds done/listed; `python studies/paper.py run`): {', '.join(short)}",
              file=sys.stderr)
    params = {lab: _params(ov) for s in studies.values() for lab, ov in s.items()}
    md, trends = [], []
    for name, spec in studies.items():
        got = {lab: reps[lab] for lab in spec if reps[lab]}
        if got:
            write_study_tables(got, out / name, params)
    _grid(reps, params, out, md, trends, plt, experiment)
    _fig06(reps, md, trends, plt, out, experiment)
    _fig10_11(reps, md, trends, plt, out, experiment)
    _fig14_15(reps, studies, md, trends, plt, out, experiment)
    _fig12(reps, studies, md, plt, out, loop_radii)
    if experiment is not None:
        _experiment(reps, studies, experiment, md, out)
    _cost(reps, studies, md, out)
    done = [p for ps in reps.values() for p in ps]
    if not done:
        print("paper_report: no complete run yet; nothing written", file=sys.stderr)
        return 0
    if trends:
        tab = pd.DataFrame(trends)
        tab.to_csv(out / "trend_table.csv", index=False)
        md.insert(0, f"## The paper's trends\n\nEach claim is judged on a difference between two points paired by "
                     f"packing seed: **yes** when its {CONFIDENCE:.0%} t interval lies above 0, **no** when below, "
                     f"*not resolved* when it spans 0 (one seed gives no interval).\n\n" + md_table(tab) + "\n")
    head = [f"# Paper study results (generated by `python studies/paper.py report`)\n"]
    cells = [p for p in done if "box_mm" in p["summary"].get("scene_info", {})]  # the shear cell's runs
    if cells:
        s0 = cells[0]["summary"]
        box = s0["scene_info"]["box_mm"]
        length = cells[0]["config"].get("fibres", {}).get("length", "?")
        head.append(f"Cell: {s0['n_fibres_initial']} fibres of {length} ({s0['n_beads']} segments), box "
                    f"{box[0]:.3f} x {box[1]:.3f} x {box[2]:.3f} mm, volume fraction "
                    f"{s0['scene_info']['volume_fraction']:.4f}, dt = {s0['dt_s']:.3g} s. ")
    head.append(f"{len(done)} complete runs. Commit {_git()}.\n")
    if short:
        head.append(f"Not yet complete (seeds done/listed): {', '.join(short)}.\n")
    (out / "RESULTS.md").write_text("\n".join(head + md) + "\n")
    print(f"wrote {out / 'RESULTS.md'}")
    return 0


def _git() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True, cwd=Path(__file__).parent).strip()
    except Exception:
        return "unknown"
