"""Declared ranges of an SSP's FMUs, checked before anything is instantiated.

Every bounded parameter and input of an FMU declares ``min``/``max`` in its
modelDescription.xml. :func:`check_ranges` reads them (straight from the FMU zip: no FMU is
loaded) and refuses a parameter set value or an override outside them with one
:class:`RangeError` (a ``ValueError``: the command line's exit 2) naming the variable and its
range, before the run pays for instantiating the FMUs. The FMU would refuse the value too,
at initialisation; an open end of a range (``(0, 2000]``) is declared as its bound, so the
bound itself is left for the FMU to refuse.
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .execution import split_name

__all__ = ["RangeError", "declared_ranges", "check_ranges"]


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


def check_ranges(system, parameter_set: str | None = None,
                 overrides: dict | None = None) -> None:
    """Refuse (:class:`RangeError`) the first value of the parameter set ``parameter_set``
    of ``system`` (a loaded :class:`~.system.System`; None: its default binding) or of
    ``overrides`` (``{"component.variable": value}``) that lies outside its FMU's declared
    range. Unknown sets, components and variables are left to the execution, which names
    them."""
    key = system.default_parameter_set if parameter_set is None else parameter_set
    values: dict[tuple[str, str], tuple[object, str]] = {}
    for comp, per in system.parameter_sets.get(key, {}).items():
        for var, v in per.items():
            values[(comp, var)] = (v, f" (parameter set {key})")
    for name, v in (overrides or {}).items():
        try:
            comp, var = split_name(name)
        except ValueError:
            continue
        values[(comp, var)] = (v, "")
    ranges: dict[str, dict] = {}
    for (comp, var), (v, origin) in values.items():
        if comp not in system.components or isinstance(v, bool) \
                or not isinstance(v, numbers.Real):
            continue
        if comp not in ranges:
            ranges[comp] = declared_ranges(system.components[comp].fmu)
        if var not in ranges[comp]:
            continue
        lo, hi, unit, typ = ranges[comp][var]
        if typ == "Integer" and not (isinstance(v, numbers.Integral)
                                     and -2**31 <= v < 2**31):
            continue                                    # the setter names the type problem
        if not (lo <= v <= hi):                         # NaN too
            u = f" {unit}" if unit and unit != "1" else ""
            raise RangeError(f"{comp}.{var} = {v!r}{u}{origin} is outside its range "
                             f"[{_text(lo)}, {_text(hi)}]{u} "
                             f"({system.components[comp].fmu.name} min/max)")
