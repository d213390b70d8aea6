"""Values with units: ``75deg``, ``1.8 deg/s``, ``50t``, ``12km/h``, ``0.5 m``, converted to a
variable's unit by the FMU's own unit definitions.

One implementation for every place a value is given (``--set``, the drive profiles, fault
files, sweep and calibration specs). A value is a number or a text ``NUMBER [UNIT]``:

* a **bare number** is in the variable's own unit (``crane.luff.angle.start=1.3`` is 1.3
  rad), as it always was; so is a dimensionless number for an angle (``0.5`` = 0.5 rad);
* a number **with a unit** is converted to the variable's unit. The variable's unit is what
  its FMU's ``<UnitDefinitions>`` say: the ``BaseUnit`` exponents of kg, m, s, A, K, mol, cd
  and rad with its ``factor``/``offset`` (SI value = factor * value + offset), and its
  ``DisplayUnit`` elements (display value = factor * value + offset). A unit the FMU names
  itself (``t``, ``deg``, ``kN.m``, ``m/s2``, ``mm``) is taken from those definitions; any other
  (``km/h``, ``rpm``, ``min``, ``%``, ``kN/m``) is parsed by pint, whose dimensions are checked
  against the FMU's exponents. Modelica's spelling (``kg.m2``, ``m/s2``) is understood too.
* The units' **dimension must match** the variable's, with the angle counted as a dimension
  of its own (pint treats the radian as dimensionless; here the exponent of rad is compared
  too): ``5m`` or ``50%`` for an angle, or ``75deg`` for a dimensionless variable, are refused
  with one line naming both dimensions (:class:`UnitError`, a ``ValueError``).
* ``t`` is the tonne (1000 kg), ``h`` the hour, ``min`` the minute; NaN and infinities are
  refused; so is a comma as a decimal separator (``1,5 m``).

pint is imported only when a value carries a unit: bare numbers cost nothing.

>>> units = Units.of(system)                                         # doctest: +SKIP
>>> units.convert("crane.luff.angle.start", "75deg")                 # doctest: +SKIP
1.3089969389957472
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field

__all__ = ["UnitError", "UnitDefinition", "Given", "Units", "parse", "has_unit", "resolve",
           "unit_definitions", "to_unit", "dimension_name", "BASE"]

#: the SI base units of FMI 2.0's ``BaseUnit``, in its order (rad: the angle)
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_PINT_DIMS = {"[mass]": "kg", "[length]": "m", "[time]": "s", "[current]": "A",
              "[temperature]": "K", "[substance]": "mol", "[luminosity]": "cd"}
_PINT_NAMES = {"kg": "kilogram", "m": "meter", "s": "second", "A": "ampere", "K": "kelvin",
               "mol": "mole", "cd": "candela", "rad": "radian"}


class UnitError(ValueError):
    """A value that cannot be given to a variable: not a number with a unit, an unknown unit,
    a dimension that does not match, not finite (one line)."""

    def __init__(self, message: str, name: str | None = None):
        super().__init__(message)
        self.name = name                     # the variable, where one is concerned


def _exps(**kw) -> tuple:
    return tuple(kw.get(b, 0) for b in BASE)


#: names of the dimensions the FMUs use (and a few more), for messages
_DIMENSIONS = {
    _exps(): "dimensionless", _exps(kg=1): "a mass", _exps(m=1): "a length",
    _exps(s=1): "a time", _exps(rad=1): "an angle", _exps(rad=1, s=-1): "an angular rate",
    _exps(rad=1, s=-2): "an angular acceleration", _exps(m=1, s=-1): "a speed",
    _exps(m=1, s=-2): "an acceleration", _exps(kg=1, m=1, s=-2): "a force",
    _exps(kg=1, m=2, s=-2): "a moment (or an energy)", _exps(kg=1, s=-2): "a stiffness",
    _exps(kg=1, s=-1): "a damping coefficient", _exps(s=-1): "a frequency",
    _exps(kg=1, m=-3): "a density", _exps(m=2): "an area", _exps(m=3): "a volume",
    _exps(kg=1, m=-1, s=-2): "a pressure", _exps(kg=1, m=2, s=-3): "a power",
    _exps(K=1): "a temperature", _exps(A=1): "an electric current",
    _exps(kg=1, m=2): "a moment of inertia", _exps(kg=1, m=-1): "a mass per length",
}


def _si_text(exps: tuple) -> str:
    up = [f"{b}{e if e != 1 else ''}" for b, e in zip(BASE, exps) if e > 0]
    down = [f"{b}{-e if e != -1 else ''}" for b, e in zip(BASE, exps) if e < 0]
    return (".".join(up) or "1") + ("/" + ".".join(down) if down else "")


def dimension_name(exps: tuple) -> str:
    """``"a mass"``, ``"an angle"``, ... for exponents over :data:`BASE` (else the SI
    base units: ``"a quantity in kg.m/s3"``)."""
    return _DIMENSIONS.get(tuple(exps), f"a quantity in {_si_text(exps)}")


@dataclass(frozen=True)
class UnitDefinition:
    """One ``<Unit>`` of a modelDescription: SI value = ``factor`` * value + ``offset``,
    with the dimension ``exponents`` over :data:`BASE`; ``display``: its display units
    ``(name, factor, offset)`` (display value = factor * value + offset)."""
    name: str
    exponents: tuple = _exps()
    factor: float = 1.0
    offset: float = 0.0
    display: tuple = ()


def unit_definitions(model_description) -> dict[str, UnitDefinition]:
    """``{unit name: UnitDefinition}`` of an fmpy ``ModelDescription``."""
    out = {}
    for u in getattr(model_description, "unitDefinitions", None) or ():
        b = u.baseUnit
        exps = tuple(int(getattr(b, k, 0) or 0) for k in BASE) if b is not None else _exps()
        factor = float(getattr(b, "factor", 1.0) or 1.0) if b is not None else 1.0
        offset = float(getattr(b, "offset", 0.0) or 0.0) if b is not None else 0.0
        display = tuple((d.name, float(d.factor if d.factor is not None else 1.0),
                         float(d.offset or 0.0)) for d in u.displayUnits or ())
        out[u.name] = UnitDefinition(u.name, exps, factor, offset, display)
    return out


# -- a value as written ------------------------------------------------------------------------
_NUMBER = re.compile(r"\s*([+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?))"
                     r"\s*(.*?)\s*", re.IGNORECASE)


@dataclass(frozen=True)
class Given:
    """A value as written: its ``text``, the number and the unit (None: a bare number)."""
    text: str
    magnitude: float
    unit: str | None = None

    def __str__(self) -> str:
        return self.text


def parse(value) -> Given:
    """A number or a text ``NUMBER [UNIT]`` (``"75deg"``, ``"0.5 m"``, ``"1.8 deg/s"``) as a
    :class:`Given`; :class:`UnitError` for anything else, and for NaN or infinities. The
    unit itself is checked where it is converted."""
    if isinstance(value, Given):
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise UnitError(f"{value!r} is not a finite number")
        return Given(repr(value), float(value), None)
    if not isinstance(value, str):
        raise UnitError(f"{value!r} is not a number or a number with a unit")
    m = _NUMBER.fullmatch(value)
    if m is None or "," in value:
        raise UnitError(f"{value!r} is not a number or a number with a unit (75deg, "
                        "1.8 deg/s, 50t, 0.5 m)")
    magnitude = float(m.group(1))
    if not math.isfinite(magnitude):
        raise UnitError(f"{value!r} is not finite")
    return Given(value.strip(), magnitude, m.group(2) or None)


def has_unit(value) -> bool:
    """Whether ``value`` is a text that parses as a number with a unit."""
    if not isinstance(value, str):
        return False
    try:
        return parse(value).unit is not None
    except UnitError:
        return False


# -- pint, only when a unit is given -------------------------------------------------------------
_REGISTRY = None


def _registry():
    global _REGISTRY
    if _REGISTRY is None:
        import pint

        _REGISTRY = pint.UnitRegistry()
    return _REGISTRY


def _modelica(text: str) -> str:
    """Modelica's unit spelling as pint's: ``kg.m2`` -> ``kg*m**2``, ``m/s2`` -> ``m/s**2``."""
    t = re.sub(r"(?<=[A-Za-z])\.(?=[A-Za-z])", "*", text)
    return re.sub(r"(?<=[A-Za-z])(-?\d+)", r"**\1", t)


def _pint_unit(text: str):
    """``(exponents, scale, offset)`` of the unit ``text`` as pint reads it (SI value =
    scale * value + offset)."""
    ureg = _registry()
    import pint

    unit = None
    for t in dict.fromkeys((text, _modelica(text))):
        try:
            unit = ureg.parse_units(t)
            break
        except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError,
                ValueError, TypeError, AttributeError, SyntaxError, KeyError):
            continue
    if unit is None:
        raise UnitError(f"unknown unit {text!r}")
    dims = dict(unit.dimensionality)
    if any(d not in _PINT_DIMS for d in dims):
        raise UnitError(f"unit {text!r} has a dimension FMI does not know ({unit.dimensionality})")
    root = dict(ureg.Quantity(1.0, unit).to_root_units().unit_items())
    exps = {_PINT_DIMS[d]: e for d, e in dims.items()}
    exps["rad"] = root.get("radian", 0)
    if any(float(e) != int(e) for e in exps.values()):
        raise UnitError(f"unit {text!r} has a fractional exponent")
    exps = _exps(**{k: int(e) for k, e in exps.items()})
    si = ureg.Unit("*".join(f"{_PINT_NAMES[b]}**{e}" for b, e in zip(BASE, exps) if e) or
                   "dimensionless")
    try:
        zero = ureg.Quantity(0.0, unit).to(si).magnitude
        scale = ureg.Quantity(1.0, unit).to(si).magnitude - zero
    except pint.errors.DimensionalityError:             # pragma: no cover - checked above
        raise UnitError(f"unit {text!r} does not convert to {si}") from None
    return exps, float(scale), float(zero)


def resolve(text: str, definitions: dict | None = None) -> tuple[tuple, float, float]:
    """``(exponents, scale, offset)`` of the unit ``text`` (SI value = scale * value +
    offset): from an FMU's ``definitions`` (a unit or display unit it names), else from
    pint; :class:`UnitError` for a unit neither knows."""
    definitions = definitions or {}
    for d in definitions.values():
        if text == d.name:
            return d.exponents, d.factor, d.offset
    for d in definitions.values():
        for name, f, o in d.display:
            if text == name:                  # value = (display - o) / f
                return d.exponents, d.factor / f, d.offset - d.factor * o / f
    return _pint_unit(text)


def to_unit(value, unit: str, what: str = "value", definitions: dict | None = None) -> float:
    """``value`` (a number: already in ``unit``; or a text with a unit) in the SI unit
    ``unit`` (``"s"``, ``"m/s"``, ``"rad"``, ...), for keys whose unit is fixed (times, a
    gust's speed); ``what`` names the value in the messages."""
    g = parse(value)
    if g.unit is None:
        return g.magnitude
    exps, scale, offset = resolve(unit, definitions or {})
    gexps, gscale, goffset = _given_unit(g, what, definitions or {})
    if gexps != exps:
        raise UnitError(f"{g.unit} is {dimension_name(gexps)}, {what} is "
                        f"{dimension_name(exps)} ({unit})")
    return ((gscale * g.magnitude + goffset) - offset) / scale


def _given_unit(g: Given, what, definitions):
    try:
        return resolve(g.unit, definitions)
    except UnitError as e:
        raise UnitError(f"{e} (for {what})") from None


# -- the units of a system's variables ---------------------------------------------------------
@dataclass
class Units:
    """The units of a system's variables, from its FMUs' model descriptions:
    ``variables`` ``{"component.variable": Variable}`` (as
    :meth:`~crane_cosim.engine.system.System.variables`) and ``definitions``
    ``{component: {unit name: UnitDefinition}}``. Built by :meth:`of`; picklable."""

    variables: dict
    definitions: dict = field(default_factory=dict)

    @classmethod
    def of(cls, system) -> "Units":
        """The units of a loaded :class:`~crane_cosim.engine.system.System`."""
        return cls(system.variables(), system.unit_definitions())

    def unit(self, name: str) -> str:
        """The unit the variable ``name`` declares (``""``: none)."""
        return self.variables[name].unit

    def _variable_unit(self, name: str):
        v = self.variables[name]
        defs = self.definitions.get(v.component, {})
        if not v.unit:
            return None, defs
        if v.unit in defs:
            d = defs[v.unit]
            return (d.exponents, d.factor, d.offset), defs
        return resolve(v.unit, defs), defs

    def convert(self, name: str, value, *, difference: bool = False):
        """``value`` for the variable ``name``, in its unit: a number is returned as it is
        (it is in the variable's unit); a text ``NUMBER UNIT`` is converted (``difference``:
        as a difference of two values, without the units' offsets: a fault's offset or
        noise). An Integer variable gets an int (the value must be whole). ``KeyError`` for
        an unknown variable; :class:`UnitError` for a unit that does not fit."""
        if isinstance(value, bool) or (isinstance(value, numbers.Real)
                                       and not isinstance(value, Given)):
            return value
        g = parse(value)
        var = self.variables[name]
        if g.unit is None:
            return int(g.magnitude) if var.type == "Integer" and g.magnitude.is_integer() \
                else g.magnitude
        target, defs = self._variable_unit(name)
        if var.type not in ("Real", "Integer"):
            raise UnitError(f"{g.unit}: {name} is {var.type}, not a number", name)
        if target is None:
            raise UnitError(f"{name} declares no unit: give a bare number", name)
        exps, scale, offset = target
        gexps, gscale, goffset = _given_unit(g, name, defs)
        if gexps != exps:
            raise UnitError(f"{g.unit} is {dimension_name(gexps)}, {name} is "
                            f"{dimension_name(exps)} ({var.unit})", name)
        if difference:
            goffset = offset = 0.0
        out = ((gscale * g.magnitude + goffset) - offset) / scale
        if var.type == "Integer":
            r = round(out)
            if abs(out - r) > 1e-9 * max(1.0, abs(out)):
                raise UnitError(f"{g.text} is {out:g} {var.unit}: {name} is an Integer", name)
            return int(r)
        return out

    def express(self, name: str, value: float, unit: str) -> float:
        """The value ``value`` of the variable ``name`` (in its unit) in the unit ``unit``
        (for messages: a range shown in the unit the user typed)."""
        target, defs = self._variable_unit(name)
        exps, scale, offset = target
        uexps, uscale, uoffset = resolve(unit, defs)
        if uexps != exps:
            raise UnitError(f"{unit} is {dimension_name(uexps)}, {name} is "
                            f"{dimension_name(exps)}", name)
        return ((scale * value + offset) - uoffset) / uscale
