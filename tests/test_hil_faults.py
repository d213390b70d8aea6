"""`crane-cosim hil --faults` and `--checkpoint`/`--resume` (issue 14) with real processes and
real UDP sockets on 127.0.0.1 (factor 4, ephemeral ports, timeouts, killed in finally)."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from crane_cosim.engine.observers import read_csv
from crane_cosim.faults import DropDecision
from crane_cosim.hil import bridge

from fmu_host import EXE

H = 0.01


def _start(ssp, out, *args):
    p = subprocess.Popen([*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--out",
                          str(out), "--stats-json", str(Path(out) / "stats.json"), "--factor",
                          "4", "--quiet", "--no-plots", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    if not m:
        p.kill()
        p.wait(timeout=10)
        raise AssertionError(f"bench did not start: {line!r} {p.stderr.read()}")
    return p, ("127.0.0.1", int(m.group(1)))


def _kill(p):
    if p.poll() is None:
        p.kill()
        p.wait(timeout=10)


FAULTS = """
[[fault]]
kind = "freeze"
target = "crane.slew.angle"
start = 1.0
end = 2.0

[[fault]]
kind = "drop"
name = "lost"
target = "states"
fraction = 0.3
seed = 7
start = 0.5
end = 2.5
"""
STATES = ["crane.slew.angle", "crane.slew.rate", "fault.freeze-1", "fault.lost"]


def test_freeze_and_drop_states(ssp, tmp_path):
    """freeze on a state signal: the sent value holds over its window (the model's own goes
    on: it jumps back at the end); drop on states: exactly the frames DropDecision names are
    missing; the fault flags are in the state list."""
    (tmp_path / "f.toml").write_text(FAULTS)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    rx.settimeout(20)
    p, addr = _start(ssp, tmp_path, "--faults", str(tmp_path / "f.toml"), "--duration", "3",
                     "--states", ",".join(STATES), "--command-timeout", "100", "--send",
                     f"127.0.0.1:{rx.getsockname()[1]}")
    frames = {}
    try:
        rx.sendto(bridge.pack_command(1, [0.05, 0.0, 0.0]), addr)     # slew, once
        while True:
            try:
                k, _w, t, st = bridge.unpack_state_datagram(rx.recvfrom(65536)[0], len(STATES))
            except socket.timeout:
                break
            frames[k] = (t, st)
            if t >= 3.0 - 1e-9:
                break
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    finally:
        rx.close()
        _kill(p)
    d = DropDecision(0.3, 7)
    expected = {k for k in range(301) if not (0.5 - 1e-9 <= k * H < 2.5 - 1e-9 and d.drops(k))}
    assert set(frames) == expected
    assert 301 - len(expected) > 20                        # the schedule dropped some
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["datagrams"]["state_fault_dropped"] == 301 - len(expected)
    ks = sorted(frames)
    ang = {k: frames[k][1][0] for k in ks}
    flag = {k: frames[k][1][2] for k in ks}
    inside = [k for k in ks if 100 <= k < 200]
    assert {ang[k] for k in inside} == {ang[inside[0]]}          # held
    assert all(flag[k] == 1.0 for k in inside)
    assert all(flag[k] == 0.0 for k in ks if k < 100 or k >= 200)
    before = [ang[k] for k in ks if 50 <= k < 100]
    after = [ang[k] for k in ks if k >= 200]
    assert np.all(np.diff(before) > 0) and np.all(np.diff(after) > 0)   # slewing outside
    assert after[0] > ang[inside[0]] + 0.5 * 0.05 * 1.0       # the model went on slewing
    assert {frames[k][1][3] for k in ks if 50 <= k < 250} == {1.0}       # (received ones)
    # the CSV records what the outside sees, with the fault columns
    c = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    w = (c["time"] >= 1.0 - 1e-9) & (c["time"] < 2.0 - 1e-9)
    assert len(np.unique(c["crane.slew.angle"][w])) == 1
    assert np.all(c["fault.freeze-1"][w] == 1.0) and np.all(c["fault.freeze-1"][~w] == 0.0)


def test_faults_bad_schedule_exit_2(ssp, tmp_path):
    (tmp_path / "bad.toml").write_text('[[fault]]\nkind = "freeze"\nstart = 1.0\n'
                                       'target = "crane.no.such"\n')
    r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--duration",
                        "1", "--out", str(tmp_path), "--faults", str(tmp_path / "bad.toml")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "crane.no.such" in lines[0], r.stderr


def test_checkpoint_on_sigterm_then_resume(ssp, tmp_path):
    ck = tmp_path / "bench.ckpt"
    p, _ = _start(ssp, tmp_path, "--checkpoint", str(ck), "--send", "127.0.0.1:9")
    try:
        time.sleep(1.5)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        _kill(p)
    assert p.returncode == 143, err
    m = re.search(r"checkpoint: .* \(t = ([0-9.]+) s", out)
    assert m, out
    t_ck = float(m.group(1))
    assert t_ck > 0.5 and ck.is_file()
    csv = tmp_path / "hil-paper-slew-50t.csv"
    assert read_csv(csv)["time"][-1] == pytest.approx(t_ck)
    # resume: the run goes on from the checkpoint's time to t_ck + 1 s; the CSV continues
    stop = round(t_ck + 1.0, 2)
    p, _ = _start(ssp, tmp_path, "--resume", str(ck), "--duration", str(stop), "--send",
                  "127.0.0.1:9")
    try:
        out, err = p.communicate(timeout=60)
    finally:
        _kill(p)
    assert p.returncode == 0, err
    assert f"resumed from {ck} at t = {t_ck:g} s" in out
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["sim_time_s"] == pytest.approx(stop)
    assert stats["frames"] == round((stop - t_ck) / H)
    d = read_csv(csv)
    assert d["time"][0] == 0.0 and d["time"][-1] == pytest.approx(stop)
    assert np.allclose(np.diff(d["time"]), H)                   # every frame once
    # damaged, and foreign (another frame): exit 2, one line, the checkpoint kept
    before = ck.read_bytes()
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(before[: len(before) // 2])
    for args in (["--resume", str(bad)], ["--resume", str(ck), "--frame", "0.02"]):
        r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--out",
                            str(tmp_path / "x"), "--duration", "100", *args],
                           capture_output=True, text=True, timeout=60)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "checkpoint" in lines[0] and "Traceback" not in r.stderr
    assert ck.read_bytes() == before
    assert not (tmp_path / "x").exists() or not list((tmp_path / "x").glob("*.csv"))
