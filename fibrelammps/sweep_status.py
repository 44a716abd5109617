"""Where a sweep stands, run by run: complete, running, interrupted (with the simulated time its
checkpoint reached), pending, unstable or failed; the wall time spent; and the wall time left,
estimated from the run's own pace or, for a run not begun, from the sweep's complete runs.

For a campaign that runs over many sessions (the paper study: ~100 h on two cores) this is the
page that says what to run next and how long it will take. Nothing here starts or changes a run.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import checkpoint as ckpt
from .lock import held
from .rundir import find_partial

#: the columns of :func:`run_rows`, with their units
COLUMNS = ("label", "replicate", "seed", "run_dir", "status", "t_s", "duration_s", "wall_s", "wall_left_s",
           "left_from")


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _last_time(lengths: Path) -> float | None:
    """The simulated time of the last record of a run's lengths.csv (s), or None."""
    try:
        with open(lengths, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode(errors="replace").strip().splitlines()
        return float(tail[-1].split(",")[0]) if len(tail) > 1 else None
    except (OSError, ValueError, IndexError):
        return None


def run_state(run_dir: Path, duration_s: float) -> dict:
    """Status, simulated time reached (s), wall time spent (s) and, where the run has begun,
    the wall time left at its own pace so far (s; the pace of its checkpointed part)."""
    from .sweep import status

    run_dir = Path(run_dir)
    st = status(run_dir)
    row = {"status": st, "t_s": None, "wall_s": None, "wall_left_s": None, "left_from": None}
    if st == "complete":
        s = _json(run_dir / "summary.json")
        row.update(t_s=s.get("simulated_time_s"), wall_s=s.get("wall_time_s"), wall_left_s=0.0)
    elif st == "interrupted":
        partial = find_partial(run_dir)[1]
        point = ckpt.find(partial)
        state = _json(point / "state.json") if point is not None else {}
        t_ck, wall = state.get("time_s"), state.get("wall_s")
        if held(run_dir):
            row["status"] = "running"
        t_now = _last_time(partial / "lengths.csv") if row["status"] == "running" else None
        row.update(t_s=max(t for t in (t_ck, t_now, 0.0) if t is not None), wall_s=wall)
        if t_ck and wall:
            row.update(wall_left_s=max(0.0, duration_s - row["t_s"]) * wall / t_ck, left_from="its own pace")
        if point is None:
            row["left_from"] = "no checkpoint yet"
    return row


def run_rows(sweep, root: Path) -> list[dict]:
    """One row per run of a loaded sweep (:func:`fibrelammps.sweep.load`) whose run directories
    are under ``root`` (columns :data:`COLUMNS`). A run not begun is estimated at the mean wall
    time per simulated second of the sweep's complete runs (None when there are none)."""
    from .sweep import assign_run_dirs
    from .units import to_model

    assign_run_dirs(sweep, Path(root).absolute())
    rows = []
    for p in sweep.points:
        duration = float(to_model(p.cfg.values["run.duration"]))
        rows.append({"label": p.label, "replicate": p.replicate, "seed": p.cfg.values["run.seed"],
                     "run_dir": p.name, "duration_s": duration, **run_state(p.run_dir, duration)})
    done = [r for r in rows if r["status"] == "complete" and r["wall_s"] and r["t_s"]]
    pace = sum(r["wall_s"] for r in done) / sum(r["t_s"] for r in done) if done else None
    for r in rows:
        if r["status"] == "pending" and pace is not None:
            r.update(wall_left_s=r["duration_s"] * pace, left_from=f"the mean of {len(done)} complete")
    return rows


def _hours(s) -> str:
    return "-" if s is None else f"{s / 3600:.2f}"


def status_table(rows: list[dict], title: str) -> str:
    """A Markdown table of the rows, with the totals of wall time spent and left (h)."""
    lines = [f"### {title}", "",
             "| point | replicate | status | simulated (s) | wall spent (h) | wall left (h) | left estimated from |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        t = "-" if r["t_s"] is None else f"{r['t_s']:.4g} / {r['duration_s']:g}"
        lines.append(f"| {r['label']} | {r['replicate']} | {r['status']} | {t} | {_hours(r['wall_s'])} | "
                     f"{_hours(r['wall_left_s'])} | {r['left_from'] or '-'} |")
    spent = sum(r["wall_s"] or 0.0 for r in rows)
    left = [r["wall_left_s"] for r in rows if r["status"] in ("running", "interrupted", "pending")]
    known = [x for x in left if x is not None]
    counts = {s: sum(r["status"] == s for r in rows) for s in
              ("complete", "running", "interrupted", "pending", "unstable", "failed")}
    runs = lambda n: f"{n} run{'' if n == 1 else 's'}"  # noqa: E731
    lines += ["", ", ".join(f"{n} {s}" for s, n in counts.items() if n) + f" of {runs(len(rows))}; wall spent "
              f"{spent / 3600:.2f} h, left {sum(known) / 3600:.2f} h"
              + (f" (+ {runs(len(left) - len(known))} not estimated: no complete run to take a pace from)"
                 if len(known) < len(left) else "") + ".", ""]
    return "\n".join(lines)
