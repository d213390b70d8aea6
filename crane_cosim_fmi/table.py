"""Variable tables and units of the project's FMUs (plain data, no FMI import)."""

from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["Var", "UNITS", "parameter", "parameter_vars", "input_", "output",
           "markdown_table", "DESCRIPTION_MAX", "bounded_inputs"]

#: longest ``description`` of a variable in modelDescription.xml (the provenance of a
#: parameter is in its :class:`~crane_cosim_fmi.component.ParameterInfo` and docs/model.md)
DESCRIPTION_MAX = 120


class Var(NamedTuple):
    """One FMU variable. The value reference is the row's index in its table."""

    name: str           # structured name, e.g. "boom.head.stiffness.z"
    type: str           # "Real", "Integer" or "Boolean"
    causality: str      # "parameter", "input" or "output"
    variability: str    # "fixed", "tunable", "continuous" or "discrete"
    start: Any          # start value (None for calculated outputs)
    unit: str | None    # SI unit symbol of a Real (a key of UNITS)
    display: str | None # display unit for humans ("deg", "t", "kN") or None
    description: str    # one line, at most DESCRIPTION_MAX characters (provenance: the docs)
    min: float | None = None      # declared range (FMI ``min``/``max``), None: unbounded
    max: float | None = None
    nominal: float | None = None  # FMI ``nominal`` of a Real whose scale is far from 1

    @property
    def initial(self) -> str | None:
        """FMI 2.0 ``initial``: parameters exact, inputs none, outputs calculated."""
        return {"parameter": "exact", "output": "calculated"}.get(self.causality)


def _nominal(type, start):
    """A ``nominal`` where it helps a solver's scaling: Reals of magnitude >= 100."""
    if type == "Real" and isinstance(start, (int, float)) and abs(start) >= 100.0:
        return abs(float(start))
    return None


def parameter(name, start, unit, description, type="Real", display=None, variability="fixed",
              min=None, max=None):
    if type != "Real":
        unit = display = None
    return Var(name, type, "parameter", variability, start, unit, display, description,
               min, max, _nominal(type, start))


def parameter_vars(infos) -> list[Var]:
    """The parameter rows of an FMU from its component's
    :class:`~crane_cosim_fmi.component.ParameterInfo` table: the one-line description, and
    the valid range as ``min``/``max`` (an open end is declared as its bound; the component
    refuses the bound itself). The provenance stays in the table and the docs."""
    return [parameter(i.fmu_name, i.default, i.unit, i.description,
                      type="Integer" if i.integer else "Real",
                      display=None if i.display in (None, i.unit) else i.display,
                      min=i.low, max=i.high)
            for i in infos]


def input_(name, start, unit, description, type="Real", display=None, min=None, max=None):
    """An input; ``min``/``max``: its declared range, the FMU refuses a step from a value
    outside it (:func:`bounded_inputs`)."""
    return Var(name, type, "input", "continuous" if type == "Real" else "discrete", start,
               unit, display, description, min, max)


def bounded_inputs(table) -> tuple[tuple[int, float, float, str], ...]:
    """``(value reference, min, max, message)`` of every input of ``table`` with a declared
    range; the message is the refusal's text after the value."""
    out = []
    for i, v in enumerate(table):
        if v.causality == "input" and (v.min is not None or v.max is not None):
            lo = -float("inf") if v.min is None else float(v.min)
            hi = float("inf") if v.max is None else float(v.max)
            unit = f" {v.unit}" if v.unit and v.unit != "1" else ""
            out.append((i, lo, hi, f"{unit} is outside its declared range [{lo:g}, {hi:g}]"
                                   f"{unit}"))
    return tuple(out)


def output(name, unit, description, type="Real", display=None):
    return Var(name, type, "output", "continuous" if type == "Real" else "discrete", None,
               unit if type == "Real" else None, display, description)


_DEG = 57.29577951308232
#: unit -> (SI base-unit exponents, [(display unit, factor, offset)]); display = factor * value
UNITS: dict[str, tuple[dict[str, int], list[tuple[str, float, float]]]] = {
    "1": ({}, []),
    "m": ({"m": 1}, [("mm", 1000.0, 0.0)]),
    "m2": ({"m": 2}, []),
    "s": ({"s": 1}, []),
    "1/s": ({"s": -1}, []),
    "kg": ({"kg": 1}, [("t", 0.001, 0.0)]),
    "rad": ({"rad": 1}, [("deg", _DEG, 0.0)]),
    "rad/s": ({"rad": 1, "s": -1}, [("deg/s", _DEG, 0.0)]),
    "m/s": ({"m": 1, "s": -1}, []),
    "m/s2": ({"m": 1, "s": -2}, []),
    "N": ({"kg": 1, "m": 1, "s": -2}, [("kN", 0.001, 0.0)]),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, [("kN.m", 0.001, 0.0)]),
    "N/m": ({"kg": 1, "s": -2}, []),
    "kg/m3": ({"kg": 1, "m": -3}, []),
}


def markdown_table(table) -> str:
    """The table as Markdown (the README's variable tables are this, checked by a test)."""
    rows = ["| name | causality | type | unit | start | description |",
            "| --- | --- | --- | --- | --- | --- |"]
    for v in table:
        start = "" if v.start is None else (f"{v.start:.6g}" if isinstance(v.start, float)
                                            else str(v.start))
        desc = v.description.split(" [")[0]
        rows.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit or ''} | {start} | "
                    f"{desc} |")
    return "\n".join(rows)

