"""The command line's conveniences (issue 23), through the installed command in a fresh
process: --version, usage on a bare call, "did you mean", a quiet closed pipe, plain help
with defaults and the PROFILE syntax, one-line errors for files that are not what they
should be, and --json with a schema key for run, list, fmu-info and cache."""

from __future__ import annotations

import json
import subprocess

import pytest

from fmu_host import EXE


def cli(*args, timeout=300, cwd=None):
    r = subprocess.run([*EXE, *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd)
    return r.returncode, r.stdout, r.stderr


def test_version():
    from crane_cosim.build.sources import version

    rc, out, err = cli("--version")
    assert rc == 0 and out.startswith(f"crane-cosim {version()} (Python 3."), out + err


def test_a_bare_call_prints_usage_and_exits_2(tmp_path):
    rc, out, err = cli(cwd=tmp_path)
    assert rc == 2 and "usage: crane-cosim" in err and "crane-cosim run" in err
    assert not list(tmp_path.iterdir())                   # no run, nothing written


@pytest.mark.parametrize("args, near", [
    (["rn"], "'run'"),
    (["run", "--stp", "3"], "'--stop'"),
    (["list", "variable"], "'variables'"),
])
def test_did_you_mean_for_commands_options_and_choices(args, near):
    rc, _, err = cli(*args)
    lines = err.strip().splitlines()
    assert rc == 2 and "did you mean" in lines[-1] and near in lines[-1], err


def test_did_you_mean_for_scenarios_parameter_sets_and_variables(fmus, tmp_path):
    ssp = fmus["SSP"]
    for args, near in ((["run", "paper-slew-5t"], "'paper-slew-50t'"),
                       (["run", "--parameter-set", "paper-wnd-10t"], "'paper-wind-10t'"),
                       (["run", "--set", "crane.payload.mas=3"], "'payload.mass'"),
                       (["run", "--record", "crane.slew.angl"], "'crane.slew.angle'")):
        rc, _, err = cli(*args, "--ssp", ssp, "--stop", "0.1", "--no-plots", "--no-progress",
                         "--out", tmp_path)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, err
        assert "did you mean" in lines[0] and near in lines[0], lines[0]


def test_a_closed_pipe_ends_quietly(fmus):
    """`crane-cosim list variables | head -1`: before, "Broken pipe" and exit 2."""
    p = subprocess.Popen([*EXE, "list", "variables", "--ssp", str(fmus["SSP"])],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = p.stdout.readline()
    p.stdout.close()                                      # the reader goes away
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 0, err
    assert first.startswith(b"variables of") and err == ""


def test_help_is_plain_text_with_defaults_and_the_profile_syntax():
    rc, out, _ = cli("--help")
    assert rc == 0 and "``" not in out and ":mod:" not in out
    assert "crane-cosim run" in out and "Exit status" in out
    rc, out, _ = cli("run", "--help")
    assert rc == 0 and "(default: 0.01)" in out and "(default: 0.05)" in out
    assert "PROFILE" in out and "paper1" in out and "FILE.csv[:COLUMN]" in out
    for cmd in ("list", "plot", "build", "cache", "fmu-info", "hil", "controller", "sweep",
                "envelope", "calibrate", "view"):
        rc, out, _ = cli(cmd, "--help")
        assert rc == 0, cmd
        # every argument has a help text: argparse prints an argument's line alone
        # (no text after it) only when it has none
        body = out.split("\n\n", 1)[1]
        for line in body.splitlines():
            s = line.strip()
            if s.startswith("-") and "  " not in s and not s.endswith(","):
                nxt = body.splitlines()[body.splitlines().index(line) + 1].strip() \
                    if line != body.splitlines()[-1] else ""
                assert nxt and not nxt.startswith("-"), (cmd, line)


@pytest.mark.parametrize("path, words", [
    ("/etc/passwd", ["fmu-info /etc/passwd", "not an FMU"]),
    ("/nonexistent.fmu", ["fmu-info /nonexistent.fmu", "no such file"]),
])
def test_fmu_info_of_a_file_that_is_not_an_fmu(path, words):
    rc, _, err = cli("fmu-info", path)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and all(w in lines[0] for w in words), err


def test_json_outputs_carry_their_schema_and_documented_keys(fmus, tmp_path):
    rc, out, err = cli("list", "--ssp", fmus["SSP"], "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["schema"] == "crane-cosim/list/1"
    assert {"parameter_sets", "variables"} <= set(d)
    v = next(x for x in d["variables"] if x["name"] == "crane.payload.mass")
    assert {"causality", "type", "unit", "start", "min", "max", "description"} <= set(v)
    assert v["causality"] == "parameter" and v["unit"] == "kg"
    rc, out, err = cli("list", "scenarios", "--json")
    d = json.loads(out)
    assert [s["name"] for s in d["scenarios"]][:1] == ["paper-slew-50t"]

    rc, out, err = cli("fmu-info", fmus["Crane"], "--json")
    d = json.loads(out)
    assert rc == 0 and d["schema"] == "crane-cosim/fmu-info/1" and d["fmu"] == str(fmus["Crane"])

    rc, out, err = cli("run", "paper-slew-50t", "--ssp", fmus["SSP"], "--stop", "20",
                       "--no-plots", "--no-progress", "--out", tmp_path, "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["schema"] == "crane-cosim/run/2" and d["status"] == "done"
    assert d["steps"] == 2000 and d["reached_s"] == pytest.approx(20.0)
    assert d["csv"] == str(tmp_path / "paper-slew-50t.csv")
    q = {r["quantity"]: r for r in d["summary"]}
    assert "peak swing, slewing plane [deg]" in q
    assert q["peak swing, slewing plane [deg]"]["paper"] == 2.60


def test_cache_json(tmp_path):
    import os

    env = {**os.environ, "CRANE_COSIM_CACHE": str(tmp_path)}
    r = subprocess.run([*EXE, "cache", "--json"], capture_output=True, text=True, env=env,
                       timeout=120)
    d = json.loads(r.stdout)
    assert r.returncode == 0 and d["schema"] == "crane-cosim/cache/1"
    assert d["ssp"].startswith(str(tmp_path)) and d["built"] is False
