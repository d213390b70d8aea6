"""The calibration spec: free parameters, targets and the runs that produce them (TOML).

::

    name = "site-test"                    # optional (default: the file's stem)
    ssp = "their.ssp"                     # optional (default: the project's SSP)
    step = 0.01                           # s, communication step of every run (default 0.01)
    output_interval = 0.05                # s, recording interval the targets see (default 0.05)

    [parameters."crane.boom.head.stiffness.y"]     # a Real parameter, component.variable
    start = 165451.0
    bounds = [1.0e4, 1.0e8]
    log = true                            # optional: fit log(value) (bounds > 0)

    [parameters."slew.profile.decel_time"]        # a drive-profile parameter (issue 26):
    start = 5.0                           # <drive>.profile[.paper1|.paper2].accel_time or
    bounds = [0.5, 30.0]                  # .decel_time, s: the ramps of every run whose
                                          # drive is that paper signal (no signal: either)

    [targets.swing]                       # a time series: a CSV of measured signals
    scenario = "paper-slew-50t"           # or parameter_set = "..." with drives
    stop = 40.0                           # s, optional (default: the scenario's)
    set = { "crane.payload.mass" = 4.0e4 }        # optional overrides of this run
    drives = { slew = "paper1" }          # optional: slew/luff/hoist = number, paper1/paper2,
                                          # or a CSV profile (relative to the spec)
    csv = "measured.csv"                  # relative to the spec; a `time` column (s)
    time_column = "time"                  # optional
    signals = { "crane.payload.swing.y" = "swing_y" }   # model output -> CSV column
    unit = "deg"                          # unit of the CSV's values (or a table per signal)
    window = [2.0, 40.0]                  # s, optional (default: the whole run)
    weight = 1.0                          # per sample (or a table per signal); ~ 1/sigma

    [targets.peak_x]                      # a scalar feature of a run (value in `unit`)
    scenario = "paper-slew-50t"
    feature = "peak"                      # peak (max |signal| over the window),
                                          # value_at (at `time`), mean (over the window)
    signal = "crane.payload.swing.x"
    value = 2.31                          # the measured or reference value, in `unit`
    unit = "deg"
    window = [0.0, 150.0]                 # optional; value_at takes time = ... instead
    weight = 1.0                          # optional; 0: reported, not fitted
    baseline = "paper-slew-10t"           # optional (features): the value is the feature of
                                          # this run minus the same feature of the same run
                                          # with this scenario instead (wind increments)

    [fit]                                 # optional
    rel_step = 0.01                       # relative finite-difference step
    max_evaluations = 40                  # points the optimiser may evaluate (not counting
                                          # the Jacobians' runs)
    ftol = 1e-4                           # scipy least_squares tolerances
    xtol = 1e-4
    gtol = 1e-8

    [output]                              # optional: complete parameter sets for users
    sets = { "site-fit-40t" = "paper-slew-50t" }   # new set = that set + the fitted values

Units: ``unit`` is any unit of the signal's dimension (``deg``, ``mm``, ``kN``, ``km/h``,
...: :mod:`crane_cosim.engine.units`, by the FMU's unit definitions and pint). Every other
number may be written with a unit, as a string: ``start = "160 kN/m"``, ``bounds = ["10 kN/m",
"100000 kN/m"]``, ``set = { "crane.payload.mass" = "40 t" }``, ``stop = "40 s"``,
``window = ["2 s", "40 s"]``, ``drives = { slew = "1.8 deg/s" }``, ``value = "2.31 deg"``
(then ``unit`` may be left out); a free parameter's start and bounds, a run's overrides and
drives are converted to the parameter's unit by :func:`validate_spec`. A bare number is in
the FMU's unit (``value``: in ``unit``).

Residual of a target: ``weight * (model - measured)`` in the target's unit (for a time
series, at each CSV time inside the window, the model interpolated linearly between its
recorded points). Targets whose runs are identical (scenario, set, drives, stop, step)
share one run per evaluation.

:func:`parse_spec` reads the file and checks its shape; :func:`validate_spec` checks it
against the SSP and reads the CSVs. Every problem is a :class:`SpecError` whose ``str()`` is
one line naming the file and the key.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..app.profiles import is_profile_word
from ..engine.files import SpecError, read_spec_table
from ..engine.units import UnitError, parse, resolve, to_unit
from ..ensemble.spec import DRIVE_KEYS, parameter_type, parameter_types

__all__ = ["Spec", "Parameter", "Target", "RunDef", "SpecError", "parse_spec",
           "validate_spec", "FEATURES", "profile_parameter", "PROFILE_FIELDS"]

FEATURES = ("peak", "value_at", "mean")

_TOP = {"name", "ssp", "step", "output_interval", "parameters", "targets", "fit", "output"}
_PARAM_KEYS = {"start", "bounds", "log"}
_RUN_KEYS = {"scenario", "parameter_set", "stop", "set", "drives"}
_SERIES_KEYS = _RUN_KEYS | {"csv", "time_column", "signals", "unit", "window", "weight"}
_FEATURE_KEYS = _RUN_KEYS | {"feature", "signal", "value", "unit", "window", "time", "weight",
                              "baseline"}
_FIT_KEYS = {"rel_step": 0.01, "max_evaluations": 40, "ftol": 1e-4, "xtol": 1e-4,
             "gtol": 1e-8}


@dataclass
class Parameter:
    key: str                       # component.variable
    start: float                   # in the parameter's unit (a text with a unit until
    low: float                     # validate_spec converts it)
    high: float
    log: bool = False


@dataclass
class RunDef:
    """What one run is: the scenario (or parameter set), its overrides, drives and grid."""
    scenario: str | None
    parameter_set: str | None
    stop: float | None
    step: float
    overrides: dict = field(default_factory=dict)
    drives: dict = field(default_factory=dict)   # "crane.<drive>.rate.cmd" -> profile word

    def key(self) -> str:
        return json.dumps([self.scenario, self.parameter_set, self.stop, self.step,
                           sorted(self.overrides.items()), sorted(self.drives.items())])


@dataclass
class Target:
    name: str
    kind: str                      # "series" or a feature of FEATURES
    run: RunDef
    signals: list[str]             # model outputs (one for a feature)
    unit: dict[str, str]           # signal -> unit of the measured values
    weight: dict[str, float]       # signal -> weight
    window: tuple[float, float] | None = None
    time: float | None = None      # value_at
    value: float | None = None     # a feature's measured value (in its unit)
    csv: Path | None = None
    time_column: str = "time"
    columns: dict[str, str] = field(default_factory=dict)     # signal -> CSV column
    data: dict = field(default_factory=dict)   # after validation: "time" and signal -> array
    factors: dict = field(default_factory=dict)   # after validation: signal -> factor
    baseline: RunDef | None = None  # a feature minus the same feature of this run

    def factor(self, signal: str) -> float:
        """The signal's value (in its FMU's unit) of 1 of the target's unit: by the FMU's
        unit definitions once validated, else the unit's SI factor."""
        if signal in self.factors:
            return self.factors[signal]
        return resolve(self.unit[signal])[1]


@dataclass
class Spec:
    name: str
    path: Path | None = None
    ssp: str | None = None
    step: float = 0.01
    output_interval: float = 0.05
    parameters: list[Parameter] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    fit: dict = field(default_factory=lambda: dict(_FIT_KEYS))
    sets: dict[str, str] = field(default_factory=dict)      # output set -> base set

    def where(self) -> str:
        return str(self.path) if self.path else self.name

    def relative(self, p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() or self.path is None else self.path.parent / q


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v) -> bool:
    return _num(v) and math.isfinite(v)


def _text(v) -> bool:
    """A text with a unit (``"40 t"``)."""
    try:
        return isinstance(v, str) and parse(v).unit is not None
    except UnitError:
        return False


def _value(v) -> bool:
    return _finite(v) or _text(v)


def _seconds(v, err, key, what="a number > 0 (s)"):
    """A number of seconds: a number, or a text with a time unit (``"2 min"``)."""
    if isinstance(v, str):
        try:
            return to_unit(v, "s", key.rpartition(" ")[2])
        except UnitError as e:
            raise err(key, str(e)) from None
    return v


def _check_parameter(err, label, s, b, lg, unit: str = "") -> None:
    u = f" {unit}" if unit and unit != "1" else ""
    if not b[0] < b[1]:
        raise err(f"{label} bounds", f"reversed or empty: low {b[0]!r}{u} must be < high "
                  f"{b[1]!r}{u}")
    if not b[0] <= s <= b[1]:
        raise err(f"{label} start", f"{s!r}{u} is outside the bounds {list(b)}{u}")
    if lg and b[0] <= 0:
        raise err(f"{label} bounds", f"a log-scale parameter needs bounds > 0, got "
                  f"{list(b)}{u}")


def parse_spec(source: str | Path | dict, name: str | None = None) -> Spec:
    """Read a spec (a file, or an already-parsed dict) and check its shape."""
    data, path, err, spec_name = read_spec_table(source, name, _TOP, ("name", "ssp"),
                                                 "calibration")
    spec = Spec(name=spec_name, path=path)
    spec.ssp = data.get("ssp")
    for key in ("step", "output_interval"):
        if key in data:
            v = _seconds(data[key], err, key)
            if not (_finite(v) and v > 0):
                raise err(key, f"must be a number > 0 (s), got {data[key]!r}")
            setattr(spec, key, float(v))

    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        raise err("[parameters]", 'name at least one free parameter: [parameters."component.'
                  'variable"] with start and bounds')
    for key, p in params.items():
        label = f'[parameters."{key}"]'
        if not isinstance(p, dict):
            raise err(label, "must be a table with start and bounds")
        extra = sorted(set(p) - _PARAM_KEYS)
        if extra:
            raise err(f"{label} {extra[0]}", f"unknown key; valid: {sorted(_PARAM_KEYS)}")
        b = p.get("bounds")
        if not (isinstance(b, list) and len(b) == 2 and all(_value(x) for x in b)):
            raise err(f"{label} bounds", f"must be [low, high] (two finite numbers, with or "
                      f"without a unit), got {b!r}")
        s = p.get("start")
        if not _value(s):
            raise err(f"{label} start", f"must be a finite number (with or without a unit), "
                      f"got {s!r}")
        lg = p.get("log", False)
        if not isinstance(lg, bool):
            raise err(f"{label} log", f"must be true or false, got {lg!r}")
        if all(_finite(x) for x in (s, *b)):           # else once converted (validate_spec)
            _check_parameter(err, label, s, b, lg)
        def num(x):
            return float(x) if _finite(x) else x

        spec.parameters.append(Parameter(key, num(s), num(b[0]), num(b[1]), lg))

    targets = data.get("targets")
    if not isinstance(targets, dict) or not targets:
        raise err("[targets]", "name at least one target: [targets.<name>] with a csv or a "
                  "feature")
    for tname, t in targets.items():
        spec.targets.append(_parse_target(spec, tname, t, err))
    fit = data.get("fit", {})
    if not isinstance(fit, dict):
        raise err("[fit]", "must be a table")
    for k, v in fit.items():
        if k not in _FIT_KEYS:
            raise err(f"[fit] {k}", f"unknown key; valid: {sorted(_FIT_KEYS)}")
        if k == "max_evaluations":
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise err(f"[fit] {k}", f"must be an integer >= 1, got {v!r}")
        elif not (_finite(v) and 0 < v < 1):
            raise err(f"[fit] {k}", f"must be a number in (0, 1), got {v!r}")
        spec.fit[k] = v
    out = data.get("output", {})
    if not isinstance(out, dict):
        raise err("[output]", "must be a table")
    extra = sorted(set(out) - {"sets"})
    if extra:
        raise err(f"[output] {extra[0]}", "unknown key; valid: ['sets']")
    sets = out.get("sets", {})
    if not isinstance(sets, dict):
        raise err("[output] sets", "must be a table: new set name = base parameter set")
    for k, v in sets.items():
        if not (isinstance(v, str) and v) or not _set_name(k):
            raise err(f'[output] sets "{k}"', "must map a set name (letters, digits, - _) to "
                      f"a parameter set of the SSP, got {v!r}")
    if not _set_name(spec.name):
        raise err("name", f"{spec.name!r}: the fitted set is named after the spec: use "
                  "letters, digits, - and _")
    spec.sets = dict(sets)
    return spec


def _set_name(s: str) -> bool:
    return bool(s) and all(c.isalnum() or c in "-_" for c in s)


def _parse_target(spec: Spec, tname: str, t, err) -> Target:
    label = f"[targets.{tname}]"
    if not isinstance(t, dict):
        raise err(label, "must be a table")
    series = "csv" in t
    allowed = _SERIES_KEYS if series else _FEATURE_KEYS
    extra = sorted(set(t) - allowed)
    if extra:
        kind = "time series" if series else "feature"
        raise err(f"{label} {extra[0]}", f"unknown key for a {kind} target; valid: "
                  f"{sorted(allowed)}")
    for key in ("scenario", "parameter_set"):
        if key in t and not (isinstance(t[key], str) and t[key].strip()):
            raise err(f"{label} {key}", f"must be a non-empty string, got {t[key]!r}")
    if "scenario" not in t and "parameter_set" not in t:
        raise err(f"{label} scenario", "give the scenario (or parameter_set) that produces it")
    stop = t.get("stop")
    stop = _seconds(stop, err, f"{label} stop") if stop is not None else None
    if stop is not None and not (_finite(stop) and stop > 0):
        raise err(f"{label} stop", f"must be a number > 0 (s), got {t.get('stop')!r}")
    over = t.get("set", {})
    if not isinstance(over, dict):
        raise err(f"{label} set", "must be a table of component.variable = value")
    for k, v in over.items():
        if not (isinstance(v, bool) or _value(v)):
            raise err(f'{label} set "{k}"', f"must be a finite number (with or without a "
                      f"unit) or a boolean, got {v!r}")
        if k in {p.key for p in spec.parameters}:
            raise err(f'{label} set "{k}"', "is a free parameter: fit it or fix it, not both")
    drives = {}
    dr = t.get("drives", {})
    if not isinstance(dr, dict):
        raise err(f"{label} drives", "must be a table: slew/luff/hoist = profile")
    for k, v in dr.items():
        full = DRIVE_KEYS.get(k, k)
        if full not in DRIVE_KEYS.values():
            raise err(f"{label} drives {k}", f"unknown drive; valid: {sorted(DRIVE_KEYS)}")
        if _num(v):
            v = repr(float(v))
        if not isinstance(v, str):
            raise err(f"{label} drives {k}", f"must be a number, paper1/paper2 or a CSV "
                      f"profile, got {v!r}")
        if not is_profile_word(v):
            f = spec.relative(v.rpartition(":")[0] if ":" in v and not spec.relative(v).exists()
                              else v)
            if not f.exists():
                raise err(f"{label} drives {k}", f"{v!r} is neither a number, paper1/paper2 "
                          "nor an existing CSV profile")
            v = str(spec.relative(v))
        drives[full] = v
    run = RunDef(t.get("scenario"), t.get("parameter_set"),
                 float(stop) if stop is not None else None, spec.step, dict(over), drives)
    window = t.get("window")
    if window is not None:
        if isinstance(window, list):
            window = [_seconds(x, err, f"{label} window") for x in window]
        if not (isinstance(window, list) and len(window) == 2 and all(_finite(x) for x in window)
                and window[0] < window[1]):
            raise err(f"{label} window", f"must be [start, end] with start < end (s), got "
                      f"{window!r}")
        window = (float(window[0]), float(window[1]))

    def per_signal(key, value, signals, check, what):
        if isinstance(value, dict):
            for s in value:
                if s not in signals:
                    raise err(f'{label} {key} "{s}"', f"is not one of the target's signals "
                              f"{signals}")
            missing = [s for s in signals if s not in value]
            if missing:
                raise err(f"{label} {key}", f"no {what} for {missing[0]}")
            out = dict(value)
        else:
            out = {s: value for s in signals}
        for v in out.values():
            if not check(v):
                raise err(f"{label} {key}", f"bad {what} {v!r}")
        return out

    def unit_ok(u):
        if not (isinstance(u, str) and u.strip()):
            raise err(f"{label} unit", f"must be a unit (deg, mm, kN, ...), got {u!r}")
        try:
            resolve(u)
        except UnitError as e:
            raise err(f"{label} unit", str(e)) from None
        return True

    def weight_ok(w):
        return _finite(w) and w >= 0

    if series:
        cols = t.get("signals")
        if not (isinstance(cols, dict) and cols and all(isinstance(c, str) and c
                                                         for c in cols.values())):
            raise err(f"{label} signals", 'must map model outputs to CSV columns: '
                      '{ "crane.payload.swing.y" = "swing_y" }')
        signals = list(cols)
        if not (isinstance(t["csv"], str) and t["csv"]):
            raise err(f"{label} csv", f"must be a file name, got {t['csv']!r}")
        tc = t.get("time_column", "time")
        if not (isinstance(tc, str) and tc):
            raise err(f"{label} time_column", f"must be a column name, got {tc!r}")
        if "unit" not in t:
            raise err(f"{label} unit", "give the unit of the CSV's values (e.g. deg, mm, rad)")
        units = per_signal("unit", t["unit"], signals, unit_ok, "unit")
        weights = per_signal("weight", t.get("weight", 1.0), signals, weight_ok, "weight")
        return Target(tname, "series", run, signals, units, {k: float(v) for k, v in
                                                             weights.items()},
                      window=window, csv=spec.relative(t["csv"]), time_column=tc,
                      columns=dict(cols))
    feat = t.get("feature")
    if feat not in FEATURES:
        raise err(f"{label} feature", f"give csv (a time series) or feature = one of "
                  f"{list(FEATURES)}, got {feat!r}")
    sig = t.get("signal")
    if not (isinstance(sig, str) and sig):
        raise err(f"{label} signal", "name the model output (component.variable)")
    val = t.get("value")
    unit = t.get("unit")
    if _text(val):                                 # "2.31 deg": in `unit`, or its own unit
        g = parse(val)
        if unit is None:
            unit = g.unit
        unit_ok(unit)
        try:
            val = to_unit(g, unit, "the value")
        except UnitError as e:
            raise err(f"{label} value", str(e)) from None
    if not _finite(val):
        raise err(f"{label} value", f"must be a finite number (the measured value, with or "
                  f"without a unit), got {val!r}")
    if unit is None:
        raise err(f"{label} unit", "give the unit of the value (e.g. deg, mm, rad)")
    unit_ok(unit)
    w = t.get("weight", 1.0)
    if not weight_ok(w):
        raise err(f"{label} weight", f"must be a number >= 0, got {w!r}")
    tm = t.get("time")
    tm = _seconds(tm, err, f"{label} time") if tm is not None else None
    if feat == "value_at":
        if not (_finite(tm) and tm >= 0):
            raise err(f"{label} time", f"value_at needs time = a number >= 0 (s), got {tm!r}")
        if window is not None:
            raise err(f"{label} window", "value_at takes a time, not a window")
        tm = float(tm)
    elif tm is not None:
        raise err(f"{label} time", f"only value_at takes a time; {feat} takes a window")
    target = Target(tname, feat, run, [sig], {sig: unit}, {sig: float(w)}, window=window,
                    time=tm, value=float(val))
    if "baseline" in t:
        target.baseline = _baseline_run(run, t["baseline"], lambda m: err(f"{label} baseline", m))
    return target


def validate_spec(spec: Spec, system) -> None:
    """Check ``spec`` against a loaded :class:`~crane_cosim.engine.System`: every free parameter
    a Real parameter of a component, every run's scenario or parameter set known and its stop
    a whole number of steps, every signal a variable of its component in a unit compatible
    with the target's, every CSV readable with the named columns and samples in the window;
    fills each time-series target's ``data``."""
    from fmpy import read_model_description

    from ..app.run import check_grid
    from ..app.scenarios import SCENARIOS

    where = spec.where()

    def err(key, msg):
        return SpecError.at(where, key, msg)

    types = parameter_types(system)
    variables = {}
    for name, comp in system.components.items():
        md = read_model_description(str(comp.fmu))
        variables[name] = {v.name: (v.type, getattr(v, "unit", None) or "1", v.causality)
                           for v in md.modelVariables}

    def check_param(label, key):
        return parameter_type(types, key, label, err)

    units = system.units()

    def convert(label, key, value):
        if not isinstance(value, str):
            return value
        try:
            return units.convert(key, value)
        except UnitError as e:
            raise err(label, f"{value!r}: {e}") from None

    _validate_profile_parameters(spec, err)
    for p in spec.parameters:
        if profile_parameter(p.key):
            continue
        label = f'[parameters."{p.key}"]'
        typ = check_param(label, p.key)
        if typ != "Real":
            raise err(label, f"{p.key} is a parameter of type {typ}: only "
                      "Real parameters can be fitted")
        p.start = float(convert(f"{label} start", p.key, p.start))
        p.low, p.high = (float(convert(f"{label} bounds", p.key, b)) for b in (p.low, p.high))
        _check_parameter(err, label, p.start, (p.low, p.high), p.log, units.unit(p.key))
    for base in spec.sets.values():
        if base not in system.parameter_sets:
            raise err("[output] sets", f"the SSP has no parameter set {base!r}; valid: "
                      f"{sorted(system.parameter_sets)}")
    for t in spec.targets:
        label = f"[targets.{t.name}]"
        r = t.run
        if r.scenario is not None and r.scenario not in SCENARIOS:
            raise err(f"{label} scenario", f"unknown scenario {r.scenario!r}; valid: "
                      f"{sorted(SCENARIOS)}")
        pset = r.parameter_set or (SCENARIOS[r.scenario].parameter_set if r.scenario else None)
        if pset not in system.parameter_sets:
            raise err(f"{label} {'parameter_set' if r.parameter_set else 'scenario'}",
                      f"the SSP has no parameter set {pset!r}; valid: "
                      f"{sorted(system.parameter_sets)}")
        if t.baseline is not None:
            b = t.baseline
            if b.scenario not in SCENARIOS:
                raise err(f"{label} baseline", f"unknown scenario {b.scenario!r}; valid: "
                          f"{sorted(SCENARIOS)}")
            if SCENARIOS[b.scenario].parameter_set not in system.parameter_sets:
                raise err(f"{label} baseline", f"the SSP has no parameter set "
                          f"{SCENARIOS[b.scenario].parameter_set!r}")
            if b.stop is None:
                b.stop = SCENARIOS[b.scenario].stop_time
        if r.stop is None:
            r.stop = SCENARIOS[r.scenario].stop_time if r.scenario else (
                system.stop_time - system.start_time if system.stop_time else None)
        if r.stop is None:
            raise err(f"{label} stop", "no stop time: the SSP's default experiment has none")
        try:
            check_grid(r.stop, spec.step, spec.output_interval)
        except ValueError as e:
            raise err(f"{label} stop", str(e)) from None
        for k, v in list(r.overrides.items()):
            typ = check_param(f'{label} set "{k}"', k)
            if typ in ("Real", "Integer"):
                v = r.overrides[k] = convert(f'{label} set "{k}"', k, v)
            if typ == "Real" and _num(v):
                r.overrides[k] = float(v)
            elif typ == "Integer" and isinstance(v, int) and not isinstance(v, bool):
                pass
            elif not (typ == "Boolean" and isinstance(v, bool)):
                raise err(f'{label} set "{k}"', f"{k} is a parameter of type {typ}, got {v!r}")
        for s in t.signals:
            comp, _, var = s.partition(".")
            key = f'{label} signals "{s}"' if t.kind == "series" else f"{label} signal"
            if comp not in variables or var not in variables[comp]:
                raise err(key, f"{s!r} is not a variable of the system's components "
                          f"{sorted(variables)}")
            typ, unit, _ = variables[comp][var]
            if typ != "Real":
                raise err(key, f"{s} is of type {typ}: targets compare Real signals")
            try:
                t.factors[s] = units.convert(s, f"1 {t.unit[s]}", difference=True)
            except UnitError as e:
                raise err(f"{label} unit", f"{t.unit[s]!r} does not measure {s}, whose unit "
                          f"is {unit!r} ({e})") from None
        for k, word in list(r.drives.items()):
            if _text(word) and k in units.variables:   # a constant: in the input's unit
                try:
                    r.drives[k] = repr(float(units.convert(k, word)))
                except UnitError as e:
                    raise err(f"{label} drives", f"{word!r}: {e}") from None
        if t.window is not None and not (0 <= t.window[0] and t.window[1] <= r.stop + 1e-9):
            raise err(f"{label} window", f"{list(t.window)} is not inside the run [0, "
                      f"{r.stop:g}] s")
        if t.time is not None and t.time > r.stop + 1e-9:
            raise err(f"{label} time", f"{t.time:g} s is after the run's stop {r.stop:g} s")
        if t.kind == "series":
            t.data = _read_series(t, r.stop, lambda k, m, lb=label: err(f"{lb} {k}", m))


def _read_series(t: Target, stop: float, err) -> dict:
    import numpy as np

    try:
        with open(t.csv, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise err("csv", f"{t.csv}: cannot read ({e.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise err("csv", f"{t.csv}: not a CSV text file ({type(e).__name__})") from None
    if len(rows) < 2:
        raise err("csv", f"{t.csv}: needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    if t.time_column not in header:
        raise err("time_column", f"no column {t.time_column!r} in {t.csv.name}; columns: "
                  f"{header}")
    for s, c in t.columns.items():
        if c not in header:
            raise err(f'signals "{s}"', f"no column {c!r} in {t.csv.name}; columns: {header}")
    idx = {c: header.index(c) for c in [t.time_column, *t.columns.values()]}
    cols = {c: [] for c in idx}
    for n, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        for c, i in idx.items():
            try:
                v = float(r[i])
            except (ValueError, IndexError):
                raise err("csv", f"{t.csv.name}, line {n}: column {c!r} is not a number") \
                    from None
            if not math.isfinite(v):
                raise err("csv", f"{t.csv.name}, line {n}: column {c!r} is not finite ({v!r})")
            cols[c].append(v)
    time = np.asarray(cols[t.time_column])
    if np.any(np.diff(time) <= 0):
        raise err("csv", f"{t.csv.name}: the {t.time_column!r} column must increase strictly")
    lo, hi = t.window if t.window is not None else (0.0, stop)
    keep = (time >= lo - 1e-9) & (time <= min(hi, stop) + 1e-9)
    if not np.any(keep):
        raise err("window", f"no sample of {t.csv.name} in [{lo:g}, {min(hi, stop):g}] s")
    out = {"time": time[keep]}
    for s, c in t.columns.items():
        out[s] = np.asarray(cols[c])[keep]
    return out


# -- drive-profile parameters (issue 26) ------------------------------------------------------
#: the fields of a paper signal a spec may free: the ramp durations (s), placed against the
#: figure's plateau (:func:`crane_cosim.app.profiles.paper_slew_ramps`)
PROFILE_FIELDS = {"accel_time": "accel", "decel_time": "decel"}


def profile_parameter(key: str):
    """``(drive input, signal or None, field)`` of a drive-profile parameter key
    ``<drive>.profile[.paper1|.paper2].<accel_time|decel_time>``, None for an FMU parameter."""
    parts = key.split(".")
    if len(parts) not in (3, 4) or parts[1] != "profile" or parts[0] not in DRIVE_KEYS:
        return None
    if parts[-1] not in PROFILE_FIELDS:
        return None
    signal = parts[2] if len(parts) == 4 else None
    if signal is not None and signal not in ("paper1", "paper2"):
        return None
    return DRIVE_KEYS[parts[0]], signal, parts[-1]


def _validate_profile_parameters(spec: Spec, err) -> None:
    """A profile parameter's bounds are durations inside (0, 60] s, and some run's drive is
    the paper signal it names (else no target could see it)."""
    from ..app.scenarios import SCENARIOS

    for p in spec.parameters:
        pp = profile_parameter(p.key)
        if pp is None:
            if p.key.split(".")[1:2] == ["profile"]:
                raise err(f'[parameters."{p.key}"]', "a drive-profile parameter is "
                          "<slew|luff|hoist>.profile[.paper1|.paper2].<accel_time|decel_time>")
            continue
        if p.log is False and not (0 < p.low and p.high <= 60):
            raise err(f'[parameters."{p.key}"] bounds', f"a ramp duration needs bounds inside "
                      f"(0, 60] s, got {[p.low, p.high]}")
        if p.log and p.high > 60:
            raise err(f'[parameters."{p.key}"] bounds', "a ramp duration needs bounds inside "
                      f"(0, 60] s, got {[p.low, p.high]}")
        drive, signal, _ = pp
        seen = False
        for t in spec.targets:
            for r in (t.run, t.baseline):
                if r is None:
                    continue
                word = run_drive_word(r, drive, SCENARIOS)
                if word and _paper_signal(word) and (signal is None or
                                                     _paper_signal(word) == signal):
                    seen = True
        if not seen:
            raise err(f'[parameters."{p.key}"]', f"no target's run drives {drive} with "
                      f"{signal or 'a paper signal'}: nothing could see this parameter")


def run_drive_word(run: RunDef, drive: str, scenarios) -> str | None:
    """The profile word that drives ``drive`` in ``run``: its own ``drives``, else the
    scenario's."""
    if drive in run.drives:
        return run.drives[drive]
    if run.scenario and run.scenario in scenarios:
        sc = scenarios[run.scenario]
        for k, v in sc.drives.items():
            if f"{sc.driven}.{k}" == drive:
                return str(v)
    return None


def _paper_signal(word: str) -> str | None:
    head = word.strip().lower().partition(":")[0]
    return head if head in ("paper1", "paper2") else None


def _baseline_run(run: RunDef, value, err) -> RunDef:
    if not (isinstance(value, str) and value.strip()):
        raise err(f"must be a scenario name (the run to subtract), got {value!r}")
    return RunDef(value, None, run.stop, run.step, dict(run.overrides), dict(run.drives))
