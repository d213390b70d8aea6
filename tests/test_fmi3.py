"""The FMI 3.0 Co-Simulation FMUs (docs/fmi3.md, issue 25) beside the FMI 2.0 ones: the same
variables in FMI 3.0's types, validated by fmpy; the same numbers bitwise as the FMI 2.0
FMUs on the paper cases through fmpy (the master's FMU3Slave) and through a C host written
against the FMI 3.0 headers (``tests/c_host/fmi3_host.c``, beside the FMI 2.0 C host);
a refusal ends the host's run at the refusal time with terminateSimulation; misuse is
fmi3Error and the host lives on; FMU states round trip bitwise.

fmusim (the Reference-FMUs' host) is not used: no package registry of this machine has it,
and it is not built from fetched sources.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

from fmu_host import C_CASES, C_ENV, C_HOST3, H, compile_c_host, run_c_host, unzip

NAMES = ("Crane", "Wind", "CraneWind")
OK, ERROR = 0, 3


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_the_fmi3_fmu_validates_and_declares_the_fmi2_variables_in_fmi3_types(fmus, fmus3,
                                                                              name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus3[name])) == []
    r2, r3 = _md(fmus[name]), _md(fmus3[name])
    assert r3.get("fmiVersion") == "3.0" and r3.get("instantiationToken") == r2.get("guid")
    cs = r3.find("CoSimulation")
    assert cs.get("canGetAndSetFMUState") == cs.get("canSerializeFMUState") == "true"
    assert cs.get("hasEventMode") == "false"
    v2 = {sv.get("name"): (sv, next(iter(sv))) for sv in r2.iter("ScalarVariable")}
    v3 = {v.get("name"): v for v in r3.find("ModelVariables")}
    assert v3.pop("time").get("causality") == "independent"        # FMI 3.0's, added
    assert list(v3) == list(v2)                                      # same names, same order
    expected = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    for n, (sv, typed) in v2.items():
        t3 = v3[n].tag
        assert t3 == ("UInt64" if n.rsplit(".", 1)[-1] == "seed"
                      else expected[typed.tag]), n
        for attr in ("valueReference", "causality", "variability", "initial"):
            assert v3[n].get(attr) == sv.get(attr), (n, attr)
        for attr in ("start", "min", "max", "nominal", "unit", "displayUnit"):
            assert v3[n].get(attr) == typed.get(attr), (n, attr)
    seeds = [n for n in v3 if n.endswith("seed")]
    assert (name == "Crane") == (not seeds)
    assert all(v3[n].get("max") == "2147483647" and v3[n].get("min") == "0" for n in seeds)
    assert [u.get("name") for u in r3.iter("Unit")] == [u.get("name") for u in r2.iter("Unit")]
    outputs = [int(sv.get("valueReference")) for sv, _ in v2.values()
               if sv.get("causality") == "output"]
    assert [int(o.get("valueReference")) for o in r3.find("ModelStructure")
            if o.tag == "Output"] == outputs
    from crane_cosim.build.runtime import fmu_info

    info = fmu_info(fmus3[name])                    # crane-cosim fmu-info
    assert "FMI 3.0" in info["model"] and r2.get("guid") in info["model"]
    assert info["glibc"].endswith("(x86_64-linux)") and info["runtime"] == "portable"


# --- the paper cases through the master (fmpy's FMU2Slave and FMU3Slave) ------------------

@pytest.mark.parametrize("case,overrides", [
    ("paper-slew-10t", {}), ("paper-slew-50t", {}),
    ("paper-wind-10t", {"wind.onset.time": 0.5}),        # the wind from 0.5 s, not 100 s
])
def test_the_master_gives_bitwise_the_fmi2_numbers_on_the_paper_cases(fmus, fmus3, case,
                                                                       overrides):
    from crane_cosim.app.run import run

    res = {v: run(case, ssp=f["SSP"], stop_time=3.0, out_dir=None, progress=False,
                  overrides=overrides, output_interval=0.01, seed=7 if overrides else None)
           for v, f in (("fmi2", fmus), ("fmi3", fmus3))}
    assert res["fmi2"].ok and res["fmi3"].ok and res["fmi3"].steps == 300
    assert list(res["fmi2"].data) == list(res["fmi3"].data)
    for col, a in res["fmi2"].data.items():
        b = res["fmi3"].data[col]
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), col
    if overrides:                       # the wind (its UInt64 seed set) moved the payload
        d = res["fmi3"].data
        assert np.ptp(d["wind.payload.vel.x"]) > 0.1


def test_cranewind_fmu_gives_bitwise_the_fmi2_numbers(fmus, fmus3):
    """CraneWind.fmu, the two models in one FMU, through fmpy's simulate_fmu on both
    interfaces: every output, at every sample, bitwise."""
    from fmpy import simulate_fmu

    start = {"crane.payload.mass": 10e3, "wind.mean.speed": 9.35, "wind.onset.time": 0.2,
             "wind.seed": 3}
    sig = np.array([(0.0, 0.05), (2.0, 0.05)],
                   dtype=[("time", float), ("crane.slew.rate.cmd", float)])
    r2, r3 = (simulate_fmu(str(f["CraneWind"]), stop_time=2.0, step_size=H, input=sig,
                           start_values=start) for f in (fmus, fmus3))
    assert r2.dtype.names == r3.dtype.names and len(r2) == len(r3) == 201
    for col in r2.dtype.names:
        a, b = r2[col], r3[col].astype(r2[col].dtype)
        assert a.tobytes() == b.tobytes(), col
    assert np.ptp(r3["crane.payload.swing.y"]) > 0


# --- a C host against the FMI 3.0 headers ---------------------------------------------------

@pytest.fixture(scope="module")
def hosts(bare_c_host, tmp_path_factory):
    exe3 = compile_c_host(tmp_path_factory.mktemp("c_host3"), C_HOST3)
    return SimpleNamespace(c2=bare_c_host, exe3=exe3, env=dict(C_ENV))


@pytest.fixture(scope="module")
def unzipped3(fmus3, tmp_path_factory):
    base = tmp_path_factory.mktemp("unzipped3")
    return {name: unzip(fmus3[name], base / name) for name in ("Crane", "Wind")}


def run_c_host3(hosts, u, n, params, inputs, outputs, extra=()):
    vr = {v.name: v.valueReference for v in u.md.modelVariables}
    args = [str(hosts.exe3), str(u.dir), u.md.coSimulation.modelIdentifier, u.md.guid, str(n),
            repr(H)]
    for kind, values in (("p", params), ("u", inputs)):
        for name, value in values.items():
            args += [kind, str(vr[name]), repr(float(value))]
    for name in outputs:
        args += ["o", str(vr[name])]
    r = subprocess.run(args + list(extra), env=hosts.env, capture_output=True, text=True,
                       timeout=120, cwd=u.dir)
    lines = r.stdout.splitlines()
    name_of = {str(vr[name]): name for name in outputs}
    values = {name_of[k]: v for k, _, v in (ln.partition(" ") for ln in lines) if k in name_of}
    return r, lines, values


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_the_c_hosts_give_bitwise_equal_outputs_and_misuse_leaves_the_fmu_usable(
        hosts, unzipped, unzipped3, name):
    """The FMI 3.0 host (no Python anywhere in its environment) runs the FMI 2.0 C host's
    scenario; before and after initialisation it first misuses the FMU (calls out of order,
    an unknown value reference, the wrong type, a wrong value count, a NaN step): each is
    fmi3Error with a message, and the run that follows gives the FMI 2.0 host's outputs to
    the last bit (printed with 17 digits). Halfway it serializes the FMU state; restored at
    the end, the second half again gives the same bits."""
    n, params, inputs = C_CASES[name]
    u2, u3 = unzipped[name], unzipped3[name]
    outputs = [v.name for v in u2.md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    r2, _, _ = run_c_host(hosts.c2, u2.dir, u2.md, n, params, inputs, outputs)
    assert r2.returncode == 0, r2.stderr[-2000:]
    text2 = {ln.partition(" ")[0]: ln.partition(" ")[2] for ln in r2.stdout.splitlines()}
    r3, lines, values = run_c_host3(hosts, u3, n, params, inputs, outputs,
                                    ["--misuse", "--state"])
    assert r3.returncode == 0 and lines[-1] == "done rc 0", r3.stdout + r3.stderr[-3000:]
    assert "fmi version 3.0" in lines
    misuse = dict(ln.split()[1:] for ln in lines if ln.startswith("misuse "))
    assert len(misuse) == 10 and set(misuse.values()) == {str(ERROR)}, misuse
    for said in ("fmi3DoStep is not allowed in state Instantiated",
                 "fmi3ExitInitializationMode is not allowed in state Instantiated",
                 "value reference 4000000000 is not a variable of this FMU",
                 "is a Float64 variable, not UInt64", "is a Float64 variable, not Int32",
                 "2 values for 1 value references",
                 "fmi3EnterInitializationMode is not allowed in state StepMode",
                 "communicationStepSize = nan"):
        assert said in r3.stderr, said
    assert "fmi2" not in r3.stderr                 # FMI 3.0's vocabulary throughout
    assert "state bitwise 1" in lines
    vr = {v.name: str(v.valueReference) for v in u3.md.modelVariables}
    for o in outputs:
        assert values[o] == text2[vr[o]], o        # the same 17 significant digits
    assert all(math.isfinite(float(v)) for v in values.values())


def test_out_of_process_the_fmi3_face_gives_the_same_bits(hosts, unzipped3):
    """CRANE_COSIM_OUT_OF_PROCESS=1: the instance is the core's worker process (which calls
    the FMU library's FMI 2.0 face under its private prefix); the same outputs, misuse and
    state round trip as in process."""
    n, params, inputs = C_CASES["Wind"]
    u = unzipped3["Wind"]
    outputs = ["head.vel.x", "payload.vel.y"]
    _, lines, inproc = run_c_host3(hosts, u, 100, params, inputs, outputs)
    env, hosts.env = hosts.env, {**hosts.env, "CRANE_COSIM_OUT_OF_PROCESS": "1"}
    try:
        r, lines, values = run_c_host3(hosts, u, 100, params, inputs, outputs,
                                       ["--misuse", "--state"])
    finally:
        hosts.env = env
    assert r.returncode == 0 and lines[-1] == "done rc 0", r.stdout + r.stderr[-3000:]
    assert "the model runs out of process" in r.stderr
    assert {ln.split()[2] for ln in lines if ln.startswith("misuse ")} == {str(ERROR)}
    assert "state bitwise 1" in lines and values == inproc


def test_a_refusal_ends_the_c_hosts_run_with_terminate_simulation_at_the_last_good_time(
        hosts, unzipped3, fmus):
    """luff.rate.cmd = 0.5 rad/s raises the boom until the model refuses a step; the FMI 3.0
    host ends there: terminateSimulation, lastSuccessfulTime the end of the last good step
    (the FMI 2.0 FMU's fmi2LastSuccessfulTime in the same run), earlyReturn only when
    allowed; then fmi3Terminate and fmi3FreeInstance succeed."""
    from fmu_host import Slave

    u3 = unzipped3["Crane"]
    s = Slave(fmus["Crane"], name="fmi2-refusal").init()
    do_step = s.fmu._functions["fmi2DoStep"]
    try:
        k = 0
        while True:
            s.set({"luff.rate.cmd": 0.5})
            if do_step(s.fmu.component, k * H, H, 1) != OK:
                break
            k += 1
            assert k < 2000
    finally:
        s.fmu.freeInstance()
    for extra, early in (([], "0"), (["--early-return"], "1")):
        r, lines, _ = run_c_host3(hosts, u3, 2000, {}, {"luff.rate.cmd": 0.5},
                                  ["luff.angle"], extra)
        assert r.returncode == 0 and lines[-1] == "done rc 0", r.stdout + r.stderr[-2000:]
        term = [ln.split() for ln in lines if ln.startswith("terminated ")]
        assert term and float(term[0][1]) == pytest.approx(k * H, abs=1e-12), lines
        assert term[0][2] == early


_SIMULATE = textwrap.dedent("""
    import json, sys
    import numpy as np
    from fmpy import simulate_fmu
    rows = [(0.0, 0.02), (3.0, 0.02), (3.0, np.nan), (10.0, np.nan)]
    sig = np.array(rows, dtype=[("time", float), ("slew.rate.cmd", float)])
    out = {}
    for key, path, kw in (("fmi2", sys.argv[1], {}), ("fmi3", sys.argv[2], {}),
                          ("fmi3-early", sys.argv[2], {"early_return_allowed": True})):
        res = simulate_fmu(path, stop_time=10.0, step_size=0.01, input=sig,
                           output=["slew.angle", "boom.head.deflection.z"], **kw)
        out[key] = {"time": res["time"].tolist(), "slew": res["slew.angle"].tolist(),
                    "defl": res["boom.head.deflection.z"].tolist()}
    print(json.dumps(out))
""")


def test_a_refusal_ends_fmpys_run_at_the_refusal_time(fmus, fmus3):
    """A slew command that turns NaN at 3 s: the model refuses the step from 3 s, fmi3DoStep
    says terminateSimulation with lastSuccessfulTime 3 s, and fmpy's simulate_fmu stops
    there: no step after it, the same samples as the FMI 2.0 FMU's run bitwise. fmpy places
    its last row at the end of the refused step (3.01 s; it reads lastSuccessfulTime only
    with earlyReturn) unless early returns are allowed: then at 3 s exactly, as for FMI 2.0.
    In a process of its own (a refusal that hung would hang it, not the test session)."""
    r = subprocess.run([sys.executable, "-c", _SIMULATE, str(fmus["Crane"]),
                        str(fmus3["Crane"])], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    two, three, early = out["fmi2"], out["fmi3"], out["fmi3-early"]
    assert two["time"][-2:] == [3.0, 3.0] and early["time"] == two["time"]
    assert three["time"][:-1] == two["time"][:-1] and three["time"][-1] == pytest.approx(3.01)
    for res in (three, early):
        assert res["slew"] == two["slew"] and res["defl"] == two["defl"]  # bitwise (json)
        assert all(math.isfinite(x) for x in res["slew"])


# --- fmpy: misuse, state ---------------------------------------------------------------------

class Fmu3:
    """fmpy's FMU3Slave on an extracted FMU, its messages kept."""

    def __init__(self, u, name="fmi3"):
        from fmpy.fmi3 import FMU3Slave

        self.md = u.md
        self.vr = {v.name: v.valueReference for v in u.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def log(env, status, category, message):
            self.log.append((status, message.decode()))

        self.fmu = FMU3Slave(guid=u.md.guid, unzipDirectory=str(u.dir),
                             modelIdentifier=u.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=True, logMessage=log)
        self.outputs = [self.vr[v.name] for v in u.md.modelVariables
                        if v.causality == "output" and v.type == "Float64"]

    def run(self, t0, n, inputs):
        for k in range(n):
            self.fmu.setFloat64([self.vr[i] for i in inputs], list(inputs.values()))
            _, terminate, _, last = self.fmu.doStep(t0 + k * H, H)
            assert not terminate and last == t0 + k * H + H
        return self.fmu.getFloat64(self.outputs)


def test_misuse_through_fmpy_is_fmi3_error_and_the_instance_lives_on(unzipped3):
    from fmpy.fmi1 import FMICallException

    f = Fmu3(unzipped3["Wind"])
    seed, speed = f.vr["seed"], f.vr["mean.speed"]
    calls = [lambda: f.fmu.doStep(0.0, H),                          # before initialisation
             lambda: f.fmu.getInt32([seed]),                        # a UInt64
             lambda: f.fmu.setFloat64([seed], [1.0]),
             lambda: f.fmu.setUInt64([speed], [3]),                 # a Float64
             lambda: f.fmu.setUInt64([seed], [2**40]),              # above its max
             lambda: f.fmu.getFloat64([123456]),
             lambda: f.fmu.enterEventMode(),
             lambda: f.fmu.enterStepMode()]
    for call in calls:
        with pytest.raises(FMICallException) as e:
            call()
        assert e.value.status == ERROR
    f.fmu.setUInt64([seed], [5])
    f.fmu.enterInitializationMode(startTime=0.0)
    f.fmu.exitInitializationMode()
    assert f.fmu.getUInt64([seed]) == [5]
    out = f.run(0.0, 10, {"head.height": 120.0, "payload.height": 60.0})
    assert all(math.isfinite(x) for x in out)
    errors = [m for s, m in f.log if s >= ERROR]
    assert len(errors) == len(calls) and not any("fmi2" in m for m in errors), errors
    f.fmu.terminate()
    f.fmu.freeInstance()


def test_fmu_state_round_trips_bitwise_through_bytes_into_another_instance(unzipped3):
    """Wind (a stochastic process: its state includes the noise's) at 1 s, serialized,
    deserialized into a second instance: both continue to the same bits."""
    u = unzipped3["Wind"]
    ins = {"head.height": 120.0, "payload.height": 60.0}
    a, b = Fmu3(u, "a"), Fmu3(u, "b")
    for f in (a, b):
        f.fmu.setFloat64([f.vr["onset.time"], f.vr["turbulence.intensity"]], [0.2, 0.15])
        f.fmu.setUInt64([f.vr["seed"]], [11])
        f.fmu.enterInitializationMode(startTime=0.0)
        f.fmu.exitInitializationMode()
    a.run(0.0, 100, ins)
    state = a.fmu.getFMUState()
    data = a.fmu.serializeFMUState(state)
    a.fmu.freeFMUState(state)
    later = a.run(1.0, 100, ins)
    state = b.fmu.deserializeFMUState(data)
    b.fmu.setFMUState(state)
    b.fmu.freeFMUState(state)
    assert b.run(1.0, 100, ins) == later
    assert len(set(later)) > 1
    for f in (a, b):
        f.fmu.terminate()
        f.fmu.freeInstance()


def test_crane_cosim_run_takes_the_fmi3_ssp(fmus3, tmp_path):
    from fmu_host import crane_cosim

    r = crane_cosim("run", "paper-slew-10t", "--ssp", fmus3["SSP"], "--stop", "1",
                    "--out", tmp_path, "--no-plots", "--no-progress", "--json")
    report = json.loads(r.stdout)
    assert report["ok"] if "ok" in report else True
    assert list(tmp_path.glob("*.csv"))


def test_fmi3_ssps_carry_the_fmi3_fmus(fmus3):
    for key, inside in (("SSP", ["Crane", "Wind"]), ("SSP1", ["CraneWind"])):
        with zipfile.ZipFile(fmus3[key]) as z:
            for n in inside:
                with zipfile.ZipFile(io.BytesIO(z.read(f"resources/{n}.fmu"))) as fmu:
                    md = ET.fromstring(fmu.read("modelDescription.xml"))
                assert md.get("fmiVersion") == "3.0", (key, n)
