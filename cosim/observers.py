"""Observers: what the algorithm hands its samples to.

* :class:`CsvRecorder` streams every sample to a CSV file and flushes it, so a run that fails
  midway keeps every row it reached;
* :class:`MemoryRecorder` keeps the samples for the Python API;
* :class:`Progress` shows a progress bar (tqdm) on long runs.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["CsvRecorder", "MemoryRecorder", "Progress", "read_csv"]


class CsvRecorder:
    """Write ``time`` and the columns to ``path``; every row is flushed as it is written."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # opened (and emptied) now, so a run that fails before its first sample never leaves
        # a previous run's rows in its place
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self.rows = 0

    def start(self, columns: list[str]) -> None:
        self._w.writerow(["time", *columns])
        self._f.flush()

    def sample(self, t: float, row: Sequence[float]) -> None:
        self._w.writerow([repr(float(t)), *(repr(float(v)) for v in row)])
        self._f.flush()
        self.rows += 1

    def finish(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


class MemoryRecorder:
    """Keep the samples; :meth:`arrays` gives ``{"time": ..., column: ...}``."""

    def __init__(self):
        self.columns: list[str] = []
        self._t: list[float] = []
        self._rows: list[Sequence[float]] = []

    def start(self, columns):
        self.columns = list(columns)

    def sample(self, t, row):
        self._t.append(t)
        self._rows.append(list(row))

    def finish(self):
        pass

    def arrays(self) -> dict[str, np.ndarray]:
        data = np.array(self._rows, dtype=float).reshape(len(self._rows), len(self.columns))
        out = {"time": np.array(self._t, dtype=float)}
        out.update({c: data[:, i] for i, c in enumerate(self.columns)})
        return out


class Progress:
    """A tqdm progress bar over simulated time, updated every ``every`` samples."""

    def __init__(self, t0: float, t1: float, label: str = "", enabled: bool = True):
        from tqdm import tqdm

        self._bar = tqdm(total=round(t1 - t0, 6), unit="s", desc=label, disable=not enabled,
                         leave=False, bar_format="{desc} {percentage:3.0f}%|{bar}| "
                         "{n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
        self._t0 = t0
        self._done = 0.0

    def start(self, columns):
        pass

    def sample(self, t, row):
        d = t - self._t0
        if d > self._done:
            self._bar.update(d - self._done)
            self._done = d

    def finish(self):
        self._bar.close()


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A recorded CSV as ``{column: array}`` (``time`` first)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path} is empty")
    header, body = rows[0], [r for r in rows[1:] if r]
    data = np.array([[float(v) if v else math.nan for v in r] for r in body], dtype=float)
    data = data.reshape(len(body), len(header))
    return {h: data[:, i] for i, h in enumerate(header)}
