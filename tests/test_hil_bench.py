"""The HIL bench on the one-FMU system, its described layout, its statistics JSON and its
real-time options (issues 21, 24, 27), with real `crane-cosim hil` processes and real UDP
sockets on 127.0.0.1.

No wall-clock assertions: the runs are short (a few hundred frames), every process has a
timeout and is killed in ``finally``.
"""

from __future__ import annotations

import datetime
import json
import os
import select
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from crane_cosim.engine.observers import read_csv
from crane_cosim.hil import bridge
from crane_cosim.hil.bench import DEFAULT_COMMANDS, DEFAULT_STATES

from fmu_host import EXE, free_port

#: struct codes of the types --describe names (the C types a peer declares)
CODES = {"char[4]": "4s", "uint16": "H", "uint64": "Q", "int64": "q", "float64": "d"}


def _describe(ssp, *args):
    r = subprocess.run([*EXE, "hil", "--ssp", str(ssp), "--describe", *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


# -- --describe: every header field, offsets, lengths, port, frame ---------------------------
def test_describe_offsets_lengths_port_frame_and_one_fmu_layout(fmus):
    port = free_port()
    args = ["--listen", f"127.0.0.1:{port}", "--frame", "0.005", "--factor", "2"]
    two = _describe(fmus["SSP"], *args)
    one = _describe(fmus["SSP1"], *args)
    for d in (two, one):
        assert d["port"] == port and d["listen"] == f"127.0.0.1:{port}"
        assert d["frame_s"] == 0.005 and d["factor"] == 2.0 and d["frame_wall_s"] == 0.0025
        for kind, fmt, names, magic in (("command", "<4sHHQ", DEFAULT_COMMANDS, "CCMD"),
                                        ("state", "<4sHHQqd", DEFAULT_STATES, "CSTA")):
            g = d[kind]
            # the keys of before, unchanged
            assert g["format"] == fmt and g["magic"] == magic and g["version"] == 1
            assert [s["name"] for s in g["signals"]] == names
            # each field's offset is struct's size of the fields before it, its size its
            # own; the header is the format's size; the values follow as float64
            codes = [CODES[f["type"]] for f in g["header"]]
            assert "<" + "".join(codes) == fmt
            for i, f in enumerate(g["header"]):
                assert f["offset"] == struct.calcsize("<" + "".join(codes[:i])), f
                assert f["size"] == struct.calcsize("<" + codes[i]), f
            assert g["header_size"] == struct.calcsize(fmt)
            assert [s["offset"] for s in g["signals"]] == [
                struct.calcsize(fmt + "d" * i) for i in range(len(names))]
            assert g["length"] == struct.calcsize(fmt + "d" * len(names))
        assert [f["name"] for f in d["state"]["header"]] == ["magic", "version", "count",
                                                             "frame", "wall_ns", "time"]
    # the one-FMU system is described exactly as the two-FMU one, names, units and all
    # (a controller cannot tell them apart); only the system's own names differ
    system_keys = ("ssp", "components", "system_names")
    assert {k: v for k, v in one.items() if k not in system_keys} == {
        k: v for k, v in two.items() if k not in system_keys}
    assert one["components"] == ["cranewind"] and sorted(two["components"]) == ["crane", "wind"]
    assert one["system_names"]["crane.slew.rate.cmd"] == "cranewind.crane.slew.rate.cmd"
    assert two["system_names"] == {}


# -- the one-FMU system on the bench, bitwise as the two FMUs -------------------------------
def _pack_by_layout(layout, seq, values):
    """A command datagram built from --describe's offsets alone (as a C or LabVIEW peer
    would), not by the bridge's packer."""
    buf = bytearray(layout["length"])
    header = {"magic": layout["magic"].encode(), "version": layout["version"],
              "count": len(values), "seq": seq}
    for f in layout["header"]:
        struct.pack_into("<" + CODES[f["type"]], buf, f["offset"], header[f["name"]])
    for s, v in zip(layout["signals"], values):
        struct.pack_into("<d", buf, s["offset"], v)
    return bytes(buf)


def _unpack_by_layout(layout, data):
    head = {f["name"]: struct.unpack_from("<" + CODES[f["type"]], data, f["offset"])[0]
            for f in layout["header"]}
    values = [struct.unpack_from("<d", data, s["offset"])[0] for s in layout["signals"]]
    return head, values


def _bench_with_held_command(ssp, out, layout, command, *args, timeout=120):
    """A bench whose state datagrams go to a socket of ours: before its first frame (while
    it loads, until it prints that it listens) we send it ``command`` again and again, so
    every frame from the first has it; its command timeout outlasts the run. Returns the
    datagrams received (bytes, in order), the exit status and the statistics."""
    port = free_port()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    got, p = [], None
    try:
        p = subprocess.Popen([*EXE, "hil", "--ssp", str(ssp), "--listen", f"127.0.0.1:{port}",
                              "--send", f"127.0.0.1:{rx.getsockname()[1]}", "--out", str(out),
                              "--stats-json", str(out / "stats.json"), "--quiet",
                              "--no-plots", "--max-overruns", "0", "--command-timeout", "1000",
                              *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        seq, end = 0, time.monotonic() + timeout
        while True:                            # knock until it listens
            seq += 1
            try:
                tx.sendto(_pack_by_layout(layout, seq, command), ("127.0.0.1", port))
            except OSError:                    # not bound yet (ICMP port unreachable)
                pass
            if select.select([p.stdout], [], [], 0.002)[0]:
                line = p.stdout.readline()
                assert "listening on" in line, line + p.stderr.read()
                break
            assert p.poll() is None and time.monotonic() < end, p.stderr.read()
        while time.monotonic() < end:          # the datagrams, while it runs and after
            try:
                got.append(rx.recv(65536))
            except socket.timeout:
                if p.poll() is not None:
                    break
        out_, err = p.communicate(timeout=30)
        return got, p.returncode, err, json.loads((out / "stats.json").read_text())
    finally:
        rx.close()
        tx.close()
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def test_one_fmu_bench_sends_the_two_fmu_benchs_states_bitwise(fmus, tmp_path):
    """CraneWindOne.ssp (CraneWind.fmu, one FMI step per frame) and CraneWind.ssp (two FMUs,
    Jacobi at the frame) on the bench, same held command, paper-wind-10t (turbulence on),
    200 frames of 5 ms (so CraneWind.fmu's coupling step is set to the frame, not its
    default 10 ms): the state datagrams are the same bytes but for the wall-clock field; the
    layout --describe gives builds the command and reads the states."""
    layout = _describe(fmus["SSP1"])
    command = [0.02, 0.01, 0.05]               # rad/s, rad/s, m/s: all three drives move
    runs, errors = {}, []

    def run(name, ssp):
        out = tmp_path / name
        out.mkdir()
        try:
            runs[name] = _bench_with_held_command(ssp, out, layout["command"], command,
                                                  "paper-wind-10t", "--duration", "1",
                                                  "--frame", "0.005", "--factor", "10")
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=a) for a in (("two", fmus["SSP"]),
                                                              ("one", fmus["SSP1"]))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=200)
    if errors:
        raise errors[0]
    st = layout["state"]
    wall = next(f for f in st["header"] if f["name"] == "wall_ns")
    cut = slice(wall["offset"], wall["offset"] + wall["size"])
    for name, (got, rc, err, stats) in runs.items():
        assert rc == 0, err
        assert stats["frames"] == 200 and len(got) == 201, (name, len(got))
        # every frame computed with the command: the CSV's command columns from row 0
        d = read_csv(tmp_path / name / "hil-paper-wind-10t.csv")
        for n, v in zip(DEFAULT_COMMANDS, command):
            assert (d[n] == v).all(), (name, n, d[n][:5])
        # the layout of --describe reads the real datagrams as the bridge does
        t0 = time.time_ns()
        for k, data in enumerate(got):
            assert len(data) == st["length"]
            head, values = _unpack_by_layout(st, data)
            frame, wall_ns, t, vals = bridge.unpack_state_datagram(data, len(DEFAULT_STATES))
            assert head == {"magic": b"CSTA", "version": 1, "count": len(DEFAULT_STATES),
                            "frame": k, "wall_ns": wall_ns, "time": t}
            assert t == pytest.approx(0.005 * k, abs=1e-12) and tuple(values) == vals
            assert 0 < t0 - wall_ns < 600e9          # a wall-clock time of this run
        assert stats["datagrams"]["dropped_total"] == 0
    two, one = runs["two"][0], runs["one"][0]
    # the dynamics went somewhere (the comparison is not of constants)
    i_slew = DEFAULT_STATES.index("crane.slew.angle")
    i_swing = DEFAULT_STATES.index("crane.payload.swing.y")
    last = _unpack_by_layout(st, one[-1])[1]
    assert last[i_slew] > 0.005 and abs(last[i_swing]) > 1e-6
    strip = [(a[:cut.start] + a[cut.stop:], b[:cut.start] + b[cut.stop:])
             for a, b in zip(two, one)]
    differ = [k for k, (a, b) in enumerate(strip) if a != b]
    assert not differ, f"frames {differ[:5]} differ: {_unpack_by_layout(st, two[differ[0]])}"\
                       f" vs {_unpack_by_layout(st, one[differ[0]])}"
    # the statistics of the one-FMU run: schema, times, host, every option in force
    stats = runs["one"][3]
    assert stats["schema"] == 2
    t_start = datetime.datetime.fromisoformat(stats["started"])
    t_end = datetime.datetime.fromisoformat(stats["ended"])
    assert t_start.tzinfo is not None and t_start < t_end
    assert stats["host"]["kernel"] == os.uname().release
    assert stats["host"]["cpu_count"] == os.cpu_count()
    assert stats["host"]["python"] == ".".join(map(str, sys.version_info[:3]))
    o = stats["options"]
    assert (o["target"], o["frame"], o["factor"], o["duration"]) == ("paper-wind-10t", 0.005,
                                                                       10.0, 1.0)
    assert o["ssp"] == str(fmus["SSP1"]) and o["commands"] == DEFAULT_COMMANDS
    assert o["states"] == DEFAULT_STATES and o["command_timeout"] == 1000.0
    assert o["realtime"] == {"cpu": None, "rt_priority": None, "lock_memory": False}
    assert stats["system"]["components"] == ["cranewind"]
    assert stats["system"]["parameters_set"] == {"coupling.step": 0.005}
    assert runs["two"][3]["system"]["parameters_set"] == {}
    rt = stats["realtime"]
    assert rt["policy"] == "SCHED_OTHER" and rt["affinity"] == sorted(os.sched_getaffinity(0))


# -- --cpu, --rt-priority, --lock-memory ----------------------------------------------------
SETPRIV = shutil.which("setpriv")


def _no_caps(args, rlimits=()):
    """``args`` in a child without any capability (setpriv empties its bounding set, so the
    exec'd root process has none) and with the given resource limits."""
    def limits():
        import resource

        for which, value in rlimits:
            resource.setrlimit(which, (value, value))
    return subprocess.run([SETPRIV, "--inh-caps=-all", "--bounding-set=-all", *args],
                          capture_output=True, text=True, timeout=120, preexec_fn=limits)


@pytest.mark.skipif(SETPRIV is None, reason="needs setpriv (util-linux)")
@pytest.mark.parametrize("command", ["hil", "controller"])
@pytest.mark.parametrize("option", ["--rt-priority", "--lock-memory"])
def test_realtime_refused_without_permission_exit_2_one_line(ssp, tmp_path, command, option):
    import resource

    port = free_port()
    base = {"hil": ["hil", "--ssp", ssp, "--duration", "1", "--listen", f"127.0.0.1:{port}",
                    "--out", str(tmp_path)],
            "controller": ["controller", "--bench", f"127.0.0.1:{port}", "--duration", "1"]}
    extra, limits, says = {
        "--rt-priority": (["--rt-priority", "10"], [(resource.RLIMIT_RTPRIO, 0)],
                          "--rt-priority 10: SCHED_FIFO not permitted"),
        "--lock-memory": (["--lock-memory"], [(resource.RLIMIT_MEMLOCK, 65536)],
                          "--lock-memory: mlockall failed")}[option]
    r = _no_caps([*EXE, *base[command], *extra], limits)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"crane-cosim: {says}"), r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not list(tmp_path.iterdir())                 # nothing written, nothing run


@pytest.mark.parametrize("args, says", [
    (["--cpu", "4096"], "--cpu 4096: CPU [4096] not available"),
    (["--cpu", "one"], "--cpu 'one': 'one' is not a CPU number"),
    (["--rt-priority", "0"], "--rt-priority 0: must be an integer 1..99")])
def test_realtime_bad_values_exit_2_one_line(ssp, tmp_path, args, says):
    r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--duration", "1", "--out", str(tmp_path),
                        "--listen", "127.0.0.1:0", *args], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert r.stderr.startswith(f"crane-cosim: {says}"), r.stderr


def _may_fifo():
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (PermissionError, AttributeError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def _proc(pid, key):
    """``key`` of /proc/PID/status, and the scheduling policy (field 41 of /proc/PID/stat)."""
    with open(f"/proc/{pid}/status") as f:
        status = dict(line.rstrip("\n").split(":\t", 1) for line in f if ":\t" in line)
    with open(f"/proc/{pid}/stat") as f:
        policy = int(f.read().rsplit(")", 1)[1].split()[38])
    return status[key].strip(), policy


@pytest.mark.skipif(not Path("/proc/self/stat").exists() or not _may_fifo()
                    or len(os.sched_getaffinity(0)) < 2,
                    reason="needs SCHED_FIFO permission, /proc and two CPUs")
def test_realtime_in_force_in_stats_json_bench_and_controller(ssp, tmp_path):
    """With permission (root): the bench on CPU 0 at SCHED_FIFO 5 with its memory locked,
    the reference controller on CPU 1 at SCHED_FIFO 4; the kernel shows the policy and
    the affinity while they run (/proc), and both statistics files say so."""
    cpus = sorted(os.sched_getaffinity(0))
    port = free_port()
    cj, bj = tmp_path / "ctl.json", tmp_path / "stats.json"
    ctl = subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port}", "--duration",
                            "1", "--idle-timeout", "30", "--stats-json", str(cj), "--cpu",
                            str(cpus[1]), "--rt-priority", "4"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bench = None
    seen = set()
    try:
        bench = subprocess.Popen([*EXE, "hil", "--ssp", ssp, "--listen", f"127.0.0.1:{port}",
                                  "--out", str(tmp_path), "--stats-json", str(bj), "--quiet",
                                  "--no-plots", "--duration", "1", "--max-overruns", "0",
                                  "--command-timeout", "10", "--cpu", str(cpus[0]),
                                  "--rt-priority", "5", "--lock-memory"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 120
        while bench.poll() is None and time.monotonic() < end:
            try:
                seen.add(_proc(bench.pid, "Cpus_allowed_list"))
            except (OSError, KeyError, IndexError):
                pass
            time.sleep(0.01)
        _o, err = bench.communicate(timeout=60)
        assert bench.returncode == 0, err
        cout, cerr = ctl.communicate(timeout=60)
        assert ctl.returncode == 0, cout + cerr
    finally:
        for p in (bench, ctl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    assert (str(cpus[0]), 1) in seen, seen        # SCHED_FIFO (1) on the CPU, from /proc
    b = json.loads(bj.read_text())
    assert b["datagrams"]["applied"] > 0            # the controller was attached
    rt = b["realtime"]
    assert (rt["policy"], rt["priority"], rt["affinity"]) == ("SCHED_FIFO", 5, [cpus[0]])
    assert rt["memory_locked"] and rt["memory_locked_kb"] > 10_000
    assert rt["requested"] == {"cpu": [cpus[0]], "rt_priority": 5, "lock_memory": True}
    assert b["options"]["realtime"] == rt["requested"]
    c = json.loads(cj.read_text())
    rc_ = c["realtime"]
    assert (rc_["policy"], rc_["priority"], rc_["affinity"]) == ("SCHED_FIFO", 4, [cpus[1]])
    assert c["schema"] == 2 and c["options"]["bench"] == f"127.0.0.1:{port}"


# -- the lateness series and figure (in process) --------------------------------------------
def test_series_bins_are_the_max_and_mean_of_their_frames():
    import random

    from crane_cosim.hil.stats import Series

    rng = random.Random(3)
    values = [rng.randrange(0, 10**7) for _ in range(1000)]
    s = Series(8)
    for v in values:
        s.add(v)
    bins = s.bins()
    assert 4 <= len(bins) <= 9 and s.width == 128    # 1000 frames in bins of 128 (+ rest)
    for first, n, mx, mean in bins:
        chunk = values[first:first + n]
        assert n == len(chunk) and mx == max(chunk) * 1e-3
        assert mean == pytest.approx(sum(chunk) / n * 1e-3, rel=1e-12)
    assert sum(n for _f, n, _m, _a in bins) == 1000


def test_lateness_figure_writes_a_png(tmp_path):
    """The figure of a pacer's frames is written (its look is checked by eye: docs/hil.md
    shows one)."""
    from types import SimpleNamespace

    from crane_cosim.hil.bench import _plot_lateness
    from crane_cosim.hil.pacer import RealTimePacer

    opts = SimpleNamespace(frame=0.001, factor=1.0)
    for name, n in (("some", 3000),):
        pacer = RealTimePacer()
        for k in range(n):
            pacer.lateness.add(int(1e3 * (5 + (k % 97) ** 2)))
            pacer.lateness_series.add(int(1e3 * (5 + (k % 97) ** 2)))
            pacer.compute_series.add(400_000)
            pacer.compute.add(400_000)
        pacer.frames = n
        png = _plot_lateness(pacer, tmp_path / f"{name}.png", opts)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_options_in_force_every_field_and_no_secret():
    """Every BenchOptions field is in the statistics' ``options``; the OPC UA users table
    (password hashes) never is."""
    import dataclasses

    from crane_cosim.hil.bench import BenchOptions, options_in_force
    from crane_cosim.hil.opcua import OpcuaConfig
    from crane_cosim.hil.realtime import RealtimeOptions

    o = BenchOptions(frame=0.002, realtime=RealtimeOptions([1, 0], 7, True))
    o.opcua = OpcuaConfig("opc.tcp://127.0.0.1:4840/crane-cosim", users="users.txt")
    o.opcua.users = {"alice": "scrypt$16384$8$1$c2FsdA$aGFzaA"}
    d = options_in_force(o)
    assert set(d) == {f.name for f in dataclasses.fields(BenchOptions)}
    assert d["frame"] == 0.002 and d["commands"] == DEFAULT_COMMANDS
    assert d["realtime"] == {"cpu": [0, 1], "rt_priority": 7, "lock_memory": True}
    assert d["opcua"]["url"] == "opc.tcp://127.0.0.1:4840/crane-cosim"
    assert d["opcua"]["users_file"] == "users.txt"
    text = json.dumps(d)
    assert "scrypt" not in text and "alice" not in text
