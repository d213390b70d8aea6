"""The build's progress display on stderr: one numbered line per stage with its time; on a
terminal the line of the running stage shows first and is completed in place."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

__all__ = ["Progress"]


class Progress:
    """``with progress.stage("Crane.fmu: mypyc"): ...`` prints ``[3/9] Crane.fmu: mypyc
    ... 12.3 s`` to stderr (nothing when ``quiet``); ``total`` is the number of stages."""

    def __init__(self, total: int, quiet: bool = False, stream=None):
        self.total, self.quiet = total, quiet
        self.stream = stream or sys.stderr
        self.n = 0
        self._open, self._in = False, False
        self._notes: list[str] = []
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def _write(self, text: str) -> None:
        if not self.quiet:
            self.stream.write(text)
            self.stream.flush()

    @contextmanager
    def stage(self, label: str):
        self.n += 1
        head = f"[{self.n}/{self.total}] {label}"
        self._open, self._notes, self._in = self.tty, [], True
        if self.tty:
            self._write(f"{head} ...")
        t = time.perf_counter()
        try:
            yield
        except BaseException:
            self._write(("\r" if self._open else "") + f"{head} ... failed\n")
            self._open = False
            raise
        dt = time.perf_counter() - t
        self._write(("\r" if self._open else "") + f"{head} ... {dt:.1f} s\n"
                    + "".join(self._notes))
        self._open, self._notes, self._in = False, [], False

    def note(self, text: str) -> None:
        """A line of detail, shown under the running stage's line."""
        if self._in and not self.tty:
            self._notes.append(f"      {text}\n")
            return
        self._write(("\n" if self._open else "") + f"      {text}\n")
        self._open = False

    def done(self, text: str) -> None:
        self._write(f"{text} in {time.perf_counter() - self.t0:.1f} s\n")
