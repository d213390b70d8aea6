"""Issue 19, self-describing FMUs: what the built FMUs and the SSP declare about themselves
(ranges, tool, platforms, descriptions, units, connectors), the parameter sets an SSP tool
can reach (``crane-cosim ssp``), and the refusal of values outside the declared ranges (by
the FMU at a step, by the master before any FMU is instantiated)."""

import math
import re
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmu_host import Slave, crane_cosim

SSD = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml")), z.namelist()


def _tables():
    from crane_fmu.interface import VARIABLES as crane
    from crane_fmu.parameters import parameter_info as crane_info
    from wind_fmu.interface import VARIABLES as wind
    from wind_fmu.parameters import parameter_info as wind_info

    return {"Crane": (crane, crane_info()), "Wind": (wind, wind_info())}


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_every_documented_range_is_min_max_in_the_xml(fmus, name):
    root, _ = _md(fmus[name])
    svs = {sv.get("name"): sv for sv in root.iter("ScalarVariable")}
    table, infos = _tables()[name]
    bounded = 0
    for i in infos:                                   # the parameter table: one source
        typed = svs[i.fmu_name].find("Integer" if i.integer else "Real")
        for attr, bound in (("min", i.low), ("max", i.high)):
            if bound is None:
                assert typed.get(attr) is None, (i.fmu_name, attr)
            else:
                assert float(typed.get(attr)) == bound, (i.fmu_name, attr)
                bounded += 1
    for v in table:                                   # solver settings and inputs
        if v.causality == "input":
            assert v.min is not None and v.max is not None, v.name
        typed = svs[v.name].find(v.type)
        for attr in ("min", "max", "nominal"):
            want = getattr(v, attr)
            assert (typed.get(attr) is None if want is None
                    else float(typed.get(attr)) == want), (v.name, attr)
            if attr == "nominal" and want is not None:
                assert want > 0
        if v.min is not None and v.start is not None:
            assert v.min <= v.start <= v.max, v.name
    assert bounded == sum((i.low is not None) + (i.high is not None) for i in infos) > 10


def test_the_paper_scenarios_drive_well_inside_the_input_ranges():
    from crane_cosim.app.profiles import paper_slew_signal
    from crane_fmu.interface import INPUT_RANGES

    t = np.linspace(0.0, 260.0, 5201)
    for signal in (1, 2):
        peak = max(abs(paper_slew_signal(signal)(x)) for x in t)
        assert 0 < peak < 0.1 * INPUT_RANGES["slew.rate.cmd"][1]
    # the profiles the tests drive to push the model past its validity stay inside too
    assert 1.2 < 0.5 * INPUT_RANGES["slew.rate.cmd"][1]
    assert 0.5 <= 0.5 * INPUT_RANGES["luff.rate.cmd"][1]
    assert 25.0 <= 0.5 * INPUT_RANGES["hoist.rate.cmd"][1]


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_tool_platforms_and_descriptions(fmus, name):
    from crane_cosim.build.sources import version
    from crane_cosim_fmi.table import DESCRIPTION_MAX

    assert validate_fmu(str(fmus[name])) == []
    root, names = _md(fmus[name])
    assert root.get("generationTool") == f"crane-cosim {version()}"
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"   # self-contained
    assert {n.split("/")[1] for n in names if n.startswith("binaries/")} == {"linux64"}
    lengths = [len(e.get("description") or "") for e in [root, *root.iter("ScalarVariable")]]
    assert max(lengths) <= DESCRIPTION_MAX == 120 and min(lengths) > 0
    from fmpy import supported_platforms

    assert supported_platforms(str(fmus[name])) == ["linux64"]


def test_wind_fmu_alone_gives_wind(fmus):
    """Defaults: 10 m/s from t = 0 (the paper's 9.35 m/s at 100 s is in its parameter set)."""
    res = simulate_fmu(str(fmus["Wind"]), stop_time=5.0)
    assert np.all(res["head.speed"] > 1.0) and np.all(res["payload.speed"] > 1.0)
    assert np.mean(res["head.speed"]) == pytest.approx(10.0, rel=0.5)


@pytest.mark.parametrize("name, var, bad, text", [
    ("Crane", "slew.rate.cmd", 5.0, "slew.rate.cmd = 5.0 rad/s is outside its declared range "
                                    "[-3, 3] rad/s"),
    ("Wind", "head.height", 2e4, "head.height = 20000.0 m is outside its declared range "
                                 "[-10000, 10000] m"),
])
def test_an_input_outside_its_range_is_refused_at_the_step(fmus, name, var, bad, text):
    s = Slave(fmus[name]).init()
    try:
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        s.set({var: bad})
        with pytest.raises(FMICallException) as e:
            s.fmu.doStep(currentCommunicationPoint=0.01, communicationStepSize=0.01)
        assert e.value.status == 2                    # fmi2Discard
        assert text in s.errors(), s.errors()
    finally:
        s.close()


def test_the_ssd_declares_every_input_output_and_unit(fmus):
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(fmus["SSP"]))                        # the SSP 1.0 schemas
    with zipfile.ZipFile(fmus["SSP"]) as z:
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
    units = {u.get("name"): {k: int(v) for k, v in u.find("ssc:BaseUnit", SSD).attrib.items()}
             for u in ssd.iterfind("ssd:Units/ssc:Unit", SSD)}
    for comp in ssd.iterfind("ssd:System/ssd:Elements/ssd:Component", SSD):
        fmu = fmus[comp.get("source").split("/")[-1][:-4]]
        root, _ = _md(fmu)
        fmu_units = {u.get("name"): {k: int(v) for k, v in u.find("BaseUnit").attrib.items()}
                     for u in root.find("UnitDefinitions")}
        conns = {c.get("name"): c for c in comp.iterfind("ssd:Connectors/ssd:Connector", SSD)}
        for sv in root.iter("ScalarVariable"):
            if sv.get("causality") not in ("input", "output"):
                continue
            c = conns.pop(sv.get("name"))             # declared
            assert c.get("kind") == sv.get("causality")
            typed = sv[0]
            assert c[0].tag.split("}")[1] == typed.tag
            if typed.tag == "Real":
                assert c[0].get("unit") == typed.get("unit")
                assert units[typed.get("unit")] == fmu_units[typed.get("unit")]
        assert not conns, conns                       # and nothing else
    names = {c.get("name") for c in ssd.iter(f"{{{SSD['ssd']}}}Connector")}
    assert {"payload.swing.x", "payload.swing.y", "rope.tension", "head.speed"} <= names


def test_crane_cosim_ssp_binds_a_parameter_set(fmus, tmp_path):
    from fmpy.ssp.ssd import read_ssd

    from crane_cosim.app.run import run
    from crane_cosim.build.ssp import check_ssp
    from crane_cosim.engine.system import load_system

    out = tmp_path / "wind.ssp"
    r = crane_cosim("ssp", "--parameter-set", "paper-wind-10t", "-o", out, "--ssp", fmus["SSP"])
    assert r.stdout.strip() == str(out)
    read_ssd(str(out))
    with zipfile.ZipFile(out) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    assert re.findall(r'ParameterBinding source="([^"]+)"', ssd) == [
        "resources/paper-wind-10t.wind.ssv", "resources/paper-wind-10t.crane.ssv"]
    system = load_system(out)
    try:
        assert system.default_parameter_set == "paper-wind-10t"
    finally:
        system.close()
    check_ssp(out)                                    # the XSDs, the FMUs, libcosim
    res = run(None, ssp=out, stop_time=0.5, out_dir=None, progress=False).raise_for_error()
    assert res.parameters["wind"]["mean.speed"] == 9.35
    assert res.parameters["crane"]["payload.mass"] == 10e3
    # a set with no file for a component: that component gets no binding (its defaults)
    crane_cosim("ssp", "--parameter-set", "paper-fit", "-o", tmp_path / "fit.ssp",
                "--ssp", fmus["SSP"])
    r = crane_cosim("ssp", "--parameter-set", "nope", "-o", tmp_path / "x.ssp", "--ssp",
                    fmus["SSP"], check=False)
    assert r.returncode == 2 and "paper-wind-10t" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_out_of_range_set_exits_2_before_any_fmu_is_instantiated(fmus, tmp_path):
    r = crane_cosim("run", "--ssp", fmus["SSP"], "--set", "crane.payload.mass=-5",
                    "--out", tmp_path, "--no-plots", "--no-progress", check=False)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == ["crane-cosim: crane.payload.mass = -5 kg is outside its range "
                     "[1, 1e+07] kg (Crane.fmu min/max)"], r.stderr
    assert "instantiate" not in r.stdout + r.stderr and not list(tmp_path.iterdir())


def test_the_range_check_comes_before_instantiation(fmus, monkeypatch):
    """Timing-free: the master's FMU slave class is never constructed."""
    import crane_cosim.engine.execution as execution
    from crane_cosim.app.run import run
    from crane_cosim.engine.ranges import RangeError, check_ranges
    from crane_cosim.engine.system import load_system

    made = []
    monkeypatch.setattr(execution, "FMUSlave", lambda *a, **k: made.append(a))
    for over in ({"crane.payload.mass": -5}, {"wind.mean.speed": 1e3},
                 {"crane.solver.max_step": 2.0}, {"wind.seed": -1}, {"crane.gravity": math.nan},
                 {"crane.rope.length.start": -1.0}):
        with pytest.raises(RangeError) as e:
            run("paper-slew-50t", ssp=fmus["SSP"], overrides=over, out_dir=None,
                progress=False)
        name = next(iter(over))
        assert str(e.value).startswith(f"{name} = ") and "range [" in str(e.value)
    assert made == []
    # a start value of the parameter set itself
    system = load_system(fmus["SSP"])
    try:
        system.parameter_sets["paper-slew-10t"]["crane"]["rope.falls"] = 0
        with pytest.raises(RangeError, match=r"crane.rope.falls = 0 \(parameter set "
                                             r"paper-slew-10t\) is outside its range \[1, 64\]"):
            check_ranges(system, "paper-slew-10t")
        check_ranges(system, "paper-slew-50t", {"crane.payload.mass": 2e4})     # fine
    finally:
        system.close()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
