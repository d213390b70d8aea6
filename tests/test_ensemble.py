"""Ensembles on Dask (crane_cosim/ensemble/): sweeps on an embedded LocalCluster and on a
scheduler and workers started as processes, against serial runs, with killed workers,
interrupts and bad specs. Real FMUs, real processes, loopback only, every wait bounded."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from crane_cosim.ensemble.envelope import _crossing, envelope_table  # noqa: E402
from crane_cosim.ensemble.runner import METRICS  # noqa: E402
from crane_cosim.ensemble.samples import sample_id  # noqa: E402
from crane_cosim.ensemble.table import read_table  # noqa: E402

from fmu_host import EXE, free_port  # noqa: E402

BIN = Path(sys.executable).parent
TIMEOUT = 240

# 12 samples: 3 payloads (one the model refuses at initialisation) x 2 winds x 2 seeds
GRID_SPEC = """
scenario = "paper-wind-10t"
stop = 5.0
[set]
"wind.onset.time" = 0.0
[grid]
"crane.payload.mass" = [-1.0, 10000, 30000.0]
"wind.mean.speed" = [5.0, 12.0]
[seeds]
count = 2
"""

# 12 longer samples (slewing) for the kill and interrupt tests
LONG_SPEC = """
scenario = "paper-slew-10t"
stop = 25.0
[drives]
slew = "paper1"
[grid]
"crane.payload.mass" = [10000.0, 20000.0, 30000.0]
"crane.rope.length.start" = [40.0, 60.0]
[seeds]
count = 2
"""


def _spec(tmp_path, text, name="spec"):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def sweep(spec, out, ssp, *args, check=True, timeout=TIMEOUT):
    r = subprocess.run(EXE + ["sweep", str(spec), "--out", str(out), "--ssp", str(ssp),
                              "--no-progress", *args],
                       capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def rows_of(out):
    return read_table(Path(out) / "samples.parquet")


def assert_same_table(a, b):
    """Row for row, metric for metric, bitwise (NaN = NaN); wall time aside."""
    assert [r["sample_id"] for r in a] == [r["sample_id"] for r in b]
    for x, y in zip(a, b):
        assert set(x) == set(y)
        for k in x:
            if k == "wall_s":
                continue
            u, v = x[k], y[k]
            if isinstance(u, float) and math.isnan(u):
                assert isinstance(v, float) and math.isnan(v), (k, u, v)
            else:
                assert u == v and type(u) is type(v), (x["sample_id"], k, u, v)


def journal(out):
    p = Path(out) / "samples.journal.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


@pytest.fixture(scope="module")
def serial_grid(fmus, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial")
    spec = _spec(tmp, GRID_SPEC, "grid")
    sweep(spec, tmp / "out", fmus["SSP"], "--workers", "0")
    return spec, rows_of(tmp / "out")


@pytest.fixture(scope="module")
def serial_long(fmus, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial-long")
    spec = _spec(tmp, LONG_SPEC, "long")
    sweep(spec, tmp / "out", fmus["SSP"], "--workers", "0")
    return spec, rows_of(tmp / "out")


def test_serial_table_columns_and_refusals(serial_grid, fmus):
    spec, rows = serial_grid
    assert len(rows) == 12 and len({r["sample_id"] for r in rows}) == 12
    assert list(rows[0]) == ["sample_id", "crane.payload.mass", "wind.mean.speed", "seed",
                             *METRICS]
    refused = [r for r in rows if r["refused"]]
    assert {r["crane.payload.mass"] for r in refused} == {-1.0}
    assert len(refused) == 4 and all("payload.mass" in r["reason"] for r in refused)
    ok = [r for r in rows if not r["refused"]]
    assert all(r["reason"] == "" and r["slack_time_s"] == 0.0 for r in ok)
    # the physics shows through: more wind, more payload offset, at either payload
    for m in (10000.0, 30000.0):
        for s in (1, 2):
            off = {r["wind.mean.speed"]: r["max_payload_offset_m"] for r in ok
                   if r["crane.payload.mass"] == m and r["seed"] == s}
            assert 0 < off[5.0] < off[12.0]
    heavy = [r for r in ok if r["crane.payload.mass"] == 30000.0]
    assert all(r["min_rope_tension_N"] > 0.9 * 30000.0 * 9.81 for r in heavy)
    # the CSV is the same table
    import csv

    with open(Path(spec).parent / "out" / "samples.csv") as f:
        csv_rows = list(csv.DictReader(f))
    assert [r["sample_id"] for r in csv_rows] == [r["sample_id"] for r in rows]
    assert float(csv_rows[5]["max_rope_tension_N"]) == rows[5]["max_rope_tension_N"]


def test_grid_on_two_workers_equals_serial_bitwise(serial_grid, fmus, tmp_path):
    spec, serial = serial_grid
    r = sweep(spec, tmp_path / "out", fmus["SSP"], "--workers", "2", "--timeseries")
    assert "dashboard" in r.stderr
    par = rows_of(tmp_path / "out")
    assert_same_table(par, serial)
    pids = {j["worker_pid"] for j in journal(tmp_path / "out")}
    assert len(pids) == 2 and os.getpid() not in pids          # both workers, not us
    ts = sorted((tmp_path / "out" / "timeseries").iterdir())
    assert [p.stem for p in ts] == sorted(r["sample_id"] for r in par if not r["refused"])
    from crane_cosim.engine import read_csv

    d = read_csv(ts[0])
    assert d["time"][-1] == pytest.approx(5.0) and "crane.payload.swing.x" in d


def test_external_scheduler_and_workers_give_the_same_table(serial_grid, fmus, tmp_path):
    spec, serial = serial_grid
    port = free_port(socket.SOCK_STREAM)
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=env, start_new_session=True))
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                 "--nworkers", "1", "--no-dashboard", "--local-directory",
                 str(tmp_path / f"w{i}")], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, env=env, start_new_session=True))
        from distributed import Client

        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(addr, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=max(1, deadline - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        sweep(spec, tmp_path / "out", fmus["SSP"], "--scheduler", addr)
        assert_same_table(rows_of(tmp_path / "out"), serial)
        pids = {j["worker_pid"] for j in journal(tmp_path / "out")}
        assert len(pids) == 2
        # the SSP reached the workers through the plugin (no shared folder named), and the
        # workers ran the FMUs' own compiled crane, not a copy imported before them
        assert all(list((tmp_path / f"w{i}").rglob("SystemStructure.ssd")) for i in range(2))
        with Client(addr, timeout="10s") as c:
            files = c.run(lambda: sys.modules["crane_fmu.model"].__file__)
        assert len(files) == 2
        for f in files.values():
            assert f.endswith(".so") and "resources" in f and not f.startswith(
                str(Path(__file__).resolve().parents[1]))
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for p in procs:
            p.wait(timeout=30)


def _spawned_workers(ppid: int) -> list[int]:
    """The worker processes an embedded LocalCluster spawned under ``ppid``."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == ppid and b"multiprocessing.spawn" in cmd:
            out.append(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _gone(pids, timeout=30) -> bool:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def _wait_rows(out, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while len(journal(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no result in time"
        time.sleep(0.02)
    return len(journal(out))


def _start_sweep(spec, out, ssp, *args):
    return subprocess.Popen(EXE + ["sweep", str(spec), "--out", str(out), "--ssp", str(ssp),
                                   "--no-progress", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(p, timeout=TIMEOUT):
    try:
        return p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def test_a_worker_killed_mid_sweep_is_replaced_and_every_row_arrives_once(
        serial_long, fmus, tmp_path):
    spec, serial = serial_long
    out = tmp_path / "out"
    p = _start_sweep(spec, out, fmus["SSP"], "--workers", "2")
    try:
        done = _wait_rows(out, 2, p)
        workers = _spawned_workers(p.pid)
        assert len(workers) == 2
        os.kill(workers[0], signal.SIGKILL)
    finally:
        _, err = _finish(p)
    assert p.returncode == 0, err
    assert done < 12                                   # it was killed mid-sweep
    rows = journal(out)
    assert len(rows) == 12 and len({r["sample_id"] for r in rows}) == 12   # all, none twice
    assert workers[0] not in {r["worker_pid"] for r in rows[done + 2:]}
    assert_same_table(rows_of(out), serial)


def test_an_interrupted_sweep_resumes_with_only_the_missing_samples(
        serial_long, fmus, tmp_path):
    spec, serial = serial_long
    out = tmp_path / "out"
    p = _start_sweep(spec, out, fmus["SSP"], "--workers", "2")
    try:
        _wait_rows(out, 3, p)
        workers = _spawned_workers(p.pid)
        assert len(workers) == 2
        os.killpg(p.pid, signal.SIGINT)                # Ctrl-C: the whole process group
    finally:
        _, err = _finish(p, timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "run the same command again" in err, err
    first = journal(out)
    assert 3 <= len(first) < 12, err
    part = rows_of(out)                                # the table so far is a valid table
    assert [r["sample_id"] for r in part] == [r["sample_id"] for r in serial
                                              if r["sample_id"] in {j["sample_id"]
                                                                    for j in first}]
    assert _gone(workers), workers                      # no worker left behind
    r = sweep(spec, out, fmus["SSP"], "--workers", "2")
    assert f"{len(first)} already in" in r.stderr and f"{12 - len(first)} to run" in r.stderr
    rows = journal(out)
    assert len(rows) == 12 and len({j["sample_id"] for j in rows}) == 12
    assert rows[:len(first)] == first                  # the first ones were not run again
    assert_same_table(rows_of(out), serial)
    r = sweep(spec, out, fmus["SSP"], "--workers", "0")   # nothing left to run
    assert "0 to run" in r.stderr and len(journal(out)) == 12


BAD = [
    ('scenario = "paper-wind-10t"\n[grid]\n"crane.payload.mas" = [1.0]\n',
     '"crane.payload.mas"', "did you mean crane.payload.mass"),
    ('scenario = "paper-wind-10t"\n[grid]\n"crane.payload.mass" = [1.0]\n'
     '[lhs]\nn = 2\n"wind.mean.direction" = [1.5, 0.0]\n', '"wind.mean.direction"', "reversed"),
    ('scenario = "paper-wind-10t"\n[grid]\n"crane.payload.mass" = []\n',
     '"crane.payload.mass"', "empty"),
    ('scenario = "paper-wind-10t"\n[grid]\n', "[grid]", "empty"),
    ('scenario = "paper-wind-10t"\n[grid]\n"crane.payload.mass" = ["heavy"]\n',
     '"crane.payload.mass"', "numbers"),
    ('scenario = "paper-wind-10t"\n[grid]\n"wind.seed" = [1.5]\n', '"wind.seed"',
     "type Integer"),
    ('scenario = "paper-wind-10t"\nstop = "long"\n[seeds]\ncount = 2\n', "stop", "number"),
    ('scenario = "paper-wind-10t"\n[seeds]\ncount = 0\n', "[seeds] count", ">= 1"),
    ('scenario = "paper-wind-10t"\nstops = 3.0\n[seeds]\ncount = 2\n', "stops", "unknown key"),
    ('scenario = "paper-wind-11t"\n[seeds]\ncount = 2\n', "scenario", "unknown scenario"),
    ('scenario = "paper-wind-10t"\nstop = 1.005\n[seeds]\ncount = 2\n', "stop", "whole number"),
    ('scenario = "paper-wind-10t"\n[grid\n', "not valid TOML", ""),
]


@pytest.mark.parametrize("text,key,words", BAD)
def test_a_bad_spec_exits_2_with_one_line_naming_the_key(fmus, tmp_path, text, key, words):
    spec = _spec(tmp_path, text)
    r = sweep(spec, tmp_path / "out", fmus["SSP"], "--workers", "0", check=False, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("crane-cosim: "), r.stderr
    assert key in lines[0] and words in lines[0], lines[0]
    assert not (tmp_path / "out").exists()             # nothing ran, nothing written


def test_sample_ids_are_stable_and_name_the_fmus():
    params = {"crane": {"payload.mass": 1e4}, "wind": {"seed": 1, "mean.speed": 5.0}}
    fmus = {"crane": {"guid": "a", "sha256": "1"}, "wind": {"guid": "b", "sha256": "2"}}
    a = sample_id(params, {}, 5.0, 0.01, fmus)
    reordered = {"wind": {"mean.speed": 5.0, "seed": 1}, "crane": {"payload.mass": 1e4}}
    assert sample_id(reordered, {}, 5.0, 0.01, fmus) == a
    assert sample_id(params, {}, 5.0, 0.01, {**fmus, "wind": {"guid": "b", "sha256": "3"}}) != a
    assert sample_id({**params, "wind": {"seed": 2, "mean.speed": 5.0}}, {}, 5.0, 0.01,
                     fmus) != a
    assert sample_id(params, {}, 6.0, 0.01, fmus) != a
    assert len(a) == 16 and int(a, 16) >= 0


def _row(m, v, seed, off, swing=0.1, slack=0.0, refused=False):
    return {"crane.payload.mass": m, "wind.mean.speed": v, "seed": seed,
            "max_payload_offset_m": off, "peak_swing_x_deg": swing, "peak_swing_y_deg": 0.0,
            "slack_time_s": slack, "refused": refused}


def test_envelope_speed_is_where_the_percentile_reaches_the_limit():
    assert _crossing([0, 10, 20], [0.0, 0.5, 1.5]) == (15.0, "")
    assert _crossing([0, 10], [0.2, 0.4]) == (10, "above_grid")
    assert _crossing([0, 10], [1.2, 2.0]) == (0, "below_grid")
    # offset ~ v^2 / 400 (limit 0.5 m: 14.1 m/s), seed 2 a little worse; 20 t slack at 20
    rows = [_row(1e4, v, s, (v * v / 400) * (1 + 0.1 * (s - 1))) for v in (0, 10, 20)
            for s in (1, 2)]
    rows += [_row(2e4, v, s, v * v / 800, slack=0.5 if v == 20 else 0.0) for v in (0, 10, 20)
             for s in (1, 2)]
    t = envelope_table(rows, max_offset=0.5, max_swing=3.0, percentile=95)
    assert [r["payload_mass_kg"] for r in t] == [1e4, 2e4]
    lo, hi = 10 + 10 * (0.5 - 0.275) / (1.1 - 0.275), 10 + 10 * (0.5 - 0.25) / (1.0 - 0.25)
    assert t[0]["v_allow_seed_min_mps"] == pytest.approx(lo)
    assert t[0]["v_allow_seed_max_mps"] == pytest.approx(hi)
    assert lo < t[0]["v_allow_p95_mps"] < t[0]["v_allow_seed_median_mps"] < hi
    assert t[0]["governing"] == "offset" and t[1]["governing"] == "slack"
    assert 10 < t[1]["v_allow_p95_mps"] < 10.001        # slack at 20 m/s: just above 10


def test_envelope_command_writes_table_and_chart(fmus, tmp_path):
    r = subprocess.run(EXE + ["envelope", "--ssp", str(fmus["SSP"]), "--masses", "10000,30000",
                              "--winds", "0,10,20", "--seeds", "2", "--stop", "5",
                              "--max-offset", "0.3", "--workers", "0", "--no-progress",
                              "--out", str(tmp_path / "env")],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    assert "highest allowable mean wind" in r.stdout
    import csv

    with open(tmp_path / "env" / "envelope.csv") as f:
        table = list(csv.DictReader(f))
    assert [float(x["payload_mass_kg"]) for x in table] == [10000.0, 30000.0]
    for x in table:
        v = float(x["v_allow_p95_mps"])
        assert 0 < v < 20 and x["governing"] == "offset"
        assert float(x["v_allow_seed_min_mps"]) <= float(x["v_allow_seed_max_mps"])
    assert (tmp_path / "env" / "envelope.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(rows_of(tmp_path / "env")) == 12


def test_a_small_sweep_without_workers_runs_serially(serial_grid, fmus, tmp_path):
    """Issue 24: fewer samples than SERIAL_BELOW and no --workers: serially in this process
    (said on stderr; no dashboard, no worker processes in the journal), the same rows as
    the serial grid's for the same samples."""
    from crane_cosim.ensemble.pool import SERIAL_BELOW

    spec = _spec(tmp_path, GRID_SPEC.replace("[-1.0, 10000, 30000.0]", "[10000]")
                 .replace("[5.0, 12.0]", "[12.0]"), "small")
    r = sweep(spec, tmp_path / "out", fmus["SSP"])
    assert SERIAL_BELOW > 2
    assert "2 samples run serially in this process" in r.stderr, r.stderr
    assert "dashboard" not in r.stderr
    rows = journal(tmp_path / "out")
    assert len(rows) == 2 and all("worker_pid" not in row for row in rows)
    _, grid = serial_grid
    ids = {row["sample_id"] for row in rows}
    assert_same_table(rows_of(tmp_path / "out"), [g for g in grid if g["sample_id"] in ids])


def test_dashboard_address_checked_before_anything_starts(fmus, tmp_path):
    from crane_cosim.ensemble.pool import DEFAULT_DASHBOARD, dashboard_address

    assert dashboard_address(None) == DEFAULT_DASHBOARD == "127.0.0.1:8787"
    assert dashboard_address("off") is None
    assert dashboard_address("localhost:0") == "localhost:0"
    assert dashboard_address("[::1]:8787") == "[::1]:8787"
    assert dashboard_address("0.0.0.0:8787", insecure=True) == "0.0.0.0:8787"
    for bad in ("0.0.0.0:8787", ":8787", "192.0.2.1:8787", "dask.example:8787"):
        with pytest.raises(ValueError, match="not loopback.*--insecure"):
            dashboard_address(bad)
    for bad in ("127.0.0.1", "127.0.0.1:99999", "127.0.0.1:x"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            dashboard_address(bad)
    spec = _spec(tmp_path, GRID_SPEC)
    r = sweep(spec, tmp_path / "out", fmus["SSP"], "--dashboard-address", "0.0.0.0:0",
              check=False, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "not loopback" in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_dashboard_line_comes_before_the_progress_bar_and_the_dashboard_answers(
        fmus, tmp_path):
    """Issue 24: on a terminal (a real pty: the progress bar is on), the dashboard's address
    is a line of its own before the bar's first output, and an HTTP GET on it answers while
    the sweep runs (Bokeh is in the ensemble extra); Ctrl-C then ends the sweep."""
    import fcntl
    import pty
    import re
    import struct
    import termios
    import threading
    import urllib.request

    spec = _spec(tmp_path, LONG_SPEC, "long")
    out = tmp_path / "out"
    master, slave = pty.openpty()
    # a terminal of 24 x 100 (tqdm draws nothing on a terminal of width 0)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    p = subprocess.Popen(EXE + ["sweep", str(spec), "--out", str(out), "--ssp",
                                str(fmus["SSP"]), "--workers", "1", "--dashboard-address",
                                "127.0.0.1:0"], stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=slave, start_new_session=True)
    os.close(slave)
    buf = bytearray()

    def drain():
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:                       # the other side closed
                return
            if not data:
                return
            buf.extend(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + TIMEOUT
        while b"%|" not in buf:                   # the bar's first output
            assert p.poll() is None, bytes(buf).decode(errors="replace")
            assert time.monotonic() < deadline, bytes(buf).decode(errors="replace")
            time.sleep(0.05)
        text = bytes(buf).decode(errors="replace")
        m = re.search(r"(?:^|\n)dashboard: (http://127\.0\.0\.1:(\d+)/status)\r?\n", text)
        assert m, text
        assert int(m.group(2)) != 0
        assert m.end() <= text.index("%|"), text                  # before the bar
        with urllib.request.urlopen(m.group(1), timeout=60) as resp:
            body = resp.read().decode(errors="replace")
            assert resp.status == 200
        assert "bokeh" in body.lower() and p.poll() is None        # served while running
        p.send_signal(signal.SIGINT)
        p.wait(TIMEOUT)
        assert p.returncode == 130, bytes(buf).decode(errors="replace")
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)
        reader.join(5)
        os.close(master)
