"""The operability envelope: up to which mean wind speed a payload stays within its limits.

A sweep over payload mass x mean wind speed (x mean wind direction, optional) with ``N``
turbulence seeds each, on a lift (default: the ``paper-wind-10t`` crane and rope, the
payload held, the mean wind on from the start; ``--slew paper1`` slews during it) -> per run
the utilisation

    u = max(max payload offset / offset limit, peak swing (either plane) / swing limit)

(``u`` = 1e6 if the rope went slack, unless allowed, or the model refused the run). Per
payload (and direction), over seeds, the P-th percentile ``u_P(v)`` at each wind speed ``v``
of the grid; the highest allowable mean wind is where ``u_P`` first reaches 1 (linear between
grid speeds); its spread over seeds is the same crossing of each seed's own ``u(v)`` (min,
median, max). Outputs: ``envelope.csv`` (the table), ``envelope.png`` (the map of ``u_P``
over wind x payload with the limit contour u = 1 and the allowable speeds), and the sweep's
``samples.parquet``/``.csv`` (resumable like any sweep).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ..engine.files import atomic_write

__all__ = ["run_envelope", "envelope_table", "plot_envelope"]

SLACK = 1e6          # utilisation of a run whose rope went slack (or that was refused)


def _floats(text: str, what: str) -> list[float]:
    from ..app.errors import UsageError

    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--{what} {text!r}: expected comma-separated numbers") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"--{what} {text!r}: expected finite comma-separated numbers")
    if len(set(vals)) != len(vals):
        raise UsageError(f"--{what} {text!r}: a value is repeated")
    return sorted(vals)


def _spec(a):
    from ..app.errors import UsageError
    from .spec import parse_spec

    if a.seeds < 1:
        raise UsageError(f"--seeds {a.seeds}: must be >= 1")
    for name in ("max_offset", "max_swing"):
        v = getattr(a, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{name.replace('_', '-')} {v!r}: must be a number > 0")
    if not 0 <= a.percentile <= 100:
        raise UsageError(f"--percentile {a.percentile!r}: must be within 0..100")
    grid = {"crane.payload.mass": _floats(a.masses, "masses"),
            "wind.mean.speed": _floats(a.winds, "winds")}
    if a.directions:
        grid["wind.mean.direction"] = [math.radians(d) for d in
                                       _floats(a.directions, "directions")]
    return parse_spec({"scenario": a.scenario, "stop": a.stop, "grid": grid,
                       "seeds": {"count": a.seeds},
                       "set": {"wind.onset.time": 0.0, "wind.onset.ramp": 0.0},
                       "drives": {"slew": a.slew}}, name="envelope")


def run_envelope(a, stop=None):
    """The ``crane-cosim envelope`` command: the sweep, the table, the chart. Returns the
    table's rows, or None if interrupted."""
    from .pool import sweep
    from .table import read_table

    spec = _spec(a)
    out = Path(a.out)
    from .pool import DEFAULT_DASHBOARD

    rep = sweep(spec, out, ssp=a.ssp, workers=a.workers, scheduler=a.scheduler,
                progress=False if a.no_progress else None, stop=stop,
                dashboard=getattr(a, "dashboard", DEFAULT_DASHBOARD))
    if rep.interrupted:
        return None
    rows = read_table(out / "samples.parquet")
    table = envelope_table(rows, a.max_offset, a.max_swing, not a.allow_slack, a.percentile)
    (out / "envelope.csv").write_text(_csv(table))
    png = Path(a.png) if a.png else out / "envelope.png"
    plot_envelope(rows, table, png, a.max_offset, a.max_swing, not a.allow_slack,
                  a.percentile)
    print(format_table(table, a.percentile))
    print(f"table: {out / 'envelope.csv'}\nchart: {png}")
    return table


def utilisation(row, max_offset, max_swing, slack_counts=True) -> tuple[float, str]:
    """``(u, governing limit)`` of one run (see the module docstring)."""
    if row["refused"] or (slack_counts and row["slack_time_s"] > 0):
        return SLACK, "refused" if row["refused"] else "slack"
    uo = row["max_payload_offset_m"] / max_offset
    us = max(row["peak_swing_x_deg"], row["peak_swing_y_deg"]) / max_swing
    return (uo, "offset") if uo >= us else (us, "swing")


def _crossing(v, u) -> tuple[float, str]:
    """The speed where ``u(v)`` first reaches 1 (linear between points): ``(speed, "")``;
    ``(v[0], "below_grid")`` if already above at the lowest speed, ``(v[-1], "above_grid")``
    if never."""
    if u[0] > 1.0:
        return v[0], "below_grid"
    for i in range(1, len(v)):
        if u[i] > 1.0:
            f = (1.0 - u[i - 1]) / (u[i] - u[i - 1])
            return v[i - 1] + f * (v[i] - v[i - 1]), ""
    return v[-1], "above_grid"


def _groups(rows):
    groups: dict = {}
    for r in rows:
        key = (r["crane.payload.mass"], r.get("wind.mean.direction"))
        groups.setdefault(key, {}).setdefault(r["wind.mean.speed"], []).append(r)
    return groups


def envelope_table(rows, max_offset, max_swing, slack_counts=True, percentile=95.0):
    """One row per payload (and direction): the allowable mean wind at the percentile
    criterion and its spread over seeds."""
    import numpy as np

    out = []
    for (mass, direction), by_v in sorted(_groups(rows).items(),
                                          key=lambda kv: (kv[0][0], kv[0][1] or 0.0)):
        speeds = sorted(by_v)
        seeds = sorted({r["seed"] for rs in by_v.values() for r in rs})
        u = {v: {r["seed"]: utilisation(r, max_offset, max_swing, slack_counts)
                 for r in by_v[v]} for v in speeds}
        up = [float(np.percentile([x[0] for x in u[v].values()], percentile)) for v in speeds]
        v_allow, bound = _crossing(speeds, up)
        per_seed = [_crossing(speeds, [u[v][s][0] if s in u[v] else SLACK for v in speeds])[0]
                    for s in seeds]
        i = next((k for k, x in enumerate(up) if x > 1.0), None)
        governing = "" if i is None else max(u[speeds[i]].values())[1]
        row = {"payload_mass_kg": mass}
        if direction is not None:
            row["mean_direction_deg"] = math.degrees(direction)
        row.update({f"v_allow_p{percentile:g}_mps": v_allow, "bound": bound,
                    "v_allow_seed_min_mps": min(per_seed),
                    "v_allow_seed_median_mps": float(np.median(per_seed)),
                    "v_allow_seed_max_mps": max(per_seed), "governing": governing,
                    "seeds": len(seeds)})
        out.append(row)
    return out


def _csv(table) -> str:
    buf = io.StringIO()
    if table:
        w = csv.DictWriter(buf, list(table[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(table)
    return buf.getvalue()


def format_table(table, percentile) -> str:
    if not table:
        return "no rows"
    key = f"v_allow_p{percentile:g}_mps"
    lines = [f"highest allowable mean wind (P{percentile:g} over seeds within the limits):",
             f"  {'payload':>9} {'dir':>6} {'v_allow':>8} {'seeds min..median..max':>24}  "
             "governing"]
    for r in table:
        d = f"{r['mean_direction_deg']:.0f}" if "mean_direction_deg" in r else "-"
        mark = {"above_grid": ">=", "below_grid": "<"}.get(r["bound"], "")
        lines.append(f"  {r['payload_mass_kg'] / 1e3:7.1f} t {d:>6} {mark:>2}{r[key]:5.1f} "
                     f"m/s {r['v_allow_seed_min_mps']:6.1f} ..{r['v_allow_seed_median_mps']:5.1f}"
                     f" ..{r['v_allow_seed_max_mps']:5.1f}  {r['governing'] or '-'}")
    return "\n".join(lines)


def plot_envelope(rows, table, png, max_offset, max_swing, slack_counts=True,
                  percentile=95.0) -> Path:
    """The map of the P-th percentile utilisation over mean wind x payload mass (one panel
    per direction), the limit contour u = 1 and the allowable speeds with their spread over
    seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = _groups(rows)
    directions = sorted({d for _, d in groups}, key=lambda d: d or 0.0)
    masses = sorted({m for m, _ in groups})
    speeds = sorted({v for g in groups.values() for v in g})
    fig, axes = plt.subplots(1, len(directions), figsize=(5.2 * len(directions), 3.6),
                             squeeze=False, dpi=90)
    key = f"v_allow_p{percentile:g}_mps"
    for ax, d in zip(axes[0], directions):
        U = np.full((len(masses), len(speeds)), np.nan)
        for i, m in enumerate(masses):
            for j, v in enumerate(speeds):
                rs = groups.get((m, d), {}).get(v, [])
                if rs:
                    U[i, j] = np.percentile([utilisation(r, max_offset, max_swing,
                                                         slack_counts)[0] for r in rs],
                                            percentile)
        t = np.array(masses) / 1e3
        shown = np.clip(U, 0, 2)
        if len(masses) >= 2 and len(speeds) >= 2:
            cf = ax.contourf(speeds, t, shown, levels=np.linspace(0, 2, 21), cmap="RdYlGn_r",
                             extend="max")
            ax.contour(speeds, t, U, levels=[1.0], colors="k", linewidths=2)
        else:                        # one mass or one speed: no area to contour, the points
            V, T = np.meshgrid(speeds, t)
            cf = ax.scatter(V.ravel(), T.ravel(), c=shown.ravel(), cmap="RdYlGn_r", vmin=0,
                            vmax=2, s=120, marker="s")
        rows_d = [r for r in table if r.get("mean_direction_deg") in
                  (None if d is None else math.degrees(d),)] if d is not None else table
        va = np.array([r[key] for r in rows_d])
        lo = va - np.array([r["v_allow_seed_min_mps"] for r in rows_d])
        hi = np.array([r["v_allow_seed_max_mps"] for r in rows_d]) - va
        ax.errorbar(va, t, xerr=[np.maximum(lo, 0), np.maximum(hi, 0)], fmt="o", color="k",
                    ms=4, capsize=3, label=f"allowable (P{percentile:g}); bars: seeds")
        ax.set_xlabel("mean wind speed [m/s]")
        ax.set_ylabel("payload mass [t]")
        title = f"P{percentile:g} utilisation, limit contour u = 1"
        if d is not None:
            title += f", wind toward {math.degrees(d):.0f} deg"
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
        fig.colorbar(cf, ax=ax, label="max(offset / %.2g m, swing / %.2g deg)"
                     % (max_offset, max_swing))
    fig.tight_layout()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic_write(png, lambda f: fig.savefig(f, format="png"))
    finally:
        plt.close(fig)
    return png
