"""Fault injection in `crane-cosim run --faults FILE`: every kind changes what it should and
nothing else; the same schedule and seed give the same bytes; bad schedules are refused by
name. Real FMUs through the SSP, the real command in its own process."""

import math

import numpy as np
import pytest

from crane_cosim.engine.observers import read_csv
from crane_cosim.faults import DropDecision, FaultError, parse_schedule

from fmu_host import crane_cosim

H = 0.01


def run_csv(fmus, out, *args, name="run"):
    crane_cosim("run", *args, "--ssp", fmus["SSP"], "--out", out, "--name", name,
                "--no-plots", "--no-baseline", "--no-progress")
    return out / f"{name}.csv"


def schedule(path, *entries):
    lines = []
    for e in entries:
        lines.append("[[fault]]")
        for k, v in e.items():
            lines.append(f"{k} = {v!r}".replace("'", '"'))
        lines.append("")
    path.write_text("\n".join(lines))
    return path


OUTPUTS = ("crane.payload.swing.x,crane.payload.swing.y,crane.rope.tension,crane.slew.angle,"
           "crane.slew.rate,crane.slew.rate.cmd,crane.boom.head.pos.z,wind.head.speed")


def window(d, a, b):
    return (d["time"] >= a - 1e-9) & (d["time"] < b - 1e-9)


def test_output_faults_change_what_the_outside_sees_and_nothing_else(fmus, tmp_path):
    """freeze, offset, noise and delay on unconnected outputs: the recorded target changes
    as specified inside its window only, every other column (and the targets outside their
    windows) is bitwise the run without faults: the model's own state is untouched."""
    f = schedule(tmp_path / "out.toml",
                 {"kind": "freeze", "start": 10.0, "end": 20.0, "target": "crane.payload.swing.x"},
                 {"kind": "offset", "start": 5.0, "end": 15.0, "target": "crane.rope.tension",
                  "value": 1000.0},
                 {"kind": "noise", "start": 12.0, "end": 22.0, "target": "crane.payload.swing.y",
                  "sigma": 0.001, "seed": 7},
                 {"kind": "delay", "start": 11.0, "end": 21.0, "target": "crane.slew.angle",
                  "frames": 10})
    args = ["paper-slew-50t", "--stop", 25, "--record", OUTPUTS]
    base = read_csv(run_csv(fmus, tmp_path / "a", *args))
    got = read_csv(run_csv(fmus, tmp_path / "b", *args, "--faults", f))
    targets = {"crane.payload.swing.x": (10, 20), "crane.rope.tension": (5, 15),
               "crane.payload.swing.y": (12, 22), "crane.slew.angle": (11, 21)}
    for col in base:
        if col not in targets:
            assert np.array_equal(got[col], base[col]), col
    for col, (a, b) in targets.items():
        w = window(base, a, b)
        assert np.array_equal(got[col][~w], base[col][~w]), col
        assert not np.array_equal(got[col][w], base[col][w]), col
    w = window(base, 10, 20)
    frozen = got["crane.payload.swing.x"][w]
    assert np.all(frozen == frozen[0]) and frozen[0] == base["crane.payload.swing.x"][w][0]
    assert np.ptp(base["crane.payload.swing.x"][w]) > 1e-3          # the model's own moves
    w = window(base, 5, 15)
    assert np.array_equal(got["crane.rope.tension"][w], base["crane.rope.tension"][w] + 1000.0)
    w = window(base, 12, 22)
    n = (got["crane.payload.swing.y"][w] - base["crane.payload.swing.y"][w]) / 0.001
    assert len(n) == 200 and abs(n.mean()) < 0.3 and 0.75 < n.std() < 1.25
    w = np.flatnonzero(window(base, 11, 21))            # 10 frames = 2 rows of 50 ms late
    assert np.array_equal(got["crane.slew.angle"][w], base["crane.slew.angle"][w - 2])


def test_same_schedule_and_seed_same_bytes_other_seed_other_noise(fmus, tmp_path):
    entry = {"kind": "noise", "start": 2.0, "end": 8.0, "target": "crane.payload.swing.y",
             "sigma": 0.01, "seed": 11}
    args = ["paper-wind-10t", "--stop", 10, "--set", "wind.onset.time=1",
            "--fault-columns"]
    f = schedule(tmp_path / "n.toml", entry,
                 {"kind": "gust", "start": 3.0, "end": 6.0, "speed": 5.0, "direction": 1.0,
                  "rise": 1.0})
    one = run_csv(fmus, tmp_path / "1", *args, "--faults", f).read_bytes()
    two = run_csv(fmus, tmp_path / "2", *args, "--faults", f).read_bytes()
    assert one == two
    g = schedule(tmp_path / "m.toml", {**entry, "seed": 12},
                 {"kind": "gust", "start": 3.0, "end": 6.0, "speed": 5.0, "direction": 1.0,
                  "rise": 1.0})
    assert run_csv(fmus, tmp_path / "3", *args, "--faults", g).read_bytes() != one


def test_gust_adds_wind_at_head_and_payload_and_the_flags_mark_the_window(fmus, tmp_path):
    """The crane's wind inputs get speed * ramp * (cos d, sin d) on top of what the wind
    component delivers (no mean wind here: exactly the gust); the payload answers only
    after the gust starts; fault.<name> is 1 on the rows start <= t < end."""
    d, v, rise = 0.5236, 8.0, 2.0
    f = schedule(tmp_path / "g.toml", {"kind": "gust", "name": "g", "start": 5.0, "end": 15.0,
                                       "speed": v, "direction": d, "rise": rise})
    rec = ("crane.wind.head.vel.x,crane.wind.head.vel.y,crane.wind.payload.vel.x,"
           "crane.wind.payload.vel.y,wind.head.vel.x,crane.payload.pos.x,crane.payload.pos.y")
    args = ["paper-slew-50t", "--stop", 20, "--record", rec]
    base = read_csv(run_csv(fmus, tmp_path / "a", *args))
    got = read_csv(run_csv(fmus, tmp_path / "b", *args, "--faults", f, "--fault-columns"))
    t = got["time"]
    # the input recorded at t was set for the step [t - h, t]: the gust sampled at t - h
    ts = t - H
    ramp = np.clip(np.minimum((ts - 5.0) / rise, (15.0 - ts) / rise), 0.0, 1.0)
    ramp[(ts < 5.0 - 1e-9) | (ts >= 15.0 - 1e-9)] = 0.0
    for where in ("head", "payload"):
        np.testing.assert_allclose(got[f"crane.wind.{where}.vel.x"], v * ramp * math.cos(d),
                                   atol=1e-12)
        np.testing.assert_allclose(got[f"crane.wind.{where}.vel.y"], v * ramp * math.sin(d),
                                   atol=1e-12)
    assert np.all(base["crane.wind.head.vel.x"] == 0.0) and np.all(got["wind.head.vel.x"] == 0.0)
    before = t <= 5.0 + 1e-9
    for c in ("crane.payload.pos.x", "crane.payload.pos.y"):
        assert np.array_equal(got[c][before], base[c][before])
        assert np.max(np.abs(got[c] - base[c])) > 1e-3
    assert np.array_equal(got["fault.g"], window(got, 5.0, 15.0).astype(float))


def test_drive_faults_stuck_limit_and_dropped_commands(fmus, tmp_path):
    """On a slew command ramping 0 -> 0.03 rad/s over 20 s: dropped command frames keep the
    previous command (exactly the frames DropDecision names), a stuck drive holds the rate
    it had at the fault's start, a limited one is clamped; outside the windows the drive
    follows its command again, and before the first fault everything is bitwise the
    fault-free run."""
    prof = tmp_path / "slew.csv"
    prof.write_text("time,rate\n0,0\n20,0.03\n")
    f = schedule(tmp_path / "d.toml",
                 {"kind": "drop", "start": 2.0, "end": 4.0, "target": "commands",
                  "fraction": 0.4, "seed": 5},
                 {"kind": "drive-stuck", "start": 6.0, "end": 8.0,
                  "target": "crane.slew.rate.cmd"},
                 {"kind": "drive-limit", "start": 10.0, "end": 12.0,
                  "target": "crane.slew.rate.cmd", "max": 0.012})
    args = ["paper-slew-50t", "--stop", 14, "--slew", prof, "--output-interval", H,
            "--record", OUTPUTS]
    base = read_csv(run_csv(fmus, tmp_path / "a", *args))
    got = read_csv(run_csv(fmus, tmp_path / "b", *args, "--faults", f))
    t, rate, cmd = got["time"], got["crane.slew.rate"], base["crane.slew.rate"]
    pre = t <= 2.0 + 1e-9
    for c in base:
        assert np.array_equal(got[c][pre], base[c][pre]), c
    # dropped: the command of the step [t - h, t] is the one before; the drive reaches its
    # command at the step end, so the rate recorded at t is that command
    dec = DropDecision(0.4, 5)
    dropped = np.array([2.0 - 1e-9 <= tt - H < 4.0 - 1e-9 and dec.drops(round((tt - H) / H))
                        for tt in t])
    assert 0.25 < dropped.sum() / 200 < 0.55
    k = np.flatnonzero(window(got, 2.0, 4.0 + H))
    for i in k:
        assert rate[i] == (rate[i - 1] if dropped[i] else cmd[i]), t[i]
    # stuck from 6 s: the rate it had at 6 s, held through the window
    w = window(got, 6.0 + H, 8.0 + H)
    i6 = np.flatnonzero(np.isclose(t, 6.0))[0]
    assert np.all(rate[w] == cmd[i6]) and np.ptp(cmd[w]) > 1e-3
    # limited: clamped at 0.012 while the command is above
    w = window(got, 10.0 + H, 12.0 + H)
    assert np.all(cmd[w] > 0.012) and np.all(rate[w] == 0.012)
    after = t > 12.0 + 1.5 * H
    np.testing.assert_array_equal(rate[after], cmd[after])      # follows its command again
    between = window(got, 4.0 + 1.5 * H, 6.0)
    np.testing.assert_array_equal(rate[between], cmd[between])


def test_bad_schedules_are_refused_by_name_in_one_line(fmus, tmp_path):
    cases = [
        ({"kind": "jam", "start": 1.0, "end": 2.0}, "unknown kind 'jam'"),
        ({"kind": "freeze", "start": 1.0, "end": 2.0, "target": "crane.slew.angle",
          "speed": 3.0}, "unknown key 'speed'"),
        ({"kind": "offset", "start": 1.0, "end": 2.0, "target": "crane.slew.angle"},
         "no 'value'"),
        ({"kind": "freeze", "start": 3.0, "end": 2.0, "target": "crane.slew.angle"},
         "must be after start"),
        ({"kind": "delay", "start": 1.0, "end": 2.0, "target": "crane.slew.angle",
          "frames": 1.5}, "frames must be an integer"),
        ({"kind": "freeze", "start": 1.0, "end": 2.0, "target": "crane.nothing"},
         "no variable 'crane.nothing'"),
        ({"kind": "freeze", "start": 1.0, "end": 2.0, "target": "crane.slew.rate.cmd"},
         "needs a Real output"),
        ({"kind": "drop", "start": 1.0, "end": 2.0, "target": "states", "fraction": 0.1},
         "target \"states\""),
    ]
    for entry, words in cases:
        f = schedule(tmp_path / "bad.toml", entry)
        r = crane_cosim("run", "--ssp", fmus["SSP"], "--stop", 1, "--out", tmp_path / "o",
                        "--faults", f, check=False)
        assert r.returncode == 2, (entry, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "fault 1" in lines[0], lines
    (tmp_path / "x.toml").write_text("[[fault]\nkind=")
    r = crane_cosim("run", "--ssp", fmus["SSP"], "--stop", 1, "--out", tmp_path / "o",
                    "--faults", tmp_path / "x.toml", check=False)
    assert r.returncode == 2 and "not valid TOML" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_schedule_names_defaults_and_the_drop_decision():
    s = parse_schedule({"fault": [
        {"kind": "gust", "start": 1.0, "end": 9.0, "speed": 3.0, "direction": 0.0},
        {"kind": "freeze", "name": "frozen", "start": 2, "target": "crane.slew.angle"}]})
    assert s.names() == ["gust-1", "frozen"]
    assert s.faults[0].params["rise"] == 0.0 and math.isinf(s.faults[1].end)
    flags = dict(s.columns())
    assert flags["fault.gust-1"](1.0) == 1.0 and flags["fault.gust-1"](9.0) == 0.0
    with pytest.raises(FaultError, match="also the name"):
        parse_schedule({"fault": [{"kind": "freeze", "name": "a", "start": 0,
                                   "target": "c.v"}] * 2})
    with pytest.raises(FaultError, match="unknown key 'faults'"):
        parse_schedule({"faults": []})
    d = DropDecision(0.25, seed=3)
    picks = [d.drops(k) for k in range(20000)]
    assert picks == [DropDecision(0.25, seed=3).drops(k) for k in range(20000)]
    assert 0.23 < sum(picks) / len(picks) < 0.27
    assert picks != [DropDecision(0.25, seed=4).drops(k) for k in range(20000)]
    assert not any(DropDecision(0.0).drops(k) for k in range(100))
    assert all(DropDecision(1.0).drops(k) for k in range(100))
