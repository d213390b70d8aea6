"""The coupled system as described by an SSP package (``.ssp`` zip or an unpacked folder).

:func:`load_system` reads ``SystemStructure.ssd`` with fmpy's SSP reader (which validates it
against the SSP 1.0 schemas) and the parameter files ``resources/*.ssv``. What is read:

* components: instance name, FMU file, declared connectors with their kind;
* connections ``(from component, output) -> (to component, input)``;
* parameter sets by name: ``{set: {component: {variable: value}}}``, from the files
  ``resources/<set>.<component>.ssv`` (one per component, bare variable names, as a
  component's ParameterBinding reads them; SSP tools such as libcosim apply the default
  binding as it is); the set the SSD binds by default is
  :attr:`System.default_parameter_set`;
* the default experiment: start and stop time, and the OSP fixed-step base step.

What variables the system has (:meth:`System.variables`, read from the FMUs' model
descriptions, nothing instantiated) and which inputs its connections write
(:meth:`System.connected_inputs`) have one answer here, for every caller (the CLI's
``list variables``, fault targets, the HIL bench's signal lists, the SSP check).
"""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from .hints import suggest
from .ssv import read_parameter_set

__all__ = ["System", "Component", "Connection", "Variable", "load_system",
           "read_parameter_set"]

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}


@dataclass
class Component:
    name: str
    fmu: Path
    connectors: dict[str, str]          # connector name -> "input" | "output" | ...


@dataclass(frozen=True)
class Connection:
    source: str
    output: str
    target: str
    input: str


@dataclass(frozen=True)
class Variable:
    """One variable of a component's FMU, as its model description declares it."""
    component: str
    name: str                       # the FMU's variable name ("payload.swing.y")
    causality: str                  # "input", "output", "parameter", "local", ...
    type: str                       # "Real", "Integer", "Boolean", "String", ...
    variability: str = ""
    unit: str = ""                  # "" when none is declared
    description: str = ""
    start: object = None            # the declared start value (as fmpy reads it) or None
    min: float | None = None        # the declared range, None where open
    max: float | None = None

    @property
    def qualified(self) -> str:
        """``"component.variable"``."""
        return f"{self.component}.{self.name}"


@dataclass
class System:
    name: str
    root: Path                                        # folder with SystemStructure.ssd
    components: dict[str, Component]
    connections: list[Connection]
    parameter_sets: dict[str, dict[str, dict[str, object]]]
    default_parameter_set: str | None
    start_time: float = 0.0
    stop_time: float | None = None
    base_step: float | None = None
    _tmp: str | None = field(default=None, repr=False)
    _vars: dict | None = field(default=None, repr=False)
    _units: dict | None = field(default=None, repr=False)

    def close(self) -> None:
        """Remove the folder a ``.ssp`` zip was unpacked into."""
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def variables(self) -> dict[str, Variable]:
        """``{"component.variable": Variable}`` of every component's FMU, in component and
        model-description order (read once from the model descriptions; nothing is
        instantiated)."""
        if self._vars is None:
            from fmpy import read_model_description

            from .units import unit_definitions

            out, units = {}, {}
            for name, comp in self.components.items():
                md = read_model_description(str(comp.fmu))
                units[name] = unit_definitions(md)
                for v in md.modelVariables:
                    lo, hi = getattr(v, "min", None), getattr(v, "max", None)
                    out[f"{name}.{v.name}"] = Variable(
                        name, v.name, v.causality, v.type, v.variability or "",
                        getattr(v, "unit", None) or "", v.description or "", v.start,
                        None if lo in (None, "") else float(lo),
                        None if hi in (None, "") else float(hi))
            self._vars, self._units = out, units
        return dict(self._vars)

    def unit_definitions(self) -> dict:
        """``{component: {unit name: UnitDefinition}}``: the ``<UnitDefinitions>`` of every
        component's FMU (:mod:`.units`; read with :meth:`variables`)."""
        if self._units is None:
            self.variables()
        return {c: dict(d) for c, d in self._units.items()}

    def units(self):
        """The :class:`~.units.Units` of the system's variables: values with units
        (``"75deg"``) converted to a variable's unit by its FMU's definitions."""
        from .units import Units

        return Units.of(self)

    def resolve_parameters(self, parameter_set: str | None = None,
                           parameters: dict | None = None,
                           overrides: dict | None = None) -> dict[str, dict[str, object]]:
        """``{component: {variable: value}}`` for every component: ``parameters`` if given,
        else the parameter set ``parameter_set`` (None: the SSD's default binding, if any),
        plus ``overrides`` (``{"component.variable": value}``). ``KeyError`` naming the
        valid choices for an unknown set or component, or a name that is not a parameter."""
        if parameters is None:
            parameters = ({c: dict(v) for c, v in self.parameters(parameter_set).items()}
                          if parameter_set is not None or self.default_parameter_set else {})
        params = {c: dict(parameters.get(c, {})) for c in self.components}
        unknown = sorted(set(parameters) - set(self.components))
        if unknown:
            raise KeyError(f"parameters for unknown component(s) {unknown}; valid: "
                           f"{sorted(self.components)}")
        for name, value in (overrides or {}).items():
            comp, _, var = str(name).partition(".")
            if not comp or not var:
                raise ValueError(f"{name!r} must be 'component.variable'")
            if comp not in params:
                raise KeyError(f"{name!r}: unknown component {comp!r}; valid: "
                               f"{sorted(params)}")
            params[comp][var] = value
        known = self.variables()
        for comp, values in params.items():
            for var in values:
                v = known.get(f"{comp}.{var}")
                if v is None or v.causality != "parameter":
                    names = sorted(k.name for k in known.values()
                                   if k.component == comp and k.causality == "parameter")
                    raise KeyError(f"{comp}.{var} is not a parameter of {comp}"
                                   f"{suggest(var, names)} (crane-cosim list variables lists "
                                   "them)")
        return params

    def connected_inputs(self) -> set[str]:
        """``"component.input"`` of every input a connection of the system writes."""
        return {f"{c.target}.{c.input}" for c in self.connections}

    def parameters(self, name: str | None) -> dict[str, dict[str, object]]:
        """The parameter set ``name`` (None: the default one); unknown names raise
        ``KeyError`` listing the valid ones."""
        key = self.default_parameter_set if name is None else name
        if key not in self.parameter_sets:
            raise KeyError(f"unknown parameter set {name!r}"
                           f"{suggest(name, self.parameter_sets)}; valid: "
                           f"{sorted(self.parameter_sets)}")
        return self.parameter_sets[key]


def load_system(path: str | Path) -> System:
    """Read an SSP package (a ``.ssp`` zip or a folder holding ``SystemStructure.ssd``); a
    zip is unpacked into a temporary folder that :meth:`System.close` removes (and that is
    removed at once if the package is refused)."""
    tmp: list[str] = []
    try:
        return _load(Path(path), tmp)
    except BaseException:
        for d in tmp:
            shutil.rmtree(d, ignore_errors=True)
        raise


def _unpacked_ssp(path: Path) -> Path:
    """The folder the SSP zip ``path`` is read from: unpacked once per content into the user
    cache (every member's CRC checked as it is unpacked) and reused, checked against its
    manifest on every use (:mod:`.unpack`)."""
    from .unpack import unpacked_fmu

    try:
        return unpacked_fmu(path)
    except (zipfile.BadZipFile, zlib.error, EOFError) as e:
        raise ValueError(f"{path}: damaged SSP package ({e})") from None


def _load(path: Path, tmp_dirs: list) -> System:
    tmp = None
    if path.is_file():
        if not zipfile.is_zipfile(path):
            raise ValueError(f"{path} is neither an SSP zip nor a folder")
        from fmpy.ssp.ssd import read_ssd

        try:
            read_ssd(str(path))                       # schema validation
        except Exception as e:  # noqa: BLE001 - fmpy raises plain Exceptions for schema errors
            raise ValueError(f"{path}: not a valid SSP 1.0 package "
                             f"({' '.join(str(e).split())[:300]})") from None
        root = _unpacked_ssp(path)
    else:
        root = path
    ssd_file = root / "SystemStructure.ssd"
    if not ssd_file.exists():
        raise FileNotFoundError(f"no SystemStructure.ssd in {path}")
    try:
        ssd = ET.parse(ssd_file).getroot()
    except ET.ParseError as e:
        raise ValueError(f"{ssd_file}: not well-formed XML ({e})") from None
    system_el = ssd.find("ssd:System", _NS)
    components: dict[str, Component] = {}
    default_set = None
    for c in system_el.iterfind("ssd:Elements/ssd:Component", _NS):
        connectors = {k.get("name"): k.get("kind")
                      for k in c.iterfind("ssd:Connectors/ssd:Connector", _NS)}
        for b in c.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", _NS):
            if b.get("prefix"):
                raise ValueError(f"component {c.get('name')}: binding prefixes are not "
                                 "supported (bind a component's own parameter file)")
            if b.get("source"):
                default_set = read_parameter_set(root / b.get("source"))[0]
        components[c.get("name")] = Component(c.get("name"), root / c.get("source"),
                                              connectors)
    connections = [Connection(c.get("startElement"), c.get("startConnector"),
                              c.get("endElement"), c.get("endConnector"))
                   for c in system_el.iterfind("ssd:Connections/ssd:Connection", _NS)]
    targets = [(c.target, c.input) for c in connections]
    for t in {t for t in targets if targets.count(t) > 1}:
        raise ValueError(f"input {t[0]}.{t[1]} is the end of more than one connection")
    for conn in connections:
        for comp, var in ((conn.source, conn.output), (conn.target, conn.input)):
            if comp not in components:
                raise ValueError(f"connection names unknown component {comp!r}")
            if var not in components[comp].connectors:
                raise ValueError(f"connection names undeclared connector {comp}.{var}")
    sets: dict[str, dict[str, dict[str, object]]] = {}
    for f in sorted((root / "resources").glob("*.ssv")):
        stem, _, comp = f.stem.rpartition(".")
        if comp not in components:
            raise ValueError(f"{f.name}: parameter files are named <set>.<component>.ssv with "
                             f"a component of {sorted(components)}")
        name, values = read_parameter_set(f)
        if name != stem:
            raise ValueError(f"{f.name}: its ParameterSet is named {name!r}, not {stem!r}")
        sets.setdefault(name, {c: {} for c in components})[comp] = values
    start = stop = step = None
    de = ssd.find("ssd:DefaultExperiment", _NS)
    if de is not None:
        def number(el, attr):
            raw = el.get(attr)
            if raw is None:
                return None
            try:
                v = float(raw)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise ValueError(f"{ssd_file.name}: {attr}={raw!r} is not a finite number")
            return v

        start = number(de, "startTime")
        stop = number(de, "stopTime")
        fs = de.find(".//osp:FixedStepAlgorithm", _NS)
        step = number(fs, "baseStepSize") if fs is not None else None
        if step is not None and step <= 0:
            raise ValueError(f"{ssd_file.name}: baseStepSize={step!r} must be > 0")
    return System(name=ssd.get("name"), root=root, components=components,
                  connections=connections, parameter_sets=sets,
                  default_parameter_set=default_set, start_time=start or 0.0,
                  stop_time=stop, base_step=step, _tmp=tmp)
