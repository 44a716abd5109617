"""Output files that a resumed run continues: opened fresh or cut back to the byte position a
checkpoint recorded, so that no row is lost or written twice."""

from __future__ import annotations

import os
from pathlib import Path


def cut_back(path: Path, size: int) -> None:
    """Truncate ``path`` to ``size`` bytes (rows written after the checkpoint go)."""
    with open(path, "r+b") as fh:
        fh.truncate(size)


class CsvFile:
    """A CSV file written by rank 0 (other ranks write to /dev/null).

    Parameters
    ----------
    name : str
        File name in the run directory.
    columns : sequence of str
        Header.
    """

    def __init__(self, name: str, columns):
        self.name = name
        self.columns = tuple(columns)
        self.fh = None
        self.rows = 0
        self._resume_at = None  # (bytes, rows) from a checkpoint

    def open(self, folder: Path, root: bool) -> None:
        path = Path(folder) / self.name
        if not root:
            self.fh = open(os.devnull, "w")
            return
        if self._resume_at is not None:
            size, self.rows = self._resume_at
            cut_back(path, size)
            self.fh = open(path, "a")
            return
        self.fh = open(path, "w")
        self.fh.write(",".join(self.columns) + "\n")
        self.fh.flush()

    def write(self, text_row: str) -> None:
        self.fh.write(text_row + "\n")
        self.fh.flush()
        self.rows += 1

    def state(self) -> dict:
        return {"bytes": self.fh.tell() if self.fh is not None else 0, "rows": self.rows}

    def restore(self, state: dict) -> None:
        self._resume_at = (int(state["bytes"]), int(state["rows"]))

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None
