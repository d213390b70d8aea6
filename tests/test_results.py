"""The results a crane engineer reads (issue 23): the summary's relative difference and verdict
against the stated tolerance, the hook load and its dynamic factor, the windless baseline of
``paper-wind-10t`` run in the same invocation, the overview PNG by default and the single
panels on request, the paper's numbers as reference lines read from the summary's table."""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from crane_cosim.app.plots import _panels, _references, dynamic_factor, static_tension
from crane_cosim.app.scenarios import SCENARIOS
from crane_cosim.app.summary import TOLERANCE, Row, format_summary, hook_load

from fmu_host import EXE


def cli(*args, timeout=300, cwd=None):
    r = subprocess.run([*EXE, *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd)
    return r.returncode, r.stdout, r.stderr


def files(folder):
    """The names in ``folder`` but the hidden ones (the results' lock folder)."""
    return sorted(p.name for p in folder.iterdir() if p.name[0] != ".")


def test_relative_difference_and_verdict_against_hand_values():
    sc = SCENARIOS["paper-slew-50t"]
    rows = [Row("boom-head Z deflection at rest after slewing [mm]", -1764.89, -1767.3, -1764.6),
            Row("peak swing, luffing plane [deg]", 2.69, 2.31, 2.10),
            Row("peak swing, slewing plane [deg]", 2.31 * 1.149, 2.31, None),  # inside 15 %
            Row("x [deg]", math.nan, 2.6, None), Row("y [mm]", 3.0, None, None)]
    assert TOLERANCE == 0.15
    assert rows[0].difference == pytest.approx(2.41)
    assert rows[0].relative == pytest.approx(2.41 / 1767.3) and rows[0].verdict == "ok"
    assert rows[1].relative == pytest.approx(0.38 / 2.31)          # 16.45 %: outside 15 %
    assert rows[1].verdict == "off"
    assert rows[2].verdict == "ok" and rows[2]._replace(ours=2.31 * 1.151).verdict == "off"
    assert rows[2]._replace(ours=2.31 * 0.851).verdict == "ok"
    assert rows[2]._replace(ours=2.31 * 0.849).verdict == "off"
    assert rows[1]._replace(tolerance=0.2).verdict == "ok"
    for r in rows[3:]:                                   # nothing to compare: no verdict
        assert r.difference is None and r.relative is None and r.verdict is None
    text = format_summary(sc, rows).splitlines()
    assert text[1].split()[-2:] == ["rel.", "verdict"]
    assert text[2].split()[-4:] == ["+2.41", "+0.1", "%", "ok"]
    assert text[3].endswith("+16.5 %  off") and text[4].endswith("+14.9 %  ok")
    assert text[5].endswith("n/a") and "within 15 % of the paper's model" in text[7]


def test_dynamic_factor_of_a_hand_made_record():
    d = {"time": np.array([0.0, 1.0, 2.0]),
         "crane.rope.tension": np.array([98100.0, 127530.0, 90000.0])}
    assert static_tension(d) == 98100.0
    assert dynamic_factor(d) == (127530.0, 1.0, pytest.approx(1.3))
    # the peak over every step (RunResult.peaks) wins over the recorded rows'
    assert dynamic_factor(d, {"crane.rope.tension": (130000.0, 1.5)})[::2] == (
        130000.0, pytest.approx(130000.0 / 98100.0))
    assert hook_load({"time": d["time"]}) is None
    assert math.isnan(dynamic_factor({"time": d["time"]})[2])


def test_reference_lines_read_the_summarys_table():
    sc = SCENARIOS["paper-slew-50t"]
    refs = _references(sc)
    assert {v for _, _, v, _ in refs["swing"]} == {2.31, 2.60}
    assert refs["boom-head-z"] == [("crane.boom.head.deflection.z", "rest", -1767.3,
                                    "paper -1767.3 mm")]
    # another number in the table, another line: one source
    other = replace(sc, paper={**sc.paper, "peak swing, slewing plane [deg]": (3.0, None)})
    assert {v for _, _, v, _ in _references(other)["swing"]} == {2.31, 3.0}
    # the wind case: the windless peak plus the paper's increase, the static offset in m
    w = _references(SCENARIOS["paper-wind-10t"])
    assert sorted(v for _, _, v, _ in w["swing"]) == pytest.approx([4.29 + 0.29, 5.19 + 0.19])
    assert w["payload-offset"][0][2] == pytest.approx(0.385)
    assert _references(None) == {}


def test_no_flat_wind_or_slew_panel():
    t = np.linspace(0, 1, 5)
    d = {"time": t, **{c: np.zeros(5) for c in (
        "crane.payload.swing.x", "crane.payload.swing.y", "crane.rope.tension",
        "wind.head.speed", "wind.payload.speed", "crane.slew.rate", "crane.slew.rate.cmd")}}
    assert [k for k, _ in _panels(d)] == ["swing", "hook-load"]     # a swing of 0 is a result
    d["wind.payload.speed"] = t
    d["crane.slew.rate.cmd"] = t
    assert [k for k, _ in _panels(d)] == ["swing", "hook-load", "drive", "wind-speed"]


def test_a_run_at_rest_has_the_payload_weight_as_hook_load_and_a_dynamic_factor_of_1(
        fmus, tmp_path):
    """No slewing, no wind: the crane starts in static equilibrium and stays there; the rope
    carries m_q g = 50 000 kg x 9.81 m/s2 = 490 500 N (hook block in m_q) at every step. The
    default plots: the overview PNG only, without a slew or wind panel."""
    rc, out, err = cli("run", "paper-slew-50t", "--slew", "0", "--stop", "5", "--ssp",
                       fmus["SSP"], "--no-progress", "--out", tmp_path, "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["schema"] == "crane-cosim/run/2"
    assert files(tmp_path) == ["paper-slew-50t.csv",
                                                           "paper-slew-50t.png"]
    assert d["plots"] == [str(tmp_path / "paper-slew-50t.png")]
    h = d["hook_load"]
    assert h["static_N"] == pytest.approx(50000 * 9.81, rel=1e-9)
    assert h["peak_N"] == pytest.approx(50000 * 9.81, rel=1e-6)
    assert h["dynamic_factor"] == pytest.approx(1.0, abs=1e-6)
    for r in d["summary"]:                      # the rows carry the new keys
        assert {"difference", "relative_difference", "tolerance", "verdict"} <= set(r)
        if r["verdict"] is not None:
            rel = (r["crane_cosim"] - r["paper"]) / abs(r["paper"])
            assert r["relative_difference"] == pytest.approx(rel)
            assert r["verdict"] == ("ok" if abs(rel) <= r["tolerance"] else "off")
    swing = next(r for r in d["summary"] if r["quantity"].startswith("peak swing, slew"))
    assert swing["crane_cosim"] == 0.0 and swing["verdict"] == "off"       # -100 %
    rc, out, err = cli("plot", tmp_path / "paper-slew-50t.csv", "--plots", "all", "--out",
                       tmp_path / "all")
    assert rc == 0, err
    assert files(tmp_path / "all") == sorted(
        f"paper-slew-50t{s}.png" for s in ("", "-boom-head-z", "-hook-load",
                                           "-payload-offset", "-swing"))


def test_paper_wind_10t_runs_its_windless_baseline_and_fills_every_row(fmus, tmp_path):
    """The increments over the windless case equal those against a separate run of
    ``paper-slew-10t`` (the wind case's parameter set without the wind), computed by hand
    from the two CSVs."""
    from crane_cosim.engine.observers import read_csv

    wind = ["--set", "wind.onset.time=5", "--stop", "15", "--ssp", fmus["SSP"],
            "--no-progress", "--no-plots"]
    rc, out, err = cli("run", "paper-wind-10t", *wind, "--out", tmp_path / "w", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["baseline"]["status"] == "done" and d["baseline"]["steps"] == 1500
    assert d["baseline"]["overrides"] == {"wind.mean.speed": 0.0}
    q = {r["quantity"]: r for r in d["summary"]}
    assert len(q) == 5 and all(r["crane_cosim"] is not None for r in q.values()), q
    from crane_cosim import run

    b = run("paper-slew-10t", ssp=fmus["SSP"], stop_time=15.0, out_dir=None, progress=False,
            overrides={"wind.onset.time": 5.0}).raise_for_error().data
    w = read_csv(tmp_path / "w" / "paper-wind-10t.csv")
    for col, name in (("crane.payload.swing.x", "luffing"), ("crane.payload.swing.y",
                                                              "slewing")):
        inc = math.degrees(np.max(np.abs(w[col])) - np.max(np.abs(b[col])))
        assert inc > 0.01                                   # the wind swung the payload
        assert q[f"increase of peak swing, {name} plane [deg]"]["crane_cosim"] == \
            pytest.approx(inc, abs=1e-12)
    dpos = np.hypot(w["crane.payload.pos.x"] - b["crane.payload.pos.x"],
                    w["crane.payload.pos.y"] - b["crane.payload.pos.y"])
    assert q["largest change of payload position, wind vs no wind [mm]"]["crane_cosim"] == \
        pytest.approx(1e3 * np.max(dpos), abs=1e-9)
    for r in q.values():                        # a verdict wherever the paper has a number
        assert (r["verdict"] is None) == (r["paper"] is None), r


def test_plots_option_is_checked_before_anything_runs(fmus, tmp_path):
    from crane_cosim import run

    with pytest.raises(ValueError, match="plots 'some'"):
        run("paper-slew-50t", ssp=fmus["SSP"], out_dir=tmp_path, plots="some")
    assert not files(tmp_path)
    rc, _, err = cli("run", "--plots", "some", "--ssp", fmus["SSP"], "--out", tmp_path)
    assert rc == 2 and "'some'" in err and not files(tmp_path)
