"""Values with units (crane_cosim/engine/units.py) wherever a value is given: --set, the drive
profiles, fault files, sweep specs, calibration specs. Conversions against hand-computed
values for every unit family the FMUs use, refusals by name, and the command line's refusals
before any FMU is instantiated (a fresh cache: the SSP is unpacked, no FMU is). Nothing here
runs the model longer than two steps."""

from __future__ import annotations

import math
import os
import subprocess

import pytest

from crane_cosim.engine.system import Variable, load_system
from crane_cosim.engine.units import (
    BASE,
    UnitDefinition,
    UnitError,
    Units,
    dimension_name,
    parse,
    to_unit,
)

from fmu_host import EXE

DEG = math.pi / 180


@pytest.fixture(scope="module")
def system(fmus):
    s = load_system(fmus["SSP"])
    yield s
    s.close()


@pytest.fixture(scope="module")
def units(system):
    return system.units()


#: (variable, value as typed, the value in the variable's unit, computed by hand)
CONVERSIONS = [
    # angle (rad; the FMU's display unit deg, pint's turn)
    ("crane.luff.angle.start", "75deg", 75 * math.pi / 180),
    ("crane.luff.angle.start", "75 deg", 75 * math.pi / 180),
    ("crane.luff.angle.start", "0.2 turn", 0.2 * 2 * math.pi),
    ("crane.luff.angle.start", "1.2 rad", 1.2),
    ("crane.luff.angle.start", "0.5", 0.5),                 # a bare number: rad
    ("wind.mean.direction", "-30deg", -math.pi / 6),
    # angular rate (rad/s)
    ("crane.slew.rate.cmd", "1.8deg/s", 1.8 * math.pi / 180),
    ("crane.slew.rate.cmd", "0.3 rpm", 0.3 * 2 * math.pi / 60),
    ("crane.luff.rate.cmd", "6 deg/min", 0.1 * math.pi / 180),
    # mass (kg; t is the tonne)
    ("crane.payload.mass", "50t", 50_000.0),
    ("crane.payload.mass", "50 t", 50_000.0),
    ("crane.payload.mass", "2500 g", 2.5),
    ("crane.payload.mass", "10000 lb", 10000 * 0.45359237),
    # length (m; the FMU's display unit mm)
    ("crane.rope.length.start", "0.5 m", 0.5),
    ("crane.rope.length.start", "500 mm", 0.5),
    ("crane.rope.length.start", "0.06km", 60.0),
    ("crane.rope.length.start", "100 ft", 30.48),
    # speed (m/s)
    ("wind.mean.speed", "12km/h", 12 / 3.6),
    ("wind.mean.speed", "10 knot", 10 * 1852 / 3600),
    ("crane.hoist.rate.cmd", "12 m/min", 0.2),
    # time (s)
    ("wind.onset.time", "2 min", 120.0),
    ("wind.onset.time", "1.5 h", 5400.0),
    ("wind.turbulence.grid_step", "250 ms", 0.25),
    # force (N, an output; the FMU's display unit kN), moment (N.m, display kN.m)
    ("crane.rope.tension", "10 kN", 10_000.0),
    ("crane.rope.tension", "2 kgf", 2 * 9.80665),
    ("crane.slew.torque", "5 kN.m", 5000.0),
    # stiffness (N/m), acceleration (m/s2: Modelica's spelling), density, area, frequency
    ("crane.boom.head.stiffness.y", "165 kN/m", 165_000.0),
    ("crane.gravity", "9.81 m/s2", 9.81),
    ("crane.gravity", "1000 cm/s**2", 10.0),
    ("crane.air.density", "1.2 g/l", 1.2),
    ("crane.boom.drag.area", "20000 cm**2", 2.0),
    ("crane.payload.air_damping", "6 1/min", 0.1),
    # dimensionless (1)
    ("crane.payload.swing.damping_ratio", "1.5 %", 0.015),
    ("crane.payload.swing.damping_ratio", "0.02", 0.02),
]


@pytest.mark.parametrize("name, text, want", CONVERSIONS,
                         ids=[f"{n}={t}" for n, t, _ in CONVERSIONS])
def test_conversions_by_unit_family_against_hand_computed_values(units, name, text, want):
    got = units.convert(name, text)
    assert got == pytest.approx(want, rel=1e-12, abs=0), (name, text, got)


def test_a_bare_number_keeps_its_meaning_and_integers_stay_integers(units):
    assert units.convert("crane.payload.mass", 50000.0) == 50000.0      # as it is
    assert units.convert("crane.payload.mass", "50000") == 50000.0
    assert units.convert("wind.seed", "7") == 7 and isinstance(units.convert("wind.seed", "7"),
                                                                 int)
    assert units.convert("crane.rope.falls", 4) == 4


def test_the_fmus_unit_definitions_are_the_source_of_truth():
    """A display unit pint does not know, a unit whose BaseUnit has a factor and an offset:
    the conversion follows the modelDescription (what FMI 2.0 defines: SI = factor * value +
    offset; display = factor * value + offset)."""
    kg = (1,) + (0,) * (len(BASE) - 1)
    m = (0, 1) + (0,) * (len(BASE) - 2)
    k = tuple(1 if b == "K" else 0 for b in BASE)
    variables = {"c.mass": Variable("c", "mass", "parameter", "Real", unit="kg"),
                 "c.x": Variable("c", "x", "parameter", "Real", unit="km"),
                 "c.temp": Variable("c", "temp", "parameter", "Real", unit="K")}
    defs = {"c": {"kg": UnitDefinition("kg", kg, display=(("crate", 0.01, 0.0),)),
                  "km": UnitDefinition("km", m, factor=1000.0),
                  "K": UnitDefinition("K", k, display=(("degC", 1.0, -273.15),))}}
    u = Units(variables, defs)
    assert u.convert("c.mass", "3 crate") == pytest.approx(300.0)      # 1 crate = 100 kg
    assert u.convert("c.x", "500 m") == pytest.approx(0.5)             # the unit is km
    assert u.convert("c.x", "2") == 2.0                                # bare: km
    assert u.convert("c.temp", "20 degC") == pytest.approx(293.15)
    assert u.convert("c.temp", "20 degC", difference=True) == pytest.approx(20.0)
    assert u.express("c.x", 0.5, "m") == pytest.approx(500.0)
    with pytest.raises(UnitError, match="unknown unit 'crate'"):       # not pint's
        Units(variables, {}).convert("c.mass", "3 crate")


REFUSED = [
    ("crane.luff.angle.start", "75kg", "kg is a mass, crane.luff.angle.start is an angle (rad)"),
    ("crane.luff.angle.start", "5m", "m is a length, crane.luff.angle.start is an angle (rad)"),
    ("crane.luff.angle.start", "50 %", "% is dimensionless, crane.luff.angle.start is an angle"),
    ("crane.payload.swing.damping_ratio", "5deg",
     "deg is an angle, crane.payload.swing.damping_ratio is dimensionless (1)"),
    ("crane.slew.rate.cmd", "2 Hz", "Hz is a frequency, crane.slew.rate.cmd is an angular rate"),
    ("wind.onset.time", "5 t", "t is a mass, wind.onset.time is a time (s)"),
    ("crane.rope.tension", "3 kg", "kg is a mass, crane.rope.tension is a force (N)"),
    ("crane.payload.mass", "nan t", "'nan t' is not finite"),
    ("crane.payload.mass", "inf", "'inf' is not finite"),
    ("crane.payload.mass", "1,5 t", "is not a number or a number with a unit"),
    ("crane.payload.mass", "5 tonnez", "unknown unit 'tonnez'"),
    ("wind.seed", "3 m", "wind.seed declares no unit"),
]


@pytest.mark.parametrize("name, text, words", REFUSED, ids=[f"{n}={t}" for n, t, _ in REFUSED])
def test_a_unit_that_does_not_fit_is_refused_by_name(units, name, text, words):
    with pytest.raises(UnitError) as e:
        units.convert(name, text)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_parse_and_fixed_units():
    assert parse("75deg").magnitude == 75.0 and parse("75deg").unit == "deg"
    assert parse(" 0.5  m ").unit == "m" and parse("1e3").unit is None
    assert to_unit("2 min", "s") == 120.0 and to_unit(3.0, "s") == 3.0
    assert to_unit("36 km/h", "m/s") == pytest.approx(10.0)
    assert to_unit("20 %", "1") == pytest.approx(0.2)
    assert dimension_name((1, 1, -2, 0, 0, 0, 0, 0)) == "a force"
    with pytest.raises(UnitError, match="m is a length, start is a time"):
        to_unit("1 m", "s", "start")


# -- the command line ------------------------------------------------------------------------
def cli(*args, env=None):
    r = subprocess.run(EXE + [str(a) for a in args], capture_output=True, text=True,
                       timeout=300, env=env)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture(scope="module")
def hollow_ssp(fmus, tmp_path_factory):
    """The session's SSP as a folder whose FMUs hold their modelDescription.xml only: what
    the master reads before it instantiates anything is all there; an FMU instantiated
    would have no binary."""
    import io
    import zipfile

    out = tmp_path_factory.mktemp("hollow") / "ssp"
    with zipfile.ZipFile(fmus["SSP"]) as z:
        for n in z.namelist():
            (out / n).parent.mkdir(parents=True, exist_ok=True)
            if n.endswith(".fmu"):
                md = zipfile.ZipFile(io.BytesIO(z.read(n))).read("modelDescription.xml")
                with zipfile.ZipFile(out / n, "w") as f:
                    f.writestr("modelDescription.xml", md)
            else:
                (out / n).write_bytes(z.read(n))
    return out


def test_the_command_line_refuses_a_wrong_dimension_or_range_before_any_fmu_is_instantiated(
        hollow_ssp, tmp_path):
    """Each refusal: exit 2, its one line, no results folder, and nothing unpacked into a
    fresh cache (an FMU is unpacked there to be instantiated, and these have no binary);
    then a value that fits: the run goes on to instantiate, and fails there, so the
    observation can fail."""
    cache = tmp_path / "cache"
    env = {**os.environ, "CRANE_COSIM_CACHE": str(cache)}
    out = tmp_path / "out"
    common = ["--ssp", hollow_ssp, "--out", out, "--no-plots", "--no-progress"]
    cases = [
        (["--set", "crane.luff.angle.start=75kg"],
         "crane-cosim: --set crane.luff.angle.start=75kg: kg is a mass, "
         "crane.luff.angle.start is an angle (rad)"),
        (["--set", "crane.luff.angle.start=95deg"],
         "crane-cosim: crane.luff.angle.start = 95deg (1.65806 rad) is outside its range "
         "[0, 90] deg = [0, 1.5708] rad (Crane.fmu min/max)"),
        (["--set", "crane.payload.mass=20000 t"],
         "crane-cosim: crane.payload.mass = 20000 t (2e+07 kg) is outside its range "
         "[0.001, 10000] t = [1, 1e+07] kg (Crane.fmu min/max)"),
        (["--slew", "75kg"],
         "crane-cosim: --slew 75kg: kg is a mass, crane.slew.rate.cmd is an angular rate "
         "(rad/s)"),
        (["--slew", "200deg/s"],
         "crane-cosim: drive crane.slew.rate.cmd = 200deg/s (3.49066 rad/s) is outside its "
         "range [-171.887, 171.887] deg/s = [-3, 3] rad/s (Crane.fmu min/max)"),
    ]
    for args, first in cases:
        rc, _, err = cli("run", *common, *args, env=env)
        assert rc == 2, (args, err)
        assert err.splitlines()[0] == first, (args, err)
        assert len(err.strip().splitlines()) == 1, (args, err)
        assert not out.exists() and not cache.exists(), args
    # the control: values that fit pass the checks, and the FMUs are unpacked to start
    rc, _, err = cli("run", *common, "--set", "crane.luff.angle.start=75deg", "--slew",
                     "1.8 deg/s", env=env)
    assert rc != 0 and "shared library" in err, err
    assert [p for p in (cache / "unpacked").iterdir() if p.is_dir()], err


def test_values_with_units_reach_the_fmus(fmus, tmp_path):
    """Through the command line on the real SSP: the CSV holds the converted values."""
    out = tmp_path / "out"
    rc, _, err = cli("run", "--ssp", fmus["SSP"], "--out", out, "--no-plots", "--no-progress",
                     "--stop", "0.02", "--output-interval", "0.01",
                     "--set", "crane.luff.angle.start=75deg", "--set", "crane.payload.mass=40t",
                     "--slew", "1.8 deg/s", "--record", "crane.slew.rate.cmd,crane.luff.angle")
    assert rc == 0, err
    rows = (out / "paper-slew-50t.csv").read_text().splitlines()
    assert rows[0] == "time,crane.slew.rate.cmd,crane.luff.angle" and len(rows) == 4
    for row in rows[1:]:
        _, rate, angle = map(float, row.split(","))
        assert rate == pytest.approx(1.8 * DEG, rel=1e-15)
        assert angle == pytest.approx(75 * DEG, rel=1e-9)       # luffing does not move


def test_overrides_with_units_in_the_plan(fmus):
    from crane_cosim.app.wiring import RunSpec, plan_run

    plan = plan_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0, overrides={
        "crane.payload.mass": "40 t", "crane.luff.angle.start": "75deg",
        "wind.mean.speed": "12km/h", "crane.rope.length.start": 55.0}))
    try:
        crane, wind = plan.parameters["crane"], plan.parameters["wind"]
        assert crane["payload.mass"] == 40000.0 and crane["rope.length.start"] == 55.0
        assert crane["luff.angle.start"] == pytest.approx(75 * DEG, rel=1e-15)
        assert wind["mean.speed"] == pytest.approx(12 / 3.6, rel=1e-15)
    finally:
        plan.close()


def test_list_shows_the_parameter_sets_values_with_their_units(fmus):
    rc, out, err = cli("list", "parameter-sets", "--ssp", fmus["SSP"])
    assert rc == 0, err
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("paper-slew-50t"))
    assert "crane.payload.mass=50000 kg" in line and "wind.mean.speed=0 m/s" in line
    assert "wind.seed=1," in line                                      # no unit declared


# -- the files: a profile, a fault schedule, a sweep spec, a calibration spec -----------------
def test_a_drive_profile_with_a_unit(fmus):
    from crane_cosim.app.profiles import is_profile_word, parse_profile
    from crane_cosim.app.wiring import RunSpec, plan_run

    assert is_profile_word("1.8deg/s") and is_profile_word("0.2 m/s")
    assert not is_profile_word("fast") and not is_profile_word("nan deg/s")
    plan = plan_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0,
                            drives={"slew.rate.cmd": "1.8 deg/s", "hoist.rate.cmd": "12 m/min",
                                    "luff.rate.cmd": "0.01"}))
    try:
        p = plan.profiles
        assert p[("crane", "slew.rate.cmd")](5.0) == pytest.approx(1.8 * DEG, rel=1e-15)
        assert p[("crane", "hoist.rate.cmd")](5.0) == pytest.approx(0.2, rel=1e-15)
        assert p[("crane", "luff.rate.cmd")](5.0) == 0.01                 # bare: rad/s
    finally:
        plan.close()
    with pytest.raises(ValueError, match="needs the input"):
        parse_profile("1.8 deg/s")                         # no input, no unit to convert to


def test_a_csv_profile_with_units_in_its_header(fmus, tmp_path):
    from crane_cosim.app.wiring import RunSpec, plan_run

    (tmp_path / "p.csv").write_text("time [min],rate [deg/s],hoist\n0,0,0.1\n1,6,0.3\n")
    plan = plan_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0,
                            drives={"slew.rate.cmd": f"{tmp_path / 'p.csv'}:rate",
                                    "hoist.rate.cmd": f"{tmp_path / 'p.csv'}:hoist"}))
    try:
        slew, hoist = plan.profiles[("crane", "slew.rate.cmd")], \
            plan.profiles[("crane", "hoist.rate.cmd")]
        assert slew(30.0) == pytest.approx(3 * DEG, rel=1e-12)     # half-way: 3 deg/s
        assert slew(90.0) == pytest.approx(6 * DEG, rel=1e-12)     # held after the last row
        assert hoist(30.0) == pytest.approx(0.2, rel=1e-12)        # no unit: m/s
    finally:
        plan.close()
    (tmp_path / "bad.csv").write_text("time,rate [kg]\n0,0\n1,6\n")
    with pytest.raises(ValueError, match="kg is a mass, crane.slew.rate.cmd is an angular"):
        plan_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0,
                         drives={"slew.rate.cmd": str(tmp_path / "bad.csv")}))


def test_units_in_a_fault_file(fmus, tmp_path):
    from crane_cosim.faults import (
        FaultError,
        build_manipulators,
        load_schedule,
        system_interface,
    )

    (tmp_path / "f.toml").write_text(
        '[[fault]]\nkind = "gust"\nstart = "0.5 min"\nend = "1 min"\nspeed = "36 km/h"\n'
        'direction = "30 deg"\nrise = "500 ms"\n'
        '[[fault]]\nkind = "offset"\ntarget = "crane.payload.swing.y"\nstart = 0\n'
        'value = "1 deg"\n'
        '[[fault]]\nkind = "drive-limit"\ntarget = "crane.slew.rate.cmd"\nstart = 0\n'
        'max = "1 deg/s"\n'
        '[[fault]]\nkind = "drop"\ntarget = "commands"\nstart = 0\nfraction = "20 %"\n')
    sched = load_schedule(tmp_path / "f.toml")
    gust, offset, limit, drop = sched.faults
    assert (gust.start, gust.end) == (30.0, 60.0)
    assert gust.params["speed"] == pytest.approx(10.0) and gust.params["rise"] == 0.5
    assert gust.params["direction"] == pytest.approx(math.pi / 6)
    assert drop.params["fraction"] == pytest.approx(0.2)
    assert offset.params["value"] == "1 deg"            # the target's unit: when built
    variables, connected, units = system_interface(fmus["SSP"], units=True)
    mans = {m.name: m for m in build_manipulators(sched, variables, connected, units=units)}
    assert mans["offset-2"].fault.params["value"] == pytest.approx(DEG, rel=1e-15)
    assert mans["drive-limit-3"].fault.params["max"] == pytest.approx(DEG, rel=1e-15)
    # a wrong dimension, through the command line: before anything runs
    (tmp_path / "bad.toml").write_text('[[fault]]\nkind = "offset"\n'
                                       'target = "crane.payload.swing.y"\nstart = 0\n'
                                       'value = "1 kg"\n')
    rc, _, err = cli("run", "--ssp", fmus["SSP"], "--faults", tmp_path / "bad.toml", "--out",
                     tmp_path / "o", "--no-plots", "--no-progress")
    assert rc == 2 and err.splitlines()[0] == (
        f"crane-cosim: {tmp_path / 'bad.toml'}: fault 1 (offset): value '1 kg': kg is a mass, "
        "crane.payload.swing.y is an angle (rad)"), err
    assert not (tmp_path / "o").exists()
    # a key of a fixed unit: refused as the file is read
    (tmp_path / "bad2.toml").write_text('[[fault]]\nkind = "gust"\nstart = "2 m"\nspeed = 1\n'
                                        'direction = 0\n')
    with pytest.raises(FaultError) as e:
        load_schedule(tmp_path / "bad2.toml")
    assert str(e.value) == (f"{tmp_path / 'bad2.toml'}: fault 1 (gust): start '2 m': m is a "
                            "length, start is a time (s)")


def test_units_in_a_sweep_spec(fmus, tmp_path):
    from crane_cosim.ensemble.pool import prepare
    from crane_cosim.ensemble.spec import parse_spec

    with_units = {"scenario": "paper-slew-50t", "stop": "0.5 min",
                  "grid": {"crane.payload.mass": ["10 t", "30 t"]},
                  "lhs": {"n": 2, "seed": 3, "wind.mean.direction": ["0 deg", "90 deg"]},
                  "set": {"wind.mean.speed": "36 km/h"}, "drives": {"slew": "1.8 deg/s"}}
    bare = {"scenario": "paper-slew-50t", "stop": 30.0,
            "grid": {"crane.payload.mass": [10000.0, 30000.0]},
            "lhs": {"n": 2, "seed": 3, "wind.mean.direction": [0.0, math.pi / 2]},
            "set": {"wind.mean.speed": 10.0}, "drives": {"slew": repr(1.8 * DEG)}}
    preps = [prepare(parse_spec(s, name="u"), fmus["SSP"]) for s in (with_units, bare)]
    try:
        a, b = (p.spec for p in preps)
        assert a.stop == 30.0 and a.grid == {"crane.payload.mass": [10000.0, 30000.0]}
        assert a.lhs.bounds["wind.mean.direction"] == pytest.approx((0.0, math.pi / 2))
        assert a.fixed["wind.mean.speed"] == pytest.approx(10.0)
        assert float(a.drives["crane.slew.rate.cmd"]) == pytest.approx(1.8 * DEG, rel=1e-15)
        # the samples (and so their ids) are those of the spec written in the FMU's units
        ids = [[s["id"] for s in p.samples] for p in preps]
        assert len(ids[0]) == 4 and ids[0] == ids[1]
    finally:
        for p in preps:
            p.system.close()
    (tmp_path / "bad.toml").write_text('scenario = "paper-slew-50t"\n[lhs]\nn = 2\n'
                                       '"wind.mean.direction" = ["0 m", "90 deg"]\n')
    rc, _, err = cli("sweep", tmp_path / "bad.toml", "--ssp", fmus["SSP"], "--workers", "0",
                     "--out", tmp_path / "o", "--no-progress")
    assert rc == 2, err
    assert err.splitlines()[-1] == (f"crane-cosim: {tmp_path / 'bad.toml'}: [lhs] "
                                    "\"wind.mean.direction\": '0 m': m is a length, "
                                    "wind.mean.direction is an angle (rad)"), err


def test_units_in_a_calibration_specs_bounds(fmus, tmp_path):
    from crane_cosim.calibrate.spec import SpecError, parse_spec, validate_spec

    def spec(bounds, start="160 kN/m"):
        return parse_spec({
            "step": "10 ms",
            "parameters": {"crane.boom.head.stiffness.y": {"start": start, "bounds": bounds,
                                                           "log": True}},
            "targets": {"a": {"scenario": "paper-slew-50t", "stop": "0.5 min",
                              "set": {"crane.payload.mass": "40 t"},
                              "drives": {"slew": "1.8 deg/s"}, "feature": "peak",
                              "signal": "crane.payload.swing.x", "value": "2.31 deg",
                              "window": ["2 s", "0.25 min"]}}}, name="u")

    s = spec(["10 kN/m", "1e5 kN/m"])
    system = load_system(fmus["SSP"])
    try:
        validate_spec(s, system)
        p, t = s.parameters[0], s.targets[0]
        assert (p.start, p.low, p.high) == pytest.approx((1.6e5, 1e4, 1e8))
        assert s.step == pytest.approx(0.01) and t.run.stop == 30.0 and t.window == (2.0, 15.0)
        assert t.run.overrides == {"crane.payload.mass": 40000.0}
        assert float(t.run.drives["crane.slew.rate.cmd"]) == pytest.approx(1.8 * DEG)
        assert (t.value, t.unit[t.signals[0]]) == (2.31, "deg")
        assert t.factor(t.signals[0]) == pytest.approx(DEG, rel=1e-15)
        for bounds, start, key, words in (
                (["1 m", "2 m"], "150 kN/m", "bounds", "m is a length, "
                 "crane.boom.head.stiffness.y is a stiffness (N/m)"),
                (["100 kN/m", "10 kN/m"], "50 kN/m", "bounds", "reversed"),
                (["10 kN/m", "100 kN/m"], "1 kN/m", "start", "outside the bounds")):
            with pytest.raises(SpecError) as e:
                validate_spec(spec(bounds, start), system)
            assert f'[parameters."crane.boom.head.stiffness.y"] {key}' in str(e.value)
            assert words in str(e.value), str(e.value)
    finally:
        system.close()
