"""The HIL bench (issue 13) with real processes and real UDP sockets on 127.0.0.1.

Every bench is a `crane-cosim hil` process listening on an ephemeral port (``--listen
127.0.0.1:0``; it prints the port), run at a real-time factor > 1 to keep the tests short,
with a timeout and killed in ``finally``. No wall-clock assertions: bounds are counted in
simulation frames from the state datagrams.
"""

from __future__ import annotations

import json
import math
import random
import re
import signal
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from crane_cosim.engine.observers import read_csv
from crane_cosim.hil import bridge
from crane_cosim.hil.stats import Histogram

from fmu_host import EXE, BenchProcess, free_port


class Bench(BenchProcess):
    """A `crane-cosim hil` process; :attr:`port` once it listens."""

    def __init__(self, ssp, out, *args, timeout=60, listen=0):
        self.out = Path(out)
        self.cmd = [*EXE, "hil", "--ssp", ssp, "--listen", f"127.0.0.1:{listen}", "--out",
                    str(out), "--stats-json", str(self.out / "stats.json"), *args]
        self.p = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        self.timeout = timeout
        line = self.p.stdout.readline()
        m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        if not m:
            self.kill()
            raise AssertionError(f"bench did not start: {line!r} {self.p.stderr.read()}")
        self.port = int(m.group(1))
        self.addr = ("127.0.0.1", self.port)



def states_of(names, bench_states):
    return {n: i for i, n in enumerate(bench_states)}


# -- the wire format, in process -----------------------------------------------------------
def test_wire_format_round_trip_and_drop_reasons():
    d = bridge.pack_command(7, [0.1, -0.2, 3.0])
    assert d[:4] == b"CCMD" and struct.unpack_from("<4sHHQ", d) == (b"CCMD", 1, 3, 7)
    assert bridge.unpack_command(d, 3) == (7, (0.1, -0.2, 3.0))
    s = bridge.pack_state_datagram(12, 1_700_000_000_000_000_000, 0.12, [1.0, 2.0])
    assert struct.unpack_from("<4sHHQqd", s) == (b"CSTA", 1, 2, 12, 1_700_000_000_000_000_000,
                                                 0.12)
    assert bridge.unpack_state_datagram(s, 2) == (12, 1_700_000_000_000_000_000, 0.12,
                                                  (1.0, 2.0))
    bad = {"short": d[:10], "magic": b"XCMD" + d[4:], "version": d[:4] + b"\x02\x00" + d[6:],
           "count": bridge.pack_command(8, [0.0, 0.0]), "length": d[:-3],
           "nonfinite": bridge.pack_command(9, [0.0, math.nan, 0.0])}
    for reason, data in bad.items():
        with pytest.raises(bridge.BadDatagram) as e:
            bridge.unpack_command(data, 3)
        assert e.value.reason == reason


def test_histogram_is_fixed_size_and_percentiles():
    h = Histogram()
    n0 = len(h.counts)
    for us in range(1, 1001):
        h.add(us * 1000)
    h.add(5_000_000_000)               # 5 s: the overflow bucket
    assert len(h.counts) == n0
    assert h.percentile(50) == pytest.approx(501, abs=1)
    assert h.percentile(99) == pytest.approx(991, abs=10)
    assert h.summary()["max_us"] == 5e6


def test_describe_prints_the_layout(ssp):
    r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--describe", "--commands",
                        "crane.slew.rate.cmd", "--states", "crane.slew.rate,bench.watchdog"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["command"]["format"] == "<4sHHQ" and d["command"]["magic"] == "CCMD"
    assert d["state"]["format"] == "<4sHHQqd" and d["state"]["version"] == 1
    assert [s["name"] for s in d["state"]["signals"]] == ["crane.slew.rate", "bench.watchdog"]
    assert d["command"]["signals"][0]["unit"] == "rad/s"


# -- bad usage: exit 2, one line --------------------------------------------------------------
@pytest.mark.parametrize("case", ["port in use", "unknown signal", "state is an input",
                                  "command is an output"])
def test_bad_usage_exit_2_one_line(ssp, tmp_path, case):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        args = {"port in use": ["--listen", f"127.0.0.1:{busy.getsockname()[1]}"],
                "unknown signal": ["--states", "crane.slew.angle,crane.no.such"],
                "state is an input": ["--states", "crane.slew.angle,crane.luff.rate.cmd"],
                "command is an output": ["--commands", "crane.slew.angle"]}[case]
        r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--duration", "1", "--out",
                            str(tmp_path), *args], capture_output=True, text=True, timeout=60)
    finally:
        busy.close()
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("crane-cosim: "), r.stderr
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.csv"))


# -- closed loop --------------------------------------------------------------------------
def _controller(port, *args):
    """The controller first (it knocks until the bench answers), so the bench's first frame
    already has its command."""
    return subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port}",
                             "--idle-timeout", "30", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _closed_loop(ssp, out, anti_sway):
    port = free_port()
    ctl = _controller(port, "--duration", "105", *(["--anti-sway"] if anti_sway else []))
    bench = None
    try:
        # factor 4 (the issue's): a frame is 2.5 ms of wall-clock time, so the controller
        # (another Python process) answers within the next frame even on a loaded machine;
        # at factor 25 (0.4 ms a frame) a busy machine delays its commands by many frames
        # and the loop's phase margin goes (seen: 37 % instead of > 50 % less swing). The
        # watchdog counts simulated time: 10 s is 2.5 s of wall-clock time here.
        bench = Bench(ssp, out, "--factor", "4", "--duration", "105", "--max-overruns", "0",
                      "--command-timeout", "10", "--quiet", "--no-plots", listen=port,
                      timeout=180)
        assert bench.wait() == 0, bench.stderr
        cout, cerr = ctl.communicate(timeout=30)
        assert ctl.returncode == 0, cout + cerr
        assert "command-to-state latency" in cout
    finally:
        if bench is not None:
            bench.kill()
        if ctl is not None and ctl.poll() is None:
            ctl.kill()
            ctl.wait(timeout=10)
    return read_csv(out / "hil-paper-slew-50t.csv"), bench.stats()


def test_closed_loop_anti_sway_halves_the_residual_swing(ssp, tmp_path):
    runs = {}
    for fb in (False, True):
        (tmp_path / str(fb)).mkdir()
        runs[fb] = _closed_loop(ssp, tmp_path / str(fb), fb)
    resid = {}
    for fb, (d, stats) in runs.items():
        t = d["time"]
        assert t[-1] == pytest.approx(105.0)
        assert np.all(np.diff(t) > 0) and len(t) == 10501         # every frame recorded
        assert stats["datagrams"]["dropped_total"] == 0
        # the manoeuvre happened: paper signal 1 slews ~112 deg
        assert math.degrees(d["crane.slew.angle"][-1]) == pytest.approx(112.5, abs=5)
        resid[fb] = np.abs(d["crane.payload.swing.y"][t >= 75.0]).max()
    assert math.degrees(resid[False]) > 1.0                        # there is a swing to damp
    assert resid[True] <= 0.5 * resid[False], (resid, )


# -- watchdog and garbage --------------------------------------------------------------------
STATES = ["crane.slew.rate", "crane.slew.angle", "bench.watchdog", "bench.status",
          "bench.command.seq"]


def _recv_state(sock, m):
    data, _ = sock.recvfrom(65536)
    return bridge.unpack_state_datagram(data, m)


def test_watchdog_and_garbage(ssp, tmp_path):
    """A test-side controller answers every state with a slew command; between valid
    commands it sends every kind of garbage; then it goes silent, then sends again."""
    frame, timeout = 0.01, 0.2
    bench = Bench(ssp, tmp_path, "--factor", "4", "--duration", "4", "--max-overruns", "0",
                  "--states", ",".join(STATES), "--command-timeout", str(timeout), "--quiet",
                  "--no-plots")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10)
    rng = random.Random(1)
    seq = 0
    sent_bad = dict.fromkeys(bridge.DROP_REASONS, 0)
    frames = {}
    RATE = 0.02

    def garbage():
        kind = rng.choice(["random", "short", "magic", "version", "count", "nonfinite",
                           "stale"])
        good = bridge.pack_command(seq + 1, [RATE, 0.0, 0.0])
        if kind == "random":
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 60)))
            try:
                bridge.unpack_command(data, 3)
                return                                # (a valid one by chance: don't send)
            except bridge.BadDatagram as e:
                if e.reason == "stale":
                    return
                reason = e.reason
        elif kind == "short":
            data, reason = good[:rng.randint(0, 15)], "short"
        elif kind == "magic":
            data, reason = b"CSTA" + good[4:], "magic"
        elif kind == "version":
            data, reason = good[:4] + struct.pack("<H", 2) + good[6:], "version"
        elif kind == "count":
            data, reason = bridge.pack_command(seq + 1, [RATE] * 4), "count"
        elif kind == "nonfinite":
            data, reason = bridge.pack_command(seq + 1, [rng.choice([math.nan, math.inf]),
                                                         0.0, 0.0]), "nonfinite"
        else:
            data, reason = bridge.pack_command(max(seq - 3, 0), [9.9, 9.9, 9.9]), "stale"
        sock.sendto(data, bench.addr)
        sent_bad[reason] += 1

    try:
        sock.sendto(bridge.pack_command(1, [RATE, 0.0, 0.0]), bench.addr)
        seq = 1
        phase = "on"
        k_silent = k_back = None
        while True:
            try:
                k, wall, t, st = _recv_state(sock, len(STATES))
            except socket.timeout:
                break
            frames[k] = st
            if st[STATES.index("bench.status")] or t >= 4.0 - 1e-9:
                break
            if phase == "on" and t >= 1.5:
                phase, k_silent = "silent", k                 # stop sending
            if phase == "silent" and t >= 2.3:
                phase, k_back = "back", k
            if phase != "silent":
                seq += 1
                sock.sendto(bridge.pack_command(seq, [RATE, 0.0, 0.0]), bench.addr)
                if phase == "on":
                    for _ in range(rng.randint(0, 3)):
                        garbage()
        assert bench.wait() == 0, bench.stderr
    finally:
        sock.close()
        bench.kill()
    stats = bench.stats()
    dg = stats["datagrams"]
    # every bad datagram dropped under its reason, every good one applied
    assert dg["dropped"] == sent_bad, (dg, sent_bad)
    # (the answer to the last state or two may come after the bench's last frame)
    assert seq - 2 <= dg["applied"] <= seq
    assert dg["received"] == dg["applied"] + sum(sent_bad.values())
    assert sum(sent_bad.values()) > 50
    # frames kept coming: every frame computed and recorded
    assert stats["frames"] == 400
    d = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    assert len(d["time"]) == 401
    # no FMU ever saw a bad value: the slew command was only ever RATE or 0 (watchdog)
    cmd = d["crane.slew.rate.cmd"]
    assert np.all(np.isfinite(cmd)) and set(np.unique(cmd)) <= {0.0, RATE}
    assert np.all(d["crane.luff.rate.cmd"] == 0.0) and np.all(d["crane.hoist.rate.cmd"] == 0.0)
    # the watchdog: the first frame computed with the last command before the silence...
    ks = sorted(frames)
    iw, iseq, irate = (STATES.index(n) for n in ("bench.watchdog", "bench.command.seq",
                                                 "crane.slew.rate"))
    last_seq = max(frames[k][iseq] for k in ks if k <= k_silent + 1)
    k_last = min(k for k in ks if frames[k][iseq] == last_seq)
    engaged = [k for k in ks if k > k_last and frames[k][iw] == 1.0]
    assert engaged, "the watchdog never engaged"
    k_wd = engaged[0]
    # ... engages within command-timeout + 2 frames of it
    assert k_wd <= k_last + round(timeout / frame) + 2, (k_last, k_wd)
    assert frames[k_last][iw] == 0.0 and frames[k_last][irate] == pytest.approx(RATE)
    # the slew rate decays to zero while it holds
    held = [k for k in ks if k_wd <= k <= k_back and frames[k][iw] == 1.0]
    assert frames[held[-1]][irate] == pytest.approx(0.0, abs=1e-9)
    # sending again clears it
    after = [k for k in ks if k > k_back + 5]
    assert after and all(frames[k][iw] == 0.0 for k in after)
    assert frames[after[-1]][irate] == pytest.approx(RATE)


# -- refusal ---------------------------------------------------------------------------------
def test_refusal_last_datagram_status_1_csv_complete_exit_1(ssp, tmp_path):
    states = ["crane.luff.angle", "bench.status"]
    bench = Bench(ssp, tmp_path, "--factor", "4", "--duration", "30", "--states",
                  ",".join(states), "--quiet", "--no-plots")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10)
    last = None
    try:
        seq = 0
        while True:                     # raise the boom at 0.5 rad/s: out of (0, 90) deg
            seq += 1
            sock.sendto(bridge.pack_command(seq, [0.0, 0.5, 0.0]), bench.addr)
            try:
                last = _recv_state(sock, 2)
            except socket.timeout:
                break
            if last[3][1] != 0.0:
                break
        rc = bench.wait()
    finally:
        sock.close()
        bench.kill()
    assert rc == 1, bench.stderr
    assert last is not None and last[3][1] == 1.0             # bench.status = 1
    assert "STOPPED" in bench.stderr and "crane" in bench.stderr
    assert "Traceback" not in bench.stderr
    d = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    assert d["time"][-1] == pytest.approx(last[2])             # every frame up to the stop
    assert np.all(np.diff(d["time"]) > 0)
    assert bench.stats()["status"] == 1


# -- Ctrl-C ------------------------------------------------------------------------------------
def test_ctrl_c_exit_130_csv_complete(ssp, tmp_path):
    bench = Bench(ssp, tmp_path, "--factor", "4", "--send", "127.0.0.1:9", "--quiet",
                  "--no-plots", "--states", "crane.slew.angle")
    try:
        time.sleep(1.0)
        bench.p.send_signal(signal.SIGINT)
        rc = bench.wait()
    finally:
        bench.kill()
    assert rc == 130, bench.stderr
    d = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    assert len(d["time"]) > 10 and np.all(np.diff(d["time"]) > 0)
    assert d["time"][-1] == pytest.approx(bench.stats()["sim_time_s"])


# -- soak (short; bench/hil_soak.py has the two hours) ------------------------------------------
def _rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_soak_short_nothing_accumulates(ssp, tmp_path):
    """300 s simulated at factor 60 with the controller attached: the bench's RSS after the
    first 60 s of simulated time grows by less than 5 MB, no collection caused an overrun."""
    port = free_port()
    ctl = _controller(port, "--anti-sway", "--duration", "300")
    bench = None
    rss = []
    try:
        bench = Bench(ssp, tmp_path, "--factor", "60", "--duration", "300", "--max-overruns",
                      "0", "--quiet", "--no-plots", "--output-interval", "0.1",
                      "--command-timeout", "5", timeout=60,
                      listen=port)
        t_end = time.monotonic() + 50
        while bench.p.poll() is None and time.monotonic() < t_end:
            try:
                rss.append(_rss_kb(bench.p.pid))
            except (OSError, AssertionError):
                break
            time.sleep(0.1)
        assert bench.wait() == 0, bench.stderr
        ctl.communicate(timeout=30)
    finally:
        if bench is not None:
            bench.kill()
        if ctl is not None and ctl.poll() is None:
            ctl.kill()
            ctl.wait(timeout=10)
    stats = bench.stats()
    assert stats["frames"] == 30000, stats
    assert stats["datagrams"]["applied"] > 1000, stats     # the controller was attached
    assert stats["gc_in_overrun"] == 0
    # after warm-up (the first fifth of the samples: 60 s simulated at factor 60)
    warm = rss[len(rss) // 5:]
    assert len(warm) >= 5
    assert max(warm) - warm[0] < 5 * 1024, (warm[0], max(warm))
