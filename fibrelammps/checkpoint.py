"""Checkpoints on disk: LAMMPS' restart file plus our own state, written atomically.

Layout inside the run directory::

    checkpoint/            the last complete checkpoint
        lammps.restart     LAMMPS write_restart (positions, box, bonds, angles, fix state)
        state.json         our state; arrays stand in it as {"__array__": key}
        state.npz          those arrays
        COMPLETE           written last: the folder is whole (step, time_s, written)

A new checkpoint is built as ``checkpoint.new/`` and swapped in by renames; the previous one
stays until the new one is complete (a crash in between leaves ``checkpoint.old/``, which
:func:`find` falls back to).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

CURRENT, NEW, OLD = "checkpoint", "checkpoint.new", "checkpoint.old"
RESTART = "lammps.restart"
FORMAT = 1


def _split_arrays(obj, arrays: dict):
    """The JSON-able tree of ``obj``, with numpy arrays moved into ``arrays``."""
    if isinstance(obj, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {"__array__": key}
    if isinstance(obj, dict):
        return {str(k): _split_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_split_arrays(v, arrays) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _join_arrays(obj, arrays):
    if isinstance(obj, dict):
        if set(obj) == {"__array__"}:
            return arrays[obj["__array__"]]
        return {k: _join_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join_arrays(v, arrays) for v in obj]
    return obj


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def begin(folder: Path, root: bool) -> Path:
    """Start a checkpoint: an empty ``checkpoint.new/``; LAMMPS writes its restart file there."""
    new = Path(folder) / NEW
    if root:
        shutil.rmtree(new, ignore_errors=True)
        new.mkdir()
    return new


def finish(folder: Path, state: dict, root: bool) -> Path:
    """Complete the checkpoint begun with :func:`begin`: our state, the marker, the swap."""
    folder = Path(folder)
    new, cur, old = folder / NEW, folder / CURRENT, folder / OLD
    if not root:
        return cur
    arrays: dict = {}
    tree = _split_arrays({"format": FORMAT, **state}, arrays)
    with open(new / "state.npz", "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    _write_synced(new / "state.json", json.dumps(tree).encode())
    info = {"step": state.get("step"), "time_s": state.get("time_s"), "written": state.get("written")}
    _write_synced(new / "COMPLETE", json.dumps(info).encode())
    if cur.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(cur, old)
    os.replace(new, cur)
    shutil.rmtree(old, ignore_errors=True)
    return cur


def discard(folder: Path) -> None:
    """Remove every checkpoint of a run directory."""
    for name in (CURRENT, NEW, OLD):
        shutil.rmtree(Path(folder) / name, ignore_errors=True)


def find(folder: Path) -> Path | None:
    """The newest complete checkpoint folder in a run directory, or None."""
    for name in (CURRENT, NEW, OLD):
        p = Path(folder) / name
        if (p / "COMPLETE").exists() and (p / RESTART).exists():
            return p
    return None


def info(path: Path) -> dict:
    """Step, simulated time and write time of a checkpoint folder (without loading it)."""
    try:
        return json.loads((Path(path) / "COMPLETE").read_text() or "{}")
    except (OSError, ValueError):
        return {}


def load(path: Path) -> dict:
    """The state of a checkpoint folder (arrays back in place)."""
    path = Path(path)
    tree = json.loads((path / "state.json").read_text())
    with np.load(path / "state.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    state = _join_arrays(tree, arrays)
    if state.get("format") != FORMAT:
        raise ValueError(f"{path}: checkpoint format {state.get('format')!r}, this version reads {FORMAT}")
    return state
