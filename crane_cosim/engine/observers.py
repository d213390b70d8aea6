"""Observers: what the algorithm hands its samples to.

* :class:`CsvRecorder` streams every sample to a CSV file and flushes it, so a run that fails
  midway keeps every row it reached;
* :class:`MemoryRecorder` keeps the samples for the Python API;
* :class:`Progress` shows a progress bar (tqdm) on long runs.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from pathlib import Path
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = ["Observer", "RestoreListener", "CsvRecorder", "MemoryRecorder", "PeakRecorder",
           "Progress",
           "ExtraColumns", "read_csv"]


class Observer(Protocol):
    """Receives the values of its columns at the start time and every ``every`` steps.

    ``start(columns)`` comes once, before the first sample: at initialisation, or, for an
    execution put into a saved state before it ran
    (:meth:`Execution.restore_state <crane_cosim.engine.execution.Execution.restore_state>`
    on a fresh execution: a resumed run), at that restore, with no sample of the restored
    time (the earlier run had it)."""

    def start(self, columns: list[str]) -> None: ...
    def sample(self, t: float, row: Sequence[float]) -> None: ...
    def finish(self) -> None: ...


@runtime_checkable
class RestoreListener(Protocol):
    """An observer that wants to hear when the execution's state is restored: after
    :meth:`Execution.restore_state <crane_cosim.engine.execution.Execution.restore_state>`
    the time is ``t`` and the next sample is of a step after ``t`` (samples after ``t``
    already seen belong to a future that was abandoned)."""

    def restored(self, t: float) -> None: ...


class CsvRecorder:
    """Stream ``time`` and the columns to a CSV file, whole rows only.

    The rows go to a hidden part file beside ``path`` (``.<name>.part-<pid>``), flushed row
    by row, so a run that stops (a refusal, Ctrl-C, a full disk) keeps every row it reached;
    :meth:`finish` moves it to ``path`` in one rename, so a reader never sees a torn file and
    an existing result is replaced only by a run that recorded at least one row. A write
    that fails midway (disk full) is cut back to the last whole row and raises
    :class:`OSError` naming the file.

    Two runs writing the same name at once: the name is locked (an ``flock`` in the hidden
    folder ``.crane-cosim-locks`` beside it) for the run's life; a second run gets a unique
    name ``<stem>-<date>-<time>-<pid>.csv`` instead (see :attr:`path`).
    """

    def __init__(self, path: str | Path):
        import datetime
        import fcntl
        import os

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        locks = path.parent / ".crane-cosim-locks"
        locks.mkdir(exist_ok=True)
        self._lock = None
        for candidate in (path, None):
            if candidate is None:
                stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
                candidate = path.with_name(f"{path.stem}-{stamp}-{os.getpid()}{path.suffix}")
            lock = open(locks / (candidate.name + ".lock"), "w")
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                lock.close()
                continue
            self._lock, path = lock, candidate
            break
        if self._lock is None:
            raise OSError(f"{path}: locked by another run")
        self.path = path
        self._part = path.with_name(f".{path.name}.part-{os.getpid()}")
        # unbuffered: a row is in the file or, after a failed write, cut off again
        self._f = open(self._part, "wb", buffering=0)
        self._line = io.StringIO()
        self._w = csv.writer(self._line)
        self._good = 0                       # file offset after the last whole row
        self.rows = 0
        self.last_time = math.nan
        self._continued = False

    def _write(self, row) -> None:
        self._line.seek(0)
        self._line.truncate()
        self._w.writerow(row)
        data = self._line.getvalue().encode()
        try:
            view = memoryview(data)
            while view:
                n = self._f.write(view)
                view = view[n:]
        except OSError as e:
            try:
                self._f.truncate(self._good)
                self._f.seek(self._good)
            except OSError:
                pass
            raise OSError(e.errno, f"writing {self.path} failed ({e.strerror}); it keeps the "
                          f"{self.rows} whole rows written") from None
        self._good += len(data)

    def start(self, columns: list[str]) -> None:
        if not self._continued:                  # continued: the earlier run's header
            self._write(["time", *columns])

    def sample(self, t: float, row: Sequence[float]) -> None:
        self._write([repr(float(t)), *(repr(float(v)) for v in row)])
        self.rows += 1
        self.last_time = t

    def continue_from(self, data: bytes, rows: int, last_time: float) -> None:
        """Start the file with ``data`` (the header and ``rows`` whole rows of an earlier
        run, up to ``last_time``) instead of a header: a resumed run continues its CSV.
        Called before :meth:`start` (which then writes no header)."""
        self._continued = True
        try:
            view = memoryview(bytes(data))
            while view:
                n = self._f.write(view)
                view = view[n:]
        except OSError as e:
            raise OSError(e.errno, f"writing {self.path} failed ({e.strerror})") from None
        self._good = len(data)
        self.rows, self.last_time = rows, last_time

    def position(self) -> dict:
        """Where the file is: ``{"file", "part", "rows", "bytes", "last_time"}`` (``bytes``:
        the length of the whole rows written, which are on disk in ``part`` until
        :meth:`finish` renames it to ``file``)."""
        import os

        return {"file": os.path.abspath(self.path), "part": os.path.abspath(self._part),
                "rows": self.rows, "bytes": self._good, "last_time": self.last_time}

    def finish(self) -> None:
        """Close and move the rows into place (nothing replaces ``path`` if no row was
        recorded); release the name."""
        import os

        if self._f is None:
            return
        try:
            try:
                self._f.truncate(self._good)
            except OSError:
                pass
            self._f.close()
            if self.rows:
                os.replace(self._part, self.path)
            else:
                os.unlink(self._part)
        finally:
            self._f = None
            if self._lock is not None:
                self._lock.close()
                self._lock = None

    def __del__(self):                       # an abandoned recorder leaves no part file
        try:
            if self._f is not None:
                self._f.close()
                import os

                os.unlink(self._part)
        except Exception:  # noqa: BLE001
            pass


class PeakRecorder:
    """The largest magnitude of each observed column over every sample it is given (observe
    it every step: a peak between recorded rows is not lost), with its time. ``peaks``:
    ``{column: (max |value|, t)}``; a restore keeps the peaks so far (a resumed run's peak
    is over the part after the resume)."""

    def __init__(self):
        self.columns: list[str] = []
        self._max: list[float] = []
        self._at: list[float] = []

    def start(self, columns):
        self.columns = list(columns)
        self._max = [-1.0] * len(self.columns)
        self._at = [math.nan] * len(self.columns)

    def sample(self, t, row):
        m = self._max
        for i, v in enumerate(row):
            a = abs(v)
            if a > m[i]:
                m[i] = a
                self._at[i] = t

    def finish(self):
        pass

    @property
    def peaks(self) -> dict[str, tuple[float, float]]:
        return {c: (m, t) for c, m, t in zip(self.columns, self._max, self._at) if m >= 0}


class MemoryRecorder:
    """Keep the samples in compact arrays (8 bytes a value); :meth:`arrays` gives
    ``{"time": ..., column: ...}`` as numpy arrays."""

    def __init__(self):
        self.columns: list[str] = []
        self._t = array("d")
        self._rows = array("d")

    def start(self, columns):
        self.columns = list(columns)
        self._t = array("d")
        self._rows = array("d")

    def sample(self, t, row):
        self._t.append(t)
        self._rows.extend(row)

    def finish(self):
        pass

    def __len__(self) -> int:
        return len(self._t)

    def arrays(self) -> dict[str, np.ndarray]:
        n = len(self._t)
        data = np.frombuffer(self._rows, dtype=float).reshape(n, len(self.columns)).copy()
        out = {"time": np.frombuffer(self._t, dtype=float).copy()}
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


class ExtraColumns:
    """Wrap an observer: ``columns`` (``[(name, f(t))]``) computed from the time are
    appended to every row (e.g. the flags of active faults)."""

    def __init__(self, observer: Observer, columns: Sequence):
        self.observer = observer
        self.names = [n for n, _ in columns]
        self._fns = [f for _, f in columns]

    def start(self, columns):
        self.observer.start([*columns, *self.names])

    def sample(self, t, row):
        self.observer.sample(t, [*row, *(f(t) for f in self._fns)])

    def restored(self, t):
        if isinstance(self.observer, RestoreListener):
            self.observer.restored(t)

    def finish(self):
        self.observer.finish()


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A recorded CSV as ``{column: array}`` (``time`` first). ``ValueError`` naming the
    file and line for anything that is not such a table (binary data, a ragged or
    non-numeric row); a UTF-8 byte-order mark before the header is accepted."""
    path = Path(path)
    try:
        f = open(path, newline="", encoding="utf-8-sig")
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    with f:
        try:
            reader = csv.reader(f)
            header = next(reader, None)
            if not header:
                raise ValueError(f"{path} is empty")
            if "\0" in "".join(header):
                raise ValueError(f"{path} is not a CSV file")
            n = len(header)
            values = array("d")
            for i, r in enumerate(reader, start=2):
                if not r:
                    continue
                if len(r) != n:
                    raise ValueError(f"{path}, line {i}: {len(r)} fields, the header has {n}")
                try:
                    values.extend(float(v) if v else math.nan for v in r)
                except ValueError:
                    raise ValueError(f"{path}, line {i}: not a number in {r[:4]}...") from None
        except (UnicodeDecodeError, csv.Error) as e:
            raise ValueError(f"{path} is not a CSV file ({e.__class__.__name__})") from None
    data = np.frombuffer(values, dtype=float).reshape(-1, n)
    return {h: data[:, i].copy() for i, h in enumerate(header)}
