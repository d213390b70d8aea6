"""The FMI 2.0 Co-Simulation state machine of the native layer (issue 12): calls out of
order, values that may not be set, statuses after refusals, status queries, FMU-state
round trips through the state machine. Real FMUs through fmpy's FMU2Slave; raw ctypes calls
where the status itself is under test (fmpy raises above fmi2Warning)."""

from __future__ import annotations

import ctypes
import math

import pytest
from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2PendingStatus, fmi2Terminated

from fmu_host import Slave

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
H = 0.01
P = ctypes.c_void_p
VR = ctypes.c_uint


class Raw:
    """The FMU's C functions with their status returned (no fmpy exception)."""

    def __init__(self, s: Slave):
        self.s, self.lib, self.c = s, s.fmu.dll, s.fmu.component

    def _arr(self, typ, xs):
        return (typ * len(xs))(*xs)

    def set_real(self, names_or_vrs, values):
        vrs = [self.s.vr[n] if isinstance(n, str) else n for n in names_or_vrs]
        f = self.lib.fmi2SetReal
        f.argtypes = [P, ctypes.POINTER(VR), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double)]
        return f(self.c, self._arr(VR, vrs), len(vrs), self._arr(ctypes.c_double, values))

    def set_integer(self, names, values):
        vrs = [self.s.vr[n] for n in names]
        f = self.lib.fmi2SetInteger
        f.argtypes = [P, ctypes.POINTER(VR), ctypes.c_size_t, ctypes.POINTER(ctypes.c_int)]
        return f(self.c, self._arr(VR, vrs), len(vrs), self._arr(ctypes.c_int, values))

    def get_real(self, names):
        vrs = [self.s.vr[n] if isinstance(n, str) else n for n in names]
        out = (ctypes.c_double * len(vrs))()
        f = self.lib.fmi2GetReal
        f.argtypes = [P, ctypes.POINTER(VR), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double)]
        return f(self.c, self._arr(VR, vrs), len(vrs), out), list(out)

    def do_step(self, t, h=H):
        f = self.lib.fmi2DoStep
        f.argtypes = [P, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        return f(self.c, t, h, 1)

    def simple(self, name):
        f = getattr(self.lib, name)
        f.argtypes = [P]
        return f(self.c)

    def status(self, fn, kind, ctype):
        f = getattr(self.lib, fn)
        f.argtypes = [P, ctypes.c_int, P]
        v = ctype()
        return f(self.c, kind, ctypes.cast(ctypes.byref(v), P)), v.value

    def setup(self, t0=0.0):
        f = self.lib.fmi2SetupExperiment
        f.argtypes = [P, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                      ctypes.c_double]
        return f(self.c, 0, 0.0, t0, 0, 0.0)


@pytest.fixture
def crane(fmus):
    s = Slave(fmus["Crane"], name="crane")
    yield s, Raw(s)
    s.fmu.freeInstance()


@pytest.fixture
def wind(fmus):
    s = Slave(fmus["Wind"], name="wind")
    yield s, Raw(s)
    s.fmu.freeInstance()


def last_error(s: Slave) -> str:
    return [m for st, m in s.log if st >= ERROR][-1]


def test_do_step_before_and_during_initialisation_is_an_error_without_traceback(crane):
    s, r = crane
    assert r.do_step(0.0) == ERROR
    assert last_error(s) == "fmi2DoStep is not allowed in state Instantiated"
    assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
    assert r.do_step(0.0) == ERROR
    assert last_error(s) == "fmi2DoStep is not allowed in state InitializationMode"
    assert r.simple("fmi2ExitInitializationMode") == OK
    assert r.do_step(0.0) == OK
    assert "Traceback" not in s.errors()


def test_calls_out_of_order_are_refused_and_change_nothing(crane):
    s, r = crane
    assert r.simple("fmi2ExitInitializationMode") == ERROR
    assert "fmi2ExitInitializationMode is not allowed in state Instantiated" in s.errors()
    assert r.simple("fmi2Terminate") == ERROR
    assert r.get_real(["slew.angle"])[0] == ERROR          # outputs only from initialisation
    s.init()
    assert r.setup() == ERROR                               # only when instantiated
    assert r.simple("fmi2EnterInitializationMode") == ERROR
    assert "fmi2EnterInitializationMode is not allowed in state StepComplete" in s.errors()
    assert r.do_step(0.0) == OK                             # still stepping normally


def test_after_terminate_do_step_and_set_are_errors(crane):
    s, r = crane
    s.init()
    assert r.do_step(0.0) == OK
    assert r.simple("fmi2Terminate") == OK
    assert r.do_step(H) == ERROR
    assert "fmi2DoStep is not allowed in state Terminated" in last_error(s)
    assert r.set_real(["slew.rate.cmd"], [0.1]) == ERROR
    assert "fmi2SetReal is not allowed in state Terminated" in last_error(s)
    status, values = r.get_real(["slew.rate.cmd", "slew.angle"])
    assert status == OK and values[0] == 0.0                # gets remain allowed
    assert r.simple("fmi2Reset") == OK                      # and a reset starts over
    s.init()
    assert r.do_step(0.0) == OK


def test_set_on_an_output_is_an_error_and_the_output_keeps_its_value(crane):
    s, r = crane
    s.init()
    before = r.get_real(["slew.angle"])[1][0]
    assert r.set_real(["slew.angle"], [1.0]) == ERROR
    assert "slew.angle (value reference" in last_error(s) and "is an output" in last_error(s)
    assert r.get_real(["slew.angle"])[1][0] == before


def test_fixed_parameter_after_initialisation_is_refused_and_a_state_round_trip_keeps_it(
        crane, fmus):
    """Before: fmi2OK, the new value read back, the model kept the old one until a
    get/set FMU-state round trip silently applied it."""
    s, r = crane
    s.init()
    assert r.set_real(["payload.mass"], [10e3]) == ERROR
    assert "payload.mass" in last_error(s) and "fixed parameter" in last_error(s)
    assert r.get_real(["payload.mass"])[1][0] == 50e3
    s.set({"luff.rate.cmd": 0.002})
    for k in range(50):
        assert r.do_step(k * H) == OK
    ref = s.out()
    state = s.fmu.getFMUstate()
    s.fmu.setFMUstate(state)
    s.fmu.freeFMUstate(state)
    assert s.out() == ref
    for k in range(50, 100):
        assert r.do_step(k * H) == OK
    plain = Slave(fmus["Crane"], name="plain")
    try:
        plain_r = Raw(plain)
        plain.init()
        plain.set({"luff.rate.cmd": 0.002})
        for k in range(100):
            assert plain_r.do_step(k * H) == OK
        assert plain.out() == s.out()                     # the refused set changed nothing
    finally:
        plain.fmu.freeInstance()


def test_a_set_with_one_bad_reference_writes_nothing(crane):
    s, r = crane
    s.init()
    assert r.set_real(["slew.rate.cmd", 4_000_000], [0.1, 0.2]) == ERROR
    assert "value reference 4000000 is not a variable of this FMU" in last_error(s)
    assert r.set_real(["slew.rate.cmd", "slew.angle"], [0.1, 0.2]) == ERROR
    assert r.set_real(["slew.rate.cmd", s.vr["rope.falls"]], [0.1, 3.0]) == ERROR
    assert "rope.falls" in last_error(s) and "Integer" in last_error(s)
    assert r.get_real(["slew.rate.cmd"])[1][0] == 0.0
    assert r.get_real([s.vr["rope.slack"]])[0] == ERROR     # a Boolean read as Real


def test_tunable_rules_inputs_settable_in_every_set_state(crane):
    s, r = crane
    assert r.set_real(["slew.rate.cmd", "payload.mass"], [0.0, 20e3]) == OK   # instantiated
    s.init()
    assert r.get_real(["payload.mass"])[1][0] == 20e3
    assert r.set_real(["slew.rate.cmd"], [0.01]) == OK


def test_a_refused_step_is_discard_with_terminated_true_and_the_last_good_time(crane):
    s, r = crane
    s.init()
    for k in range(3):
        assert r.do_step(k * H) == OK
    good = s.fmu.getFMUstate()
    assert r.status("fmi2GetBooleanStatus", fmi2Terminated, ctypes.c_int) == (OK, 0)
    s.set({"slew.rate.cmd": math.nan})
    assert r.do_step(3 * H) == DISCARD
    assert "slew.rate.cmd = nan" in s.errors()
    assert r.status("fmi2GetBooleanStatus", fmi2Terminated, ctypes.c_int) == (OK, 1)
    st, t_ok = r.status("fmi2GetRealStatus", fmi2LastSuccessfulTime, ctypes.c_double)
    assert st == OK and t_ok == pytest.approx(3 * H, abs=1e-15)
    assert r.status("fmi2GetStatus", 0, ctypes.c_int) == (OK, DISCARD)
    assert r.do_step(3 * H) == ERROR                         # no retry of a failed step
    assert "fmi2DoStep is not allowed in state StepFailed" in last_error(s)
    assert r.get_real(["slew.angle"])[0] == OK               # outputs of the last good point
    s.fmu.setFMUstate(good)                                  # a rewind makes it usable
    s.fmu.freeFMUstate(good)
    assert r.status("fmi2GetBooleanStatus", fmi2Terminated, ctypes.c_int) == (OK, 0)
    s.set({"slew.rate.cmd": 0.0})
    assert r.do_step(3 * H) == OK
    assert r.simple("fmi2Terminate") == OK


def test_status_queries_per_the_standard(crane):
    s, r = crane
    assert r.status("fmi2GetBooleanStatus", fmi2Terminated, ctypes.c_int)[0] == ERROR
    assert "fmi2GetBooleanStatus is not allowed in state Instantiated" in last_error(s)
    s.init()
    assert r.status("fmi2GetStatus", fmi2PendingStatus, ctypes.c_int)[0] == DISCARD
    assert r.status("fmi2GetIntegerStatus", fmi2Terminated, ctypes.c_int)[0] == DISCARD
    assert r.status("fmi2GetStringStatus", fmi2PendingStatus, P)[0] == DISCARD
    assert r.status("fmi2GetRealStatus", fmi2Terminated, ctypes.c_double)[0] == DISCARD
    assert r.status("fmi2GetBooleanStatus", fmi2LastSuccessfulTime, ctypes.c_int)[0] == DISCARD
    f = r.lib.fmi2GetBooleanStatus
    f.argtypes = [P, ctypes.c_int, P]
    assert f(r.c, fmi2Terminated, None) == ERROR              # no place for the value
    assert r.status("fmi2GetRealStatus", fmi2LastSuccessfulTime, ctypes.c_double) == (OK, 0.0)


def test_bad_step_arguments_are_errors_and_change_nothing(crane):
    s, r = crane
    s.init()
    for t, h in ((0.0, 0.0), (0.0, -H), (0.0, math.nan), (math.inf, H)):
        assert r.do_step(t, h) == ERROR
    assert "must be finite, the step size > 0" in last_error(s)
    assert r.do_step(0.0) == OK


def test_exit_initialisation_refused_is_the_error_state_then_terminate_or_reset(crane):
    s, r = crane
    assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
    assert r.set_real(["payload.mass"], [-5.0]) == OK
    assert r.simple("fmi2ExitInitializationMode") == ERROR
    assert "payload.mass" in s.errors() and "-5.0" in s.errors()
    assert r.do_step(0.0) == ERROR
    assert last_error(s) == "fmi2DoStep is not allowed in state Error"
    assert r.set_real(["payload.mass"], [10e3]) == ERROR
    assert r.get_real(["payload.mass"]) == (OK, [-5.0])
    assert r.simple("fmi2Reset") == OK                     # a fresh slave, corrected
    s.init(reals={"payload.mass": 10e3})
    assert r.do_step(0.0) == OK
    assert r.simple("fmi2Terminate") == OK


@pytest.mark.parametrize("name, value, shown", [
    ("boom.head.stiffness.x", 1e300, "1e+300"), ("payload.mass", 1e-300, "1e-300"),
    ("solver.max_step", 1e-12, "1e-12"), ("rope.stiffness", 1e300, "1e+300"),
    ("boom.head.mass", 1e-300, "1e-300"), ("boom.length", 1e9, "1000000000.0"),
    ("solver.max_step", 0.5, "0.5"),
])
def test_absurd_parameters_are_refused_at_exit_initialisation_by_name(crane, name, value, shown):
    """Before: accepted, then the first step was fmi2Discard with 'math domain error' and a
    traceback (stiffness, mass), or never returned (max_step)."""
    s, r = crane
    assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
    assert r.set_real([name], [value]) == OK
    assert r.simple("fmi2ExitInitializationMode") == ERROR
    err = s.errors()
    assert name in err and shown in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("name, value", [("wind.head.vel.x", math.nan),
                                         ("slew.rate.cmd", math.inf)])
def test_a_non_finite_input_set_in_initialisation_is_refused(crane, name, value):
    """Before: fmi2OK and NaN outputs."""
    s, r = crane
    assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
    assert r.set_real([name], [value]) == OK
    assert r.simple("fmi2ExitInitializationMode") == ERROR
    assert f"input {name} = {value!r}" in s.errors()


def test_wind_nan_height_in_initialisation_is_refused(wind):
    s, r = wind
    assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
    assert r.set_real(["mean.speed", "head.height"], [9.35, math.nan]) == OK
    assert r.simple("fmi2ExitInitializationMode") == ERROR
    assert "head.height" in s.errors() and "nan" in s.errors()


@pytest.mark.parametrize("fmu, name, value", [("Crane", "rope.falls", 0),
                                              ("Crane", "rope.falls", 65),
                                              ("Wind", "seed", -1)])
def test_out_of_range_integers_are_refused_by_name(fmus, fmu, name, value):
    s = Slave(fmus[fmu], name="ints")
    r = Raw(s)
    try:
        assert r.setup() == OK and r.simple("fmi2EnterInitializationMode") == OK
        assert r.set_integer([name], [value]) == OK
        assert r.simple("fmi2ExitInitializationMode") == ERROR
        assert name in s.errors() and str(value) in s.errors()
    finally:
        s.fmu.freeInstance()


def test_a_step_needing_too_many_sub_steps_is_refused_promptly(crane):
    """Before: doStep(0, 1e6) took about 1600 s."""
    s, r = crane
    s.init()
    assert r.do_step(0.0, 1e6) == DISCARD
    assert "RK4 sub-steps" in s.errors() and "100000" in s.errors()
    assert r.status("fmi2GetBooleanStatus", fmi2Terminated, ctypes.c_int) == (OK, 1)


def test_fmu_state_taken_before_initialisation_fits_only_there(crane):
    s, r = crane
    early = s.fmu.getFMUstate()                       # instantiated
    s.init()
    f = r.lib.fmi2SetFMUstate
    f.argtypes = [P, P]
    assert f(r.c, early) == ERROR
    assert "taken in state Instantiated" in last_error(s)
    s.fmu.freeFMUstate(early)
    assert r.do_step(0.0) == OK
