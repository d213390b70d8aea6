"""Drive input profiles: what the master feeds the crane's rate commands.

A profile is a callable ``rate(t) -> float``. Three kinds, for slew, luffing and hoisting:

* the paper's slew signals (:func:`paper_slew_signal`): a trapezoidal rate with sinusoidal
  acceleration ramps (exact closed form, :class:`crane_drives.SmoothRate`);
* constants (:func:`constant`);
* piecewise-linear tables read from CSV (:func:`csv_profile`), held before the first and
  after the last row.

:func:`parse_profile` turns a command-line word into one: a number, a number with a unit
(``1.8deg/s``, ``0.2 m/s``: converted to the input's unit, :mod:`crane_cosim.engine.units`),
``paper1``, ``paper2`` or ``file.csv[:column]`` (a header cell may carry its column's unit:
``time [min]``, ``rate [deg/s]``). A bare number is in the input's unit (rad/s for slew and
luff, m/s for the hoist).

The paper's signals (docs/model.md section 13; the figures give the plateaus, the ramp lengths are
our choice, read off the figures' acceleration peaks where they are legible):

=========  ======  ==============================  ==============================
signal     rate    acceleration ramp               deceleration ramp
=========  ======  ==============================  ==============================
1 (50 t)   1.8°/s  9-11 s (2 s, peak 1.8°/s², the  70-75 s (5 s, peak 0.72°/s²)
                   figure's 1.7 at 10 s)
2 (10 t)   3°/s    104-106 s (2 s, peak 3°/s², the 170-175 s (5 s, peak 1.2°/s²)
                   figure's 3.25 at 105 s)
=========  ======  ==============================  ==============================
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Callable

from crane_drives import PiecewiseLinearRate, SmoothRate

from ..engine import units

__all__ = ["RateProfile", "paper_slew_signal", "constant", "csv_profile", "parse_profile",
           "is_profile_word", "is_constant", "PAPER_SIGNALS", "PAPER_PLATEAUS",
           "paper_slew_ramps", "parse_paper_word", "paper_word", "paper_ramp_table"]

RateProfile = Callable[[float], float]

#: signal number -> (rate rad/s, accel start, accel duration, decel start, decel duration)
PAPER_SIGNALS = {
    1: (math.radians(1.8), 9.0, 2.0, 70.0, 5.0),
    2: (math.radians(3.0), 104.0, 2.0, 170.0, 5.0),
}


class _Rate:
    """The rate of a drive profile from :mod:`crane_drives` (which gives q, q', q'')."""

    def __init__(self, profile, label: str):
        self.profile, self.label = profile, label

    def __call__(self, t: float) -> float:
        return self.profile(t)[1]

    def __repr__(self) -> str:
        return self.label


def paper_slew_signal(number: int) -> RateProfile:
    """The paper's slew signal 1 or 2 as a rate profile in rad/s."""
    if number not in PAPER_SIGNALS:
        raise ValueError(f"unknown paper slew signal {number!r}; valid: {sorted(PAPER_SIGNALS)}")
    w, t1, d1, t2, d2 = PAPER_SIGNALS[number]
    return _Rate(SmoothRate(ramps=[(t1, d1, w), (t2, d2, -w)]), f"paper{number}")


def constant(value: float) -> RateProfile:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"a constant profile must be finite, got {value!r}")
    return _Rate(SmoothRate(v0=v), f"{v:g}")


_HEADER_UNIT = re.compile(r"^(.*?)\s*\[([^\[\]]+)\]$")


def _header(cell: str) -> tuple[str, str | None]:
    """``"rate [deg/s]"`` -> ``("rate", "deg/s")``; ``"rate"`` -> ``("rate", None)``."""
    m = _HEADER_UNIT.match(cell.strip())
    return (m.group(1), m.group(2).strip()) if m and m.group(1) else (cell.strip(), None)


def csv_profile(path: str | Path, column: str | None = None,
                convert: Callable[[str], float] | None = None) -> RateProfile:
    """Piecewise-linear profile from a CSV file with a header: a ``time`` column (s) and the
    value column ``column`` (default: the second column). A header cell may name its
    column's unit in brackets, ``time [min]``, ``rate [deg/s]``: the times are converted to
    s, the values by ``convert`` (a text with a unit -> the input's unit, as
    :meth:`crane_cosim.engine.units.Units.convert`); without a unit, the values are in the
    input's unit."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path}: not a CSV text file ({e.__class__.__name__})") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    if len(rows) < 2:
        raise ValueError(f"{path}: needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    names = [_header(h)[0] for h in header]
    if "time" not in names:
        raise ValueError(f"{path}: no 'time' column in header {header}")
    it = names.index("time")
    if column is None:
        others = [i for i in range(len(header)) if i != it]
        if not others:
            raise ValueError(f"{path}: no value column")
        ic = others[0]
    elif column in header:
        ic = header.index(column)
    elif column in names:
        ic = names.index(column)
    else:
        raise ValueError(f"{path}: no column {column!r}; columns: {header}")
    try:
        times = [float(r[it]) for r in rows[1:] if r]
        values = [float(r[ic]) for r in rows[1:] if r]
    except (ValueError, IndexError) as e:
        raise ValueError(f"{path}: not a numeric table ({e})") from None
    bad = [v for v in times + values if not math.isfinite(v)]
    if bad:
        raise ValueError(f"{path}: non-finite value {bad[0]!r} in the table")
    time_unit, value_unit = _header(header[it])[1], _header(header[ic])[1]
    try:
        if time_unit is not None:                       # affine: two points convert all
            t0 = units.to_unit(f"0 {time_unit}", "s", "time")
            t1 = units.to_unit(f"1 {time_unit}", "s", "time") - t0
            times = [t0 + t1 * t for t in times]
        if value_unit is not None:
            if convert is None:
                raise ValueError(f"the column {header[ic]!r} has a unit: give the profile as "
                                 "a drive of a run (the input's unit converts it)")
            v0 = convert(f"0 {value_unit}")
            v1 = convert(f"1 {value_unit}") - v0
            values = [v0 + v1 * v for v in values]
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"{path}: the time column must increase strictly")
    return _Rate(PiecewiseLinearRate(times, values), f"{path.name}:{header[ic]}")


def is_profile_word(text: str) -> bool:
    """Whether ``text`` is a profile word that needs no file: a finite number (with or
    without a unit: ``0.03``, ``1.8deg/s``), ``paper1`` or ``paper2`` (what a spec, checked
    before any run, may name), or a paper signal with its ramps (``paper1:accel=2,decel=10``,
    :func:`parse_paper_word`)."""
    if text.strip().lower() in ("paper1", "paper2") or _paper_word_ok(text):
        return True
    try:
        return math.isfinite(float(text))
    except ValueError:
        return units.has_unit(text)


def _csv_word(t: str) -> tuple[str, str, bool]:
    """``(path, column, whether the file exists)`` of a ``file.csv[:column]`` word."""
    path, _, col = t.rpartition(":") if ":" in t and not Path(t).exists() else (t, "", "")
    return path, col, Path(path).exists()


def is_constant(text: str) -> bool:
    """Whether the profile word ``text`` is a constant (a number, with or without a unit)."""
    t = text.strip()
    if t.lower() in ("paper1", "paper2"):
        return False
    try:
        float(t)
        return True
    except ValueError:
        return units.has_unit(t) and not _csv_word(t)[2]


def parse_profile(text: str, convert: Callable[[str], float] | None = None) -> RateProfile:
    """A profile from a word: ``0.03`` (constant, in the input's unit), ``1.8deg/s`` (a
    constant with a unit: ``convert(text)`` gives it in the input's unit, as
    :meth:`crane_cosim.engine.units.Units.convert` does), ``paper1``/``paper2`` or
    ``file.csv[:column]``."""
    t = text.strip()
    if t.lower() in ("paper1", "paper2"):
        return paper_slew_signal(int(t[-1]))
    if _is_paper_with_ramps(t):
        return paper_slew_ramps(*parse_paper_word(t))
    try:
        value = float(t)
    except ValueError:
        value = None
    if value is not None:
        return constant(value)              # refuses a non-finite value by name
    path, col, exists = _csv_word(t)
    if units.has_unit(t) and not exists:
        if convert is None:
            raise ValueError(f"profile {text!r}: a value with a unit needs the input it "
                             "drives (give it as a drive of a run)")
        return constant(convert(t))
    if not exists:
        raise ValueError(f"profile {text!r} is neither a number (with or without a unit), "
                         "paper1/paper2, nor an existing CSV file")
    return csv_profile(path, col or None, convert)


# -- the paper's signals with chosen ramps (issue 26) ---------------------------------------
#: signal number -> (plateau start, plateau end) in s: where the paper's figures put the flat
#: part of the rate (signal 1: 1.8 deg/s from 10 to 75 s; signal 2: 3 deg/s from 110 to 180 s)
PAPER_PLATEAUS = {1: (10.0, 75.0), 2: (110.0, 180.0)}


def paper_slew_ramps(number: int, accel: float, decel: float) -> RateProfile:
    """The paper's slew signal ``number`` with an acceleration ramp of ``accel`` s and a
    deceleration ramp of ``decel`` s placed against the figure's plateau
    (:data:`PAPER_PLATEAUS`): the acceleration **ends** at the plateau's start, the
    deceleration **starts** at its end, so the flat part is exactly where the figure puts it
    whatever the ramps. Its label is its word, ``paper1:accel=2,decel=10``."""
    if number not in PAPER_SIGNALS:
        raise ValueError(f"unknown paper slew signal {number!r}; valid: {sorted(PAPER_SIGNALS)}")
    for what, d in (("accel", accel), ("decel", decel)):
        if not (isinstance(d, (int, float)) and math.isfinite(d) and 0 < d <= 60):
            raise ValueError(f"paper{number}: {what} ramp must be a duration in (0, 60] s, "
                             f"got {d!r}")
    w = PAPER_SIGNALS[number][0]
    t_on, t_off = PAPER_PLATEAUS[number]
    if t_on - accel < 0:
        raise ValueError(f"paper{number}: accel={accel:g} s would start before t = 0 (the "
                         f"plateau starts at {t_on:g} s)")
    return _Rate(SmoothRate(ramps=[(t_on - accel, float(accel), w), (t_off, float(decel), -w)]),
                 paper_word(number, accel, decel))


def paper_word(number: int, accel: float, decel: float) -> str:
    """The profile word of :func:`paper_slew_ramps` (durations written with ``repr``, so the
    word reproduces the profile bitwise)."""
    return f"paper{number}:accel={float(accel)!r},decel={float(decel)!r}"


def _is_paper_with_ramps(text: str) -> bool:
    head = text.strip().lower().partition(":")[0]
    return head in ("paper1", "paper2") and ":" in text


def parse_paper_word(text: str) -> tuple[int, float, float]:
    """``paper1:accel=2,decel=10`` -> ``(1, 2.0, 10.0)``; a key left out keeps the signal's
    default ramp (:data:`PAPER_SIGNALS`). ``ValueError`` naming the word otherwise."""
    t = text.strip()
    head, _, rest = t.partition(":")
    number = int(head[-1])
    _, _, d1, _, d2 = PAPER_SIGNALS[number]
    vals = {"accel": d1, "decel": d2}
    for item in rest.split(","):
        k, eq, v = item.partition("=")
        k = k.strip().lower()
        if not eq or k not in vals:
            raise ValueError(f"profile {text!r}: expected paper{number}:accel=S,decel=S "
                             f"(ramp durations in s), got {item.strip()!r}")
        try:
            vals[k] = float(v)
        except ValueError:
            raise ValueError(f"profile {text!r}: {k} must be a number (s), got {v.strip()!r}") \
                from None
    for k, v in vals.items():
        if not (math.isfinite(v) and 0 < v <= 60):
            raise ValueError(f"profile {text!r}: {k} must be a duration in (0, 60] s, got {v!r}")
    if PAPER_PLATEAUS[number][0] - vals["accel"] < 0:
        raise ValueError(f"profile {text!r}: accel would start before t = 0")
    return number, vals["accel"], vals["decel"]


def _paper_word_ok(text: str) -> bool:
    if not _is_paper_with_ramps(text):
        return False
    try:
        parse_paper_word(text)
    except ValueError:
        return False
    return True


def paper_ramp_table(number: int, accel: float, decel: float) -> dict:
    """The shape of :func:`paper_slew_ramps`: ramp spans (s) and the acceleration extremes
    (deg/s^2, ``2 dv / T`` of a sinusoidal ramp) with their times, for the report's
    comparison with the figure's description."""
    w = math.degrees(PAPER_SIGNALS[number][0])
    t_on, t_off = PAPER_PLATEAUS[number]
    return {"accel_span": (t_on - accel, t_on), "decel_span": (t_off, t_off + decel),
            "accel_peak": 2 * w / accel, "accel_peak_time": t_on - accel / 2,
            "decel_peak": 2 * w / decel, "decel_peak_time": t_off + decel / 2}


#: the acceleration extremes the paper's figures of the two signals describe (value, time s);
#: the paper gives no unit. Read as deg/s^2 of a sinusoidal ramp (peak 2 dv / T), they would
#: mean an acceleration ramp of ~2 s and a deceleration ramp of ~24 s for both signals, which
#: the figures' plateaus (to 75 s and 180 s) and extreme times (70 s, 170 s) contradict.
PAPER_FIGURE_ACCEL = {1: {"accel": (1.7, 10.0), "decel": (0.15, 70.0)},
                      2: {"accel": (3.25, 105.0), "decel": (0.25, 170.0)}}
