"""The summary of a run beside the paper's numbers (docs/model.md section 13): each row with
its difference from the paper's model, the relative difference and a verdict against a stated
tolerance (:data:`TOLERANCE`), and the hook load with its dynamic factor.

The paper's numbers are ``Scenario.paper`` (:mod:`.scenarios`), the one table the summary and
the plots' reference lines (:mod:`.plots`) read."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..engine.observers import MemoryRecorder
from .plots import dynamic_factor, static_tension
from .scenarios import Scenario

__all__ = ["summarize", "format_summary", "hook_load", "run_baseline", "Row", "COLUMNS",
           "PEAKS", "HOOK", "TOLERANCE", "BASELINE_OVERRIDES"]

#: the recorded columns the summary reads (all a run must keep in memory for it)
COLUMNS = ["crane.rope.length", "crane.boom.head.deflection.z", "crane.payload.swing.x",
           "crane.payload.swing.y", "crane.payload.pos.x", "crane.payload.pos.y"]

#: the hook load's column: the summary reports it when it was recorded (keep it in memory too)
HOOK = "crane.rope.tension"

#: the columns whose peaks the summary reports: taken over every communication step
#: (``run(..., peaks=PEAKS)``), not only the recorded rows
PEAKS = ["crane.payload.swing.x", "crane.payload.swing.y", HOOK]

#: the verdict's tolerance: a row agrees ("ok") when ``|ours - paper| <= TOLERANCE * |paper|``.
#: 15 %: the paper's own model differs from its ADAMS reference by up to 15.2 % (luffing-plane
#: swing) and 14.1 % (slewing-plane swing) (paper Sect. 4.2, docs/model.md section 13); a
#: second implementation of the model agreeing with the paper within that is as close to it as
#: the paper's model is to its own reference.
TOLERANCE = 0.15

#: what makes a run's windless baseline (:func:`run_baseline`): the same run without wind
#: (the turbulence scales with the mean speed, so none is left)
BASELINE_OVERRIDES = {"wind.mean.speed": 0.0}


class Row(NamedTuple):
    """One row of the summary: ``ours`` (NaN when it cannot be computed), the paper model's
    and ADAMS's numbers (None: not reported), and the tolerance of the verdict."""

    quantity: str
    ours: float
    paper: float | None
    adams: float | None
    tolerance: float = TOLERANCE

    @property
    def difference(self) -> float | None:
        """``ours - paper`` (None without both)."""
        if self.paper is None or self.ours != self.ours:
            return None
        return self.ours - self.paper

    @property
    def relative(self) -> float | None:
        """``(ours - paper) / |paper|`` (None without both, or for a paper value of 0)."""
        d = self.difference
        if d is None or self.paper == 0:
            return None
        return d / abs(self.paper)

    @property
    def verdict(self) -> str | None:
        """"ok" within the tolerance, "off" outside it, None when there is nothing to
        compare."""
        r = self.relative
        if r is None:
            return None
        return "ok" if abs(r) <= self.tolerance else "off"


def _peak_deg(data, col):
    return float(np.degrees(np.max(np.abs(data[col]))))


def _step_peak(peaks, data, col) -> float:
    if peaks and col in peaks:
        return math.degrees(peaks[col][0])
    return _peak_deg(data, col)


def summarize(sc: Scenario, data: dict, baseline: dict | None = None,
              parameters: dict | None = None, ssp=None, peaks: dict | None = None
              ) -> list[Row]:
    """The rows (:class:`Row`: quantity, ours, paper model, ADAMS) of the quantities the
    paper reports for ``sc``; ``baseline`` is the recorded data of the windless baseline
    (:func:`run_baseline`: the same run without wind), needed for the wind increments;
    ``parameters`` the applied parameter values ``{component: {variable: value}}`` and
    ``ssp`` the system, needed for the static wind shift; ``peaks`` (``RunResult.peaks``)
    the peaks over every step, used for the peak rows (the increments compare recorded rows
    with the baseline's recorded rows)."""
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
        rows.append(Row(q, ours, paper, adams))
    return rows


def hook_load(data: dict, peaks: dict | None = None) -> dict | None:
    """The hook load of a run: ``{"static_N", "peak_N", "peak_time_s", "dynamic_factor"}``
    (the factor is peak over static, :func:`~.plots.dynamic_factor`; the static tension
    :func:`~.plots.static_tension`: the rope tension at the start, in static equilibrium),
    None when the rope tension was not recorded."""
    if HOOK not in data or not len(data[HOOK]):
        return None
    peak, at, df = dynamic_factor(data, peaks)
    return {"static_N": static_tension(data), "peak_N": peak, "peak_time_s": at,
            "dynamic_factor": df}


def run_baseline(spec, *, hooks=(), progress: bool | None = False):
    """The windless baseline of a run: the :class:`~.wiring.RunSpec` ``spec`` again (the same
    SSP, parameter set, overrides, drives, stop time, step and output interval) with
    :data:`BASELINE_OVERRIDES` on top, through the execution core (:mod:`.wiring`), recording
    :data:`COLUMNS` to memory only (no CSV). Returns its :class:`~.wiring.RunResult`. For
    ``paper-wind-10t`` it is the run of ``paper-slew-10t``, whose parameter set is the wind
    case's without the wind; a CSV of an earlier run is never read instead, since a CSV does
    not record the options it was run with."""
    from dataclasses import replace

    from .wiring import Attachments, Recording, build_run

    base = replace(spec, overrides={**dict(spec.overrides or {}), **BASELINE_OVERRIDES},
                   seed=None)
    label = getattr(spec.scenario, "name", spec.scenario)
    w = build_run(base, Recording(out_dir=None, name=f"{label} (windless baseline)",
                                  record=COLUMNS, keep="all", progress=progress),
                  Attachments(hooks=hooks))
    return w.execute()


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


def format_summary(sc: Scenario, rows: list[Row], note: str = "",
                   parameter_set: str | None = None, hook: dict | None = None) -> str:
    """The table: ours, the paper's model, ADAMS, ours minus the paper's model (the residual a
    calibration to the paper minimises), that relative to the paper's model and the verdict
    against :data:`TOLERANCE` (stated under the table); then the hook load ``hook``
    (:func:`hook_load`) when given. ``parameter_set``: named in the header when it is not
    the scenario's own."""
    rows = [r if isinstance(r, Row) else Row(*r) for r in rows]
    w = max(len(r.quantity) for r in rows) if rows else 10
    head = f"{sc.name}: {sc.description}"
    if parameter_set and parameter_set != sc.parameter_set:
        head += f"; parameter set {parameter_set}"
    out = [head,
           f"  {'quantity':<{w}}  {'crane-cosim':>11}  {'paper':>8}  {'ADAMS':>8}  "
           f"{'- paper':>8}  {'rel.':>8}  verdict"]
    for r in rows:
        o = "n/a" if r.ours != r.ours else f"{r.ours:.2f}"
        a = "" if r.adams is None else f"{r.adams:.2f}"
        pp = "" if r.paper is None else f"{r.paper:.2f}"
        d = "" if r.difference is None else f"{r.difference:+.2f}"
        rel = "" if r.relative is None else f"{100 * r.relative:+.1f} %"
        v = "n/a" if r.verdict is None else r.verdict
        out.append(f"  {r.quantity:<{w}}  {o:>11}  {pp:>8}  {a:>8}  {d:>8}  {rel:>8}  {v}")
    tols = sorted({r.tolerance for r in rows if r.verdict is not None})
    if tols:
        out.append(f"  verdict: ok = within {', '.join(f'{100 * t:g}' for t in tols)} % of the "
                   "paper's model (the paper's model vs ADAMS: up to 15.2 %)")
    if hook:
        out.append(f"  hook load: static {hook['static_N'] / 1e3:.1f} kN (rope tension at the "
                   f"start), peak {hook['peak_N'] / 1e3:.1f} kN at t = "
                   f"{hook['peak_time_s']:g} s: dynamic factor {hook['dynamic_factor']:.3f}")
    if note:
        out.append(f"  {note}")
    return "\n".join(out)
