"""Run one sample of a sweep in the current process and reduce it to its metrics.

A sample is one full co-simulation through the SSP, wired by
:func:`crane_cosim.app.wiring.build_run` (one :class:`~crane_cosim.engine.Execution` from the
SSP, the scenario's profiles, the overrides) with a :class:`Metrics` observer sampling every
communication step. Nothing here imports
``crane_fmu`` or ``wind_fmu``: the FMUs bring their own (compiled) copies into the process.

A refusal of the model (a :class:`~crane_cosim.engine.SlaveError`) is a result: ``refused`` true,
``reason`` the component's message, the metrics over the steps reached; so is a value
outside its FMU's declared range, refused before the run (no step, NaN metrics).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["Metrics", "METRICS", "run_sample", "run_batch", "batch_size", "warm", "release"]

#: the metric columns of the results table, in order
METRICS = ["peak_swing_x_deg", "peak_swing_y_deg", "max_payload_offset_m",
           "max_rope_tension_N", "min_rope_tension_N", "slack_time_s",
           "max_boom_head_deflection_m", "max_slew_torque_Nm", "refused", "reason", "wall_s"]


class Metrics:
    """Observer (every=1) of the :attr:`COLUMNS`: peaks over every communication point from
    the start (initial point included). ``slack_time_s``: the time the rope carried no load
    (tension <= 0), counted per step (the step ending at a slack point).

    A step only appends its row to a buffer; every :attr:`BATCH` rows (and at the end) numpy
    reduces the buffer: the same operations on the same doubles as a row at a time
    (``abs``, ``max``/``min`` with a NaN sticking, ``sqrt(dx*dx + dy*dy + dz*dz)`` in that
    order), so the metrics are bitwise those of the per-row loop, at a fraction of its cost
    per step (``bench/ensemble.py`` measures it)."""

    COLUMNS = ["crane.payload.swing.x", "crane.payload.swing.y", "crane.payload.offset",
               "crane.rope.tension", "crane.boom.head.deflection.x",
               "crane.boom.head.deflection.y", "crane.boom.head.deflection.z",
               "crane.slew.torque"]
    #: rows buffered between two reductions
    BATCH = 1024

    def __init__(self, step: float):
        self.step = step
        self.start([])

    def start(self, columns):
        self.swing_x = self.swing_y = self.offset = self.deflection = self.torque = 0.0
        self.t_max = -math.inf
        self.t_min = math.inf
        self.slack_steps = 0
        self.samples = 0
        self._buf: list[float] = []
        self._limit = self.BATCH * len(self.COLUMNS)   # values in the buffer

    def sample(self, t, row):
        buf = self._buf
        buf.extend(row)
        if len(buf) >= self._limit:
            self._reduce()

    def _reduce(self) -> None:
        if not self._buf:
            return
        import numpy as np

        a = np.array(self._buf, dtype=np.float64).reshape(-1, len(self.COLUMNS))
        n = len(a)
        self._buf.clear()
        sx, sy, off, ten, dx, dy, dz, tq = a.T
        # np.max/np.min propagate a NaN, as _peak/_low keep the first one seen
        self.swing_x = _peak(self.swing_x, float(np.max(np.abs(sx))))
        self.swing_y = _peak(self.swing_y, float(np.max(np.abs(sy))))
        self.offset = _peak(self.offset, float(np.max(np.abs(off))))
        self.deflection = _peak(self.deflection,
                                float(np.max(np.sqrt(dx * dx + dy * dy + dz * dz))))
        self.torque = _peak(self.torque, float(np.max(np.abs(tq))))
        self.t_max = _peak(self.t_max, float(np.max(ten)))
        self.t_min = _low(self.t_min, float(np.min(ten)))
        slack = ten <= 0.0
        if not self.samples:                        # the initial point is no step's end
            slack = slack[1:]
        self.slack_steps += int(np.count_nonzero(slack))
        self.samples += n

    def finish(self):
        self._reduce()

    def values(self) -> dict:
        self._reduce()
        none = self.samples == 0
        return {"peak_swing_x_deg": math.nan if none else math.degrees(self.swing_x),
                "peak_swing_y_deg": math.nan if none else math.degrees(self.swing_y),
                "max_payload_offset_m": math.nan if none else self.offset,
                "max_rope_tension_N": math.nan if none else self.t_max,
                "min_rope_tension_N": math.nan if none else self.t_min,
                "slack_time_s": math.nan if none else self.slack_steps * self.step,
                "max_boom_head_deflection_m": math.nan if none else self.deflection,
                "max_slew_torque_Nm": math.nan if none else self.torque}


def _peak(a: float, b: float) -> float:
    """max(a, b), except that a NaN wins (and stays)."""
    return b if (b > a or b != b) and a == a else a


def _low(a: float, b: float) -> float:
    """min(a, b), except that a NaN wins (and stays)."""
    return b if (b < a or b != b) and a == a else a


#: ssp key -> (System, InstancePool) of this process (:func:`warm`)
_WARM: dict[tuple, tuple] = {}


def warm(ssp, how: str = "reset"):
    """``(System, InstancePool)`` kept in this process for the SSP ``ssp`` (a ``.ssp`` or an
    unpacked folder): loaded once, its FMUs unpacked once per content (the user cache) and
    their instances kept across samples, renewed ``how``
    (:class:`~crane_cosim.engine.instances.InstancePool`). A changed ``ssp`` file (size or
    modification time) is loaded anew."""
    from ..engine.instances import InstancePool
    from ..engine.system import load_system

    path = Path(ssp)
    st = (path / "SystemStructure.ssd" if path.is_dir() else path).stat()
    key = (str(path.resolve()), how)
    got = _WARM.get(key)
    if got is not None and got[0] == (st.st_size, st.st_mtime_ns):
        return got[1], got[2]
    if got is not None:
        got[2].close()
    system = load_system(path)
    pool = InstancePool(how)
    _WARM[key] = ((st.st_size, st.st_mtime_ns), system, pool)
    return system, pool


def release() -> None:
    """Free every instance :func:`warm` keeps in this process."""
    for _, _, pool in _WARM.values():
        pool.close()
    _WARM.clear()


def run_sample(sample: dict, ssp, timeseries: bool = False, hooks=(),
               reuse: str | None = "reset") -> dict:
    """Run ``sample`` (from :func:`~.samples.expand`) on the SSP ``ssp`` (a ``.ssp`` or an
    unpacked folder); returns the row: ``sample_id``, the varied values, ``seed``, the
    metrics. With ``timeseries`` the row's ``timeseries`` holds the recorded CSV's bytes.
    ``hooks``: step hooks (returning False stops the run: the result is then incomplete,
    and ``interrupted`` is true). A sample may also name ``record`` (``"component.variable"``
    names) and ``output_interval`` (s, default 0.05): the row's ``signals`` then holds those
    recorded columns and ``time`` as numpy arrays (what a calibration compares).
    ``reuse``: the system and the FMU instances kept in this process across samples
    (:func:`warm`), renewed by ``"reset"`` (fmi2Reset) or ``"reinstantiate"``; None: the
    SSP loaded and the FMUs instantiated for this sample alone, freed after it."""
    from ..app.names import system_name
    from ..app.wiring import Attachments, Recording, RunSpec, build_run
    from ..engine.ranges import RangeError
    from ..engine.system import load_system

    t0 = time.perf_counter()
    if reuse:
        system, instances = warm(ssp, reuse)
    else:
        system, instances = load_system(ssp), None
    metrics = Metrics(sample["step"])
    columns = [system_name(c, system.components) for c in Metrics.COLUMNS]
    record = sample.get("record")
    tmp = tempfile.mkdtemp(prefix="crane-cosim-sample-") if timeseries else None
    stopped = []

    def watch(ex):
        for h in hooks:
            if h(ex) is False:
                stopped.append(ex.time)
                return False
        return True

    try:
        try:
            wiring = build_run(
                RunSpec(scenario=sample["scenario"], ssp=system,
                        parameter_set=sample["parameter_set"], stop_time=sample["stop"],
                        step=sample["step"],
                        output_interval=sample.get("output_interval", 0.05),
                        overrides=dict(sample["overrides"] or {}),
                        drives=dict(sample["drives"] or {})),
                Recording(out_dir=tmp, name=sample["id"], record=record,
                          keep="all" if record else None, progress=False),
                Attachments(observers=[(metrics, columns, 1)],
                            hooks=[watch] if hooks else (), instances=instances))
        except RangeError as e:
            # a value outside its FMU's declared range: refused before anything ran, a
            # result as a refusal of the model is (no step, no metric)
            return {"sample_id": sample["id"], **sample["values"], "seed": sample["seed"],
                    **metrics.values(), "refused": True, "reason": str(e),
                    "wall_s": time.perf_counter() - t0}
        res = wiring.execute()
        wall = time.perf_counter() - t0
        row = {"sample_id": sample["id"], **sample["values"], "seed": sample["seed"],
               **metrics.values(), "refused": res.error is not None,
               "reason": "" if res.error is None else str(res.error), "wall_s": wall}
        if record:
            row["signals"] = res.data
        if stopped:
            row["interrupted"] = True
        if timeseries and res.csv is not None:
            row["timeseries"] = Path(res.csv).read_bytes()
        return row
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


#: a batch (one task of a distributed sweep) holds about this many communication steps of
#: samples: at ~150 us a step, seconds of work against the scheduler's milliseconds a task
TASK_STEPS = 20_000
#: ... but the sweep is cut into at least this many tasks per worker (load balance: no
#: worker idles long at the end)
TASKS_PER_WORKER = 4


def batch_size(samples: list, workers: int) -> int:
    """Samples per task for ``samples`` on ``workers`` workers: :data:`TASK_STEPS` steps'
    worth, at most an even share of :data:`TASKS_PER_WORKER` tasks per worker, at least 1."""
    if not samples:
        return 1
    steps = max(1, max(round(s["stop"] / s["step"]) for s in samples))
    by_cost = max(1, TASK_STEPS // steps)
    by_share = max(1, len(samples) // (TASKS_PER_WORKER * max(1, workers)))
    return max(1, min(by_cost, by_share))


def run_batch(samples: list, ssp, timeseries: bool = False, retries: int = 0,
              reuse: str | None = "reset") -> list:
    """:func:`run_sample` of each of ``samples`` in order, on this process's kept
    instances; a sample that raises (not a refusal of the model: that is a row) is tried
    again ``retries`` times on new instances, then given as
    ``{"sample_id": ..., "failed": "Type: message"}`` so that the batch's other rows
    survive."""
    rows = []
    for s in samples:
        for attempt in range(retries + 1):
            try:
                rows.append(run_sample(s, ssp, timeseries, reuse=reuse))
                break
            except Exception as e:  # noqa: BLE001 - reported per sample, below
                release()                          # the next try on new instances
                if attempt == retries:
                    rows.append({"sample_id": s["id"],
                                 "failed": f"{type(e).__name__}: {' '.join(str(e).split())}"})
    return rows
