"""The calibration report: a markdown file, a figure and the numbers as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .fit import CORRELATION_LIMIT, FitResult, measured_values

__all__ = ["target_rows", "markdown", "figure", "as_json", "console", "run_profiles",
           "profile_section"]


def _g(v, digits=6) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{digits}g}"


def target_rows(fr: FitResult) -> list[dict]:
    """Per target and signal: measured, model before and after, and the residual
    (model - measured, in the target's unit; the RMS over the samples for a series)."""
    rows = []
    for t in fr.spec.targets:
        meas = measured_values(t)
        for s in t.signals:
            before, after = fr.start.model[t.name][s], fr.best.model[t.name][s]
            if t.kind == "series":
                rb = float(np.sqrt(np.mean((before - meas[s]) ** 2)))
                ra = float(np.sqrt(np.mean((after - meas[s]) ** 2)))
                rows.append({"target": t.name, "kind": "series", "signal": s,
                             "unit": t.unit[s], "weight": t.weight[s], "samples": len(meas[s]),
                             "measured": None, "before": None, "after": None,
                             "residual_before": rb, "residual_after": ra})
            else:
                rows.append({"target": t.name, "kind": t.kind, "signal": s, "unit": t.unit[s],
                             "weight": t.weight[s], "samples": 1,
                             "measured": float(meas[s][0]), "before": float(before[0]),
                             "after": float(after[0]),
                             "residual_before": float(before[0] - meas[s][0]),
                             "residual_after": float(after[0] - meas[s][0])})
    return rows


def as_json(fr: FitResult, extra: dict | None = None) -> dict:
    return {
        "name": fr.spec.name,
        "parameters": [{"key": n, "start": p.start, "bounds": [p.low, p.high], "log": p.log,
                        "value": v, "interval95": list(iv) if iv else None,
                        "at_bound": b}
                       for n, p, v, iv, b in zip(fr.names, fr.spec.parameters, fr.values,
                                                 fr.intervals, fr.at_bound)],
        "correlation": None if fr.correlation is None else
        [[None if not math.isfinite(c) else float(c) for c in row] for row in fr.correlation],
        "targets": target_rows(fr),
        "cost_start": fr.start.cost, "cost_final": fr.best.cost, "history": fr.history,
        "dof": fr.dof, "s2": fr.s2, "status": fr.status, "message": fr.message,
        "converged": fr.converged, "warnings": fr.warnings, "points": fr.n_points,
        "jacobians": fr.n_jacobians, "runs": fr.n_runs, "runs_per_point": fr.runs_per_point,
        "wall_s": fr.wall_s, "profiles": run_profiles(fr), **(extra or {})}


def _interval(iv) -> str:
    return "n/a" if iv is None else f"[{_g(iv[0], 4)}, {_g(iv[1], 4)}]"


def markdown(fr: FitResult, *, title: str | None = None, figure_name: str | None = None,
             files: list[str] = (), intro: str = "", machine: str = "") -> str:
    sp = fr.spec
    out = [f"# {title or 'Calibration ' + sp.name}", ""]
    if intro:
        out += [intro, ""]
    out += [f"{fr.n_runs} co-simulations ({fr.runs_per_point} per parameter vector: "
            f"{fr.n_points} points of the optimiser, {fr.n_jacobians} finite-difference "
            f"Jacobians) in {fr.wall_s:.1f} s wall{machine}. "
            f"Optimiser: {fr.message} (status {fr.status}). Cost (half the sum of squared "
            f"weighted residuals): {_g(fr.start.cost, 5)} at the start, "
            f"{_g(fr.best.cost, 5)} fitted.", ""]
    if figure_name:
        out += [f"![{sp.name}]({figure_name})", ""]
    out += ["## Parameters", "",
            "| parameter | start | fitted | approx. 95 % interval | bounds | scale |",
            "| --- | --- | --- | --- | --- | --- |"]
    for n, p, v, iv, b in zip(fr.names, sp.parameters, fr.values, fr.intervals, fr.at_bound):
        out.append(f"| `{n}` | {_g(p.start)} | {_g(v)}{' (at a bound)' if b else ''} | "
                   f"{_interval(iv)} | [{_g(p.low)}, {_g(p.high)}] | "
                   f"{'log' if p.log else 'linear'} |")
    out += ["", f"Residual variance s^2 = {_g(fr.s2, 4)} with {fr.dof} degrees of freedom "
            "(intervals: z +- t(0.975, dof) sigma_z, cov_z = s^2 (J^T J)^-1, mapped back to "
            "the parameters).", ""]
    out += profile_section(fr)
    if fr.correlation is not None and len(fr.names) > 1:
        out += ["## Correlation of the fitted parameters", "",
                "| | " + " | ".join(f"`{n.split('.', 1)[1]}`" for n in fr.names) + " |",
                "| --- |" + " --- |" * len(fr.names)]
        for n, row in zip(fr.names, fr.correlation):
            out.append(f"| `{n.split('.', 1)[1]}` | " + " | ".join(
                "n/a" if not math.isfinite(c) else f"{c:+.3f}" for c in row) + " |")
        out.append("")
        out.append(f"|r| > {CORRELATION_LIMIT}: the targets cannot tell the two apart.")
        out.append("")
    fitted = [(t, s) for t in sp.targets for s in t.signals if t.weight[s] > 0]
    if fr.jacobian.size and all(t.kind != "series" for t, _ in fitted):
        out += ["## Sensitivities at the fit", "",
                "Change of each fitted target (in its unit) per unit of each scaled "
                "coordinate: per e-fold of a log-scale parameter, per its start value of a "
                "linear one (the Jacobian divided by the weights). A column of small numbers "
                "is a parameter these targets do not determine.", "",
                "| target | " + " | ".join(f"`{n.split('.', 1)[1]}`" for n in fr.names) + " |",
                "| --- |" + " --- |" * len(fr.names)]
        for (t, s), row in zip(fitted, fr.jacobian):
            out.append(f"| {t.name} [{t.unit[s]}] | " + " | ".join(
                f"{v / t.weight[s]:+.3g}" for v in row) + " |")
        out.append("")
    out += ["## Targets: residuals before and after", "",
            "| target | feature | signal | unit | weight | measured | start | fitted | "
            "residual start | residual fitted |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in target_rows(fr):
        kind = r["kind"] if r["kind"] != "series" else f"series ({r['samples']} samples, RMS)"
        out.append(f"| {r['target']} | {kind} | `{r['signal']}` | {r['unit']} | "
                   f"{_g(r['weight'], 3)} | {_g(r['measured'], 5)} | {_g(r['before'], 5)} | "
                   f"{_g(r['after'], 5)} | {_g(r['residual_before'], 4)} | "
                   f"{_g(r['residual_after'], 4)} |")
    out += ["", "## Cost history", "",
            "Cost at each point the optimiser evaluated (the Jacobians' points not counted): "
            + ", ".join(f"{c:.4g}" for _, c in fr.history), ""]
    if fr.warnings:
        out += ["## Warnings", ""] + [f"- {w}" for w in fr.warnings] + [""]
    if files:
        out += ["## Files", ""] + [f"- `{f}`" for f in files] + [""]
    return "\n".join(out)


def figure(fr: FitResult, path: Path, dpi: int = 80) -> Path:
    """Measured vs fitted (and start) for each time series, the features before and after,
    the cost history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = [(t, s) for t in fr.spec.targets if t.kind == "series" for s in t.signals]
    feats = [t for t in fr.spec.targets if t.kind != "series" and t.weight[t.signals[0]] > 0]
    units = list(dict.fromkeys(t.unit[t.signals[0]] for t in feats))
    n = len(series) + len(units) + 1
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n), squeeze=False)
    axes = axes[:, 0]
    i = 0
    for t, s in series:
        ax = axes[i]
        i += 1
        tt = t.data["time"]
        ax.plot(tt, t.data[s], ".", ms=2, color="0.5", label="measured")
        ax.plot(tt, fr.start.model[t.name][s], "-", lw=1, color="tab:orange", label="start")
        ax.plot(tt, fr.best.model[t.name][s], "-", lw=1.2, color="tab:blue", label="fitted")
        ax.set_title(f"{t.name}: {s}", fontsize=9)
        ax.set_xlabel("time [s]", fontsize=8)
        ax.set_ylabel(t.unit[s], fontsize=8)
        ax.legend(fontsize=7, loc="best")
        ax.tick_params(labelsize=7)
    for unit in units:
        group = [t for t in feats if t.unit[t.signals[0]] == unit]
        ax = axes[i]
        i += 1
        x = np.arange(len(group))
        meas = [t.value for t in group]
        before = [fr.start.model[t.name][t.signals[0]][0] for t in group]
        after = [fr.best.model[t.name][t.signals[0]][0] for t in group]
        w = 0.27
        ax.bar(x - w, meas, w, color="0.5", label="measured")
        ax.bar(x, before, w, color="tab:orange", label="start")
        ax.bar(x + w, after, w, color="tab:blue", label="fitted")
        for xi, v in zip(x, after):
            ax.annotate(f"{v:.3g}", (xi + w, v), ha="center", va="bottom", fontsize=6)
        for xi, v in zip(x, meas):
            ax.annotate(f"{v:.3g}", (xi - w, v), ha="center", va="bottom", fontsize=6)
        ax.set_xticks(x, [t.name for t in group], fontsize=7)
        ax.set_ylabel(unit, fontsize=8)
        ax.set_title(f"features [{unit}]: measured, start, fitted", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.tick_params(labelsize=7)
    ax = axes[i]
    pts, cost = zip(*fr.history)
    ax.semilogy(pts, np.maximum(cost, 1e-300), "o-", ms=3)
    ax.set_xlabel("optimiser point", fontsize=8)
    ax.set_ylabel("cost", fontsize=8)
    ax.set_title("cost history", fontsize=9)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def console(fr: FitResult) -> str:
    """The short summary printed by ``crane-cosim calibrate``."""
    w = max(len(n) for n in fr.names)
    lines = [f"calibration {fr.spec.name}: {fr.n_runs} runs ({fr.n_points} points, "
             f"{fr.n_jacobians} Jacobians) in {fr.wall_s:.1f} s; cost {fr.start.cost:.5g} -> "
             f"{fr.best.cost:.5g}; {fr.message}"]
    for n, v, iv in zip(fr.names, fr.values, fr.intervals):
        lines.append(f"  {n:<{w}}  {v:<12.6g} 95 % {_interval(iv)}")
    for r in target_rows(fr):
        if r["kind"] == "series":
            lines.append(f"  {r['target']} {r['signal']}: RMS {r['residual_before']:.4g} -> "
                         f"{r['residual_after']:.4g} {r['unit']}")
        else:
            lines.append(f"  {r['target']} ({r['kind']} {r['signal']}): measured "
                         f"{r['measured']:.4g}, start {r['before']:.4g}, fitted "
                         f"{r['after']:.4g} {r['unit']}")
    for wmsg in fr.warnings:
        lines.append(f"  warning: {wmsg}")
    return "\n".join(lines)


def _clean(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.generic):
        return _clean(o.item())
    return o


def write_json(fr: FitResult, path: Path, extra: dict | None = None) -> Path:
    path.write_text(json.dumps(_clean(as_json(fr, extra)), indent=1, allow_nan=False) + "\n")
    return path


# -- the drive profiles (issue 26) -------------------------------------------------------------
def run_profiles(fr: FitResult) -> dict:
    """``{paper signal: {"start": word, "fitted": word}}`` of the paper signals the fit's runs
    drive with freed ramps (empty when no profile parameter is fitted)."""
    from ..app.scenarios import SCENARIOS
    from .fit import profile_drives
    from .spec import profile_parameter, run_drive_word

    drives = {pp[0] for pp in map(profile_parameter, fr.names) if pp}
    out: dict = {}
    start = dict(zip(fr.names, [p.start for p in fr.spec.parameters]))
    best = dict(zip(fr.names, fr.values))
    for t in fr.spec.targets:
        for run in (t.run, t.baseline):
            if run is None:
                continue
            for d in drives:
                w0 = profile_drives(run, start).get(d)
                w1 = profile_drives(run, best).get(d)
                if w0 and w1:
                    sig = w0.partition(":")[0]
                    out.setdefault(sig, {"drive": d, "start": w0, "fitted": w1})
                elif run_drive_word(run, d, SCENARIOS) is None:
                    continue
    return out


def profile_section(fr: FitResult) -> list[str]:
    """The profile's shape before and after beside the figure's description."""
    from ..app.profiles import PAPER_FIGURE_ACCEL, paper_ramp_table, parse_paper_word

    profs = run_profiles(fr)
    if not profs:
        return []
    out = ["## Drive profiles: shape before and after, beside the paper's figures", "",
           "Ramps placed against the figure's plateau (the acceleration ends where the flat "
           "part starts, the deceleration starts where it ends); acceleration extreme of a "
           "sinusoidal ramp = 2 dv / T (deg/s^2), at the ramp's middle. The figures' "
           "extremes are given without a unit.", "",
           "| signal | | accel ramp [s] | accel extreme | at [s] | decel ramp [s] | "
           "decel extreme | at [s] | word |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for sig, p in sorted(profs.items()):
        n = int(sig[-1])
        for label in ("start", "fitted"):
            _, a, d = parse_paper_word(p[label])
            s = paper_ramp_table(n, a, d)
            out.append(f"| {sig} | {label} | {s['accel_span'][0]:.3g}-{s['accel_span'][1]:.3g} "
                       f"({a:.3g}) | {s['accel_peak']:.3g} | {s['accel_peak_time']:.3g} | "
                       f"{s['decel_span'][0]:.3g}-{s['decel_span'][1]:.4g} ({d:.3g}) | "
                       f"{s['decel_peak']:.3g} | {s['decel_peak_time']:.4g} | `{p[label]}` |")
        f = PAPER_FIGURE_ACCEL[n]
        out.append(f"| {sig} | paper's figure | | {f['accel'][0]:g} | {f['accel'][1]:g} | | "
                   f"{f['decel'][0]:g} | {f['decel'][1]:g} | |")
    out.append("")
    return out
