"""The summary of a run beside the paper's numbers (docs/model.md section 13)."""

from __future__ import annotations

import math

import numpy as np

from ..engine.observers import MemoryRecorder
from .scenarios import Scenario

__all__ = ["summarize", "format_summary", "COLUMNS", "PEAKS"]

#: the recorded columns the summary reads (all a run must keep in memory for it)
COLUMNS = ["crane.rope.length", "crane.boom.head.deflection.z", "crane.payload.swing.x",
           "crane.payload.swing.y", "crane.payload.pos.x", "crane.payload.pos.y"]


#: the columns whose peaks the summary reports: taken over every communication step
#: (``run(..., peaks=PEAKS)``), not only the recorded rows
PEAKS = ["crane.payload.swing.x", "crane.payload.swing.y"]


def _peak_deg(data, col):
    return float(np.degrees(np.max(np.abs(data[col]))))


def _step_peak(peaks, data, col) -> float:
    if peaks and col in peaks:
        return math.degrees(peaks[col][0])
    return _peak_deg(data, col)


def summarize(sc: Scenario, data: dict, baseline: dict | None = None,
              parameters: dict | None = None, ssp=None, peaks: dict | None = None
              ) -> list[tuple]:
    """Rows ``(quantity, ours, paper model, ADAMS)`` for the quantities the paper reports for
    ``sc``; ``baseline`` is the recorded data of ``sc.baseline`` (the same case without
    wind), needed for the wind increments; ``parameters`` the applied parameter values
    ``{component: {variable: value}}`` and ``ssp`` the system, needed for the static wind
    shift; ``peaks`` (``RunResult.peaks``) the peaks over every step, used for the peak
    rows (the increments compare recorded rows with the baseline's recorded rows)."""
    rows = []
    static = None
    t = data["time"]
    for q, (paper, adams) in sc.paper.items():
        ours = math.nan
        if q.startswith("boom-head Z deflection at rest"):
            # the mean over the last two pendulum periods after the slewing (the payload is
            # still swinging and loads the boom head at that period)
            L = float(data["crane.rope.length"][-1])
            span = 2 * 2 * math.pi * math.sqrt(L / 9.81)
            rest = t >= max(sc.slew_end, t[-1] - span)
            if np.any(rest):
                ours = 1e3 * float(np.mean(data["crane.boom.head.deflection.z"][rest]))
        elif q == "peak swing, luffing plane [deg]":
            ours = _step_peak(peaks, data, "crane.payload.swing.x")
        elif q == "peak swing, slewing plane [deg]":
            ours = _step_peak(peaks, data, "crane.payload.swing.y")
        elif q.startswith("boom-head equilibrium shift") and parameters and ssp:
            static = static or static_wind_response(ssp, parameters)
            ours = 1e3 * static[0]
        elif q.startswith("static payload offset under the mean wind") and parameters and ssp:
            static = static or static_wind_response(ssp, parameters)
            ours = 1e3 * static[1]
        elif baseline is not None and len(baseline["time"]) == len(t):
            if q == "increase of peak swing, luffing plane [deg]":
                ours = _peak_deg(data, "crane.payload.swing.x") - \
                    _peak_deg(baseline, "crane.payload.swing.x")
            elif q == "increase of peak swing, slewing plane [deg]":
                ours = _peak_deg(data, "crane.payload.swing.y") - \
                    _peak_deg(baseline, "crane.payload.swing.y")
            elif q == "largest change of payload position, wind vs no wind [mm]":
                dx = data["crane.payload.pos.x"] - baseline["crane.payload.pos.x"]
                dy = data["crane.payload.pos.y"] - baseline["crane.payload.pos.y"]
                ours = 1e3 * float(np.max(np.hypot(dx, dy)))
        rows.append((q, ours, paper, adams))
    return rows


def static_wind_response(ssp, parameters: dict) -> tuple[float, float]:
    """``(uz shift, payload offset)`` in m of the static equilibrium under the mean wind of
    ``parameters`` against none: the static part of the paper's 'equilibrium shifted
    downward' and of its payload offset. Computed by the FMUs themselves: the system is
    initialised (the crane starts in static equilibrium under the wind inputs of its
    initialisation, the heights and the wind iterated to agree) once with the mean wind on
    from the start and no turbulence, once without wind."""
    from ..engine.execution import Execution, split_name
    from .names import system_name

    def start(wind: dict) -> tuple[float, float]:
        params = {c: dict(v) for c, v in parameters.items()}
        for k, v in wind.items():           # the wind's names in this system (app/names.py)
            comp, var = split_name(system_name(f"wind.{k}", params))
            params.setdefault(comp, {})[var] = v
        cols = [system_name(c, params) for c in ("crane.boom.head.deflection.z",
                                                 "crane.payload.offset")]
        with Execution.from_ssp(ssp, parameters=params) as ex:
            rec = MemoryRecorder()
            ex.add_observer(rec, cols)
            ex.initialize()
            d = rec.arrays()
        return float(d[cols[0]][0]), float(d[cols[1]][0])

    t0 = 0.0
    uz_w, off_w = start({"onset.time": t0, "onset.ramp": 0.0, "turbulence.intensity": 0.0})
    uz_0, _ = start({"mean.speed": 0.0})
    return uz_w - uz_0, off_w


def format_summary(sc: Scenario, rows: list[tuple], note: str = "",
                   parameter_set: str | None = None) -> str:
    """The table: ours, the paper's model, ADAMS, and ours minus the paper's model (the
    residual a calibration to the paper minimises). ``parameter_set``: named in the header
    when it is not the scenario's own."""
    w = max(len(r[0]) for r in rows) if rows else 10
    head = f"{sc.name}: {sc.description}"
    if parameter_set and parameter_set != sc.parameter_set:
        head += f"; parameter set {parameter_set}"
    out = [head,
           f"  {'quantity':<{w}}  {'crane-cosim':>11}  {'paper':>8}  {'ADAMS':>8}  "
           f"{'- paper':>8}"]
    for q, ours, paper, adams in rows:
        o = "n/a" if ours != ours else f"{ours:.2f}"
        a = "" if adams is None else f"{adams:.2f}"
        pp = "" if paper is None else f"{paper:.2f}"
        d = "" if paper is None or ours != ours else f"{ours - paper:+.2f}"
        out.append(f"  {q:<{w}}  {o:>11}  {pp:>8}  {a:>8}  {d:>8}")
    if note:
        out.append(f"  {note}")
    return "\n".join(out)
