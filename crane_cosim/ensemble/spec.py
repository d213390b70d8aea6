"""The sweep spec: a TOML file naming the base case and its variations.

::

    scenario = "paper-wind-10t"      # or parameter_set = "..." with [drives] as in `run`
    stop = 60.0                      # s, optional (default: the scenario's)
    step = 0.01                      # s, optional communication step
    [grid]                           # cartesian product; keys are component.variable
    "crane.payload.mass" = [10000.0, 30000.0]
    "wind.mean.speed" = [5.0, 12.0]
    [seeds]
    count = 2                        # each sample replicated over wind seeds 1..count
                                     # (or list = [3, 7, 11])
    [lhs]                            # optional, instead of or beside [grid]
    n = 20
    seed = 1
    "wind.mean.direction" = [0.0, 1.5708]   # bounds, in the FMU's unit (rad)
    [set]                            # optional fixed overrides for every sample
    "wind.onset.time" = 0.0
    [drives]                         # optional: slew/luff/hoist (or crane.<x>.rate.cmd)
    slew = "paper1"                  # a number (rad/s) or paper1/paper2

Every number may be written with a unit, as a string (:mod:`crane_cosim.engine.units`):
``"crane.payload.mass" = ["10 t", "30 t"]``, ``"wind.mean.direction" = ["0 deg", "90 deg"]``,
``stop = "1 min"``, ``slew = "1.8 deg/s"``; :func:`validate_spec` converts it to the
parameter's unit by its FMU's unit definitions (so the table and the sample ids hold the
numbers in the FMU's units). A bare number is in the FMU's unit.

:func:`parse_spec` reads the file and checks its shape; :func:`validate_spec` checks it
against the SSP (every key a parameter of a component, values of the parameter's type).
Every problem is a :class:`~crane_cosim.engine.files.SpecError` with one line naming the file
and the key (or, for TOML syntax, the line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..app.profiles import is_profile_word
from ..engine.files import SpecError, check_stem, read_spec_table
from ..engine.units import UnitError, parse, to_unit

__all__ = ["Spec", "SpecError", "parse_spec", "validate_spec", "SEED_KEY", "DRIVE_KEYS",
           "MAX_SAMPLES", "parameter_type"]

#: the most samples one spec may ask for (grid size x lhs n x seeds): a sweep of more is
#: refused before anything is allocated; split it into several specs (their results folders
#: can share a name prefix)
MAX_SAMPLES = 100_000

#: the parameter the [seeds] table varies
SEED_KEY = "wind.seed"
#: short drive names -> the crane's inputs
DRIVE_KEYS = {"slew": "crane.slew.rate.cmd", "luff": "crane.luff.rate.cmd",
              "hoist": "crane.hoist.rate.cmd"}
_TOP = {"scenario", "parameter_set", "stop", "step", "ssp", "grid", "lhs", "seeds", "set",
        "drives", "name"}


@dataclass
class Lhs:
    n: int
    seed: int
    bounds: dict[str, tuple[float, float]]


@dataclass
class Spec:
    """A parsed spec. ``grid``: key -> values; ``lhs``: Latin hypercube or None;
    ``seeds``: wind seeds or None (the parameter set's own seed); ``fixed``: overrides of
    every sample; ``drives``: ``"crane.<drive>.rate.cmd"`` -> profile word."""
    name: str
    path: Path | None = None
    scenario: str | None = None
    parameter_set: str | None = None
    stop: float | None = None
    step: float = 0.01
    ssp: str | None = None
    grid: dict[str, list] = field(default_factory=dict)
    lhs: Lhs | None = None
    seeds: list[int] | None = None
    fixed: dict[str, object] = field(default_factory=dict)
    drives: dict[str, str] = field(default_factory=dict)

    @property
    def varied(self) -> list[str]:
        """The varied keys, in the order of the table's columns (grid, then lhs)."""
        return list(self.grid) + (list(self.lhs.bounds) if self.lhs else [])

    def where(self) -> str:
        return str(self.path) if self.path else self.name


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _text(v) -> bool:
    """Whether ``v`` is a text with a unit (``"50 t"``); a malformed text is not one."""
    try:
        return isinstance(v, str) and parse(v).unit is not None
    except UnitError:
        return False


def _value(v) -> bool:
    """A finite number or a number with a unit (the values of [grid], [lhs], [set])."""
    return (_num(v) and math.isfinite(v)) or _text(v)


def parse_spec(source: str | Path | dict, name: str | None = None) -> Spec:
    """Read a spec file (or an already-parsed dict) and check its shape: known keys, types,
    non-empty lists, ordered bounds. The keys' meaning is checked by :func:`validate_spec`."""
    data, path, err, spec_name = read_spec_table(
        source, name, _TOP, ("scenario", "parameter_set", "ssp", "name"), "sweep")
    spec = Spec(name=spec_name, path=path)
    try:
        check_stem(spec.name, "name")            # results/<name>/: never outside results/
    except ValueError as e:
        raise err("name", str(e).removeprefix("name ")) from None
    spec.scenario = data.get("scenario")
    spec.parameter_set = data.get("parameter_set")
    spec.ssp = data.get("ssp")
    if spec.scenario is None and spec.parameter_set is None:
        raise err("scenario", "give a scenario or a parameter_set")
    for key in ("stop", "step"):
        if key in data:
            v = data[key]
            if isinstance(v, str):
                try:
                    v = to_unit(v, "s", key)
                except UnitError as e:
                    raise err(key, str(e)) from None
            if not (_num(v) and math.isfinite(v) and v > 0):
                raise err(key, f"must be a number > 0 (s), got {v!r}")
            setattr(spec, key, float(v))

    def table(key):
        t = data.get(key)
        if t is not None and not isinstance(t, dict):
            raise err(f"[{key}]", f"must be a table, got {type(t).__name__}")
        return t

    grid = table("grid")
    if grid is not None:
        if not grid:
            raise err("[grid]", "empty: name at least one parameter with a list of values")
        for k, vals in grid.items():
            if not isinstance(vals, list):
                raise err(f'[grid] "{k}"', f"must be a list of values, got {vals!r}")
            if not vals:
                raise err(f'[grid] "{k}"', "empty list: give at least one value")
            for v in vals:
                if not (isinstance(v, (bool, int, float)) or _text(v)):
                    raise err(f'[grid] "{k}"', f"values must be numbers (with or without a "
                              f"unit) or booleans, got {v!r}")
                if _num(v) and not math.isfinite(v):
                    raise err(f'[grid] "{k}"', f"values must be finite, got {v!r}")
            if len(set(map(repr, vals))) != len(vals):
                raise err(f'[grid] "{k}"', f"repeated value in {vals}")
        spec.grid = dict(grid)
        _bounded(err, "[grid]", _count(spec))
    lhs = table("lhs")
    if lhs is not None:
        n, seed = lhs.get("n"), lhs.get("seed", 0)
        if not (_int(n) and n >= 1):
            raise err("[lhs] n", f"must be an integer >= 1, got {n!r}")
        if not (_int(seed) and seed >= 0):
            raise err("[lhs] seed", f"must be an integer >= 0, got {seed!r}")
        bounds = {}
        for k, b in lhs.items():
            if k in ("n", "seed"):
                continue
            if not (isinstance(b, list) and len(b) == 2 and all(_value(x) for x in b)):
                raise err(f'[lhs] "{k}"', f"must be bounds [low, high] (two numbers), got {b!r}")
            if all(_num(x) for x in b):
                _ordered(err, k, b)
            if k in spec.grid:
                raise err(f'[lhs] "{k}"', "also in [grid]: vary a parameter in one table")
            bounds[k] = tuple(float(x) if _num(x) else x for x in b)
        if not bounds:
            raise err("[lhs]", "no parameter bounds: add \"component.variable\" = [low, high]")
        spec.lhs = Lhs(n, seed, bounds)
        _bounded(err, "[lhs] n", _count(spec))
    seeds = table("seeds")
    if seeds is not None:
        extra = sorted(set(seeds) - {"count", "list"})
        if extra:
            raise err(f"[seeds] {extra[0]}", "unknown key; valid: count, list")
        if ("count" in seeds) == ("list" in seeds):
            raise err("[seeds]", "give exactly one of count or list")
        if "count" in seeds:
            c = seeds["count"]
            if not (_int(c) and c >= 1):
                raise err("[seeds] count", f"must be an integer >= 1, got {c!r}")
            _bounded(err, "[seeds] count", _count(spec) * c)
            spec.seeds = list(range(1, c + 1))
        else:
            lst = seeds["list"]
            if not (isinstance(lst, list) and lst and all(_int(s) and s >= 0 for s in lst)):
                raise err("[seeds] list", f"must be a non-empty list of integers >= 0, got "
                          f"{lst!r}")
            if len(set(lst)) != len(lst):
                raise err("[seeds] list", f"repeated seed in {lst}")
            spec.seeds = list(lst)
        if SEED_KEY in spec.varied:
            raise err("[seeds]", f"{SEED_KEY} is also varied in [grid] or [lhs]")
    if grid is None and lhs is None and seeds is None:
        raise err("[grid]", "nothing to vary: give [grid], [lhs] or [seeds]")
    _bounded(err, "[grid]/[lhs]/[seeds]", _count(spec) * max(len(spec.seeds or ()), 1))
    fixed = table("set") or {}
    for k, v in fixed.items():
        if not (isinstance(v, bool) or _value(v)):
            raise err(f'[set] "{k}"', f"must be a finite number (with or without a unit) or "
                      f"a boolean, got {v!r}")
        if k in spec.varied or (k == SEED_KEY and spec.seeds):
            raise err(f'[set] "{k}"', "also varied: fix or vary a parameter, not both")
    spec.fixed = dict(fixed)
    drives = table("drives") or {}
    for k, v in drives.items():
        full = DRIVE_KEYS.get(k, k)
        if full not in DRIVE_KEYS.values():
            raise err(f"[drives] {k}", f"unknown drive; valid: {sorted(DRIVE_KEYS)}")
        if _num(v):
            v = repr(float(v))
        if not isinstance(v, str) or not is_profile_word(v):
            raise err(f"[drives] {k}", f"must be a number (rad/s or m/s, or with a unit: "
                      f"\"1.8 deg/s\") or paper1/paper2, got {v!r}")
        spec.drives[full] = v
    return spec


def _ordered(err, k, b) -> None:
    if not b[0] < b[1]:
        raise err(f'[lhs] "{k}"', f"bounds reversed or empty: low {b[0]!r} must be "
                  f"< high {b[1]!r}")


def validate_spec(spec: Spec, system) -> None:
    """Check ``spec`` against a loaded :class:`~crane_cosim.engine.System` and coerce its values
    to the parameters' types (an integer literal for a Real becomes a float): every key a
    parameter of a component, Real for [lhs], Integer for the seed; the scenario or
    parameter set known; the stop time a whole number of steps."""
    from ..app.names import system_name
    from ..app.run import check_grid
    from ..app.scenarios import SCENARIOS

    where = spec.where()

    def err(key, msg):
        return SpecError.at(where, key, msg)

    if spec.scenario is not None and spec.scenario not in SCENARIOS:
        raise err("scenario", f"unknown scenario {spec.scenario!r}; valid: {sorted(SCENARIOS)}")
    pset = spec.parameter_set or (SCENARIOS[spec.scenario].parameter_set if spec.scenario
                                  else None)
    if pset is not None and pset not in system.parameter_sets:
        raise err("parameter_set" if spec.parameter_set else "scenario",
                  f"the SSP has no parameter set {pset!r}; valid: "
                  f"{sorted(system.parameter_sets)}")
    stop = spec.stop if spec.stop is not None else (
        SCENARIOS[spec.scenario].stop_time if spec.scenario else
        (system.stop_time - system.start_time if system.stop_time else None))
    if stop is None:
        raise err("stop", "no stop time: the SSP's default experiment has none")
    try:
        check_grid(stop, spec.step, spec.step)
    except ValueError as e:
        raise err("stop", str(e)) from None
    spec.stop = stop
    types = parameter_types(system)
    comps = list(system.components)
    units = []

    def coerce(table, key, value):
        label = f'[{table}] "{key}"' if table else key
        # the spec's names in this system (a one-component CraneWindOne.ssp: app/names.py)
        name = system_name(key, comps)
        typ = parameter_type(types, name, label, err)
        if isinstance(value, str) and typ in ("Real", "Integer"):
            units[:] = units or [system.units()]
            try:
                value = units[0].convert(name, value)
            except UnitError as e:
                raise err(label, f"{value!r}: {e}") from None
        if typ == "Real" and _num(value):
            return float(value)
        if typ == "Integer" and _int(value):
            if not -2**31 <= value < 2**31:
                raise err(label, f"{value!r} does not fit an FMI Integer (32 bits)")
            return value
        if typ == "Boolean" and isinstance(value, bool):
            return value
        raise err(label, f"{key} is a parameter of type {typ}, got {value!r} "
                  f"({type(value).__name__})")

    spec.grid = {k: [coerce("grid", k, v) for v in vals] for k, vals in spec.grid.items()}
    for k, vals in spec.grid.items():
        if len(set(map(repr, vals))) != len(vals):
            raise err(f'[grid] "{k}"', f"repeated value in {vals} (in the parameter's unit)")
    if spec.lhs:
        for k, b in list(spec.lhs.bounds.items()):
            coerce("lhs", k, 0.0)
            comp, _, var = system_name(k, comps).partition(".")
            if types[comp][var] != "Real":
                raise err(f'[lhs] "{k}"', "a Latin hypercube varies Real parameters only")
            b = tuple(coerce("lhs", k, x) for x in b)
            _ordered(err, k, b)
            spec.lhs.bounds[k] = b
    spec.fixed = {k: coerce("set", k, v) for k, v in spec.fixed.items()}
    if spec.seeds is not None:
        coerce("seeds", SEED_KEY, spec.seeds[0])
        for s in spec.seeds:
            coerce("seeds", SEED_KEY, s)
    for key, word in list(spec.drives.items()):
        comp, _, var = system_name(key, comps).partition(".")
        if comp not in system.components:
            raise err(f"[drives] {key}", f"the SSP has no component {comp!r}")
        if _text(word):                      # a constant with a unit: in the input's unit
            units[:] = units or [system.units()]
            try:
                spec.drives[key] = repr(float(units[0].convert(system_name(key, comps),
                                                               word)))
            except (UnitError, KeyError) as e:
                raise err(f"[drives] {key}", f"{word!r}: {e}") from None


def parameter_types(system) -> dict[str, dict[str, str]]:
    """``{component: {parameter: type}}`` from the FMUs' model descriptions."""
    from fmpy import read_model_description

    out = {}
    for name, comp in system.components.items():
        md = read_model_description(str(comp.fmu))
        out[name] = {v.name: v.type for v in md.modelVariables if v.causality == "parameter"}
    return out


def _count(spec) -> int:
    """Samples of the grid and the Latin hypercube so far (before seeds)."""
    n = math.prod(len(v) for v in spec.grid.values()) if spec.grid else 1
    return n * (spec.lhs.n if spec.lhs is not None else 1)


def _bounded(err, key, count: int) -> None:
    if count > MAX_SAMPLES:
        raise err(key, f"{count:.3g} samples; at most {MAX_SAMPLES} per spec (split the "
                       "sweep into several specs)")


def parameter_type(types: dict, key: str, label: str, err):
    """The type of parameter ``key`` (``component.variable``) in ``types``
    (:func:`parameter_types`); ``err(label, msg)`` for an unknown component or parameter,
    naming the nearest parameters."""
    import difflib

    comp, _, var = key.partition(".")
    if comp not in types or not var:
        raise err(label, f"unknown parameter: no component {comp!r}; components: "
                  f"{sorted(types)}")
    if var not in types[comp]:
        close = difflib.get_close_matches(var, types[comp], n=3)
        hint = f"; did you mean {', '.join(f'{comp}.{c}' for c in close)}?" if close \
            else f"; {comp}'s parameters: {sorted(types[comp])}"
        raise err(label, f"unknown parameter {key!r}{hint}")
    return types[comp][var]
