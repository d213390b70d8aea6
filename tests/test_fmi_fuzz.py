"""Property-based fuzz of FMI 2.0 call sequences on both FMUs (issue 12).

Hypothesis draws random sequences of calls and values (lifecycle calls in any order, sets of
inputs, fixed parameters, outputs, unknown references and the wrong type, NaN, infinities
and absurd values, steps of every size, FMU states saved, restored, freed twice and
(de)serialized, garbage bytes, status queries). A worker subprocess executes each sequence on
a fresh instance through the raw C API and answers with the statuses; every answer has a
timeout, so a crash or a hang fails the test (with the shrunk sequence). Here a model of
the FMI 2.0 state machine checks every status: a call not allowed in the state, or an
invalid reference, is fmi2Error and changes nothing; where the outcome depends on the
model (a step, an exit from initialisation) the status must be one of the allowed ones and
the model follows it. After every sequence the worker runs a valid reference run on a new
instance in the same process, which must be bitwise equal to the same run in a fresh
process.
"""

from __future__ import annotations

import json
import math
import select
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmu_host import ROOT

OK, DISCARD, ERROR = 0, 2, 3
TIMEOUT = 60.0

# states and the masks of the native layer's state machine, restated from FMI 2.0
I, N, C, F, T, E = "Instantiated", "InitializationMode", "StepComplete", "StepFailed", \
    "Terminated", "Error"
ALL = {I, N, C, F, T, E}
MASK = {"setup": {I}, "enter": {I}, "exit": {N}, "terminate": {C, F, E}, "reset": ALL,
        "get": {N, C, F, T, E}, "set": {I, N, C}, "step": {C},
        "status": {C, F, T, E}}

CASES = {
    "Crane": dict(
        reals={"slew.rate.cmd": "input", "luff.rate.cmd": "input", "wind.head.vel.x": "input",
               "payload.mass": "fixed", "solver.max_step": "fixed", "slew.angle": "output",
               "rope.tension": "output"},
        ints={"rope.falls": "fixed"},
        real_values=[0.0, 0.01, -0.02, 0.5, 1e-3, 1e300, -1e300, 1e-300, math.nan, math.inf],
        int_values=[0, 1, 8, 65, -2**31],
        reference=dict(params={"payload.mass": 10e3}, inputs={"slew.rate.cmd": 0.03}),
    ),
    "Wind": dict(
        reals={"head.height": "input", "payload.height": "input", "mean.speed": "fixed",
               "onset.time": "fixed", "head.speed": "output", "payload.vel.x": "output"},
        ints={"seed": "fixed"},
        real_values=[0.0, 9.35, 120.0, -5.0, 1e9, 1e300, 1e-300, math.nan, -math.inf],
        int_values=[0, 7, -1, 2**31 - 1],
        reference=dict(params={"mean.speed": 9.35, "onset.time": 0.0},
                       inputs={"head.height": 120.0, "payload.height": 60.0}),
    ),
}
STEPS = [0.01, 0.05, 1.0, 1e6, 0.0, -0.01, math.nan]
START_TIMES = [0.0, 2.5, 1e9, math.nan]

_WORKER = r'''
import ctypes, json, math, sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

path = sys.argv[1]
d = str(extract(path, unzipdir=tempfile.mkdtemp(prefix="fuzz_")))
md = read_model_description(d)
vr = {v.name: v.valueReference for v in md.modelVariables}
outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
lib = ctypes.CDLL(f"{d}/binaries/linux64/{md.coSimulation.modelIdentifier}.so")
P, D, U, Z, Iv = ctypes.c_void_p, ctypes.c_double, ctypes.c_uint, ctypes.c_size_t, ctypes.c_int
lib.fmi2Instantiate.restype = P
lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, Iv, ctypes.c_char_p, ctypes.c_char_p, P, Iv, Iv]
for n in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
          "fmi2Reset", "fmi2FreeInstance"):
    getattr(lib, n).argtypes = [P]
lib.fmi2SetupExperiment.argtypes = [P, Iv, D, D, Iv, D]
lib.fmi2SetReal.argtypes = lib.fmi2GetReal.argtypes = [P, ctypes.POINTER(U), Z, ctypes.POINTER(D)]
lib.fmi2SetInteger.argtypes = [P, ctypes.POINTER(U), Z, ctypes.POINTER(Iv)]
lib.fmi2DoStep.argtypes = [P, D, D, Iv]
lib.fmi2GetFMUstate.argtypes = lib.fmi2FreeFMUstate.argtypes = [P, ctypes.POINTER(P)]
lib.fmi2SetFMUstate.argtypes = [P, P]
lib.fmi2SerializedFMUstateSize.argtypes = [P, P, ctypes.POINTER(Z)]
lib.fmi2SerializeFMUstate.argtypes = [P, P, ctypes.c_char_p, Z]
lib.fmi2DeSerializeFMUstate.argtypes = [P, ctypes.c_char_p, Z, ctypes.POINTER(P)]
lib.fmi2GetBooleanStatus.argtypes = lib.fmi2GetRealStatus.argtypes = [P, Iv, P]
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(lambda *a: None)
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(ctypes.byref(cb))
uri = ("file://" + d + "/resources").encode()

def new():
    c = lib.fmi2Instantiate(b"fuzz", 1, md.guid.encode(), uri,
                            ctypes.cast(ctypes.byref(cb), P), 0, 0)
    assert c
    return c

def ref(name):
    return vr[name] if isinstance(name, str) else name

def run(c, ops):
    statuses, states, t = [], [], 0.0
    for op in ops:
        k = op[0]
        if k == "setup":
            s = lib.fmi2SetupExperiment(c, 0, 0.0, op[1], 0, 0.0)
            if s == 0: t = op[1]
        elif k in ("enter", "exit", "terminate", "reset"):
            s = getattr(lib, {"enter": "fmi2EnterInitializationMode",
                              "exit": "fmi2ExitInitializationMode",
                              "terminate": "fmi2Terminate", "reset": "fmi2Reset"}[k])(c)
            if k == "reset" and s == 0: t = 0.0
        elif k == "set_real":
            s = lib.fmi2SetReal(c, (U * 1)(ref(op[1])), 1, (D * 1)(op[2]))
        elif k == "set_two":                      # a good reference and then op[1]
            s = lib.fmi2SetReal(c, (U * 2)(ref(op[3]), ref(op[1])), 2, (D * 2)(0.0, op[2]))
        elif k == "set_int":
            s = lib.fmi2SetInteger(c, (U * 1)(ref(op[1])), 1, (Iv * 1)(op[2]))
        elif k == "get_real":
            s = lib.fmi2GetReal(c, (U * 1)(ref(op[1])), 1, (D * 1)())
        elif k == "step":
            s = lib.fmi2DoStep(c, t, op[1], 1)
            if s == 0: t += op[1]
        elif k == "get_state":
            p = P()
            s = lib.fmi2GetFMUstate(c, ctypes.byref(p))
            if s == 0: states.append([p.value, t])
        elif k in ("set_state", "free_state", "roundtrip"):
            if not states:
                statuses.append(None); continue
            p, ts = states[op[1] % len(states)]
            if k == "set_state":
                s = lib.fmi2SetFMUstate(c, p)
                if s == 0: t = ts
            elif k == "free_state":
                q = P(p)
                s = lib.fmi2FreeFMUstate(c, ctypes.byref(q))   # a copy: the list keeps p
            else:
                size = Z()
                s = lib.fmi2SerializedFMUstateSize(c, p, ctypes.byref(size))
                if s == 0:
                    buf = ctypes.create_string_buffer(size.value)
                    s = lib.fmi2SerializeFMUstate(c, p, buf, size.value)
                    if s == 0:
                        q = P()
                        s = lib.fmi2DeSerializeFMUstate(c, buf.raw, size.value, ctypes.byref(q))
                        if s == 0: states.append([q.value, ts])
        elif k == "garbage":
            q = P()
            data = bytes(op[1])
            s = lib.fmi2DeSerializeFMUstate(c, data, len(data), ctypes.byref(q))
        elif k == "terminated":
            v = Iv(-1)
            s = lib.fmi2GetBooleanStatus(c, 3, ctypes.cast(ctypes.byref(v), P))
            s = [s, v.value]
        elif k == "last_time":
            v = D(math.nan)
            s = lib.fmi2GetRealStatus(c, 2, ctypes.cast(ctypes.byref(v), P))
        statuses.append(s)
    for p, _ in states:                              # free what is left (freed ones: 3)
        q = P(p)
        lib.fmi2FreeFMUstate(c, ctypes.byref(q))
    return statuses

def reference_run(spec):
    c = new()
    lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
    lib.fmi2EnterInitializationMode(c)
    for name, value in spec["params"].items():
        assert lib.fmi2SetReal(c, (U * 1)(vr[name]), 1, (D * 1)(value)) == 0
    assert lib.fmi2ExitInitializationMode(c) == 0
    ins = [vr[n] for n in spec["inputs"]]
    rows = []
    for k in range(100):
        values = (D * len(ins))(*spec["inputs"].values())
        assert lib.fmi2SetReal(c, (U * len(ins))(*ins), len(ins), values) == 0
        assert lib.fmi2DoStep(c, k * 0.01, 0.01, 1) == 0
        o = (D * len(outs))()
        assert lib.fmi2GetReal(c, (U * len(outs))(*outs), len(outs), o) == 0
        rows.append([x.hex() for x in o])
    lib.fmi2Terminate(c)
    lib.fmi2FreeInstance(c)
    return rows

print("ready", flush=True)
for line in sys.stdin:
    msg = json.loads(line)
    if msg["cmd"] == "reference":
        print(json.dumps(reference_run(msg["spec"])), flush=True)
        continue
    c = new()
    statuses = run(c, msg["ops"])
    lib.fmi2FreeInstance(c)
    if msg.get("double_free"):
        lib.fmi2FreeInstance(c)                      # refused, never a crash
    print(json.dumps({"statuses": statuses, "reference": reference_run(msg["spec"])}), flush=True)
import shutil
shutil.rmtree(d, ignore_errors=True)
'''


class Worker:
    """The worker subprocess: one JSON line per request, each answer within TIMEOUT."""

    def __init__(self, fmu):
        self.fmu = fmu
        self.p = subprocess.Popen([sys.executable, "-c", _WORKER, str(fmu)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, cwd=str(ROOT / "tests"))
        assert self._read() == "ready"

    def _read(self) -> str:
        ready, _, _ = select.select([self.p.stdout], [], [], TIMEOUT)
        if not ready:
            self.p.kill()
            pytest.fail(f"the FMU worker hung (no answer within {TIMEOUT} s)")
        line = self.p.stdout.readline()
        if not line:
            err = self.p.stderr.read()[-3000:]
            code = self.p.wait(timeout=10)
            pytest.fail(f"the FMU worker died (exit code {code}):\n{err}")
        return line.strip()

    def ask(self, msg):
        self.p.stdin.write(json.dumps(msg) + "\n")
        self.p.stdin.flush()
        return json.loads(self._read())

    def close(self):
        self.p.stdin.close()                 # the worker ends its loop and cleans up
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(timeout=10)
        self.p.stdout.close()
        self.p.stderr.close()


def ops_strategy(case):
    reals = list(case["reals"])
    ints = list(case["ints"])
    real_v = st.sampled_from(case["real_values"])
    target = st.one_of(st.sampled_from(reals + ints), st.just(10**6))
    return st.lists(st.one_of(
        st.tuples(st.just("setup"), st.sampled_from(START_TIMES)),
        st.tuples(st.sampled_from(["enter", "exit", "terminate", "reset", "get_state",
                                   "terminated", "last_time"])),
        st.tuples(st.just("enter")), st.tuples(st.just("exit")),   # the usual path, often
        st.tuples(st.just("set_real"), target, real_v),
        st.tuples(st.just("set_two"), target, real_v, st.sampled_from(reals)),
        st.tuples(st.just("set_int"), st.sampled_from(ints + reals[:1]),
                  st.sampled_from(case["int_values"])),
        st.tuples(st.just("get_real"), target),
        st.tuples(st.just("step"), st.sampled_from(STEPS)),
        st.tuples(st.just("step"), st.just(0.01)),
        st.tuples(st.sampled_from(["set_state", "free_state", "roundtrip"]),
                  st.integers(0, 3)),
        st.tuples(st.just("garbage"), st.lists(st.integers(0, 255), max_size=48)),
    ), max_size=30)


class Model:
    """The FMI 2.0 state machine as the native layer implements it."""

    def __init__(self, case):
        self.case = case
        self.state = I
        self.terminated = False
        self.states: list[dict] = []          # saved FMU states: {"tag", "term", "freed"}

    def kind(self, name):
        if name in self.case["reals"]:
            return "Real", self.case["reals"][name]
        if name in self.case["ints"]:
            return "Integer", self.case["ints"][name]
        return None, None

    def settable(self, name, typ):
        t, caus = self.kind(name)
        if t != typ or caus == "output":
            return False
        return not (caus == "fixed" and self.state not in (I, N))

    def check(self, op, got, where):
        k = op[0]
        s = self.state

        def expect(allowed, then=None):
            assert got in allowed, f"{where}: {op} in state {s} gave {got}, expected {allowed}"
            if then:
                then(got)

        def move(new):
            self.state = new

        if k == "setup":
            if s not in MASK["setup"] or math.isnan(op[1]):
                return expect({ERROR})
            return expect({OK})
        if k in ("enter", "exit", "terminate", "reset"):
            if s not in MASK[k]:
                return expect({ERROR})
            if k == "enter":
                return expect({OK}, lambda g: move(N))
            if k == "exit":
                return expect({OK, ERROR}, lambda g: move(C if g == OK else E))
            if k == "terminate":
                return expect({OK}, lambda g: move(T))
            self.terminated = False
            return expect({OK}, lambda g: move(I))
        if k in ("set_real", "set_two", "set_int"):
            typ = "Integer" if k == "set_int" else "Real"
            ok = s in MASK["set"] and self.settable(op[1], typ) and (
                k != "set_two" or self.settable(op[3], "Real"))
            return expect({OK} if ok else {ERROR})
        if k == "get_real":
            ok = s in MASK["get"] and self.kind(op[1])[0] == "Real"
            return expect({OK} if ok else {ERROR})
        if k == "step":
            h = op[1]
            if s not in MASK["step"] or not (h > 0 and math.isfinite(h)):
                return expect({ERROR})

            def stepped(g):
                if g == DISCARD:
                    self.state, self.terminated = F, True
            return expect({OK, DISCARD}, stepped)
        if k == "get_state":
            self.states.append({"tag": s, "term": self.terminated, "freed": False})
            return expect({OK})
        if k in ("set_state", "free_state", "roundtrip"):
            if not self.states:
                return expect({None})
            saved = self.states[op[1] % len(self.states)]
            if saved["freed"]:
                return expect({ERROR})
            if k == "free_state":
                saved["freed"] = True
                return expect({OK})
            if k == "roundtrip":
                self.states.append(dict(saved))
                return expect({OK})
            pre = {I, N}
            fits = saved["tag"] == s if saved["tag"] in pre else s not in pre
            if not fits:
                return expect({ERROR})

            def restored(g):
                self.state, self.terminated = saved["tag"], saved["term"]
            return expect({OK}, restored)
        if k == "garbage":
            return expect({ERROR})
        if k == "terminated":
            if s not in MASK["status"]:
                assert got[0] == ERROR, f"{where}: fmi2GetBooleanStatus in {s} gave {got}"
                return None
            assert got == [OK, int(self.terminated)], f"{where}: fmi2Terminated {got} in {s}"
            return None
        if k == "last_time":
            return expect({OK} if s in MASK["status"] else {ERROR})
        raise AssertionError(op)


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_random_fmi_call_sequences(fmus, name):
    case = CASES[name]
    fresh = Worker(fmus[name])                          # the reference run, fresh process
    try:
        reference = fresh.ask({"cmd": "reference", "spec": case["reference"]})
    finally:
        fresh.close()
    worker = {"w": Worker(fmus[name])}
    seen = {"n": 0}

    @settings(max_examples=50, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(ops=ops_strategy(case), double_free=st.booleans())
    def run(ops, double_free):
        seen["n"] += 1
        if worker["w"] is None or worker["w"].p.poll() is not None:
            worker["w"] = Worker(fmus[name])
        try:
            got = worker["w"].ask({"cmd": "run", "ops": ops, "spec": case["reference"],
                                   "double_free": double_free})
        except BaseException:
            worker["w"] = None                          # a new worker for the next example
            raise
        model = Model(case)
        assert len(got["statuses"]) == len(ops)
        for i, (op, status) in enumerate(zip(ops, got["statuses"])):
            model.check(op, status, f"call {i}")
        assert got["reference"] == reference, "a valid run after the sequence differs"

    try:
        run()
    finally:
        if worker["w"] is not None:
            worker["w"].close()
    print(name, "sequences run:", seen["n"])
    assert seen["n"] >= 50
