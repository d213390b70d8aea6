"""The dashboard's page: one Bokeh document per browser session, built from the one panel
table :data:`PANELS` (what is plotted where, in which line style).

Values are shown in the display units the FMUs declare (``displayUnit`` with its factor and
offset in the model description: deg for angles, mm for deflections, kN for the hook
load; :func:`display_units`), so the page and ``crane-cosim list variables`` never disagree.
The live document streams new rows from a :class:`~.feed.Ring` into a ``ColumnDataSource``
(named ``"live"``) from a periodic callback, with ``rollover`` bounding what the server and
the browser keep; the finished run's document (``crane-cosim view``) holds its rows in a
source of the same name. All plotting is Bokeh's own browser code.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PANELS", "LOCAL", "PageSpec", "display_units", "build_document", "columns_of"]

#: (title, [(column, legend, style)]): style "solid", "dashed" (a command) or "step"
PANELS = [
    ("Payload swing", [("crane.payload.swing.x", "luffing plane (theta_x)", "solid"),
                       ("crane.payload.swing.y", "slewing plane (theta_y)", "solid")]),
    ("Payload offset from the boom head's plumb line",
     [("crane.payload.offset", "offset", "solid")]),
    ("Hook load", [("crane.rope.tension", "rope tension, all falls", "solid")]),
    ("Boom-head deflection (boom frame)",
     [("crane.boom.head.deflection.x", "x, along the boom", "solid"),
      ("crane.boom.head.deflection.y", "y, lateral", "solid"),
      ("crane.boom.head.deflection.z", "z, normal (negative = sag)", "solid")]),
    ("Wind speed", [("wind.head.speed", "at the boom head", "solid"),
                    ("wind.payload.speed", "at the payload", "solid")]),
    ("Slew: command and rate", [("crane.slew.rate.cmd", "command", "dashed"),
                                ("crane.slew.rate", "slew rate", "solid")]),
    ("Luff: command and rate", [("crane.luff.rate.cmd", "command", "dashed"),
                                ("crane.luff.rate", "luffing rate", "solid")]),
    ("Hoist: command and rope rate", [("crane.hoist.rate.cmd", "command", "dashed"),
                                      ("crane.rope.rate", "rope rate (+ pays out)", "solid")]),
    ("Watchdog and status", [("bench.watchdog", "watchdog holds the drives", "step"),
                             ("bench.status", "stopped by a refusal", "step")]),
    ("Frame timing (log scale)", [("frame.lateness", "start lateness", "solid"),
                                  ("frame.busy", "busy: frame start to its state", "solid")]),
]
#: the dashboard's own columns (not FMU variables): name -> unit
LOCAL = {"frame": "1", "frame.lateness": "us", "frame.busy": "us", "frame.overruns": "1",
         "bench.watchdog": "1", "bench.status": "1"}
_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def columns_of() -> list[str]:
    """Every column :data:`PANELS` plots, in order."""
    return [c for _, lines in PANELS for c, _, _ in lines]


def display_units(system, names) -> dict[str, tuple[str, float, float]]:
    """``{name: (unit shown, factor, offset)}`` of the ``names`` (the scenario's names, e.g.
    ``crane.payload.swing.x``) in ``system`` (shown = SI * factor + offset): the variable's
    ``displayUnit`` where its FMU declares one, else its unit with factor 1."""
    from fmpy import read_model_description

    from ..app.names import system_name

    comps = system.components
    per_fmu = {}
    out = {}
    for n in names:
        if n in LOCAL:
            out[n] = (LOCAL[n], 1.0, 0.0)
            continue
        comp, _, var = system_name(n, comps).partition(".")
        if comp not in comps:
            continue
        if comp not in per_fmu:
            md = read_model_description(str(comps[comp].fmu))
            disp = {(u.name, d.name): (float(d.factor), float(d.offset))
                    for u in md.unitDefinitions for d in u.displayUnits}
            per_fmu[comp] = ({v.name: v for v in md.modelVariables}, disp)
        variables, disp = per_fmu[comp]
        v = variables.get(var)
        if v is None or v.type != "Real":
            continue
        unit = v.unit or ""
        if v.displayUnit and (unit, v.displayUnit) in disp:
            out[n] = (v.displayUnit, *disp[(unit, v.displayUnit)])
        else:
            out[n] = (unit, 1.0, 0.0)
    return out


@dataclass
class PageSpec:
    """What a page shows: ``title`` (the header), ``units`` (:func:`display_units` plus the
    local columns present; a column absent from it is not plotted), ``frame`` (s: the
    deadline line of the timing panel; None: no timing), ``window`` (s of simulation time
    the live plots follow; None: everything), ``rollover`` (rows of the ring a window
    holds), ``period`` (s between updates of a live page), ``points`` (at most this many
    points a line per window: a live page shows every ``stride``-th row, the frame
    timing's largest value of the rows it stands for)."""

    title: str
    units: dict
    frame: float | None = None
    window: float | None = 30.0
    rollover: int = 6000
    period: float = 0.1
    points: int = 1000
    subtitle: str = ""
    columns: list = field(default_factory=list)      # the source's columns (set by build)


def _source_columns(spec: PageSpec) -> list[str]:
    cols = ["time", "frame"] + [c for c in columns_of() if c in spec.units]
    if "frame.overruns" in spec.units:
        cols.append("frame.overruns")
    return list(dict.fromkeys(cols))


def _convert(spec, name, values):
    unit, factor, offset = spec.units.get(name, ("", 1.0, 0.0))
    if factor == 1.0 and offset == 0.0:
        return np.asarray(values, dtype=float)
    return np.asarray(values, dtype=float) * factor + offset


def build_document(doc, spec: PageSpec, ring=None, data: dict | None = None):
    """Fill the Bokeh ``doc``: live from ``ring`` (a :class:`~.feed.Ring`), or the finished
    run's ``data`` (``{column: array}``, SI)."""
    from bokeh.layouts import column, gridplot
    from bokeh.models import (
        ColumnDataSource,
        Div,
        HoverTool,
        Label,
        Range1d,
        Span,
    )
    from bokeh.plotting import figure

    cols = _source_columns(spec)
    spec.columns = cols
    src = ColumnDataSource({c: np.zeros(0) for c in cols}, name="live")
    # one explicit time range for every panel, moved by the server: a DataRange1d shared by
    # ten plots re-ranges (and re-renders) them all for every one of them on every update
    x_range = Range1d(0.0, spec.window or 1.0, name="time-range")
    if data is not None and len(data["time"]):
        x_range.start, x_range.end = float(data["time"][0]), float(data["time"][-1])
    figs = []
    for title, lines in PANELS:
        present = [(c, lab, sty) for c, lab, sty in lines if c in spec.units]
        timing = lines[0][0] == "frame.lateness"
        if not present or (timing and spec.frame is None):
            continue
        units = list(dict.fromkeys(spec.units[c][0] for c, _, _ in present))
        label = ", ".join(u for u in units if u and u != "1") or "0 / 1"
        kw = {}
        if timing:
            top = spec.frame * 1e6
            kw = {"y_axis_type": "log", "y_range": Range1d(1.0, 4.0 * top)}
        elif lines[0][2] == "step":
            kw = {"y_range": Range1d(-0.1, 1.1)}
        # fixed sizes and borders: nothing in an update changes the page's layout (a
        # re-layout of ten plots ten times a second is more than a browser keeps up with)
        p = figure(title=title, width=620, height=210, x_range=x_range, min_border_left=70,
                   min_border_right=20,
                   x_axis_label="simulation time [s]", y_axis_label=label,
                   tools="xpan,xwheel_zoom,box_zoom,reset,save", toolbar_location="right",
                   **kw)
        p.title.text_font_size = "13px"
        for i, (c, lab, sty) in enumerate(present):
            color = _COLORS[i % len(_COLORS)]
            if sty == "step":
                r = p.step("time", c, source=src, mode="after", line_width=2, color=color,
                           legend_label=lab)
            else:
                r = p.line("time", c, source=src, line_width=1.6, color=color,
                           line_dash="dashed" if sty == "dashed" else "solid",
                           legend_label=lab)
            r.name = c
        if timing:
            p.add_layout(Span(location=top, dimension="width", line_color="#d62728",
                              line_dash="dashed", line_width=2))
            p.add_layout(Label(x=10, y=top, x_units="screen", y_units="data",
                               text=f"deadline: frame {spec.frame * 1e3:g} ms",
                               text_color="#d62728", text_font_size="12px", y_offset=4))
        p.add_tools(HoverTool(tooltips=[("t", "@time{0.000} s")] + [
            (lab, f"@{{{c}}}{{0.000}} {spec.units[c][0]}") for c, lab, _ in present],
            mode="vline", renderers=[p.renderers[0]]))
        p.legend.location = "top_left"
        p.legend.label_text_font_size = "11px"
        p.legend.background_fill_alpha = 0.6
        p.legend.click_policy = "hide"
        figs.append(p)
    # a fixed height: a new status text re-lays out nothing
    header = Div(text=_header(spec, None), width=1240, height=64, name="status")
    grid = gridplot(figs, ncols=2, merge_tools=True, toolbar_location="right")
    doc.add_root(column(header, grid))
    doc.title = spec.title
    if data is not None:
        n = len(data["time"])
        src.data = {c: (_convert(spec, c, data[c]) if c in data else
                        (np.arange(n, dtype=float) if c == "frame" else np.full(n, math.nan)))
                    for c in cols}
        header.text = _header(spec, {c: float(src.data[c][-1]) for c in cols} if n else None)
    if ring is not None:
        _live(doc, spec, ring, src, header, cols, x_range)
    return doc


def stride_of(spec: PageSpec) -> int:
    """Rows of the ring per point shown (:attr:`PageSpec.points` per window at most)."""
    return max(1, -(-spec.rollover // spec.points))


class Decimator:
    """Every ``stride``-th row (the last of each group of ``stride`` consecutive row
    numbers), with the columns ``peak`` as the largest value of the group (NaN ignored),
    across batches."""

    def __init__(self, stride: int, peak: list[int]):
        self.stride, self.peak = stride, peak
        self.carry = {j: -math.inf for j in peak}

    def __call__(self, first: int, rows: np.ndarray) -> np.ndarray:
        if self.stride == 1:
            return rows
        numbers = first + np.arange(len(rows))
        ends = np.flatnonzero(numbers % self.stride == self.stride - 1)
        out = rows[ends]
        for j in self.peak:
            v = rows[:, j]
            if not len(ends):
                self.carry[j] = float(np.fmax(self.carry[j], np.nanmax(v, initial=-np.inf)))
                continue
            starts = np.concatenate(([0], ends[:-1] + 1))
            m = np.fmax.reduceat(v[:ends[-1] + 1], starts)
            m[0] = np.fmax(m[0], self.carry[j])
            out[:, j] = m
            rest = v[ends[-1] + 1:]
            self.carry[j] = float(np.nanmax(rest, initial=-np.inf)) if len(rest) else -math.inf
        return out


def _live(doc, spec, ring, src, header, cols, x_range):
    """The periodic callback: the rows written since the last one, streamed."""
    pos = [ring.names.index(c) for c in cols]
    conv = [spec.units.get(c, ("", 1.0, 0.0))[1:] for c in cols]
    stride = stride_of(spec)
    keep = -(-spec.rollover // stride)
    dec = Decimator(stride, [i for i, c in enumerate(cols) if c in ("frame.lateness",
                                                                     "frame.busy")])
    state = {"cursor": max(0, ring.written() - spec.rollover), "shown": None, "late": [],
             "t0": None}

    def update():
        first, rows = ring.read(state["cursor"], limit=spec.rollover)
        if not len(rows):
            return
        state["cursor"] = first + len(rows)
        rows = dec(first, rows[:, pos])
        if not len(rows):
            return
        new = {}
        for i, (c, (factor, offset)) in enumerate(zip(cols, conv)):
            v = rows[:, i]
            new[c] = v * factor + offset if (factor != 1.0 or offset != 0.0) else v.copy()
        src.stream(new, rollover=keep)
        last = {c: float(new[c][-1]) for c in cols}
        if "frame.lateness" in new:
            state["late"] = (state["late"] + [float(np.nanmax(new["frame.lateness"],
                                                              initial=0.0))])[-20:]
            last["late_max"] = max(state["late"])
        t_last = last["time"]
        if state["t0"] is None:
            state["t0"] = float(new["time"][0])
        t0 = state["t0"]
        if spec.window is not None:
            x_range.update(start=max(t0, t_last - spec.window),
                           end=max(t_last, t0 + spec.window))
        else:
            x_range.update(start=t0, end=max(t_last, t0 + 1e-9))
        text = _header(spec, last)
        if text != state["shown"]:
            header.text = state["shown"] = text

    update()
    doc.add_periodic_callback(update, max(10, round(spec.period * 1e3)))


def _badge(text, ok):
    bg = "#2ca02c" if ok else "#d62728"
    return (f'<span style="background:{bg};color:white;padding:2px 8px;border-radius:4px;'
            f'font-weight:bold">{html.escape(text)}</span>')


def _header(spec: PageSpec, last: dict | None) -> str:
    parts = [f'<span style="font-size:18px;font-weight:bold">{html.escape(spec.title)}</span>']
    if spec.subtitle:
        parts.append(f'<span style="color:#555">{html.escape(spec.subtitle)}</span>')
    if last:
        parts.append(f"<b>t = {last['time']:.2f} s</b>")
        if math.isfinite(last.get("frame", math.nan)):
            parts.append(f"frame {int(last['frame'])}")
        if "bench.watchdog" in last:
            wd = last["bench.watchdog"]
            parts.append(_badge("WATCHDOG HOLDS THE DRIVES" if wd else "watchdog: commands "
                                "flowing", not wd))
        if "bench.status" in last:
            st = last["bench.status"]
            parts.append(_badge("STOPPED by a refusal" if st else "running", not st))
        if "frame.overruns" in last:
            ov = int(last["frame.overruns"])
            parts.append(_badge(f"overruns {ov}", ov == 0))
        if "late_max" in last:
            parts.append(f"start lateness max (last {20 * spec.period:g} s) "
                         f"{last['late_max']:.0f} us")
        for c, lab in (("crane.payload.swing.y", "swing y"),
                       ("crane.payload.swing.x", "swing x"),
                       ("crane.rope.tension", "hook load")):
            if c in last and c in spec.units:
                parts.append(f"{lab} {last[c]:.2f} {spec.units[c][0]}")
    return ('<div style="font-family:sans-serif;font-size:14px;display:flex;flex-wrap:wrap;'
            'gap:14px;align-items:center;padding:4px 0">' + "".join(
                f"<span>{p}</span>" for p in parts) + "</div>")
