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

__all__ = ["Metrics", "METRICS", "run_sample"]

#: the metric columns of the results table, in order
METRICS = ["peak_swing_x_deg", "peak_swing_y_deg", "max_payload_offset_m",
           "max_rope_tension_N", "min_rope_tension_N", "slack_time_s",
           "max_boom_head_deflection_m", "max_slew_torque_Nm", "refused", "reason", "wall_s"]


class Metrics:
    """Observer (every=1) of the :attr:`COLUMNS`: peaks over every communication point from
    the start (initial point included). ``slack_time_s``: the time the rope carried no load
    (tension <= 0), counted per step (the step ending at a slack point)."""

    COLUMNS = ["crane.payload.swing.x", "crane.payload.swing.y", "crane.payload.offset",
               "crane.rope.tension", "crane.boom.head.deflection.x",
               "crane.boom.head.deflection.y", "crane.boom.head.deflection.z",
               "crane.slew.torque"]

    def __init__(self, step: float):
        self.step = step
        self.start([])

    def start(self, columns):
        self.swing_x = self.swing_y = self.offset = self.deflection = self.torque = 0.0
        self.t_max = -math.inf
        self.t_min = math.inf
        self.slack_steps = 0
        self.samples = 0

    def sample(self, t, row):
        sx, sy, off, ten, dx, dy, dz, tq = row
        # keep the first NaN seen: max() against NaN would silently drop it
        self.swing_x = _peak(self.swing_x, abs(sx))
        self.swing_y = _peak(self.swing_y, abs(sy))
        self.offset = _peak(self.offset, abs(off))
        self.deflection = _peak(self.deflection, math.sqrt(dx * dx + dy * dy + dz * dz))
        self.torque = _peak(self.torque, abs(tq))
        self.t_max = _peak(self.t_max, ten)
        self.t_min = _low(self.t_min, ten)
        if self.samples and ten <= 0.0:
            self.slack_steps += 1
        self.samples += 1

    def finish(self):
        pass

    def values(self) -> dict:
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


def run_sample(sample: dict, ssp, timeseries: bool = False, hooks=()) -> dict:
    """Run ``sample`` (from :func:`~.samples.expand`) on the SSP ``ssp`` (a ``.ssp`` or an
    unpacked folder); returns the row: ``sample_id``, the varied values, ``seed``, the
    metrics. With ``timeseries`` the row's ``timeseries`` holds the recorded CSV's bytes.
    ``hooks``: step hooks (returning False stops the run: the result is then incomplete,
    and ``interrupted`` is true). A sample may also name ``record`` (``"component.variable"``
    names) and ``output_interval`` (s, default 0.05): the row's ``signals`` then holds those
    recorded columns and ``time`` as numpy arrays (what a calibration compares)."""
    from ..app.wiring import Attachments, Recording, RunSpec, build_run
    from ..engine.ranges import RangeError

    metrics = Metrics(sample["step"])
    record = sample.get("record")
    tmp = tempfile.mkdtemp(prefix="crane-cosim-sample-") if timeseries else None
    t0 = time.perf_counter()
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
                RunSpec(scenario=sample["scenario"], ssp=ssp,
                        parameter_set=sample["parameter_set"], stop_time=sample["stop"],
                        step=sample["step"],
                        output_interval=sample.get("output_interval", 0.05),
                        overrides=dict(sample["overrides"] or {}),
                        drives=dict(sample["drives"] or {})),
                Recording(out_dir=tmp, name=sample["id"], record=record,
                          keep="all" if record else None, progress=False),
                Attachments(observers=[(metrics, Metrics.COLUMNS, 1)],
                            hooks=[watch] if hooks else ()))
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
