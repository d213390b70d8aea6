"""The fault schedule: a TOML file of ``[[fault]]`` entries, read and checked.

The format (a product contract, issue 14)::

    [[fault]]
    kind = "gust"        # freeze | offset | noise | delay | drop | gust | drive-stuck | drive-limit
    start = 20.0         # s, simulation time
    end = 40.0           # s
    speed = 8.0          # gust: added mean speed, m/s (at head and payload)
    direction = 0.5236   # gust: rad, toward which it blows, from +x (as wind.mean.direction)
    rise = 2.0           # gust: s, ramp up and down

Keys by kind (besides ``kind``, ``start``, ``end`` and an optional ``name``):

============  ================================================================================
kind          keys
============  ================================================================================
freeze        ``target`` (an output, ``component.variable``)
offset        ``target``, ``value`` (added, in the target's unit)
noise         ``target``, ``sigma`` (standard deviation, target's unit), ``seed`` (integer,
              default 0)
delay         ``target``, ``frames`` (integer >= 1: the value reaches the outside that many
              frames late)
drop          ``target`` = ``"commands"`` | ``"states"``, ``fraction`` (0..1), ``seed``
              (integer, default 0)
gust          ``speed`` (m/s), ``direction`` (rad, toward which, from +x), ``rise`` (s, ramp
              up and down, default 0: a step)
drive-stuck   ``target`` (a drive command, e.g. ``crane.slew.rate.cmd``)
drive-limit   ``target`` (a drive command), ``max`` (>= 0, the rate clamp, command's unit)
============  ================================================================================

Every number may be given with a unit, as a TOML string (:mod:`crane_cosim.engine.units`):
``start = "2 min"``, ``speed = "30 km/h"``, ``direction = "30 deg"``, ``fraction = "20 %"``; a
bare number is in the unit the table names. ``value``, ``sigma`` and ``max`` are in the
target's unit, so a text of theirs (``value = "0.5 deg"``) is kept as written here and
converted by the target's FMU unit definitions when the manipulators are built
(:func:`~crane_cosim.faults.build_manipulators` with the system's units); ``offset`` and
``noise`` convert it as a difference.

A fault is active for ``start <= t < end`` (``end`` may be left out: active to the end of
the run). Its name is ``name`` if given, else ``<kind>-<n>`` with ``n`` its 1-based position
in the file (``gust-1``, ``freeze-2``); names are unique. Anything else (an unknown kind, a
key the kind does not take, a wrong type, ``end <= start``) is refused with a one-line
:class:`FaultError` naming the entry and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..engine.files import SpecError, read_toml
from ..engine.units import UnitError, parse, to_unit

__all__ = ["FaultError", "Fault", "FaultSchedule", "load_schedule", "parse_schedule", "KINDS"]


class FaultError(SpecError):
    """A fault schedule that cannot be used (one line, naming the entry and the key)."""


#: kind -> {key: (required, type)}; "number" is a finite float or int, "int" an integer.
KINDS: dict[str, dict[str, tuple[bool, str]]] = {
    "freeze": {"target": (True, "name")},
    "offset": {"target": (True, "name"), "value": (True, "number")},
    "noise": {"target": (True, "name"), "sigma": (True, "number"), "seed": (False, "int")},
    "delay": {"target": (True, "name"), "frames": (True, "int")},
    "drop": {"target": (True, "drop-target"), "fraction": (True, "number"),
             "seed": (False, "int")},
    "gust": {"speed": (True, "number"), "direction": (True, "number"),
             "rise": (False, "number")},
    "drive-stuck": {"target": (True, "name")},
    "drive-limit": {"target": (True, "name"), "max": (True, "number")},
}
_COMMON = {"kind", "start", "end", "name"}
#: the unit of each number (None: the target's, converted with the system's units)
UNITS = {"start": "s", "end": "s", "rise": "s", "speed": "m/s", "direction": "rad",
         "fraction": "1", "value": None, "sigma": None, "max": None}
_DEFAULTS = {"seed": 0, "rise": 0.0}
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_TARGET = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\.[A-Za-z0-9_.\[\]]+$")


@dataclass(frozen=True)
class Fault:
    """One entry of the schedule."""
    name: str
    kind: str
    start: float
    end: float                                # math.inf: to the end of the run
    params: dict = field(default_factory=dict)   # the kind's keys, defaults filled in
    index: int = 0                            # 1-based position in the file

    @property
    def target(self) -> str | None:
        return self.params.get("target")

    def active(self, t: float) -> bool:
        """Whether the fault acts at time ``t`` (``start <= t < end``, to 1e-9 s)."""
        return self.start - 1e-9 <= t < self.end - 1e-9

    def spec(self) -> dict:
        """The entry as plain data (what a checkpoint compares)."""
        return {"name": self.name, "kind": self.kind, "start": self.start,
                "end": None if math.isinf(self.end) else self.end, **self.params}


@dataclass(frozen=True)
class FaultSchedule:
    faults: tuple[Fault, ...]
    source: str = ""                          # where it was read from, for messages

    def __iter__(self):
        return iter(self.faults)

    def __len__(self):
        return len(self.faults)

    def names(self) -> list[str]:
        return [f.name for f in self.faults]

    def columns(self) -> list[tuple[str, object]]:
        """``[("fault.<name>", flag(t))]``: 1.0 while the fault is active, else 0.0."""
        return [(f"fault.{f.name}", (lambda t, f=f: 1.0 if f.active(t) else 0.0))
                for f in self.faults]

    def spec(self) -> list[dict]:
        return [f.spec() for f in self.faults]


def _where(i: int, kind: str | None = None) -> str:
    return f"fault {i}" + (f" ({kind})" if kind else "")


def _number(v, what: str, unit: str | None = "s"):
    """A number of the schedule: a float in ``unit`` (a text with a unit converted to it);
    for ``unit`` None (the target's unit) a text with a unit stays the text."""
    if isinstance(v, str):
        try:
            g = parse(v)
            if g.unit is None:
                return g.magnitude
            if unit is None:
                return g.text
            return float(to_unit(g, unit, what.rpartition(": ")[2]))
        except UnitError as e:
            raise FaultError(f"{what} {v!r}: {e}") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FaultError(f"{what} must be a number (or a number with a unit), got {v!r}")
    if not math.isfinite(v):
        raise FaultError(f"{what} must be finite, got {v!r}")
    return float(v)


def check_converted(f: Fault) -> None:
    """The checks of a fault's numbers in the target's unit (``sigma``, ``max`` >= 0)
    once they are numbers: at parse time, or after their units were converted."""
    w = _where(f.index, f.kind)
    for key in ("sigma", "max"):
        v = f.params.get(key)
        if isinstance(v, float) and v < 0:
            raise FaultError(f"{w}: {key} {v:g} must be >= 0")


def _check(i: int, entry) -> Fault:
    if not isinstance(entry, dict):
        raise FaultError(f"{_where(i)}: a [[fault]] entry must be a table")
    kind = entry.get("kind")
    if kind is None:
        raise FaultError(f"{_where(i)}: no 'kind'; valid: {', '.join(KINDS)}")
    if kind not in KINDS:
        raise FaultError(f"{_where(i)}: unknown kind {kind!r}; valid: {', '.join(KINDS)}")
    keys = KINDS[kind]
    w = _where(i, kind)
    unknown = [k for k in entry if k not in keys and k not in _COMMON]
    if unknown:
        raise FaultError(f"{w}: unknown key {unknown[0]!r}; {kind} takes "
                         f"{', '.join(['start', 'end', 'name', *keys])}")
    if "start" not in entry:
        raise FaultError(f"{w}: no 'start' (s, simulation time)")
    start = _number(entry["start"], f"{w}: start")
    end = math.inf
    if "end" in entry:
        end = _number(entry["end"], f"{w}: end")
        if not end > start:
            raise FaultError(f"{w}: end {end:g} s must be after start {start:g} s")
    name = entry.get("name", f"{kind}-{i}")
    if not isinstance(name, str) or not _NAME.match(name):
        raise FaultError(f"{w}: name {name!r} must be letters, digits, '_', '-' or '.'")
    params = {}
    for key, (required, typ) in keys.items():
        if key not in entry:
            if required:
                raise FaultError(f"{w}: no {key!r}")
            params[key] = _DEFAULTS[key]
            continue
        v = entry[key]
        what = f"{w}: {key}"
        if typ == "name":
            if not isinstance(v, str) or not _TARGET.match(v):
                raise FaultError(f"{what} {v!r} must be a 'component.variable' name")
        elif typ == "drop-target":
            if v not in ("commands", "states"):
                raise FaultError(f"{what} {v!r} must be \"commands\" or \"states\"")
        elif typ == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                raise FaultError(f"{what} must be an integer, got {v!r}")
        else:
            v = _number(v, what, UNITS[key])
        params[key] = v
    if kind == "delay" and not 1 <= params["frames"] <= 100000:
        raise FaultError(f"{w}: frames {params['frames']} must be 1..100000")
    if kind == "drop" and not 0.0 <= params["fraction"] <= 1.0:
        raise FaultError(f"{w}: fraction {params['fraction']:g} must be in 0..1")
    if kind == "gust":
        if params["rise"] < 0:
            raise FaultError(f"{w}: rise {params['rise']:g} s must be >= 0")
        if math.isfinite(end) and 2 * params["rise"] > end - start + 1e-12:
            raise FaultError(f"{w}: rise {params['rise']:g} s up and down does not fit in "
                             f"{start:g}..{end:g} s")
    if kind == "drive-stuck" or kind == "drive-limit":
        if not params["target"].endswith(".cmd"):
            raise FaultError(f"{w}: target {params['target']!r} must be a drive command "
                             "(a '...rate.cmd' input)")
    for key in ("seed",):
        if key in params and not 0 <= params[key] < 2**63:
            raise FaultError(f"{w}: seed {params[key]} must be in 0..2**63-1")
    fault = Fault(name, kind, start, end, params, i)
    check_converted(fault)
    return fault


def parse_schedule(data: dict, source: str = "") -> FaultSchedule:
    """A schedule from parsed TOML (``{"fault": [ {...}, ... ]}``)."""
    pre = f"{source}: " if source else ""
    try:
        if not isinstance(data, dict):
            raise FaultError("a fault schedule is a TOML document of [[fault]] entries")
        other = [k for k in data if k != "fault"]
        if other:
            raise FaultError(f"unknown key {other[0]!r}; a schedule holds [[fault]] entries "
                             "only")
        entries = data.get("fault", [])
        if not isinstance(entries, list):
            raise FaultError("'fault' must be an array of tables ([[fault]])")
        faults = [_check(i, e) for i, e in enumerate(entries, start=1)]
        seen = {}
        for f in faults:
            if f.name in seen:
                raise FaultError(f"{_where(f.index, f.kind)}: name {f.name!r} is also the name "
                                 f"of fault {seen[f.name]}")
            seen[f.name] = f.index
    except FaultError as e:
        raise FaultError(pre + str(e)) from None
    return FaultSchedule(tuple(faults), source)


def load_schedule(path: str | Path) -> FaultSchedule:
    """Read a TOML fault schedule; :class:`FaultError` (one line) for anything wrong."""
    return parse_schedule(read_toml(path, FaultError), str(path))
