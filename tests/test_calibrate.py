"""Calibration (crane_cosim/calibrate/, `crane-cosim calibrate`): synthetic recovery on real FMUs
through the SSP with the Jacobian's runs on a 2-worker embedded cluster, the parameter sets
it writes accepted by `crane-cosim run`, and bad specs refused with exit 2 and one line
naming the key. Short runs (30 s of the 50 t slewing case), two parameters."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from crane_cosim.calibrate.fit import target_values
from crane_cosim.calibrate.spec import parse_spec

from fmu_host import EXE

TIMEOUT = 600

KY = 165451.0                      # the default lateral boom-head stiffness, N/m
TRUTH = {"crane.boom.head.stiffness.y": 3 * KY, "crane.payload.swing.damping_ratio": 0.02}
NOISE = {"swing_y_deg": 0.02, "defl_y_mm": 0.5}      # standard deviations of the noise
STOP = 30.0

SPEC = """
name = "synth"
output_interval = 0.1
[parameters."crane.boom.head.stiffness.y"]
start = {ky_start}
bounds = [5.0e4, 5.0e6]
log = true
[parameters."crane.payload.swing.damping_ratio"]
start = 0.014
bounds = [0.0, 0.2]
[targets.swing]
scenario = "paper-slew-50t"
stop = {stop}
csv = "measured.csv"
window = [5.0, {stop}]
[targets.swing.signals]
"crane.payload.swing.y" = "swing_y_deg"
"crane.boom.head.deflection.y" = "defl_y_mm"
[targets.swing.unit]
"crane.payload.swing.y" = "deg"
"crane.boom.head.deflection.y" = "mm"
[targets.swing.weight]
"crane.payload.swing.y" = 50.0
"crane.boom.head.deflection.y" = 2.0
[output]
sets = {{ "synth-50t" = "paper-slew-50t" }}
"""


def _measured(fmus, path: Path) -> None:
    """The 'measurement': the system run with the true parameters, plus seeded noise."""
    from crane_cosim.app.run import run

    r = run("paper-slew-50t", ssp=fmus["SSP"], out_dir=None, stop_time=STOP,
            output_interval=0.1, progress=False, overrides=TRUTH,
            record=["crane.payload.swing.y", "crane.boom.head.deflection.y"])
    r.raise_for_error()
    rng = np.random.default_rng(20240516)
    t = r.data["time"]
    sy = np.degrees(r.data["crane.payload.swing.y"]) + rng.normal(0, NOISE["swing_y_deg"], len(t))
    dy = 1e3 * r.data["crane.boom.head.deflection.y"] + rng.normal(0, NOISE["defl_y_mm"], len(t))
    with open(path, "w") as f:
        f.write("time,swing_y_deg,defl_y_mm\n")
        for a, b, c in zip(t, sy, dy):
            f.write(f"{float(a)!r},{float(b)!r},{float(c)!r}\n")


@pytest.fixture(scope="module")
def recovered(fmus, tmp_path_factory):
    pytest.importorskip("distributed")
    d = tmp_path_factory.mktemp("synth")
    _measured(fmus, d / "measured.csv")
    (d / "synth.toml").write_text(SPEC.format(ky_start=2 * KY, stop=STOP))
    r = subprocess.run(EXE + ["calibrate", str(d / "synth.toml"), "--ssp", str(fmus["SSP"]),
                              "--workers", "2", "--out", str(d / "out"),
                              "--ssp-out", str(d / "fitted.ssp")],
                       capture_output=True, text=True, timeout=TIMEOUT)
    return d, r


def test_synthetic_recovery_interval_covers_the_truth(recovered):
    d, r = recovered
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((d / "out" / "calibration.json").read_text())
    assert res["converged"], res["message"]
    for p in res["parameters"]:
        truth = TRUTH[p["key"]]
        lo, hi = p["interval95"]
        assert lo <= p["value"] <= hi
        assert lo <= truth <= hi, (p["key"], truth, lo, hi)
        # and the interval says something: tighter than a tenth of the value
        assert (hi - lo) / truth < 0.2, (p["key"], lo, hi)
        assert not p["at_bound"]
    # from a start 33 % (stiffness) and 30 % (damping) off
    assert abs(res["parameters"][0]["start"] / TRUTH["crane.boom.head.stiffness.y"] - 1) > 0.3
    # residuals: from the start's misfit down to the noise
    rows = {t["signal"]: t for t in res["targets"]}
    sw, dy = rows["crane.payload.swing.y"], rows["crane.boom.head.deflection.y"]
    assert sw["residual_after"] < 1.3 * NOISE["swing_y_deg"] < sw["residual_before"]
    assert dy["residual_after"] < 1.3 * NOISE["defl_y_mm"] < dy["residual_before"]
    assert res["s2"] == pytest.approx(1.0, abs=0.3)       # weights were 1/sigma
    assert res["cost_final"] < res["cost_start"]
    assert res["history"][0][1] == res["cost_start"]
    # every run counted: one per point, one per perturbed point of each Jacobian
    assert res["runs"] >= res["points"] + 2 * res["jacobians"]
    assert (d / "out" / "report.png").stat().st_size > 5000
    md = (d / "out" / "report.md").read_text()
    assert "approx. 95 % interval" in md and "Correlation" in md
    assert "warning" not in r.stdout.lower()


def test_the_fitted_sets_run_through_the_ssp(recovered, fmus):
    from crane_cosim.engine.system import load_system, read_parameter_set

    d, r = recovered
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((d / "out" / "calibration.json").read_text())
    fitted = {p["key"].partition(".")[2]: p["value"] for p in res["parameters"]}
    name, values = read_parameter_set(d / "out" / "synth.crane.ssv")
    assert name == "synth" and values == fitted             # bitwise (repr round trip)
    name, values = read_parameter_set(d / "out" / "synth-50t.crane.ssv")
    assert values["payload.mass"] == 50000.0
    assert {k: values[k] for k in fitted} == fitted
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(d / "fitted.ssp"))                         # still a valid SSP 1.0 package
    system = load_system(d / "fitted.ssp")
    try:
        assert {"synth", "synth-50t", "paper-slew-50t"} <= set(system.parameter_sets)
        assert system.parameters("synth-50t")["wind"] == \
            system.parameters("paper-slew-50t")["wind"]
    finally:
        system.close()
    run = subprocess.run(EXE + ["run", "paper-slew-50t", "--ssp", str(d / "fitted.ssp"),
                                "--parameter-set", "synth-50t", "--stop", "2", "--no-plots",
                                "--no-progress", "--out", str(d / "run")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "parameter set synth-50t" in run.stdout and "- paper" in run.stdout


BAD = [
    ('[parameters."crane.boom.head.stiffnes.y"]\nstart = 1.0\nbounds = [0.5, 2.0]\n',
     '[parameters."crane.boom.head.stiffnes.y"]', "did you mean crane.boom.head.stiffness.y"),
    ('[parameters."crane.payload.swing.damping_ratio"]\nstart = 0.01\nbounds = [0.1, 0.0]\n',
     '[parameters."crane.payload.swing.damping_ratio"] bounds', "reversed"),
    (None, '[targets.swing] signals "crane.payload.swing.y"', "no column 'swing_y_deg'"),
    ("refuse", "[targets.bad]", "refused by the model at the start parameters"),
]


@pytest.mark.parametrize("case,key,words", BAD, ids=["unknown-parameter", "reversed-bounds",
                                                      "missing-column", "refusing-scenario"])
def test_a_bad_spec_exits_2_with_one_line_naming_the_key(fmus, tmp_path, case, key, words):
    (tmp_path / "measured.csv").write_text("time,other\n0.0,1.0\n5.0,1.0\n10.0,2.0\n")
    good_param = '[parameters."crane.payload.swing.damping_ratio"]\nstart = 0.01\n' \
                 'bounds = [0.0, 0.1]\n'
    series = ('[targets.swing]\nscenario = "paper-slew-50t"\nstop = 10.0\ncsv = "measured.csv"\n'
              'signals = { "crane.payload.swing.y" = "swing_y_deg" }\nunit = "deg"\n')
    if case is None:
        text = good_param + series
    elif case == "refuse":
        # a payload of -1 kg: the crane refuses at initialisation, whatever the parameters
        text = good_param + ('[targets.bad]\nscenario = "paper-slew-50t"\nstop = 2.0\n'
                             'set = { "crane.payload.mass" = -1.0 }\nfeature = "peak"\n'
                             'signal = "crane.payload.swing.y"\nvalue = 1.0\nunit = "deg"\n')
    else:
        text = case + series.replace('"swing_y_deg"', '"other"')
    (tmp_path / "bad.toml").write_text(text)
    r = subprocess.run(EXE + ["calibrate", str(tmp_path / "bad.toml"), "--ssp",
                              str(fmus["SSP"]), "--workers", "0", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    err = [ln for ln in lines if ln.startswith("crane-cosim:")]
    assert len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert key in err[0] and words in err[0], err[0]
    assert not (tmp_path / "o").exists()                      # nothing written


def test_spec_shape_errors_name_the_key(tmp_path):
    from crane_cosim.calibrate.spec import SpecError

    base = {"parameters": {"crane.payload.mass": {"start": 1.0, "bounds": [0.5, 2.0]}},
            "targets": {"a": {"scenario": "paper-slew-50t", "feature": "peak",
                              "signal": "crane.payload.swing.x", "value": 1.0, "unit": "deg"}}}
    parse_spec(base)
    for patch, key in (
            ({"parameters": {"crane.x": {"start": 5.0, "bounds": [0.0, 1.0]}}},
             '[parameters."crane.x"] start'),
            ({"parameters": {"crane.x": {"start": 1.0, "bounds": [0.0, 2.0], "log": True}}},
             '[parameters."crane.x"] bounds'),
            ({"targets": {"a": {**base["targets"]["a"], "unit": "furlongz"}}},
             "[targets.a] unit"),                       # no unit pint or the FMUs know
            ({"targets": {"a": {**base["targets"]["a"], "feature": "max"}}},
             "[targets.a] feature"),
            ({"targets": {"a": {**base["targets"]["a"], "feature": "value_at"}}},
             "[targets.a] time"),
            ({"fit": {"rel_step": 2.0}}, "[fit] rel_step")):
        with pytest.raises(SpecError) as e:
            parse_spec({**base, **patch})
        assert key in str(e.value) and "\n" not in str(e.value)


def test_features_of_a_run():
    spec = parse_spec({
        "parameters": {"crane.payload.mass": {"start": 1.0, "bounds": [0.5, 2.0]}},
        "targets": {
            "p": {"scenario": "s", "feature": "peak", "signal": "c.x", "value": 0.0,
                  "unit": "deg", "window": [1.0, 3.0]},
            "v": {"scenario": "s", "feature": "value_at", "signal": "c.x", "value": 0.0,
                  "unit": "mm", "time": 2.5},
            "m": {"scenario": "s", "feature": "mean", "signal": "c.x", "value": 0.0,
                  "unit": "m", "window": [0.0, 2.0]}}})
    data = {"time": np.array([0.0, 1.0, 2.0, 3.0, 4.0]),
            "c.x": np.array([0.0, -0.5, 0.2, 0.1, 9.0])}
    p, v, m = spec.targets
    assert target_values(p, data)["c.x"][0] == pytest.approx(math.degrees(0.5))
    assert target_values(v, data)["c.x"][0] == pytest.approx(150.0)      # mm, interpolated
    assert target_values(m, data)["c.x"][0] == pytest.approx(-0.1)


def test_the_committed_paper_fit_sets_are_the_paper_sets_plus_the_fit():
    """ssp/calibrated/: paper-fit-<case> = the case's set with the paper-fit values on top
    (one source: the calibration wrote all of them; a hand edit of one breaks this)."""
    from crane_cosim.engine.system import read_parameter_set

    ssp = Path(__file__).resolve().parent.parent / "ssp"
    _, fit = read_parameter_set(ssp / "calibrated" / "paper-fit.crane.ssv")
    assert set(fit) == {"boom.head.stiffness.y", "payload.swing.damping_ratio",
                        "boom.damping_ratio"}
    # the static calibration is not touched by the fit
    assert not {"boom.head.mass", "boom.head.stiffness.z"} & set(fit)
    for new, base in (("paper-fit-50t", "paper-slew-50t"), ("paper-fit-10t", "paper-slew-10t"),
                      ("paper-fit-wind-10t", "paper-wind-10t")):
        for comp in ("crane", "wind"):
            name, got = read_parameter_set(ssp / "calibrated" / f"{new}.{comp}.ssv")
            _, want = read_parameter_set(ssp / f"{base}.{comp}.ssv")
            assert name == new
            assert got == {**want, **(fit if comp == "crane" else {})}, (new, comp)


def test_ctrl_c_ends_a_calibration_with_130_and_writes_nothing(fmus, tmp_path):
    import signal
    import time

    (tmp_path / "measured.csv").write_text(
        "time,y\n" + "".join(f"{t:.1f},{0.1 * math.sin(t)!r}\n" for t in np.arange(0, 20, 0.5)))
    (tmp_path / "c.toml").write_text(
        '[parameters."crane.payload.swing.damping_ratio"]\nstart = 0.01\nbounds = [0.0, 0.1]\n'
        '[targets.a]\nscenario = "paper-slew-50t"\nstop = 20.0\ncsv = "measured.csv"\n'
        'signals = { "crane.payload.swing.y" = "y" }\nunit = "deg"\n'
        '[fit]\nmax_evaluations = 200\nftol = 1e-12\nxtol = 1e-12\n')
    p = subprocess.Popen(EXE + ["calibrate", str(tmp_path / "c.toml"), "--ssp", str(fmus["SSP"]),
                                "--workers", "0", "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        seen = ""
        while "start: cost" not in seen and time.monotonic() < deadline:
            line = p.stderr.readline()
            if not line:
                break
            seen += line
        assert "start: cost" in seen, seen
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == 130, (p.returncode, err)
    assert "interrupted" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
