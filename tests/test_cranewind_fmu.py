"""CraneWind.fmu (the crane and the wind coupled in one FMU, docs/cranewind.md) against the
two-FMU system run by the project's master, and in other hosts.

Bitwise: stepped at 10 ms, its outputs are those of ``crane-cosim run`` on CraneWind.ssp at
10 ms at every step (paper-slew-50t; paper-wind-10t past the wind's onset, turbulence on);
stepped at 50 ms with ``coupling.step`` = 10 ms, those of the same run at every 50 ms point
when the master's drive is held over each 50 ms (the master samples a drive profile at the
end of each of its steps: the FMU gets the value at the end of each 50 ms step). The same
numbers in fmpy's ``simulate_fmu``, libcosim and the C host; state save / restore /
serialize mid-gust bitwise; a step that is not a multiple of ``coupling.step`` is
fmi2Error naming both steps.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

from fmu_host import Slave, crane_cosim

H = 0.01
CRANE_TABLE = "crane_fmu.interface"
WIND_TABLE = "wind_fmu.interface"


def outputs_of(path):
    md = read_model_description(str(path))
    return [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def ssp_parameters(ssp, pset):
    """The parameter set of the two-component SSP as CraneWind.fmu's names."""
    from crane_cosim.engine.system import load_system

    system = load_system(ssp)
    try:
        return {f"{c}.{k}": v for c, vals in system.parameters(pset).items()
                for k, v in vals.items()}
    finally:
        system.close()


def open_cranewind(path, params, name="cranewind", t0=0.0, coupling=None, command=0.0):
    s = Slave(path, name=name)
    reals = {k: float(v) for k, v in params.items() if k != "wind.seed"}
    if coupling is not None:
        reals["coupling.step"] = coupling
    ints = {"wind.seed": int(params["wind.seed"])} if "wind.seed" in params else {}
    return s.init(t0, reals=reals, ints=ints, inputs={"crane.slew.rate.cmd": command})


def master_run(ssp, scenario, stop, columns, drives=None, output_interval=H):
    from crane_cosim.app.run import run

    res = run(scenario, ssp=ssp, stop_time=stop, step=H, output_interval=output_interval,
              out_dir=None, record=columns, drives=drives, progress=False).raise_for_error()
    return res.data


CASES = {   # scenario: stop time (paper-wind-10t: the wind blows from 100 s, the slew at 104 s)
    "paper-slew-50t": 20.0,
    "paper-wind-10t": 110.0,
}


@pytest.mark.parametrize("scenario", list(CASES))
def test_stepped_at_10ms_it_is_the_two_fmu_ssp_run_bitwise(fmus, scenario):
    from crane_cosim.app.profiles import parse_profile
    from crane_cosim.app.scenarios import get_scenario

    sc = get_scenario(scenario)
    stop = CASES[scenario]
    outs = outputs_of(fmus["CraneWind"])
    ref = master_run(fmus["SSP"], scenario, stop, outs)
    n = round(stop / H)
    assert len(ref["time"]) == n + 1
    params = ssp_parameters(fmus["SSP"], sc.parameter_set)
    profile = parse_profile(sc.drives["slew.rate.cmd"])
    s = open_cranewind(fmus["CraneWind"], params, command=profile(0.0))
    try:
        rows = [s.get(*outs)]
        for k in range(n):
            t = 0.0 + k * H
            s.set({"crane.slew.rate.cmd": profile(t + H)})     # as the master: at the end
            s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
            rows.append(s.get(*outs))
        assert s.errors() == ""
    finally:
        s.close()
    got = np.array(rows)
    want = np.column_stack([ref[c] for c in outs])
    bad = [(c, int(np.argmax(got[:, i] != want[:, i]))) for i, c in enumerate(outs)
           if not np.array_equal(got[:, i], want[:, i])]
    assert not bad, f"first differing step per output: {bad}"
    if scenario == "paper-wind-10t":           # the wind blew, turbulent, and moved the crane
        w = got[:, outs.index("wind.head.speed")]
        assert w[-1] > 5 and np.std(w[-500:]) > 0.05
        assert np.any(got[-500:, outs.index("crane.payload.swing.x")] != 0.0)


def test_stepped_at_50ms_it_is_the_ssp_run_at_every_50ms_point(fmus):
    from crane_cosim.app.profiles import parse_profile

    scenario, stop, H5 = "paper-wind-10t", 110.0, 0.05
    outs = outputs_of(fmus["CraneWind"])
    profile = parse_profile("paper2")

    def held(tt):
        """The master's step [k h, k h + h] gets held(k h + h): the value the FMU's 50 ms step
        holding it gets, profile at the end of that 50 ms step."""
        k = round(tt / H) - 1                       # the master's step index
        return profile(0.0 + (k // 5) * H5 + H5)

    ref = master_run(fmus["SSP"], scenario, stop, outs, drives={"slew.rate.cmd": held},
                     output_interval=H5)
    params = ssp_parameters(fmus["SSP"], "paper-wind-10t")
    s = open_cranewind(fmus["CraneWind"], params, coupling=H, command=profile(0.0))
    n = round(stop / H5)
    try:
        rows = [s.get(*outs)]
        for k in range(n):
            t = 0.0 + k * H5
            s.set({"crane.slew.rate.cmd": profile(t + H5)})
            s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H5)
            rows.append(s.get(*outs))
        assert s.errors() == ""
    finally:
        s.close()
    got = np.array(rows)
    want = np.column_stack([ref[c] for c in outs])
    assert got.shape == want.shape
    bad = [c for i, c in enumerate(outs) if not np.array_equal(got[:, i], want[:, i])]
    assert not bad
    assert abs(got[-1, outs.index("crane.slew.angle")]) > 0.01


def test_a_step_that_is_not_a_multiple_is_an_error_naming_both_steps(fmus):
    s = open_cranewind(fmus["CraneWind"], {}, coupling=0.01)
    try:
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.02)
        before = s.out()
        with pytest.raises(FMICallException) as e:
            s.fmu.doStep(currentCommunicationPoint=0.02, communicationStepSize=0.015)
        assert "fmi2Error" in str(e.value) or e.value.status == 3
        msg = s.errors()
        assert "0.015" in msg and "coupling.step = 0.01" in msg, msg
        assert s.out() == before                 # unchanged; a valid step goes on
        s.fmu.doStep(currentCommunicationPoint=0.02, communicationStepSize=0.03)
    finally:
        s.close()


def test_a_refusal_names_the_model_and_ends_the_run(fmus):
    from fmpy.fmi2 import fmi2Terminated

    s = open_cranewind(fmus["CraneWind"], {}, coupling=0.01)
    try:
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.05)
        s.set({"crane.luff.rate.cmd": 50.0})           # drives the boom past 90 deg
        with pytest.raises(FMICallException):
            s.fmu.doStep(currentCommunicationPoint=0.05, communicationStepSize=0.05)
        assert "refused: crane: " in s.errors(), s.errors()
        assert s.fmu.getBooleanStatus(fmi2Terminated)
        from fmpy.fmi2 import fmi2LastSuccessfulTime

        assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.05)
    finally:
        s.close()


def test_bad_parameters_are_refused_with_the_model_named(fmus):
    s = Slave(fmus["CraneWind"], name="bad")
    try:
        f = s.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([s.vr["crane.payload.mass"], s.vr["wind.mean.speed"]], [-1.0, -3.0])
        with pytest.raises(FMICallException):
            f.exitInitializationMode()
        msg = s.errors()
        assert "crane: payload" in msg and "wind: mean" in msg, msg
    finally:
        s.fmu.freeInstance()


def test_state_round_trips_bitwise_mid_gust(fmus):
    params = {"wind.mean.speed": 9.35, "wind.turbulence.intensity": 0.15,
              "wind.onset.time": 0.5, "crane.payload.mass": 10e3}
    outs = outputs_of(fmus["CraneWind"])

    def run_from(s, k0, n, h=0.05):
        rows = []
        for k in range(k0, k0 + n):
            s.set({"crane.slew.rate.cmd": 0.03})
            s.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            rows.append(s.get(*outs))
        return rows

    a = open_cranewind(fmus["CraneWind"], params, name="a")
    b = open_cranewind(fmus["CraneWind"], params, name="b")
    try:
        run_from(a, 0, 40)                             # 2 s: 1.5 s into the gusts
        state = a.fmu.getFMUstate()
        data = a.fmu.serializeFMUstate(state)
        first = run_from(a, 40, 40)
        a.fmu.setFMUstate(state)
        assert run_from(a, 40, 40) == first
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(data))
        assert run_from(b, 40, 40) == first
        assert len({r[outs.index("wind.head.speed")] for r in first}) > 30   # turbulent
        a.fmu.freeFMUstate(state)
        assert a.errors() == "" and b.errors() == ""
    finally:
        a.close()
        b.close()


def test_it_validates_and_carries_the_two_tables(fmus):
    import importlib

    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus["CraneWind"])) == []
    md = read_model_description(str(fmus["CraneWind"]))
    assert md.coSimulation.modelIdentifier == "CraneWind"
    got = {v.name: v for v in md.modelVariables}
    for prefix, module in (("crane", CRANE_TABLE), ("wind", WIND_TABLE)):
        table = importlib.import_module(module)
        for row in table.PARAMETERS + table.OUTPUTS:
            v = got[f"{prefix}.{row.name}"]
            assert (v.causality, v.type, v.unit, v.description) == \
                (row.causality, row.type, row.unit, row.description)
    assert [n for n, v in got.items() if v.causality == "input"] == \
        ["crane.slew.rate.cmd", "crane.luff.rate.cmd", "crane.hoist.rate.cmd"]
    assert got["coupling.step"].start == "0.01" or float(got["coupling.step"].start) == 0.01


def test_beside_cranefmu_in_one_process_the_crane_is_the_same(fmus):
    """Crane.fmu and CraneWind.fmu in one fmpy process (they bundle the same crane_fmu):
    without wind the coupled crane is Crane.fmu's, bitwise."""
    crane = Slave(fmus["Crane"], name="crane").init(reals={"payload.mass": 10e3})
    cw = open_cranewind(fmus["CraneWind"], {"crane.payload.mass": 10e3,
                                            "wind.mean.speed": 0.0})    # (default: 10 m/s)
    names = [n for n in crane.outputs]
    try:
        for k in range(200):
            u = 0.03 if k >= 20 else 0.0
            crane.set({"slew.rate.cmd": u})
            cw.set({"crane.slew.rate.cmd": u})
            crane.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            cw.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            assert crane.get(*names) == cw.get(*[f"crane.{n}" for n in names])
    finally:
        crane.close()
        cw.close()


# --- other hosts ---------------------------------------------------------------------------

HOST_PARAMS = {"crane.payload.mass": 10e3, "wind.mean.speed": 9.35,
               "wind.turbulence.intensity": 0.15, "wind.onset.time": 0.5}
HOST_SLEW = 0.03
HOST_N = 300


def fmpy_loop(path, n=HOST_N):
    """Every Real output after each of n 10 ms steps, constant inputs, through fmpy."""
    s = open_cranewind(path, HOST_PARAMS, name="fmpy", command=HOST_SLEW)
    try:
        rows = []
        for k in range(n):
            s.set({"crane.slew.rate.cmd": HOST_SLEW})
            s.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            rows.append(s.get(*s.outputs))
        return s.outputs, np.array(rows)
    finally:
        s.close()


def test_fmpy_simulate_fmu_gives_the_same_outputs(fmus):
    from fmpy import simulate_fmu

    names, ref = fmpy_loop(fmus["CraneWind"])
    res = simulate_fmu(str(fmus["CraneWind"]), stop_time=HOST_N * H, step_size=H,
                       output_interval=H, start_values={**HOST_PARAMS,
                                                        "crane.slew.rate.cmd": HOST_SLEW},
                       output=names)
    assert len(res) == HOST_N + 1
    got = np.column_stack([res[n] for n in names])[1:]
    np.testing.assert_array_equal(got, ref)


def test_libcosim_gives_the_same_outputs(fmus):
    """CraneWind.fmu in libcosim (its own step arithmetic in integer nanoseconds; the FMU
    keeps its coupling grid, so bitwise); CraneWindOne.ssp loads and steps in libcosim at
    the build's check (crane_cosim/build/ssp.py)."""
    from libcosimpy import CosimLogging

    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    names, ref = fmpy_loop(fmus["CraneWind"])
    ex = CosimExecution.from_step_size(step_size=10_000_000)
    ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmus["CraneWind"]),
                                       instance_name="cranewind"))
    idx = ex.slave_index_from_instance_name("cranewind")
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    for k, v in {**HOST_PARAMS, "crane.slew.rate.cmd": HOST_SLEW}.items():
        assert ex.real_initial_value(idx, vr[k], float(v))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = [vr[n] for n in names]
    rows = []
    for _ in range(HOST_N):
        assert ex.step()
        rows.append(obs.last_real_values(idx, refs))
    np.testing.assert_array_equal(np.array(rows), ref)


def test_c_host_gives_the_same_outputs(fmus, tmp_path):
    import sysconfig

    from fmu_host import C_ENV, compile_c_host, run_c_host

    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip("no shared libpython")
    from types import SimpleNamespace

    host = SimpleNamespace(exe=compile_c_host(tmp_path), env=dict(C_ENV))
    unzipped = Path(extract(str(fmus["CraneWind"]), unzipdir=str(tmp_path / "cw")))
    md = read_model_description(str(unzipped))
    names, ref = fmpy_loop(fmus["CraneWind"])
    r, lines, got = run_c_host(host, unzipped, md, HOST_N, HOST_PARAMS,
                               {"crane.slew.rate.cmd": HOST_SLEW}, names)
    assert r.returncode == 0 and lines[-1] == "done rc 0", r.stdout + r.stderr[-2000:]
    assert got == dict(zip(names, ref[-1]))


# --- the master runs it like any FMU ------------------------------------------------------

def test_the_master_runs_the_one_component_ssp_as_the_two_component_one(fmus):
    from crane_cosim.app.run import run

    a = run("paper-wind-10t", ssp=fmus["SSP"], stop_time=105.0, out_dir=None,
            progress=False).raise_for_error()
    b = run("paper-wind-10t", ssp=fmus["SSP1"], stop_time=105.0, out_dir=None,
            progress=False, seed=1).raise_for_error()
    assert list(a.data) == list(b.data)                 # the same column names
    for c in a.data:
        np.testing.assert_array_equal(a.data[c], b.data[c], err_msg=c)
    assert b.parameters["cranewind"]["crane.payload.mass"] == 10e3


def test_cli_run_of_the_one_component_ssp(fmus, tmp_path):
    r = crane_cosim("run", "--ssp", fmus["SSP1"], "paper-slew-50t", "--stop", "2",
                    "--set", "crane.payload.mass=40000", "--no-plots", "--out", tmp_path)
    csv = tmp_path / "paper-slew-50t.csv"
    head = csv.read_text().splitlines()[0]
    assert "crane.slew.angle" in head and "wind.head.speed" in head, head
    assert "cranewind." not in head
    assert not math.isnan(float(csv.read_text().splitlines()[-1].split(",")[1])), r.stdout
