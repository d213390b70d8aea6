"""The results of a sweep on disk, crash-safe and resumable.

``DIR/samples.journal.jsonl`` is the record: one JSON line per finished sample, appended,
flushed and fsync'ed as it arrives (floats round-trip exactly, NaN as ``NaN``); a crash can
at most tear the last line, which the next run drops. ``DIR/samples.parquet`` and
``DIR/samples.csv`` are views of it, rewritten whole into a temporary file and renamed into
place, so a reader sees the old table or the new one, never a torn one. Re-running a spec
reads the journal (and, if the journal is gone, the Parquet table) and skips every sample id
already there. ``DIR/.lock`` (``flock``) keeps two sweeps from writing one folder at once.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
from pathlib import Path

from ..engine.files import atomic_write

__all__ = ["ResultsTable", "read_table"]

JOURNAL = "samples.journal.jsonl"


class ResultsTable:
    def __init__(self, folder: str | Path, columns: list[str]):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._lock = open(self.folder / ".lock", "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise OSError(f"{self.folder}: another sweep is writing there") from None
        self.journal = self.folder / JOURNAL
        self.rows: dict[str, dict] = {}
        self._load()
        self._f = open(self.journal, "a", encoding="utf-8")

    def _load(self) -> None:
        if self.journal.exists():
            raw = self.journal.read_bytes()
            good = raw[:raw.rfind(b"\n") + 1]          # a torn last line is dropped
            for line in good.decode("utf-8", "replace").splitlines():
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                if isinstance(row, dict) and "sample_id" in row:
                    self.rows.setdefault(row["sample_id"], row)
            if len(good) != len(raw):
                atomic_write(self.journal, good)
        elif (self.folder / "samples.parquet").exists():
            for row in read_table(self.folder / "samples.parquet"):
                self.rows.setdefault(row["sample_id"], row)
            if self.rows:
                atomic_write(self.journal, b"".join(
                    (json.dumps(r) + "\n").encode() for r in self.rows.values()))

    def __contains__(self, sample_id: str) -> bool:
        return sample_id in self.rows

    def add(self, row: dict) -> bool:
        """Journal ``row`` (durably); False if its id is already there (not added twice)."""
        if row["sample_id"] in self.rows:
            return False
        self._f.write(json.dumps(row) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows[row["sample_id"]] = row
        return True

    def write(self, order: list[str]) -> int:
        """Rewrite ``samples.parquet`` and ``samples.csv`` with the rows of the ids
        ``order`` that are done, in that order; returns the number of rows."""
        rows = [self.rows[i] for i in order if i in self.rows]
        atomic_write(self.folder / "samples.csv", _csv_bytes(rows, self.columns))
        atomic_write(self.folder / "samples.parquet", _parquet_bytes(rows, self.columns))
        return len(rows)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else repr(v))
    return str(v)


def _csv_bytes(rows, columns) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue().encode("utf-8")


def _arrow_type(values):
    import pyarrow as pa

    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return pa.bool_()
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.float64()
    return pa.string()


def _parquet_bytes(rows, columns) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for c in columns:
        vals = [r.get(c) for r in rows]
        typ = pa.string() if c in ("sample_id", "reason") else _arrow_type(vals)
        if typ == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        arrays[c] = pa.array(vals, type=typ)
    buf = io.BytesIO()
    pq.write_table(pa.table(arrays), buf)
    return buf.getvalue()


def read_table(path: str | Path) -> list[dict]:
    """The rows of a ``samples.parquet`` as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(str(path)).to_pylist()
