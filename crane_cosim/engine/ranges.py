"""Declared ranges of an SSP's FMUs, checked before anything is instantiated.

Every bounded parameter and input of an FMU declares ``min``/``max`` in its
modelDescription.xml. :func:`check_ranges` reads them (straight from the FMU zip: no FMU is
loaded) and refuses a parameter set value or an override outside them with one
:class:`RangeError` (a ``ValueError``: the command line's exit 2) naming the variable and its
range, before the run pays for instantiating the FMUs. The FMU would refuse the value too,
at initialisation; an open end of a range (``(0, 2000]``) is declared as its bound, so the
bound itself is left for the FMU to refuse.

An override may be a text with a unit (``"75deg"``, ``"50t"``: :mod:`.units`):
:func:`check_ranges` converts it to the variable's unit by its FMU's unit definitions,
refuses a unit of another dimension (:class:`~.units.UnitError`), shows a value outside the
range in the unit it was typed in as well as in the variable's, and returns the overrides
converted.
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .execution import split_name
from .units import Given, UnitError, parse

__all__ = ["RangeError", "declared_ranges", "check_ranges", "check_value", "convert_overrides"]


class RangeError(ValueError):
    """A value outside the ``min``/``max`` its FMU declares (the message is one line)."""


def declared_ranges(fmu: str | Path) -> dict[str, tuple[float, float, str, str]]:
    """``{variable: (min, max, unit, type)}`` of every variable of ``fmu`` (a ``.fmu`` zip or
    an unpacked folder) that declares ``min`` or ``max`` (a missing end is infinite; type
    ``"Real"`` or ``"Integer"``)."""
    fmu = Path(fmu)
    if fmu.is_dir():
        xml = (fmu / "modelDescription.xml").read_bytes()
    else:
        with zipfile.ZipFile(fmu) as z:
            xml = z.read("modelDescription.xml")
    out = {}
    for sv in ET.fromstring(xml).iter("ScalarVariable"):
        for typed in sv:
            lo, hi = typed.get("min"), typed.get("max")
            if lo is None and hi is None:
                continue
            out[sv.get("name")] = (-math.inf if lo is None else float(lo),
                                   math.inf if hi is None else float(hi),
                                   typed.get("unit") or "", typed.tag)
    return out


def _text(x: float) -> str:
    return f"{x:g}"


def convert_overrides(system, overrides: dict | None) -> tuple[dict, dict]:
    """``(overrides, typed)``: ``overrides`` with every text value of a Real or Integer
    variable (``"75deg"``, ``"50 t"``, ``"0.5"``) converted to the variable's unit
    (:meth:`.units.Units.convert`), and ``{name: Given}`` of those converted. A name the
    system does not have is left as it is (the execution names it); a unit that does not fit
    raises :class:`~.units.UnitError` ``"name=text: why"``."""
    out = dict(overrides or {})
    typed: dict[str, Given] = {}
    units = None
    known = None
    for name, v in out.items():
        if not isinstance(v, (str, Given)):
            continue
        if known is None:
            known = system.variables()
        var = known.get(name)
        if var is None or var.type not in ("Real", "Integer"):
            continue
        units = units or system.units()
        text = v.text if isinstance(v, Given) else v.strip()
        try:
            g = parse(v)
            out[name] = units.convert(name, g)
        except UnitError as e:
            raise UnitError(f"{name}={text}: {e}", name) from None
        typed[name] = g
    return out, typed


def check_ranges(system, parameter_set: str | None = None,
                 overrides: dict | None = None) -> dict:
    """Refuse (:class:`RangeError`) the first value of the parameter set ``parameter_set``
    of ``system`` (a loaded :class:`~.system.System`; None: its default binding) or of
    ``overrides`` (``{"component.variable": value}``; a value may be a text with a unit,
    converted first: :func:`convert_overrides`) that lies outside its FMU's declared range.
    Unknown sets, components and variables are left to the execution, which names them.
    Returns the overrides converted to the variables' units."""
    key = system.default_parameter_set if parameter_set is None else parameter_set
    overrides, typed = convert_overrides(system, overrides)
    values: dict[tuple[str, str], tuple[object, str]] = {}
    for comp, per in system.parameter_sets.get(key, {}).items():
        for var, v in per.items():
            values[(comp, var)] = (v, f" (parameter set {key})")
    names = {}
    for name, v in overrides.items():
        try:
            comp, var = split_name(name)
        except ValueError:
            continue
        values[(comp, var)] = (v, "")
        names[(comp, var)] = name
    ranges: dict[str, dict] = {}
    for (comp, var), (v, origin) in values.items():
        _check(system, comp, var, v, origin, typed.get(names.get((comp, var))), ranges)
    return overrides


def check_value(system, name: str, value, given=None, label: str = "") -> None:
    """Refuse (:class:`RangeError`) ``value`` (in the variable's unit) of the variable
    ``name`` of ``system`` outside its FMU's declared range; ``given``: the value as typed
    (a :class:`~.units.Given`: the message shows its unit too); ``label`` goes before the
    name (``"drive "``). Unknown names are left alone."""
    try:
        comp, var = split_name(name)
    except ValueError:
        return
    _check(system, comp, var, value, "", given, {}, label)


def _check(system, comp, var, v, origin, g, ranges, label="") -> None:
    if comp not in system.components or isinstance(v, bool) \
            or not isinstance(v, numbers.Real):
        return
    if comp not in ranges:
        ranges[comp] = declared_ranges(system.components[comp].fmu)
    if var not in ranges[comp]:
        return
    lo, hi, unit, typ = ranges[comp][var]
    if typ == "Integer" and not (isinstance(v, numbers.Integral) and -2**31 <= v < 2**31):
        return                                          # the setter names the type problem
    if lo <= v <= hi:                                   # NaN is outside
        return
    u = f" {unit}" if unit and unit != "1" else ""
    fmu = system.components[comp].fmu.name
    if g is not None and g.unit is not None and origin == "":
        units = system.units()
        lo_t, hi_t = (units.express(f"{comp}.{var}", b, g.unit) if math.isfinite(b) else b
                      for b in (lo, hi))
        raise RangeError(f"{label}{comp}.{var} = {g.text} ({_text(v)}{u}) is outside its "
                         f"range [{_text(lo_t)}, {_text(hi_t)}] {g.unit} = "
                         f"[{_text(lo)}, {_text(hi)}]{u} ({fmu} min/max)")
    raise RangeError(f"{label}{comp}.{var} = {v!r}{u}{origin} is outside its range "
                     f"[{_text(lo)}, {_text(hi)}]{u} ({fmu} min/max)")
