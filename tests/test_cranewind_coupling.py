"""The coupling of CraneWind.fmu (:mod:`cranewind_fmu.coupling`, no FMI) against the two
models stepped separately by the master's own fixed-step Jacobi algorithm
(:class:`crane_cosim.engine.algorithm.FixedStepJacobi` with pure-Python slaves), coupled by
the connections read from ``ssp/SystemStructure.ssd``: bitwise equal at every step."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from crane_cosim.engine.algorithm import FixedStepJacobi
from crane_cosim.engine.slaves import PythonSlave
from crane_cosim.engine.system import Connection
from crane_fmu.parameters import CraneParameters
from crane_fmu.simulator import OUTPUT_NAMES as CRANE_OUT
from crane_fmu.simulator import CraneSimulator
from cranewind_fmu.coupling import CONNECTIONS, CraneWindCoupling, steps_in
from wind_fmu.model import OUTPUT_NAMES as WIND_OUT
from wind_fmu.model import WindModel
from wind_fmu.parameters import WindParameters

ROOT = Path(__file__).resolve().parents[1]
SSD = ROOT / "ssp" / "SystemStructure.ssd"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
CMDS = ("slew.rate.cmd", "luff.rate.cmd", "hoist.rate.cmd")
WIND_IN = ("wind.head.vel.x", "wind.head.vel.y", "wind.payload.vel.x", "wind.payload.vel.y")


def ssd_connections():
    root = ET.parse(SSD).getroot()
    return [(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
             c.get("endConnector")) for c in root.iterfind(".//ssd:Connection", NS)]


def test_connections_are_the_ssds():
    assert list(CONNECTIONS) == ssd_connections()


def test_steps_in():
    assert steps_in(0.01, 0.01) == 1
    assert steps_in(0.05, 0.01) == 5
    assert steps_in(0.1, 0.01) == 10
    assert steps_in(0.015, 0.01) is None
    assert steps_in(0.005, 0.01) is None


def separate(crane_p, wind_p, h, t0):
    """Crane and wind as two pure-Python slaves of the master's algorithm."""
    held = {}

    def crane0(inputs, params):
        sim = CraneSimulator(crane_p)
        sim.initialize(wind=[inputs[n] for n in WIND_IN], time=t0)
        held["crane"] = sim
        return dict(zip(CRANE_OUT[:-1], sim.output_values()[:-1]))

    def crane_step(t, hh, inputs):
        sim = held["crane"]
        sim.step(t, hh, [inputs[n] for n in CMDS], [inputs[n] for n in WIND_IN])
        return dict(zip(CRANE_OUT[:-1], sim.output_values()[:-1]))

    def wind0(inputs, params):
        m = WindModel(wind_p, inputs["head.height"], inputs["payload.height"])
        held["wind"] = m
        return dict(zip(WIND_OUT, m.advance(t0)))

    def wind_step(t, hh, inputs):
        m = held["wind"]
        m.set_heights(inputs["head.height"], inputs["payload.height"])
        return dict(zip(WIND_OUT, m.advance(t + hh)))

    crane = PythonSlave("crane", {n: 0.0 for n in CMDS + WIND_IN},
                        {n: 0.0 for n in CRANE_OUT[:-1]}, crane_step, crane0)
    wind = PythonSlave("wind", {"head.height": 0.0, "payload.height": 0.0},
                       {n: 0.0 for n in WIND_OUT}, wind_step, wind0)
    conns = [Connection(*c) for c in ssd_connections()]
    return FixedStepJacobi({"wind": wind, "crane": crane}, conns, h, t0), held


class Commands:
    """A slew command from 0.2 s on (a source manipulator)."""

    def __init__(self, rate):
        self.rate = rate

    def inputs(self):
        return [("crane", "slew.rate.cmd")]

    def values(self, t, h):
        return [self.rate if t + h > 0.2 else 0.0]


@pytest.mark.parametrize("onset", [0.0, 0.5], ids=["wind-at-start", "onset-0.5s"])
def test_coupling_equals_the_masters_jacobi_of_the_two_models(onset):
    crane_p = CraneParameters(payload_mass=10e3)
    wind_p = WindParameters(mean_speed=9.35, turbulence_intensity=0.15, onset_time=onset)
    h, t0, n = 0.01, 0.0, 300
    algo, held = separate(crane_p, wind_p, h, t0)
    algo.add_manipulator(Commands(0.03))
    algo.initialize()
    coupled = CraneWindCoupling(lambda: CraneSimulator(crane_p),
                                lambda zh, zp: WindModel(wind_p, zh, zp), h)
    coupled.start(t0)

    def same():
        assert coupled.crane.output_values() == held["crane"].output_values()
        assert list(coupled.wind_out) == list(held["wind"].outputs)
        assert coupled.crane.get_state() == held["crane"].get_state()
        assert tuple(coupled.wind.get_state()) == tuple(held["wind"].get_state())

    same()
    for _ in range(n):
        t = algo.t0 + algo.k * algo.h
        algo.step()
        coupled.step([0.03 if t + h > 0.2 else 0.0, 0.0, 0.0])
        same()
    assert abs(coupled.crane.output_dict()["payload.swing.y"]) > 1e-4
    assert coupled.wind_out[0] != 0.0


def test_advance_holds_the_commands_and_is_all_or_nothing():
    crane_p = CraneParameters(payload_mass=10e3)
    wind_p = WindParameters(mean_speed=9.35, turbulence_intensity=0.15, onset_time=0.0)

    def make():
        c = CraneWindCoupling(lambda: CraneSimulator(crane_p),
                              lambda zh, zp: WindModel(wind_p, zh, zp), 0.01)
        c.start(0.0)
        return c

    a, b = make(), make()
    for _ in range(20):
        a.advance(5, [0.03, 0.0, 0.0])
        for _ in range(5):
            b.step([0.03, 0.0, 0.0])
        assert a.get_state() == b.get_state()
    snap = a.get_state()
    from crane_cosim_fmi.component import Refusal

    with pytest.raises(Refusal, match="^crane: "):
        a.advance(5, [0.03, float("nan"), 0.0])
    assert a.get_state() == snap


def test_the_coupling_imports_no_fmi_code():
    code = ("import sys, cranewind_fmu.coupling, cranewind_fmu.interface; "
            "bad = [m for m in ('pythonfmu', 'fmpy', 'crane_cosim') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def test_scenario_names_in_a_one_component_system():
    """app/names.py: unchanged where the component exists (the two-component system),
    prefixed with the one component's name otherwise."""
    from crane_cosim.app.names import system_name

    two = ["wind", "crane"]
    for n in ("crane.slew.rate.cmd", "wind.seed", "slew.rate.cmd"):
        assert system_name(n, two) == n
    one = ["cranewind"]
    assert system_name("crane.slew.rate.cmd", one) == "cranewind.crane.slew.rate.cmd"
    assert system_name("wind.seed", one) == "cranewind.wind.seed"
    assert system_name("cranewind.crane.payload.mass", one) == "cranewind.crane.payload.mass"
