"""PNG plots of a run: one overview a lift planner reads at a glance (payload swing, hook load
with the dynamic factor, boom-head Z deflection, payload offset, slew rate and angle, wind
speed), and on request each panel as a file of its own.

The overview is one matplotlib figure on the Agg canvas, laid out once with fixed margins
(no constrained or tight layout) and drawn once: the overview PNG is that drawing, and the
single panels (``which="all"``) are cut out of the same pixels, not drawn again
(``bench/plots.py`` prints the cost beside the run's).

**Reference lines**: in a scenario the paper reports (``Scenario.paper``, the table the
summary reads, :mod:`.summary`), its numbers are drawn where they belong: the peak swings as
dashed lines at +- the paper's peak (for the wind case, the paper's windless peak plus its
increase), the boom-head deflection at rest after the slewing, the static payload offset
under the mean wind.

**Hook load**: ``crane.rope.tension`` (all falls) in kN; the right axis reads the same curve
as the dynamic factor ``T / T_static``. ``T_static`` is :func:`static_tension`.

**No empty panels**: the wind panel is left out when no wind blew (every wind speed
recorded is 0), the slew panel when the crane did not slew.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot_results", "PANELS", "REFERENCES", "PLOTS", "static_tension",
           "dynamic_factor"]

#: ``which`` of :func:`plot_results` (``--plots``): the overview only, the overview and
#: every single panel, or nothing
PLOTS = ("overview", "all", "none")


def _deg(v):
    return np.degrees(v)


def _mm(v):
    return 1e3 * v


def _kn(v):
    return 1e-3 * v


def _same(v):
    return v


# file stem -> (title, [(column, label, scale)], y label, optional: left out when it is flat)
PANELS = {
    "swing": ("Payload swing", [("crane.payload.swing.x", "luffing plane \u03b8x", _deg),
                                ("crane.payload.swing.y", "slewing plane \u03b8y", _deg)],
              "angle [deg]", False),
    "hook-load": ("Hook load (rope tension, all falls)",
                  [("crane.rope.tension", "rope tension", _kn)], "tension [kN]", False),
    "boom-head-z": ("Boom-head Z deflection (boom frame)",
                    [("crane.boom.head.deflection.z", "u_z", _mm)], "deflection [mm]", False),
    "payload-offset": ("Payload offset from the boom-head plumb line",
                       [("crane.payload.offset", "offset", _same)], "offset [m]", False),
    "drive": ("Slew drive", [("crane.slew.rate.cmd", "rate command", _deg),
                             ("crane.slew.rate", "slew rate", _deg)],
              "rate [deg/s]", True),
    "wind-speed": ("Wind speed", [("wind.head.speed", "boom head", _same),
                                  ("wind.payload.speed", "payload", _same)],
                   "speed [m/s]", True),
}

#: quantity of ``Scenario.paper`` -> (panel, column, kind, scale of the paper's number to the
#: panel's unit). kind "peak": +- the value; "rest": the value after the slewing; "level": the
#: value after the wind's onset; "increase": +- (the baseline scenario's paper peak of the
#: same column + the value)
REFERENCES = {
    "peak swing, luffing plane [deg]": ("swing", "crane.payload.swing.x", "peak", 1.0),
    "peak swing, slewing plane [deg]": ("swing", "crane.payload.swing.y", "peak", 1.0),
    "increase of peak swing, luffing plane [deg]":
        ("swing", "crane.payload.swing.x", "increase", 1.0),
    "increase of peak swing, slewing plane [deg]":
        ("swing", "crane.payload.swing.y", "increase", 1.0),
    "boom-head Z deflection at rest after slewing [mm]":
        ("boom-head-z", "crane.boom.head.deflection.z", "rest", 1.0),
    "static payload offset under the mean wind [mm]":
        ("payload-offset", "crane.payload.offset", "level", 1e-3),
}


def static_tension(data: dict) -> float:
    """``T_static`` [N]: the rope tension at the first recorded row. A run starts in static
    equilibrium (the master initialises the crane so), where the rope carries the payload's
    weight ``m_q g`` (``crane.payload.mass`` includes the hook block) when no wind blows at
    the start -- as in every paper scenario -- and the static hook load under the wind of the
    start otherwise. NaN when the tension was not recorded."""
    col = data.get("crane.rope.tension")
    if col is None or not len(col):
        return math.nan
    return float(col[0])


def dynamic_factor(data: dict, peaks: dict | None = None) -> tuple[float, float, float]:
    """``(peak tension [N], its time [s], peak / static)``: the peak over every step when
    ``peaks`` (``RunResult.peaks``) has it, else over the recorded rows; NaNs without the
    tension."""
    col = data.get("crane.rope.tension")
    if col is None or not len(col):
        return math.nan, math.nan, math.nan
    if peaks and "crane.rope.tension" in peaks:
        peak, at = peaks["crane.rope.tension"]
    else:
        i = int(np.argmax(col))
        peak, at = float(col[i]), float(data["time"][i])
    return float(peak), float(at), float(peak) / static_tension(data)


def _flat(data, lines) -> bool:
    return all(c not in data or not np.any(np.asarray(data[c])) for c, _, _ in lines)


def _panels(data: dict) -> list:
    known = [(k, v) for k, v in PANELS.items() if any(c in data for c, _, _ in v[1])]
    if known:
        return [(k, v) for k, v in known if not (v[3] and _flat(data, v[1]))]
    by_comp: dict[str, list] = {}      # another system: one panel per component, as recorded
    for c in data:
        if c != "time":
            by_comp.setdefault(c.partition(".")[0], []).append((c, c.partition(".")[2], _same))
    return [(comp, (comp, cols[:8], "value (SI)", False)) for comp, cols in by_comp.items()]


def _references(sc) -> dict:
    """``{panel: [(column, kind, value in the panel's unit, label)]}`` from ``sc.paper``."""
    out: dict[str, list] = {}
    if sc is None:
        return out
    base = None
    if sc.baseline:
        from .scenarios import SCENARIOS

        base = SCENARIOS.get(sc.baseline)
    for q, (paper, _adams) in sc.paper.items():
        ref = REFERENCES.get(q)
        if ref is None or paper is None:
            continue
        panel, col, kind, scale = ref
        unit = q.rpartition("[")[2].rstrip("]") if q.endswith("]") else ""
        value, label = paper * scale, f"paper {paper:g} {unit}"
        if kind == "increase":
            peak_q = q.replace("increase of peak", "peak")
            bp = base.paper.get(peak_q, (None, None))[0] if base else None
            if bp is None:
                continue
            value, label, kind = (bp + paper) * scale, f"paper {bp:g} {paper:+g} {unit}", "peak"
        out.setdefault(panel, []).append((col, kind, value, label))
    return out


def plot_results(data: dict, out_dir: Path, name: str, scenario=None, *,
                 which: str = "overview", peaks: dict | None = None,
                 dpi: int = 100) -> list[Path]:
    """Write the overview ``<name>.png`` of every panel whose columns were recorded (and,
    ``which="all"``, ``<name>-<panel>.png`` for each); returns the paths (the overview
    last). ``scenario``: a :class:`~.scenarios.Scenario` (or its name) whose paper numbers
    are drawn as reference lines; ``peaks``: ``RunResult.peaks`` (the hook load's peak over
    every step, as the summary has it)."""
    if which not in PLOTS:
        raise ValueError(f"plots {which!r}: one of {', '.join(PLOTS)}")
    if which == "none":
        return []
    if isinstance(scenario, str):
        from .scenarios import SCENARIOS

        scenario = SCENARIOS.get(scenario)
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(data["time"])
    panels = _panels(data)
    if not panels or not len(t):
        return []
    refs = _references(scenario)
    ncol = 2 if len(panels) > 2 else 1
    nrow = math.ceil(len(panels) / ncol)
    width, row_h, head = (13.0 if ncol == 2 else 8.0), 2.55, 1.05
    height = head + row_h * nrow + 0.1
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.065 if ncol == 2 else 0.1, right=0.94 if ncol == 2 else 0.9,
                        top=1 - head / height, bottom=0.45 / height,
                        hspace=0.58, wspace=0.2)
    gs = fig.add_gridspec(nrow, ncol)
    axes = {}
    for i, (key, spec) in enumerate(panels):
        r, c = divmod(i, ncol)
        span = slice(c, ncol) if i == len(panels) - 1 and c == 0 else c   # last one, alone
        ax = fig.add_subplot(gs[r, span])
        extra = _draw(ax, t, data, key, spec, refs.get(key, ()), scenario, peaks)
        axes[key] = (ax, extra)
    fig.text(0.01, 1 - 0.12 / height, _headline(name, scenario), fontsize=11,
             fontweight="bold", va="top")
    facts = _facts(data, scenario, peaks)
    if facts:
        fig.text(0.01, 1 - 0.42 / height, facts, fontsize=9, va="top")
    canvas = fig.canvas
    canvas.draw()                                          # the one drawing
    pixels = np.asarray(canvas.buffer_rgba())
    paths = []
    if which == "all":
        from matplotlib.transforms import Bbox

        renderer = canvas.get_renderer()
        H = pixels.shape[0]
        for key, (ax, extra) in axes.items():
            box = Bbox.union([a.get_tightbbox(renderer) for a in (ax, *extra)])
            x0, x1 = max(0, int(box.x0) - 6), min(pixels.shape[1], int(math.ceil(box.x1)) + 6)
            y0, y1 = max(0, int(H - box.y1) - 6), min(H, int(math.ceil(H - box.y0)) + 6)
            p = out_dir / f"{name}-{key}.png"
            _write_png(p, pixels[y0:y1, x0:x1])
            paths.append(p)
    p = out_dir / f"{name}.png"
    _write_png(p, pixels)
    paths.append(p)
    return paths


def _write_png(path: Path, rgba: np.ndarray) -> None:
    """The pixels as a PNG (Pillow, which matplotlib brings), written to a part file and
    moved into place: a reader never sees a torn picture."""
    import os

    from PIL import Image

    part = path.with_name(f".{path.name}.part-{os.getpid()}")
    try:
        Image.fromarray(np.ascontiguousarray(rgba[..., :3])).save(part, format="PNG",
                                                                  compress_level=3)
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


def _headline(name, sc) -> str:
    if sc is None or sc.name != name:
        return name if sc is None else f"{name}  ({sc.name}: {sc.description})"
    return f"{name}: {sc.description}"


def _facts(data, sc, peaks) -> str:
    """The numbers a lift planner looks at first, in one line."""
    out = []
    peak, at, df = dynamic_factor(data, peaks)
    if peak == peak:
        out.append(f"peak hook load {peak / 1e3:.1f} kN at t = {at:.1f} s = {df:.3f} x static "
                   f"({static_tension(data) / 1e3:.1f} kN)")
    sw = [(c, lab) for c, lab in (("crane.payload.swing.x", "luffing"),
                                  ("crane.payload.swing.y", "slewing")) if c in data]
    if sw:
        vals = []
        for c, lab in sw:
            v = peaks[c][0] if peaks and c in peaks else float(np.max(np.abs(data[c])))
            vals.append(f"{math.degrees(v):.2f} deg {lab}")
        paper = [sc.paper.get(f"peak swing, {lab} plane [deg]", (None,))[0] if sc else None
                 for _, lab in sw]
        out.append("peak swing " + " / ".join(vals) + (
            f" (paper {' / '.join(f'{p:.2f}' for p in paper)})" if None not in paper else ""))
    if "crane.payload.offset" in data:
        out.append(f"largest payload offset {float(np.max(data['crane.payload.offset'])):.2f} m")
    return ";  ".join(out)


def _draw(ax, t, data, key, spec, refs, sc, peaks) -> list:
    """One panel; returns the extra axes drawn on it (twin axes)."""
    title, lines, ylabel, _ = spec
    colors = {}
    extra = []
    for col, label, scale in lines:
        if col not in data:
            continue
        y = scale(np.asarray(data[col]))
        if key == "drive" and col.endswith(".cmd"):     # under the rate, visible beside it
            ax.plot(t, y, label=label, lw=4.0, color="0.75", solid_capstyle="butt")
        else:
            (ln,) = ax.plot(t, y, label=label, lw=1.0, color=f"C{len(colors)}")
            colors[col] = ln.get_color()
    for col, kind, value, label in refs:
        color = colors.get(col, "k")
        if kind == "peak":
            ax.axhline(value, ls="--", lw=0.9, color=color, label=f"{label} (peak, \u00b1)")
            ax.axhline(-value, ls="--", lw=0.9, color=color)
        elif kind in ("rest", "level"):
            t0 = (sc.slew_end if kind == "rest" else _wind_onset(t, data)) if sc else t[0]
            ax.hlines(value, t0, t[-1], ls="--", lw=1.2, color="k",
                      label=f"{label} ({'at rest' if kind == 'rest' else 'static'})")
    if key == "hook-load" and "crane.rope.tension" in data:
        ts = static_tension(data)
        if ts == ts and ts > 0:
            ax.axhline(ts / 1e3, ls=":", lw=1.0, color="k",
                       label=f"static {ts / 1e3:.1f} kN")
            peak, at, df = dynamic_factor(data, peaks)
            ax.plot([at], [peak / 1e3], "v", color="C3", ms=6,
                    label=f"peak {peak / 1e3:.1f} kN = {df:.3f} x static")
            sec = ax.secondary_yaxis("right", functions=(lambda v, s=ts: 1e3 * v / s,
                                                         lambda f, s=ts: f * s / 1e3))
            sec.set_ylabel("dynamic factor T / T_static", fontsize=8)
            sec.tick_params(labelsize=8)
            extra.append(sec)
    if key == "drive" and "crane.slew.angle" in data:
        tw = ax.twinx()
        tw.plot(t, np.degrees(np.asarray(data["crane.slew.angle"])), lw=1.0, color="C2",
                label="slew angle (right)")
        tw.set_ylabel("slew angle [deg]", fontsize=8, color="C2")
        tw.tick_params(labelsize=8, colors="C2")
        extra.append(tw)
    # y given: no automatic placement (it costs a layout of the whole axes); the pad leaves
    # room for the legend's row
    ax.set_title(title, fontsize=10, loc="left", y=1.0, pad=13, fontweight="bold")
    ax.set_ylabel(ylabel, fontsize=9)
    ax.set_xlabel("time [s]", fontsize=8, labelpad=1)
    ax.tick_params(labelsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_xlim(t[0], t[-1])
    ax.margins(y=0.08)
    handles, labels = ax.get_legend_handles_labels()
    for e in extra:
        if hasattr(e, "get_legend_handles_labels"):
            h, lab = e.get_legend_handles_labels()
            handles, labels = handles + h, labels + lab
    if len(handles) > 1:
        # between the title and the plot: the curves stay clear
        ax.legend(handles, labels, fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0),
                  ncol=min(4, len(handles)), frameon=False, borderaxespad=0.1,
                  handlelength=1.6, columnspacing=1.0)
    return extra


def _wind_onset(t, data) -> float:
    """The first time a wind blew (for the static offset's reference line)."""
    w = data.get("wind.payload.speed")
    if w is None:
        return float(t[0])
    on = np.flatnonzero(np.asarray(w) > 0)
    return float(t[on[0]]) if len(on) else float(t[-1])
