"""Checkpoint and resume of ``crane-cosim run`` (the file format is in
:mod:`crane_cosim.engine.checkpoint`).

:class:`Checkpointer` is handed to :func:`~crane_cosim.app.run.run` as ``checkpoint=``: a step hook
writes the checkpoint every ``every`` seconds of simulation time (on the grid
``t0 + n * every``) and once more when the run ends (the stop time, or Ctrl-C/SIGTERM; not
after a component's refusal, where the last good one stays), always into the same file, so
it holds the latest. Beside the execution's state it records the run's options and the CSV
recorder's position (file, rows, bytes, SHA-256 of those bytes).

:class:`Resume` is handed to ``run`` as ``resume=``: the checkpoint is read and verified when
it is made (damaged: :class:`CheckpointError` before anything runs), compared with the run's
identity before initialisation (another system, FMU build, parameters, options: refused,
naming the difference, nothing written), and after initialisation the execution is put into
the checkpoint's state; the observers see nothing before that. The CSV: if the file the run
writes (or the part file a killed run left) starts with the checkpoint's recorded bytes,
the resumed run continues it, so the finished CSV is the whole run's, byte for byte the
uninterrupted one; otherwise it holds the header and the rows after the checkpoint's time.
"""

from __future__ import annotations

import hashlib
import math
import time
import types
from pathlib import Path

from ..engine.checkpoint import (
    CheckpointError,
    check_identity,
    execution_identity,
    read_checkpoint,
    restore_checkpoint,
    write_checkpoint,
)

__all__ = ["Checkpointer", "Resume", "CheckpointError", "run_options"]


def _label(p) -> str:
    """A drive profile as the checkpoint compares it: its repr if it has its own (our
    profiles: ``paper1``, ``0.03``, ``file.csv:col``), else its qualified name."""
    if isinstance(p, (types.FunctionType, types.MethodType, types.BuiltinFunctionType)):
        return getattr(p, "__qualname__", type(p).__name__)
    if type(p).__repr__ is object.__repr__:
        return type(p).__qualname__
    return repr(p)


def run_options(scenario, parameter_set, output_interval, record, extra_columns,
                profiles, look_ahead) -> dict:
    """The options of a run that a resume must repeat (not the stop time, the output folder
    or the name)."""
    return {"scenario": getattr(scenario, "name", scenario), "parameter_set": parameter_set,
            "output_interval": output_interval, "record": list(record),
            "extra_columns": [n for n, _ in extra_columns], "look_ahead": bool(look_ahead),
            "drives": {f"{c}.{v}": _label(p) for (c, v), p in sorted(profiles.items())}}


def _identity(ex, options) -> dict:
    return {**execution_identity(ex), "options": options}


def _prefix_sha(path: str, n: int) -> str | None:
    try:
        with open(path, "rb") as f:
            data = f.read(n)
    except OSError:
        return None
    return hashlib.sha256(data).hexdigest() if len(data) == n else None


class Checkpointer:
    """Write ``path`` every ``every`` s of simulation time (None: only at the end)."""

    def __init__(self, path: str | Path, every: float | None = None):
        if every is not None and not (isinstance(every, (int, float)) and math.isfinite(every)
                                      and every > 0):
            raise ValueError(f"--checkpoint-every {every!r} s must be a finite number > 0")
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"--checkpoint {self.path} is a folder; give a file name")
        self.every = every
        self.written = 0                  # checkpoints written
        self.seconds: list[float] = []    # wall time of each write
        self.size = 0                     # bytes of the last one
        self.time = math.nan              # simulation time of the last one
        self._last_k = None
        self._n = None
        self._identity = None
        self._csv = None

    def attach(self, ex, options: dict, csv=None) -> None:
        """Called by ``run`` once the execution is set up (before initialisation)."""
        if self.every is not None:
            n = round(self.every / ex.step_size)
            if n < 1 or abs(n * ex.step_size - self.every) > 1e-9 * self.every:
                raise ValueError(f"--checkpoint-every {self.every:g} s must be a whole number "
                                 f"of steps {ex.step_size:g} s")
            self._n = n
        self._identity = _identity(ex, options)
        self._csv = csv
        ex.add_step_hook(self.hook)

    def hook(self, ex) -> None:
        if self._n is not None and ex.step_count % self._n == 0:
            self.write(ex)

    def final(self, ex) -> None:
        """The checkpoint at the end of a run (unless the last step has one already)."""
        if ex.step_count != self._last_k:
            self.write(ex)

    def write(self, ex) -> None:
        t = time.perf_counter()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = None
        if self._csv is not None:
            pos = self._csv.position()
            pos["sha256"] = _prefix_sha(pos["part"], pos["bytes"])
            rec = pos
        self.size = write_checkpoint(self.path, ex, self._identity, {"recorder": rec})
        self.seconds.append(time.perf_counter() - t)
        self.written += 1
        self._last_k = ex.step_count
        self.time = ex.time


class Resume:
    """Resume a run from the checkpoint ``path`` (read and verified now)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.checkpoint = read_checkpoint(self.path)
        self.continued: str | None = None     # the CSV bytes continued from, if any
        self.note: str | None = None

    @property
    def time(self) -> float:
        return self.checkpoint.time

    def continue_csv(self, csv) -> None:
        """After :meth:`check`, before the run starts: the CSV recorder ``csv`` continues
        the earlier run's rows when they are found (:attr:`continued` says where), else it
        will hold the header and the rows after the checkpoint (:attr:`note` says so)."""
        rec = self.checkpoint.extra.get("recorder") or {}
        prefix = None
        if rec.get("sha256") and isinstance(rec.get("bytes"), int):
            for cand in (str(csv.path), rec.get("file"), rec.get("part")):
                if cand and _prefix_sha(cand, rec["bytes"]) == rec["sha256"]:
                    with open(cand, "rb") as f:
                        prefix = f.read(rec["bytes"])
                    self.continued = cand
                    break
        if prefix is None:
            self.note = (f"{csv.path}: the rows before t = {self.time:g} s were not found (the "
                         "checkpoint's CSV is gone or changed); it holds the rows after it")
        else:
            csv.continue_from(prefix, int(rec["rows"]), float(rec["last_time"]))

    def check(self, ex, options: dict, end_time: float) -> None:
        """Refuse (:class:`CheckpointError`) a checkpoint of another system, build or
        options, or one at or after the run's end."""
        check_identity(self.checkpoint, _identity(ex, options))
        if self.checkpoint.time >= end_time - 1e-9 * max(1.0, abs(end_time)):
            raise CheckpointError(f"checkpoint {self.path} is at t = {self.time:g} s, not "
                                  f"before the stop time {end_time:g} s")

    def restore(self, ex) -> None:
        """Instead of ``ex.initialize()``: initialise, put the checkpoint's state in place;
        the observers start then (they hear ``restored(t)``, :meth:`Execution.restore_state
        <crane_cosim.engine.execution.Execution.restore_state>`) and see the steps after
        it."""
        ex.initialize(observe=False)
        restore_checkpoint(ex, self.checkpoint)
