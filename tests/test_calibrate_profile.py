"""Drive-profile parameters in the calibration (issue 26): the paper signals with chosen ramps
(``paper1:accel=A,decel=D``) against closed forms, the spec's profile keys and their errors,
and synthetic recovery of both ramps and the swing damping from a run with seeded noise, on
real FMUs through the SSP (2-worker embedded cluster), the fitted set carrying its profile
into ``plan_run`` through the SSP the command writes."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from crane_cosim.app.profiles import (
    PAPER_PLATEAUS,
    is_profile_word,
    paper_ramp_table,
    parse_paper_word,
    parse_profile,
)
from crane_cosim.calibrate.spec import SpecError, parse_spec, profile_parameter

from fmu_host import EXE

TIMEOUT = 900
W1 = math.radians(1.8)


def test_paper_word_closed_form():
    p = parse_profile("paper1:accel=4,decel=10")
    t_on, t_off = PAPER_PLATEAUS[1]
    assert p(t_on - 4.0) == 0.0                       # the ramp starts 4 s before the plateau
    assert p(t_on) == pytest.approx(W1, rel=1e-12)    # and reaches it at 10 s
    assert p(40.0) == pytest.approx(W1, rel=1e-12)
    assert p(t_off) == pytest.approx(W1, rel=1e-12)   # the deceleration starts at 75 s
    # the sinusoidal ramp's rate at its middle is half the step
    assert p(t_off + 5.0) == pytest.approx(W1 / 2, rel=1e-12)
    assert abs(p(t_off + 10.0)) < 1e-15
    # acceleration extreme 2 dv / T at the middle, by finite differences of the rate
    h = 1e-5
    a = (p(t_on - 2.0 + h) - p(t_on - 2.0 - h)) / (2 * h)
    assert math.degrees(a) == pytest.approx(paper_ramp_table(1, 4.0, 10.0)["accel_peak"],
                                            rel=1e-6)
    assert paper_ramp_table(1, 4.0, 10.0)["accel_peak"] == pytest.approx(2 * 1.8 / 4)
    assert repr(p) == "paper1:accel=4.0,decel=10.0"
    assert parse_paper_word("paper2:decel=7") == (2, 2.0, 7.0)    # accel keeps its default
    assert repr(parse_profile("paper2")) == "paper2"                # the bare word unchanged


@pytest.mark.parametrize("word", ["paper1:accel=0", "paper1:accel=11", "paper1:decel=nan",
                                  "paper1:foo=3", "paper1:accel", "paper2:decel=61"])
def test_bad_paper_words_are_refused_by_name(word):
    assert not is_profile_word(word)
    with pytest.raises(ValueError) as e:
        parse_profile(word)
    assert "\n" not in str(e.value) and ("paper1" in str(e.value) or "paper2" in str(e.value))


def test_profile_parameter_keys():
    assert profile_parameter("slew.profile.decel_time") == ("crane.slew.rate.cmd", None,
                                                            "decel_time")
    assert profile_parameter("slew.profile.paper2.accel_time") == ("crane.slew.rate.cmd",
                                                                   "paper2", "accel_time")
    assert profile_parameter("crane.boom.damping_ratio") is None
    assert profile_parameter("slew.profile.paper3.accel_time") is None


@pytest.mark.parametrize("param, words", [
    ('[parameters."slew.profile.decel_time"]\nstart = 5.0\nbounds = [0.0, 30.0]',
     ["slew.profile.decel_time", "bounds", "(0, 60]"]),
    ('[parameters."slew.profile.paper2.decel_time"]\nstart = 5.0\nbounds = [1.0, 30.0]',
     ["slew.profile.paper2.decel_time", "paper2"]),
    ('[parameters."slew.profile.jerk"]\nstart = 5.0\nbounds = [1.0, 30.0]',
     ["slew.profile.jerk", "accel_time"]),
])
def test_bad_profile_parameters_name_the_key(fmus, param, words):
    from crane_cosim.calibrate.spec import validate_spec
    from crane_cosim.engine.system import load_system

    text = (f'name = "x"\n{param}\n[targets.p]\nscenario = "paper-slew-50t"\nfeature = "peak"\n'
            'signal = "crane.payload.swing.y"\nvalue = 2.6\nunit = "deg"\n')
    spec = parse_spec(_toml(text), name="x")
    system = load_system(fmus["SSP"])
    try:
        with pytest.raises(SpecError) as e:
            validate_spec(spec, system)
    finally:
        system.close()
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def _toml(text):
    import tomllib

    return tomllib.loads(text)


# -- synthetic recovery ------------------------------------------------------------------------
TRUTH = {"slew.profile.accel_time": 3.0, "slew.profile.decel_time": 8.0,
         "crane.payload.swing.damping_ratio": 0.02}
NOISE = 0.02                      # deg, standard deviation of the measurement noise
STOP = 90.0                       # s: past signal 1's deceleration (75 s + the ramp)

SPEC = """
name = "synthprof"
output_interval = 0.5
[parameters."slew.profile.accel_time"]
start = 2.0
bounds = [0.5, 9.0]
[parameters."slew.profile.decel_time"]
start = 5.0
bounds = [0.5, 14.0]
[parameters."crane.payload.swing.damping_ratio"]
start = 0.014
bounds = [0.0, 0.2]
[targets.swing]
scenario = "paper-slew-50t"
stop = {stop}
csv = "measured.csv"
signals = {{ "crane.payload.swing.x" = "sx", "crane.payload.swing.y" = "sy" }}
unit = "deg"
weight = {weight}
[output]
sets = {{ "synthprof-50t" = "paper-slew-50t" }}
"""


@pytest.fixture(scope="module")
def recovered(fmus, tmp_path_factory):
    pytest.importorskip("distributed")
    from crane_cosim.app.run import run

    d = tmp_path_factory.mktemp("synthprof")
    # the 'measurement': the true ramps through the front door (a profile word), seeded noise
    r = run("paper-slew-50t", ssp=fmus["SSP"], out_dir=None, stop_time=STOP,
            output_interval=0.5, progress=False,
            overrides={"crane.payload.swing.damping_ratio": 0.02},
            drives={"slew.rate.cmd": "paper1:accel=3,decel=8"},
            record=["crane.payload.swing.x", "crane.payload.swing.y"])
    r.raise_for_error()
    rng = np.random.default_rng(26)
    t = r.data["time"]
    sx = np.degrees(r.data["crane.payload.swing.x"]) + rng.normal(0, NOISE, len(t))
    sy = np.degrees(r.data["crane.payload.swing.y"]) + rng.normal(0, NOISE, len(t))
    with open(d / "measured.csv", "w") as f:
        f.write("time,sx,sy\n")
        for a, b, c in zip(t, sx, sy):
            f.write(f"{float(a)!r},{float(b)!r},{float(c)!r}\n")
    (d / "synthprof.toml").write_text(SPEC.format(stop=STOP, weight=1 / NOISE))
    p = subprocess.run(EXE + ["calibrate", str(d / "synthprof.toml"), "--ssp", str(fmus["SSP"]),
                              "--workers", "2", "--out", str(d / "out"),
                              "--ssp-out", str(d / "fitted.ssp"), "--no-plots"],
                       capture_output=True, text=True, timeout=TIMEOUT)
    return d, p


def test_synthetic_recovery_of_the_ramps_and_the_damping(recovered):
    d, p = recovered
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((d / "out" / "calibration.json").read_text())
    assert res["converged"], res["message"]
    for q in res["parameters"]:
        truth = TRUTH[q["key"]]
        lo, hi = q["interval95"]
        assert lo <= q["value"] <= hi
        assert lo <= truth <= hi, (q["key"], truth, lo, hi)
        assert (hi - lo) / truth < 0.2, (q["key"], lo, hi)     # and it says something
        assert abs(q["start"] / truth - 1) > 0.3               # from a start > 30 % off
        assert not q["at_bound"]
    assert res["s2"] == pytest.approx(1.0, abs=0.3)           # weights were 1/sigma
    # the report shows the shape before and after beside the figure's description
    md = (d / "out" / "report.md").read_text()
    assert "Drive profiles: shape before and after" in md
    assert "paper's figure | | 1.7 | 10 |" in md
    fitted = {q["key"]: q["value"] for q in res["parameters"]}
    word = (f"paper1:accel={fitted['slew.profile.accel_time']!r},"
            f"decel={fitted['slew.profile.decel_time']!r}")
    assert res["profiles"]["paper1"]["fitted"] == word
    assert res["profiles"]["paper1"]["start"] == "paper1:accel=2.0,decel=5.0"
    # the set carries its profile: beside the .ssv, and in the SSP the command wrote
    prof = (d / "out" / "synthprof-50t.profiles.toml").read_text()
    assert f'paper1 = "{word}"' in prof


def test_the_fitted_set_drives_its_profile_through_the_front_door(recovered):
    from crane_cosim.app.wiring import RunSpec, plan_run

    d, p = recovered
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((d / "out" / "calibration.json").read_text())
    word = res["profiles"]["paper1"]["fitted"]
    plan = plan_run(RunSpec("paper-slew-50t", ssp=d / "fitted.ssp",
                            parameter_set="synthprof-50t"))
    try:
        prof = plan.profiles[("crane", "slew.rate.cmd")]
        assert repr(prof) == word
        assert plan.parameters["crane"]["payload.swing.damping_ratio"] == \
            res["parameters"][2]["value"]
    finally:
        plan.system.close()
    # the scenario's own set keeps the bare signal; an explicit drive wins over the set's
    for pset, drives, want in (("paper-slew-50t", {}, "paper1"),
                               ("synthprof-50t", {"slew.rate.cmd": "paper1"}, "paper1")):
        plan = plan_run(RunSpec("paper-slew-50t", ssp=d / "fitted.ssp", parameter_set=pset,
                                drives=drives))
        try:
            assert repr(plan.profiles[("crane", "slew.rate.cmd")]) == want
        finally:
            plan.system.close()


def test_the_committed_paper_fit_sets_carry_one_fitted_profile():
    """ssp/calibrated/: every paper-fit set carries the same fitted words (one source: the
    calibration wrote all of them), each a valid word of its own signal."""
    from pathlib import Path

    import tomllib

    cal = Path(__file__).resolve().parent.parent / "ssp" / "calibrated"
    files = sorted(cal.glob("*.profiles.toml"))
    assert {f.name for f in files} == {f"{s}.profiles.toml" for s in (
        "paper-fit", "paper-fit-50t", "paper-fit-10t", "paper-fit-wind-10t")}
    words = [tomllib.loads(f.read_text()) for f in files]
    assert all(w == words[0] for w in words)
    assert set(words[0]) == {"paper1", "paper2"}
    for sig, word in words[0].items():
        assert is_profile_word(word) and word.startswith(sig + ":")
        _, accel, decel = parse_paper_word(word)
        # one accel_time and one decel_time for both signals (docs/paper-fit.toml)
        assert (accel, decel) == parse_paper_word(words[0]["paper1"])[1:]
