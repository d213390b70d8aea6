"""The co-simulation master: algorithm with mock slaves, the coupled system against the
monolithic solution, reproducibility, failures, the command line."""

import csv
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from crane_cosim import run
from crane_cosim.app.profiles import csv_profile, paper_slew_signal, parse_profile
from crane_cosim.engine.algorithm import FixedStepJacobi
from crane_cosim.engine.manipulators import InputProfiles
from crane_cosim.engine.observers import CsvRecorder, MemoryRecorder, read_csv
from crane_cosim.engine.slaves import PythonSlave, SlaveError
from crane_cosim.engine.system import Connection, load_system
from crane_fmu import (
    CraneParameters,
    Held,
    derive,
    drive_inputs,
    simulate_reference,
    static_equilibrium,
)
from crane_fmu.interface import SOLVER_DEFAULTS

from fmu_host import EXE

ROOT = Path(__file__).resolve().parents[1]


# --- the algorithm with mock slaves ------------------------------------------------------

def make_pair(log):
    """a: y = u + 1 per step (u + k at initialisation); b: z = x / 2; y -> x, z -> u."""
    def step_a(t, h, u):
        log.append(("a", t, u["u"]))
        return {"y": u["u"] + 1.0}

    def step_b(t, h, u):
        log.append(("b", t, u["x"]))
        return {"z": 0.5 * u["x"]}

    a = PythonSlave("a", {"u": 0.0, "cmd": 0.0}, {"y": 0.0}, step_a,
                    outputs0=lambda u, p: {"y": u["u"] + p.get("k", 0.0)})
    b = PythonSlave("b", {"x": 0.0}, {"z": 0.0}, step_b,
                    outputs0=lambda u, p: {"z": 0.5 * u["x"]})
    conns = [Connection("a", "y", "b", "x"), Connection("b", "z", "a", "u")]
    return {"a": a, "b": b}, conns


def test_jacobi_steps_every_slave_with_inputs_from_the_step_start():
    log = []
    slaves, conns = make_pair(log)
    algo = FixedStepJacobi(slaves, conns, 0.1, init_iterations=40)
    mem = MemoryRecorder()
    algo.add_observer(mem, [("a", "y"), ("b", "z")])
    algo.initialize({"a": {"k": 0.5}})
    # initialisation iterated the cycle y = u + 0.5, u = y / 2 toward its fixed point y = 1
    # (Jacobi sweeps: the error halves every two of the 40)
    y0, z0 = slaves["a"].get_reals(["y"])[0], slaves["b"].get_reals(["z"])[0]
    assert y0 == pytest.approx(1.0, abs=2e-6) and z0 == pytest.approx(0.5, abs=2e-6)
    for _ in range(3):
        algo.step()
    # Jacobi: in each step both slaves see values from the step start
    (a0, b0, a1, b1, a2, b2) = log
    assert a0[2] == pytest.approx(0.5) and b0[2] == pytest.approx(1.0)
    assert a1[2] == pytest.approx(0.5) and b1[2] == pytest.approx(1.5)   # z1 = y0/2, x = y1
    assert a2[2] == pytest.approx(0.75) and b2[2] == pytest.approx(1.5)
    # time from the integer step count
    assert [t for name, t, _ in log if name == "a"] == [0.0, 0.1, 0.2]
    assert algo.time == 3 * 0.1
    d = mem.arrays()
    assert list(d["time"]) == [0.0, 0.1, 0.2, 3 * 0.1]
    assert d["a.y"][1] == pytest.approx(1.5)


@pytest.mark.parametrize("look_ahead, expected", [(True, [(0.0, 5.0), (0.5, 10.0)]),
                                                   (False, [(0.0, 0.0), (0.5, 5.0)])])
def test_profiles_are_sampled_at_the_step_end_with_look_ahead_else_at_its_start(
        look_ahead, expected):
    log = []
    slaves, conns = make_pair(log)
    algo = FixedStepJacobi(slaves, conns, 0.5)
    seen = []
    a = slaves["a"]
    orig = a._step
    a._step = lambda t, h, u: (seen.append((t, u["cmd"])), orig(t, h, u))[1]
    algo.add_manipulator(InputProfiles({("a", "cmd"): lambda t: 10 * t}, look_ahead))
    algo.initialize()
    algo.step(); algo.step()
    assert seen == expected
    with pytest.raises(ValueError, match="both connected and manipulated"):
        bad = FixedStepJacobi(*make_pair([]), 0.5)
        bad.add_manipulator(InputProfiles({("a", "u"): lambda t: 0.0}))
        bad.initialize()
    with pytest.raises(KeyError, match="valid"):
        FixedStepJacobi(*make_pair([]), 0.5).add_observer(MemoryRecorder(), [("c", "y")])


def test_a_refusing_slave_raises_with_its_name_and_time(tmp_path):
    slaves, conns = make_pair([])
    slaves["b"]._step = lambda t, h, u: None if t >= 0.2 else {"z": 1.0}
    algo = FixedStepJacobi(slaves, conns, 0.1)
    rec = CsvRecorder(tmp_path / "r.csv")
    algo.add_observer(rec, [("a", "y")])
    algo.initialize()
    with pytest.raises(SlaveError) as e:
        for _ in range(10):
            algo.step()
    algo.finish()
    assert e.value.component == "b" and e.value.time == pytest.approx(0.2)
    rows = read_csv(tmp_path / "r.csv")
    assert list(rows["time"]) == pytest.approx([0.0, 0.1, 0.2])


# --- profiles ----------------------------------------------------------------------------

def test_profiles(tmp_path):
    s1 = paper_slew_signal(1)
    assert s1(5.0) == 0.0 and s1(40.0) == pytest.approx(math.radians(1.8))
    assert s1(80.0) == pytest.approx(0.0, abs=1e-15)
    assert parse_profile("0.25")(3.0) == 0.25
    p = tmp_path / "hoist.csv"
    p.write_text("time,rate\n0,0\n10,1\n20,1\n")
    prof = parse_profile(f"{p}:rate")
    assert prof(5.0) == pytest.approx(0.5) and prof(30.0) == 1.0
    assert csv_profile(p)(15.0) == 1.0
    with pytest.raises(ValueError, match="neither a number"):
        parse_profile("nope.csv")
    with pytest.raises(ValueError, match="no column"):
        csv_profile(p, "speed")


# --- the SSP ------------------------------------------------------------------------------

def test_ssp_describes_the_coupled_system(fmus):
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(fmus["SSP"]))                         # SSP 1.0 schema validation
    system = load_system(fmus["SSP"])
    try:
        assert set(system.components) == {"crane", "wind"}
        conns = {(c.source, c.output, c.target, c.input) for c in system.connections}
        assert ("crane", "boom.head.pos.z", "wind", "head.height") in conns
        assert ("crane", "payload.pos.z", "wind", "payload.height") in conns
        for k in ("head.vel.x", "head.vel.y", "payload.vel.x", "payload.vel.y"):
            assert ("wind", k, "crane", f"wind.{k}") in conns
        assert set(system.parameter_sets) == {"paper-slew-50t", "paper-slew-10t",
                                              "paper-wind-10t", "paper-fit", "paper-fit-50t",
                                              "paper-fit-10t", "paper-fit-wind-10t"}
        assert system.default_parameter_set == "paper-slew-50t"
        w = system.parameters("paper-wind-10t")
        assert w["wind"]["mean.speed"] == 9.35 and w["crane"]["payload.mass"] == 10e3
        assert w["wind"]["mean.direction"] == pytest.approx(math.radians(30))
        assert w["wind"]["onset.time"] == 100.0
        assert system.base_step == 0.01
        with pytest.raises(KeyError, match="valid"):
            system.parameters("paper-slew-5t")
    finally:
        system.close()


# --- against the monolithic solution -----------------------------------------------------

def monolithic(parameters, t_eval, stop):
    crane = {k: v for k, v in parameters["crane"].items() if k not in SOLVER_DEFAULTS}
    p = CraneParameters.from_fmu(crane)
    slew = paper_slew_signal(1).profile
    inputs = drive_inputs(slew, Held(p.luff_angle_start), Held(p.rope_length_start))
    t, X = simulate_reference(derive(p), static_equilibrium(p), inputs, (0.0, stop),
                              t_eval=t_eval, breakpoints=slew.breakpoints())
    return X[:, 4], X[:, 5]


def test_cosimulation_converges_to_the_monolithic_solution(fmus):
    """paper-slew-50t through the SSP against solve_ivp on the library model: peak swing
    error at most 1 % at 10 ms and shrinking with the step."""
    stop = 90.0
    errs = {}
    for h in (0.04, 0.02, 0.01, 0.005):
        res = run("paper-slew-50t", ssp=fmus["SSP"], stop_time=stop, step=h,
                  output_interval=0.04, out_dir=None, progress=False,
                  record=["crane.payload.swing.x", "crane.payload.swing.y"]).raise_for_error()
        if h == 0.04:
            tx, ty = monolithic(res.parameters, res.data["time"], stop)
            peak = max(np.max(np.abs(tx)), np.max(np.abs(ty)))
        errs[h] = max(np.max(np.abs(res.data["crane.payload.swing.x"] - tx)),
                      np.max(np.abs(res.data["crane.payload.swing.y"] - ty))) / peak
    assert peak > math.radians(1.0)
    assert errs[0.01] <= 0.01
    steps = sorted(errs, reverse=True)
    assert all(errs[a] > errs[b] for a, b in zip(steps, steps[1:])), errs
    print("relative peak-swing error per step:", errs)


# --- reproducibility and failures --------------------------------------------------------

def test_same_seed_same_csv_other_seed_other_turbulence(fmus, tmp_path):
    kw = dict(ssp=fmus["SSP"], stop_time=5.0, progress=False,
              overrides={"wind.onset.time": 0.0, "wind.turbulence.intensity": 0.2})
    a = run("paper-wind-10t", out_dir=tmp_path / "a", seed=3, **kw).raise_for_error()
    b = run("paper-wind-10t", out_dir=tmp_path / "b", seed=3, **kw).raise_for_error()
    c = run("paper-wind-10t", out_dir=tmp_path / "c", seed=4, **kw).raise_for_error()
    assert a.csv.read_bytes() == b.csv.read_bytes()
    wa, wc = a.data["wind.head.speed"], c.data["wind.head.speed"]
    assert np.all(wa > 5.0) and np.max(np.abs(wa - wc)) > 0.1
    # the turbulence reached the crane
    assert np.max(np.abs(a.data["crane.payload.swing.y"] - c.data["crane.payload.swing.y"])) > 0


def test_a_discarded_step_stops_the_run_and_keeps_the_rows(fmus, tmp_path):
    res = run("paper-slew-50t", ssp=fmus["SSP"], stop_time=30.0, out_dir=tmp_path,
              progress=False, drives={"hoist.rate.cmd": parse_profile("25")})
    assert not res.ok
    assert res.error.component == "crane" and res.error.status == "discard"
    assert "rope slack" in res.error.message
    rows = read_csv(res.csv)
    assert 0.9 < rows["time"][-1] <= res.error.time + 1e-9 < 2.0
    assert len(rows["time"]) == len(res.data["time"]) > 10


def test_command_line_run_failure_exit_code_and_messages(fmus, tmp_path):
    r = subprocess.run(EXE + ["run", "paper-slew-50t", "--ssp", str(fmus["SSP"]), "--stop", "20",
                              "--out", str(tmp_path), "--no-plots", "--hoist", "25"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert "STOPPED" in r.stderr and "crane" in r.stderr and "rope slack" in r.stderr
    with open(tmp_path / "paper-slew-50t.csv") as f:
        n_rows = sum(1 for _ in csv.reader(f)) - 1
    assert n_rows > 10
    r = subprocess.run(EXE + ["run", "paper-slew-5t", "--ssp", str(fmus["SSP"])],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "valid" in r.stderr and "paper-slew-50t" in r.stderr
    r = subprocess.run(EXE + ["run", "--ssp", str(fmus["SSP"]), "--set", "crane.payload.mas=1",
                              "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "payload.mass" in r.stderr
    r = subprocess.run(EXE + ["list", "--ssp", str(fmus["SSP"])], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    assert "paper-wind-10t" in r.stdout and "crane.payload.swing.x" in r.stdout


def files(folder):
    """The names in ``folder`` but the hidden ones (the results' lock folder)."""
    return sorted(p.name for p in folder.iterdir() if p.name[0] != ".")


def test_command_line_main_job_writes_csv_plots_and_summary(fmus, tmp_path):
    r = subprocess.run([*EXE, "run", "--ssp", str(fmus["SSP"]),
                        "--out", str(tmp_path), "--stop", "100"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # one overview PNG by default (issue 23), nothing else beside the CSV
    assert files(tmp_path) == ["paper-slew-50t.csv",
                                                           "paper-slew-50t.png"]
    assert (tmp_path / "paper-slew-50t.png").stat().st_size > 10_000
    # our number in the summary's first column, beside the paper's 2.60 (the run's own peak)
    row = next(line for line in r.stdout.splitlines() if "peak swing, slewing plane" in line)
    ours, paper = (float(v) for v in row.split("]")[1].split()[:2])
    assert paper == 2.60
    data = read_csv(tmp_path / "paper-slew-50t.csv")
    assert ours == pytest.approx(math.degrees(np.max(np.abs(data["crane.payload.swing.y"]))),
                                 abs=0.006)
    assert 1.0 < ours < 6.0
    assert data["time"][-1] == pytest.approx(100.0)
    r = subprocess.run([*EXE, "plot",
                        str(tmp_path / "paper-slew-50t.csv"), "--out", str(tmp_path / "p")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and files(tmp_path / "p") == [
        "paper-slew-50t.png"]
    # each panel on request, cut out of the overview's drawing; no wind panel without wind
    r = subprocess.run([*EXE, "plot", str(tmp_path / "paper-slew-50t.csv"), "--plots", "all",
                        "--out", str(tmp_path / "q")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    panels = ["drive", "boom-head-z", "hook-load", "payload-offset", "swing"]
    assert files(tmp_path / "q") == sorted(
        [f"paper-slew-50t-{k}.png" for k in panels] + ["paper-slew-50t.png"])
    from PIL import Image

    whole = Image.open(tmp_path / "q" / "paper-slew-50t.png").size
    for k in panels:
        w, h = Image.open(tmp_path / "q" / f"paper-slew-50t-{k}.png").size
        assert 100 < h < whole[1] / 2 and 200 < w <= whole[0], (k, w, h, whole)


def test_bad_run_settings_are_refused_before_anything_runs(fmus, tmp_path):
    for kw, match in ((dict(step=0.0), "communication step"),
                      (dict(stop_time=float("inf")), "stop time"),
                      (dict(stop_time=1.0, step=0.3), "whole number"),
                      (dict(output_interval=0.015), "output interval")):
        with pytest.raises(ValueError, match=match):
            run("paper-slew-50t", ssp=fmus["SSP"], out_dir=None, progress=False, **kw)
    r = subprocess.run([*EXE, "run", "--ssp", str(fmus["SSP"]),
                        "--step", "0", "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "communication step" in r.stderr


def test_a_run_refused_at_initialisation_leaves_the_previous_result_intact(fmus, tmp_path):
    run("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0, out_dir=tmp_path,
        progress=False).raise_for_error()
    before = (tmp_path / "paper-slew-50t.csv").read_bytes()
    assert len(read_csv(tmp_path / "paper-slew-50t.csv")["time"]) > 10
    # outside the declared min/max: refused before any FMU is instantiated (issue 19)
    with pytest.raises(ValueError, match=r"crane.payload.mass = -1.0 kg is outside its range"):
        run("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0, out_dir=tmp_path,
            progress=False, overrides={"crane.payload.mass": -1.0})
    # the open end of a range (rope.length.start in (0, 2000]): refused by the FMU
    res = run("paper-slew-50t", ssp=fmus["SSP"], stop_time=1.0, out_dir=tmp_path,
              progress=False, overrides={"crane.rope.length.start": 0.0})
    assert not res.ok and "rope.length.start" in res.error.message
    assert res.csv is None                       # this run recorded nothing ...
    assert (tmp_path / "paper-slew-50t.csv").read_bytes() == before   # ... and broke nothing
    assert not [p for p in tmp_path.iterdir() if ".part-" in p.name]


def test_an_input_connected_twice_is_refused():
    slaves, conns = make_pair([])
    algo = FixedStepJacobi(slaves, conns + [Connection("a", "y", "a", "u")], 0.1)
    with pytest.raises(ValueError, match="connected more than once"):
        algo.initialize()
