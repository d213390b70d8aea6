"""The summary of a run beside the paper's numbers (MODEL.md section 6)."""

from __future__ import annotations

import math

import numpy as np

from .scenarios import Scenario

__all__ = ["summarize", "format_summary"]


def _peak_deg(data, col):
    return float(np.degrees(np.max(np.abs(data[col]))))


def summarize(sc: Scenario, data: dict, baseline: dict | None = None,
              parameters: dict | None = None) -> list[tuple]:
    """Rows ``(quantity, ours, paper model, ADAMS)`` for the quantities the paper reports for
    ``sc``; ``baseline`` is the recorded data of ``sc.baseline`` (the same case without
    wind), needed for the wind increments; ``parameters`` the applied parameter values
    ``{component: {variable: value}}``, needed for the static wind shift."""
    rows = []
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
            ours = _peak_deg(data, "crane.payload.swing.x")
        elif q == "peak swing, slewing plane [deg]":
            ours = _peak_deg(data, "crane.payload.swing.y")
        elif q.startswith("boom-head equilibrium shift") and parameters:
            ours = 1e3 * static_wind_response(parameters)[0]
        elif q.startswith("static payload offset under the mean wind") and parameters:
            ours = 1e3 * static_wind_response(parameters)[1]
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


def static_wind_response(parameters: dict) -> tuple[float, float]:
    """``(uz shift, payload offset)`` in m of the static equilibrium under the mean wind of
    ``parameters`` against none, at the start slew angle: the static part of the paper's
    'equilibrium shifted downward' and of its payload offset. The mean speed at each body is
    the wind model's profile at the body's static height."""
    from crane_fmu import CraneParameters, static_equilibrium
    from crane_fmu.interface import SOLVER_DEFAULTS
    from wind_fmu import WindParameters, profile_speed

    crane = {k: v for k, v in parameters.get("crane", {}).items() if k not in SOLVER_DEFAULTS}
    p = CraneParameters.from_fmi(crane)
    w = WindParameters.from_fmu_values(parameters.get("wind", {}))
    x0 = static_equilibrium(p)
    cb, sb = math.cos(p.luff_angle_start), math.sin(p.luff_angle_start)
    z_head = (p.boom_length + x0[0]) * sb + x0[2] * cb
    z_pay = z_head - (p.rope_length_start + x0[3])
    vh = profile_speed(z_head, w.mean_speed, w.reference_height, w.profile_exponent)
    vp = profile_speed(z_pay, w.mean_speed, w.reference_height, w.profile_exponent)
    c, s = math.cos(w.mean_direction), math.sin(w.mean_direction)
    wind = (vh * c, vh * s, vp * c, vp * s)
    xw = static_equilibrium(p, wind=wind)
    L = p.rope_length_start + xw[3]
    lean = L * math.sqrt(1.0 - (math.cos(xw[4]) * math.cos(xw[5])) ** 2)
    return xw[2] - x0[2], lean


def format_summary(sc: Scenario, rows: list[tuple], note: str = "") -> str:
    w = max(len(r[0]) for r in rows) if rows else 10
    out = [f"{sc.name}: {sc.description}",
           f"  {'quantity':<{w}}  {'crane-cosim':>11}  {'paper':>8}  {'ADAMS':>8}"]
    for q, ours, paper, adams in rows:
        o = "n/a" if ours != ours else f"{ours:.2f}"
        a = "" if adams is None else f"{adams:.2f}"
        pp = "" if paper is None else f"{paper:.2f}"
        out.append(f"  {q:<{w}}  {o:>11}  {pp:>8}  {a:>8}")
    if note:
        out.append(f"  {note}")
    return "\n".join(out)
