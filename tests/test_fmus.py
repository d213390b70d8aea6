"""Crane.fmu and Wind.fmu through fmpy: conformance, contract, initialisation, state, errors,
several instances, and agreement with the library."""

import json
import math
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from crane_fmu import (
    PAPER,
    Held,
    PiecewiseLinearRate,
    derive,
    drive_inputs,
    outputs,
    simulate_reference,
    static_equilibrium,
)
from wind_fmu import WindModel, WindParameters

from fmu_host import Slave

CONTRACT = {
    "Crane": {
        "parameter": """boom.length boom.foot_offset boom.head.mass boom.head.stiffness.x
            boom.head.stiffness.y boom.head.stiffness.z boom.damping_ratio boom.drag.coefficient
            boom.drag.area rope.falls rope.stiffness rope.damping_ratio rope.length.start
            payload.mass payload.drag.coefficient payload.drag.area payload.swing.damping_ratio
            payload.air_damping slew.angle.start luff.angle.start air.density gravity
            solver.max_step""",
        "input": """slew.rate.cmd luff.rate.cmd hoist.rate.cmd wind.head.vel.x wind.head.vel.y
            wind.payload.vel.x wind.payload.vel.y""",
        "output": """slew.angle slew.rate luff.angle rope.length boom.head.deflection.x
            boom.head.deflection.y boom.head.deflection.z boom.head.pos.x boom.head.pos.y
            boom.head.pos.z rope.stretch rope.tension payload.pos.x payload.pos.y payload.pos.z
            payload.swing.x payload.swing.y payload.offset slew.torque luff.torque hoist.force""",
    },
    "Wind": {
        "parameter": """mean.speed mean.direction reference.height profile.exponent
            turbulence.intensity seed onset.time onset.ramp""",
        "input": "head.height payload.height",
        "output": "head.vel.x head.vel.y payload.vel.x payload.vel.y head.speed payload.speed",
    },
}
UNITS = {"slew.rate.cmd": "rad/s", "hoist.rate.cmd": "m/s", "slew.torque": "N.m",
         "hoist.force": "N", "payload.swing.x": "rad", "boom.head.stiffness.z": "N/m",
         "payload.mass": "kg", "air.density": "kg/m3", "gravity": "m/s2", "head.speed": "m/s",
         "payload.air_damping": "1/s", "boom.drag.area": "m2"}


def run_steps(s, n, h=0.01, k0=0, inputs=None):
    for k in range(k0, k0 + n):
        if inputs:
            s.set(inputs(k * h) if callable(inputs) else inputs)
        s.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    return s.out()


# --- conformance and contract ----------------------------------------------------------

@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_fmu_validates_and_declares_the_contract(fmus, name):
    assert validate_fmu(str(fmus[name])) == []
    with zipfile.ZipFile(fmus[name]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        names = z.namelist()
    assert f"binaries/linux64/{name}.so" in names
    assert {n.split("/")[1] for n in names if n.startswith("binaries/")} == {"linux64"}
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    by_name = {sv.get("name"): sv for sv in svs}
    used = set()
    for sv in svs:
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit"), sv.get("name")
            used.add(real.get("unit"))
    assert used <= defined and used
    for causality, text in CONTRACT[name].items():
        for var in text.split():
            assert var in by_name, var
            assert by_name[var].get("causality") == causality, var
    for var, unit in UNITS.items():
        if var in by_name:
            assert by_name[var].find("Real").get("unit") == unit, var
    if name == "Crane":
        assert by_name["rope.falls"].find("Integer") is not None
    else:
        assert by_name["seed"].find("Integer") is not None
    de = root.find("DefaultExperiment")
    assert float(de.get("stepSize")) == 0.01 and float(de.get("stopTime")) > 0
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    assert cs.get("canInterpolateInputs") == "false"


def test_fmu_runs_its_bundled_code(fmus):
    """In a fresh process the FMU imports the packages bundled in it, not the host's."""
    code = textwrap.dedent(f"""
        import sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        dirs = []
        for name in ("Crane", "Wind"):
            d = str(extract({str(fmus['Crane'].parent)!r} + "/" + name + ".fmu"))
            dirs.append(d)
            md = read_model_description(d)
            s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name,
                          instanceName="x")
            s.instantiate()
            pkg = sys.modules[name.lower() + "_fmu"].__file__
            assert pkg.startswith(d), (pkg, d)
            s.freeInstance()
        # the shared support package: the first FMU's copy serves both (hence its version check)
        assert sys.modules["crane_cosim_fmi"].__file__.startswith(dirs[0])
        print("bundled")
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd="/")
    assert r.returncode == 0 and "bundled" in r.stdout, r.stderr


# --- initialisation --------------------------------------------------------------------

def test_parameters_set_before_initialisation_take_effect(fmus):
    p = PAPER.replace(payload_mass=12e3, luff_angle_start=math.radians(62.0),
                      rope_length_start=42.0, boom_head_mass=60e3, slew_angle_start=0.4)
    wind = (6.0, 3.0, 5.5, 2.5)
    s = Slave(fmus["Crane"]).init(
        reals={"payload.mass": 12e3, "luff.angle.start": math.radians(62.0),
               "rope.length.start": 42.0, "boom.head.mass": 60e3, "slew.angle.start": 0.4},
        inputs=dict(zip(["wind.head.vel.x", "wind.head.vel.y", "wind.payload.vel.x",
                         "wind.payload.vel.y"], wind)))
    try:
        o = s.out()
        x = static_equilibrium(p, wind=wind)
        ref = outputs(x, [0.4, 0, 0, p.luff_angle_start, 0, 0, 42.0, 0, 0, *wind], derive(p))
        assert o["luff.angle"] == p.luff_angle_start and o["rope.length"] == 42.0
        assert o["slew.angle"] == 0.4
        assert o["boom.head.deflection.z"] == pytest.approx(x[2], rel=1e-12)
        assert o["rope.stretch"] == pytest.approx(x[3], rel=1e-12)
        assert o["payload.swing.x"] == pytest.approx(x[4], rel=1e-12) and x[4] != 0
        assert o["payload.swing.y"] == pytest.approx(x[5], rel=1e-12) and x[5] != 0
        assert o["payload.pos.z"] == pytest.approx(ref.payload_pos[2], rel=1e-12)
        assert o["hoist.force"] == pytest.approx(ref.hoist_force, rel=1e-12)
        # at rest: stepping with no commands keeps the equilibrium
        o2 = run_steps(s, 100, inputs=dict(zip(["wind.head.vel.x", "wind.head.vel.y",
                                                "wind.payload.vel.x", "wind.payload.vel.y"],
                                               wind)))
        assert o2["boom.head.deflection.z"] == pytest.approx(x[2], abs=1e-9)
        assert o2["payload.swing.x"] == pytest.approx(x[4], abs=1e-9)
    finally:
        s.close()


def test_default_outputs_are_the_paper_equilibrium(fmus):
    s = Slave(fmus["Crane"]).init()
    try:
        assert s.get("boom.head.deflection.z") * 1e3 == pytest.approx(-1767.3, abs=1.0)
        assert s.get("rope.tension") == pytest.approx(50e3 * 9.81, rel=1e-12)
    finally:
        s.close()
    w = Slave(fmus["Wind"]).init()
    try:                                    # issue 19: the default is wind from the start
        assert w.get("head.speed") > 1.0 and w.get("payload.speed") > 1.0
    finally:
        w.close()
    w = Slave(fmus["Wind"]).init(reals={"mean.speed": 0.0})
    try:                                    # the paper's windless cases
        assert all(v == 0.0 for v in w.out().values())
    finally:
        w.close()


# --- state ------------------------------------------------------------------------------

WIND_ON = {"mean.speed": 9.35, "turbulence.intensity": 0.15, "onset.time": 0.5}


def _slew(t):
    return {"slew.rate.cmd": 0.03 if t >= 0.2 else 0.0, "wind.head.vel.x": 5.0}


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_fmu_state_round_trip_is_bitwise(fmus, name):
    reals = WIND_ON if name == "Wind" else {"payload.mass": 20e3}
    inputs = (lambda t: {"head.height": 120.0, "payload.height": 60.0}) if name == "Wind" \
        else _slew
    s = Slave(fmus[name]).init(reals=reals)
    try:
        run_steps(s, 100, inputs=inputs)                          # to t1 = 1 s
        state = s.fmu.getFMUState()
        blob = s.fmu.serializeFMUstate(state)
        first = [tuple(run_steps(s, 1, k0=100 + i, inputs=inputs).values()) for i in range(150)]
        assert len(set(first)) > 100                              # the outputs move
        s.fmu.setFMUState(state)
        again = [tuple(run_steps(s, 1, k0=100 + i, inputs=inputs).values()) for i in range(150)]
        assert again == first
        s.fmu.freeFMUState(state)
        fresh = Slave(fmus[name], name="fresh").init()           # default parameters
        try:
            fresh.fmu.setFMUState(fresh.fmu.deSerializeFMUstate(blob))
            restored = [tuple(run_steps(fresh, 1, k0=100 + i, inputs=inputs).values())
                        for i in range(150)]
            assert restored == first
            assert fresh.errors() == ""
        finally:
            fresh.close()
    finally:
        s.close()


def test_garbage_state_bytes_are_refused_without_harm(fmus):
    s = Slave(fmus["Crane"]).init()
    try:
        before = s.out()
        with pytest.raises(FMICallException) as e:                 # refused at once
            s.fmu.deSerializeFMUstate(b"not a state")
        assert e.value.status == 3                                 # fmi2Error
        assert "these 11 bytes are not a serialized FMU state of this FMU" in s.errors()
        assert "previous message" not in s.errors()
        assert s.out() == before
        run_steps(s, 10)                                           # still usable
    finally:
        s.close()


# --- refusals -----------------------------------------------------------------------------

def test_bad_parameter_is_refused_and_the_process_keeps_working(fmus):
    s = Slave(fmus["Crane"])
    with pytest.raises(FMICallException) as e:       # the native FMI layer: at initialisation
        s.init(reals={"payload.mass": -5.0, "rope.length.start": 0.0})
    assert e.value.status == 3                                     # fmi2Error
    with pytest.raises(FMICallException) as e:       # and every step is refused
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert e.value.status == 3                       # fmi2Error: the instance is in Error
    assert "fmi2DoStep is not allowed in state Error" in s.errors()
    log = s.errors()
    assert "payload.mass" in log and "-5.0" in log
    assert "rope.length.start" in log and "0.0" in log
    s.close()
    ok = Slave(fmus["Crane"], name="ok").init()
    try:
        run_steps(ok, 50)
    finally:
        ok.close()


def test_bad_wind_parameter_is_refused(fmus):
    s = Slave(fmus["Wind"])
    with pytest.raises(FMICallException) as e:
        s.init(reals={"mean.speed": -3.0, "turbulence.intensity": -0.1})
    assert e.value.status == 3                                     # fmi2Error
    with pytest.raises(FMICallException) as e:
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert e.value.status == 3
    assert "mean.speed" in s.errors() and "-3.0" in s.errors()
    assert "turbulence.intensity" in s.errors()
    s.close()


@pytest.mark.parametrize("name, bad", [("Crane", {"slew.rate.cmd": float("nan")}),
                                       ("Crane", {"wind.payload.vel.y": float("inf")}),
                                       ("Wind", {"head.height": float("nan")})])
def test_non_finite_input_gives_discard(fmus, name, bad):
    s = Slave(fmus[name]).init()
    try:
        run_steps(s, 5)
        before = s.out()
        s.set(bad)
        with pytest.raises(FMICallException) as e:
            s.fmu.doStep(currentCommunicationPoint=0.05, communicationStepSize=0.01)
        assert e.value.status == 2
        assert list(bad)[0] in s.errors()
        assert s.out() == before                        # the state stayed where it was
    finally:
        s.close()


def test_swing_beyond_validity_gives_discard(fmus):
    """Slewing up to 0.8 rad/s flies the payload out past 60 deg (a stiff boom, so that the
    boom's own limit does not trip first); a sudden slew start at 1.2 rad/s bends the boom
    beyond its linear range."""
    s = Slave(fmus["Crane"]).init(reals={"payload.mass": 10e3, "boom.head.stiffness.y": 1e7,
                                         "boom.head.stiffness.z": 1e7})
    try:
        with pytest.raises(FMICallException) as e:
            run_steps(s, 3000, inputs=lambda t: {"slew.rate.cmd": min(0.8, 0.02 * t)})
        assert e.value.status == 2
        assert "payload swing theta_x" in s.errors() and "60 deg" in s.errors()
    finally:
        s.close()
    s = Slave(fmus["Crane"]).init(reals={"payload.mass": 10e3})
    try:
        with pytest.raises(FMICallException):
            run_steps(s, 3000, inputs={"slew.rate.cmd": 1.2})
        assert "uy" in s.errors() and "10 % of the boom length" in s.errors()
    finally:
        s.close()


def test_rope_slack_too_long_gives_discard(fmus):
    s = Slave(fmus["Crane"]).init()
    try:
        with pytest.raises(FMICallException):
            run_steps(s, 500, inputs={"hoist.rate.cmd": 25.0})       # faster than free fall
        assert "rope slack" in s.errors()
    finally:
        s.close()


def test_hook_block_at_the_sheaves_gives_discard(fmus):
    s = Slave(fmus["Crane"]).init(reals={"rope.length.start": 3.0})
    try:
        with pytest.raises(FMICallException):
            run_steps(s, 500, inputs={"hoist.rate.cmd": -1.0})
        assert "hook block" in s.errors()
    finally:
        s.close()


# --- several instances --------------------------------------------------------------------

def test_two_cranes_and_a_wind_in_one_process_are_independent(fmus):
    def solo(mass):
        s = Slave(fmus["Crane"], name=f"solo{mass}").init(reals={"payload.mass": mass})
        try:
            return [tuple(run_steps(s, 1, k0=k, inputs=_slew).values()) for k in range(200)]
        finally:
            s.close()

    ref_a, ref_b = solo(10e3), solo(50e3)
    a = Slave(fmus["Crane"], name="a").init(reals={"payload.mass": 10e3})
    b = Slave(fmus["Crane"], name="b").init(reals={"payload.mass": 50e3})
    w = Slave(fmus["Wind"], name="w").init(reals=WIND_ON)
    try:
        ra, rb = [], []
        for k in range(200):
            ra.append(tuple(run_steps(a, 1, k0=k, inputs=_slew).values()))
            rb.append(tuple(run_steps(b, 1, k0=k, inputs=_slew).values()))
            run_steps(w, 1, k0=k)
        assert ra == ref_a and rb == ref_b and ra != rb
        assert w.get("head.speed") > 5.0
    finally:
        for s in (a, b, w):
            s.close()


# --- agreement with the libraries ---------------------------------------------------------

def test_crane_fmu_in_simulate_fmu_matches_the_monolithic_library_solution(fmus):
    """fmpy.simulate_fmu with a slew-rate input table; the FMU's drive reaches each command at
    the end of its step, so the monolithic reference uses the command delayed by one step."""
    h = 0.01
    knots_t = [0.0, 1.0, 3.0, 12.0, 14.0, 30.0]
    knots_r = [0.0, 0.0, 0.04, 0.04, 0.0, 0.0]
    sig = np.array(list(zip(knots_t, knots_r)), dtype=[("time", float),
                                                       ("slew.rate.cmd", float)])
    res = simulate_fmu(str(fmus["Crane"]), start_time=0.0, stop_time=30.0, step_size=h,
                       output_interval=h, input=sig,
                       output=["payload.swing.x", "payload.swing.y", "slew.angle"])
    p = PAPER
    slew = PiecewiseLinearRate([t + h for t in knots_t], knots_r)
    inputs = drive_inputs(slew, Held(p.luff_angle_start), Held(p.rope_length_start))
    t_ref, X = simulate_reference(derive(p), static_equilibrium(p), inputs, (0.0, 30.0),
                                  t_eval=res["time"], breakpoints=slew.breakpoints())
    assert np.allclose(t_ref, res["time"])
    err_x = np.max(np.abs(res["payload.swing.x"] - X[:, 4]))
    err_y = np.max(np.abs(res["payload.swing.y"] - X[:, 5]))
    assert np.max(np.abs(X[:, 5])) > 0.01                      # a real swing
    assert err_x < 1e-6 and err_y < 1e-6, (err_x, err_y)
    assert res["slew.angle"][-1] == pytest.approx(slew(30.0)[0], rel=1e-12)


def test_wind_fmu_matches_the_library(fmus):
    params = WindParameters(mean_speed=9.35, turbulence_intensity=0.15, onset_time=0.5, seed=7)
    model = WindModel(params, 120.0, 60.0)
    s = Slave(fmus["Wind"]).init(reals={"mean.speed": 9.35, "turbulence.intensity": 0.15,
                                        "onset.time": 0.5}, ints={"seed": 7},
                                 inputs={"head.height": 120.0, "payload.height": 60.0})
    try:
        for k in range(300):
            got = tuple(run_steps(s, 1, k0=k).values())
            want = model.advance(k * 0.01 + 0.01)          # the step's end as the FMU sees it
            assert got == want, k
    finally:
        s.close()


def test_outputs_read_in_initialization_mode_follow_what_was_set(fmus):
    """Masters (libcosim) read calculated outputs in initialization mode and propagate them
    before fmi2ExitInitializationMode: they must be the equilibrium of what was set so far,
    not placeholders (a placeholder once reached the crane as -1 m/s of wind)."""
    s = Slave(fmus["Crane"])
    f = s.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    assert s.get("rope.tension") == pytest.approx(50e3 * 9.81, rel=1e-12)
    f.setReal([s.vr["payload.mass"]], [10e3])
    assert s.get("rope.tension") == pytest.approx(10e3 * 9.81, rel=1e-12)
    f.setReal([s.vr["wind.payload.vel.x"]], [8.0])
    assert s.get("payload.swing.x") > 0.0
    assert f.getBoolean([s.vr["rope.slack"]]) == [False]
    f.exitInitializationMode()
    assert s.get("payload.swing.x") > 0.0
    s.close()
    w = Slave(fmus["Wind"])
    w.fmu.setupExperiment(startTime=0.0)
    w.fmu.enterInitializationMode()
    w.fmu.setReal([w.vr["mean.speed"], w.vr["onset.time"]], [9.35, 0.0])
    assert w.get("head.speed") > 5.0
    w.fmu.exitInitializationMode()
    w.close()


_CLEAN_STATE = textwrap.dedent("""
    import json, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, name = sys.argv[1], sys.argv[2]
    d = str(extract(path))
    md = read_model_description(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    def new(label, reals):
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName=label)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        for k, v in reals.items():
            s.setReal([vr[k]], [v])
        s.exitInitializationMode()
        return s
    reals = ({"payload.mass": 2e4} if name == "Crane" else
             {"mean.speed": 9.35, "turbulence.intensity": 0.15, "onset.time": 0.5})
    inp = ({"slew.rate.cmd": 0.03, "wind.head.vel.x": 5.0} if name == "Crane" else
           {"head.height": 120.0, "payload.height": 60.0})
    def run(s, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            s.setReal([vr[a] for a in inp], list(inp.values()))
            s.doStep(k * 0.01, 0.01)
            rows.append(s.getReal(outs))
        return rows
    s = new("a", reals)
    run(s, 0, 100)
    blob = s.serializeFMUstate(s.getFMUState())
    first = run(s, 100, 100)
    f = new("b", {})
    f.setFMUState(f.deSerializeFMUstate(blob))
    again = run(f, 100, 100)
    mods = {m: getattr(sys.modules[m], "__file__", "") for m in sys.modules
            if m.startswith(("crane_fmu", "wind_fmu"))}
    print(json.dumps({"equal": again == first, "moved": first[0] != first[-1], "mods": mods}))
""")


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_state_round_trip_in_a_clean_process_runs_the_bundled_code(fmus, name):
    """In this test process the FMUs reuse the already imported pure-Python packages; a
    clean process runs what the FMU bundles (for Crane the mypyc-compiled simulator), whose
    FMU state goes through JSON: serialize, deserialize into a fresh instance, bitwise."""
    r = subprocess.run([sys.executable, "-c", _CLEAN_STATE, str(fmus[name]), name],
                       capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["equal"] and res["moved"]
    pkg = name.lower() + "_fmu"
    assert all("/resources/" in f for m, f in res["mods"].items() if m.startswith(pkg)), res
    if name == "Crane" and any(f.endswith(".so") for f in res["mods"].values()):
        assert res["mods"]["crane_fmu.simulator"].endswith(".so")
