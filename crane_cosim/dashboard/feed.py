"""The dashboard's data path: a fixed ring of rows in shared memory, written by the
real-time thread and read by the dashboard's server process, with no lock and no
allocation per frame.

:class:`Ring` maps one file (in ``/dev/shm`` where there is one) of float64 values: a
header (``width``, ``capacity``, ``count``) and ``capacity`` rows of ``1 + width`` values,
the first of each row its **stamp** (the row's number + 1). The writer (one thread of one
process) fills the slot of row ``count`` value by value -- a float stored into the mapped
memory allocates nothing -- writes the stamp last and then increments ``count``; that is
the whole protocol. A reader (another process, or another thread) takes ``count``, copies
the rows it has not seen and keeps those whose stamp is the row's number + 1: a row the
writer overwrote (a reader that was too slow) or had not finished is left out, never read
torn. With a ring of seconds of frames and a reader ten times a second, nothing is lost.

:class:`FeedObserver` is the engine observer (:class:`crane_cosim.engine.observers.Observer`)
that writes an execution's samples into a ring: the FMU columns from the sample, and values
the execution does not know (a bench's watchdog, frame lateness) from callables.
"""

from __future__ import annotations

import math
import mmap
import os
import tempfile
from typing import Callable, Sequence

import numpy as np

__all__ = ["Ring", "FeedObserver"]

_HEADER = 4                        # doubles: magic, width, capacity, count
_MAGIC = 24.0e6 + 1.0              # "issue 24, layout 1"


class Ring:
    """``capacity`` rows of the columns ``names`` in the mapped file ``fd`` (made by
    :meth:`create`, opened by :meth:`attach`)."""

    def __init__(self, names: Sequence[str], capacity: int, fd: int, mm: mmap.mmap,
                 owner: bool):
        self.names = list(names)
        self.width = len(self.names)
        self.capacity = int(capacity)
        self.fd = fd
        self._mm = mm
        self._owner = owner
        self.buf = memoryview(mm).cast("d")           # the writer's view (no numpy)
        self._view = np.frombuffer(mm, dtype=float)
        self._rows = self._view[_HEADER:].reshape(self.capacity, 1 + self.width)
        self.index = {n: i + 1 for i, n in enumerate(self.names)}   # offsets in a row
        self.count = int(self.buf[3])

    @classmethod
    def create(cls, names: Sequence[str], capacity: int, folder=None) -> "Ring":
        """A new ring in a file removed at once (nothing is left behind, however the
        process ends): :attr:`fd` is what a reader process inherits (``pass_fds``)."""
        if capacity < 2:
            raise ValueError(f"ring capacity {capacity} must be >= 2")
        width = len(names)
        size = 8 * (_HEADER + capacity * (1 + width))
        folder = folder or ("/dev/shm" if os.path.isdir("/dev/shm") and
                            os.access("/dev/shm", os.W_OK) else tempfile.gettempdir())
        fd, path = tempfile.mkstemp(prefix="crane-cosim-dashboard-", suffix=".ring",
                                    dir=folder)
        try:
            os.unlink(path)
            os.ftruncate(fd, size)
            mm = mmap.mmap(fd, size)
        except BaseException:
            os.close(fd)
            raise
        ring = cls(names, capacity, fd, mm, True)
        ring.buf[0], ring.buf[1], ring.buf[2], ring.buf[3] = _MAGIC, width, capacity, 0.0
        return ring

    @classmethod
    def attach(cls, fd: int, names: Sequence[str]) -> "Ring":
        """The ring of the open file ``fd`` (inherited from its creator)."""
        mm = mmap.mmap(fd, 0)
        head = np.frombuffer(mm, dtype=float, count=_HEADER)
        if head[0] != _MAGIC or int(head[1]) != len(names):
            del head
            mm.close()
            raise ValueError(f"file {fd}: not a dashboard ring of {len(names)} columns")
        capacity = int(head[2])
        del head
        return cls(names, capacity, fd, mm, False)

    # -- the writer (one thread) -------------------------------------------------------
    def slot(self) -> int:
        """The offset in :attr:`buf` of the stamp of the row being written (row
        :attr:`count`); its values follow at ``slot + index[name]``."""
        return _HEADER + (self.count % self.capacity) * (1 + self.width)

    def commit(self, base: int) -> None:
        """The row at ``base`` (= :meth:`slot`) is complete: stamp and publish it."""
        self.count += 1
        self.buf[base] = self.count            # the stamp: row number + 1
        self.buf[3] = self.count

    def put(self, values: Sequence[float]) -> None:
        """Write one whole row (for writers that are not on a real-time path)."""
        base, buf = self.slot(), self.buf
        for j, v in enumerate(values, 1):
            buf[base + j] = v
        self.commit(base)

    # -- the reader (any other thread or process) -----------------------------------------
    def written(self) -> int:
        return int(self._view[3])

    def read(self, since: int, limit: int | None = None) -> tuple[int, np.ndarray]:
        """``(first, rows)``: a copy of the rows numbered ``first .. first + len(rows) - 1``
        (columns as :attr:`names`), the intact rows from ``since`` on (the newest ``limit``
        of them at most). ``first`` > ``since`` when rows were lost."""
        end = self.written()
        first = max(since, end - self.capacity + 1, 0)
        if limit is not None:
            first = max(first, end - limit)
        if first >= end:
            return max(since, end), np.empty((0, self.width))
        numbers = np.arange(first, end)
        rows = self._rows[numbers % self.capacity]       # fancy indexing: a copy
        good = rows[:, 0] == numbers + 1
        if not good.all():                               # overwritten or unfinished
            ok = np.flatnonzero(good)
            if not len(ok):
                return end, np.empty((0, self.width))
            # keep the longest intact run that ends before the first bad row after it
            start = ok[0]
            bad_after = np.flatnonzero(~good[start:])
            stop = start + bad_after[0] if len(bad_after) else len(good)
            rows, first = rows[start:stop], first + int(start)
        return first, rows[:, 1:]

    def close(self) -> None:
        """Unmap and close the file (the memory goes with the last process using it)."""
        if self._mm is None:
            return
        try:
            self.buf.release()
        except (ValueError, AttributeError):
            pass
        self._rows = self._view = None
        try:
            self._mm.close()
        except (BufferError, ValueError):
            pass
        self._mm = None
        try:
            os.close(self.fd)
        except OSError:
            pass


class FeedObserver:
    """Observer: each sample as one row of ``ring``. ``columns``: the ring's columns the
    execution samples (given to it as ``sampled``, the system's names, same order);
    ``local``: ``[(ring column, f())]`` filled by calling ``f`` after the sample. ``time``,
    if a ring column, gets the sample's time."""

    def __init__(self, ring: Ring, columns: Sequence[str], sampled: Sequence[str] | None = None,
                 local: Sequence[tuple[str, Callable[[], float]]] = ()):
        self.ring = ring
        self.columns = list(sampled if sampled is not None else columns)
        self._pos = [ring.index[c] for c in columns]
        self._local = [(ring.index[n], f) for n, f in local]
        self._time = ring.index.get("time")

    def start(self, columns):
        pass

    def sample(self, t, values):
        ring = self.ring
        buf, base = ring.buf, ring.slot()
        if self._time is not None:
            buf[base + self._time] = t
        for j, v in zip(self._pos, values):
            buf[base + j] = v
        for j, f in self._local:
            buf[base + j] = f()
        ring.commit(base)

    def repeat(self) -> None:
        """One more row: the last sample again with the local values read anew (the bench's
        status after a refusal, which no sample follows)."""
        ring = self.ring
        if not ring.count:
            return
        buf, w = ring.buf, ring.width
        last = _HEADER + ((ring.count - 1) % ring.capacity) * (1 + w)
        base = ring.slot()
        for j in range(1, w + 1):
            buf[base + j] = buf[last + j]
        for j, f in self._local:
            buf[base + j] = f()
        ring.commit(base)

    def finish(self):
        pass


def nan_row(width: int) -> list[float]:
    return [math.nan] * width
