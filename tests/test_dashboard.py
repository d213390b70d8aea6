"""The browser dashboard (issue 24) with real parts: a `crane-cosim hil --dashboard` process
on loopback, its state datagrams received on a real UDP socket, a real headless Chromium
(Debian's /usr/bin/chromium driven by Selenium through /usr/bin/chromedriver) reading the
page's data from Bokeh's document model; the refusal of a non-loopback address checked in
a real process whose every bind is reported by Python's audit hook.

No wall-clock assertions: time limits only bound how long a test may wait.
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from crane_cosim.engine.observers import read_csv
from crane_cosim.hil import bridge

from fmu_host import EXE, free_port

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
STATES = ["crane.payload.swing.x", "crane.payload.swing.y", "crane.rope.tension",
          "crane.boom.head.deflection.z", "crane.slew.rate", "bench.watchdog", "bench.status"]
DEG = 180.0 / math.pi
#: the page's columns in display units, from the datagram's SI value (hand-written factors)
SHOWN = {"crane.payload.swing.x": DEG, "crane.payload.swing.y": DEG,
         "crane.rope.tension": 1e-3, "crane.boom.head.deflection.z": 1e3,
         "crane.slew.rate": DEG, "bench.watchdog": 1.0, "bench.status": 1.0}
#: the page's updates per second in the test: a headless Chromium on a loaded 2-core machine
#: re-renders ten panels far less often than the default 10 Hz asks for
RATE = "1"
READ = ("const s = Bokeh.documents.length && Bokeh.documents[0].get_model_by_name('live');"
        "if (!s) return null; const out = {};"
        "for (const k of arguments[0]) out[k] = Array.from(s.data[k] || []);"
        "return out;")


# -- refused before anything binds ---------------------------------------------------------
_AUDIT = """import sys
def hook(event, args):
    if event == "socket.bind":
        print("BIND", args[1], file=sys.stderr, flush=True)
sys.addaudithook(hook)
from crane_cosim.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("cmd", ["hil", "run", "view"])
def test_non_loopback_dashboard_is_refused_before_anything_binds(ssp, tmp_path, cmd):
    port = free_port(socket.SOCK_STREAM)
    csv = tmp_path / "r.csv"
    csv.write_text("time,crane.payload.swing.x\n0.0,0.0\n")
    args = {"hil": ["hil", "--ssp", ssp, "--duration", "1", "--out", str(tmp_path),
                    "--listen", "127.0.0.1:0"],
            "run": ["run", "--ssp", ssp, "--stop", "1", "--out", str(tmp_path), "--no-plots"],
            "view": ["view", str(csv), "--ssp", ssp]}[cmd]
    r = subprocess.run([sys.executable, "-c", _AUDIT, *args, "--dashboard", f"0.0.0.0:{port}"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "not loopback" in lines[0] and "--insecure" in lines[0], lines
    assert "BIND" not in r.stderr and "listening" not in r.stdout
    # the port is still free (nothing held it, nothing holds it)
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))


def test_the_audit_hook_sees_a_bind(ssp, tmp_path):
    """The check above can fail: the same hook reports the bind of a loopback dashboard."""
    pytest.importorskip("bokeh")
    csv = tmp_path / "r.csv"
    csv.write_text("time,crane.payload.swing.x\n0.0,0.0\n")
    r = subprocess.run([sys.executable, "-c", _AUDIT, "view", str(csv), "--dashboard",
                        "127.0.0.1:0", "--duration", "0.5", "--ssp", ssp],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "BIND ('127.0.0.1', 0)" in r.stderr


# -- the ring --------------------------------------------------------------------------------
def test_ring_keeps_intact_rows_only_and_bounds_memory():
    from crane_cosim.dashboard import Ring

    ring = Ring.create(["time", "a"], 8)
    try:
        for k in range(5):
            ring.put([k * 0.1, k * k])
        first, rows = ring.read(0)
        assert first == 0 and rows.tolist() == [[k * 0.1, k * k] for k in range(5)]
        for k in range(5, 30):
            ring.put([k * 0.1, k * k])
        first, rows = ring.read(3)               # rows 3..21 were overwritten
        assert first == 30 - 8 + 1 and rows[:, 1].tolist() == [k * k for k in range(23, 30)]
        other = Ring.attach(ring.fd, ["time", "a"])  # as the server process opens it
        assert other.read(29)[1].tolist() == [[29 * 0.1, 841.0]]
        # a row being written (values in, stamp not yet) is not read
        base = ring.slot()
        ring.buf[base + 1] = 99.0
        assert other.read(29)[1].tolist() == [[29 * 0.1, 841.0]]
        other.close()
    finally:
        ring.close()


def test_run_observer_rows_equal_the_run(ssp, tmp_path):
    """`run --dashboard`'s observer on the execution core: the ring's rows are the run's."""
    from crane_cosim import run
    from crane_cosim.dashboard import run_feed
    from crane_cosim.engine.system import load_system

    system = load_system(ssp)
    try:
        ring, spec, obs = run_feed(system, 0.01, 5, 41, "t")
    finally:
        system.close()
    try:
        res = run("paper-slew-50t", ssp=ssp, stop_time=2.0, out_dir=None, observers=[obs],
                  progress=False)
        first, rows = ring.read(0)
        assert first == 0 and len(rows) == len(res.data["time"]) == 41
        cols = ring.names
        np.testing.assert_array_equal(rows[:, cols.index("time")], res.data["time"])
        np.testing.assert_array_equal(rows[:, cols.index("frame")], np.arange(41) * 5)
        for c in ("crane.payload.swing.y", "crane.rope.tension", "crane.slew.rate.cmd"):
            np.testing.assert_array_equal(rows[:, cols.index(c)], res.data[c])
        assert spec.units["crane.payload.swing.y"][0] == "deg"
        assert spec.units["crane.rope.tension"] == ("kN", 0.001, 0.0)
    finally:
        ring.close()


# -- a real browser --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        pytest.skip(f"no {CHROMIUM} / {CHROMEDRIVER} (Debian: apt-get install chromium "
                    "chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    o = webdriver.ChromeOptions()
    o.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,1500",
              "--disable-dev-shm-usage"):
        o.add_argument(a)
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)
    # a loaded machine starves the browser: one call may wait minutes for its main thread
    d.command_executor.client_config.timeout = 600
    d.set_page_load_timeout(300)
    d.set_script_timeout(300)
    try:
        yield d
    finally:
        d.quit()


def _page_data(driver, cols, deadline, more_than=0):
    while time.monotonic() < deadline:
        got = driver.execute_script(READ, list(cols))
        if got and len(got["time"]) > more_than:
            return got
        time.sleep(0.3)
    raise AssertionError("the page shows no (new) data in time")


def _server_children(parent: int) -> set[int]:
    """The dashboard server processes (``python -m crane_cosim.dashboard``) of ``parent``."""
    out = set()
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if b"-m\0crane_cosim.dashboard\0" not in (p / "cmdline").read_bytes():
                    continue
                status = (p / "status").read_text()
            except OSError:
                continue
            if re.search(rf"^PPid:\s*{parent}$", status, re.M):
                out.add(int(p.name))
    return out


def test_browser_sees_the_bench_frames_as_the_datagrams_carry_them(ssp, tmp_path, browser):
    pytest.importorskip("bokeh")
    p = subprocess.Popen([*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--out",
                          str(tmp_path), "--duration", "300", "--max-overruns", "0",
                          "--states", ",".join(STATES), "--quiet", "--no-plots",
                          "--dashboard", "127.0.0.1:0", "--dashboard-rate", RATE],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    frames: dict[int, tuple] = {}
    stop = threading.Event()
    try:
        m = re.search(r"listening on 127\.0\.0\.1:(\d+)", p.stdout.readline())
        assert m, p.stderr.read()
        bench = ("127.0.0.1", int(m.group(1)))
        m = re.search(r"dashboard on (http://127\.0\.0\.1:\d+/)", p.stdout.readline())
        assert m, p.stderr.read()
        url = m.group(1)
        ours = _server_children(p.pid)
        assert len(ours) == 1, ours

        def controller():                      # answer every state with a slew command
            seq = 1
            sock.sendto(bridge.pack_command(seq, [0.03, 0.0, 0.0]), bench)
            while not stop.is_set():
                try:
                    data, _ = sock.recvfrom(65536)
                except socket.timeout:
                    continue
                except OSError:
                    return
                k, _wall, t, st = bridge.unpack_state_datagram(data, len(STATES))
                frames[k] = (t, st)
                seq += 1
                sock.sendto(bridge.pack_command(seq, [0.03, 0.0, 0.0]), bench)

        th = threading.Thread(target=controller, daemon=True)
        th.start()
        deadline = time.monotonic() + 420
        browser.get(url)
        cols = ["frame", "time", *SHOWN]
        a = _page_data(browser, cols, deadline)
        b = _page_data(browser, cols, deadline, more_than=0)
        while max(b["frame"]) <= max(a["frame"]) + 10 and time.monotonic() < deadline:
            time.sleep(0.3)
            b = _page_data(browser, cols, deadline)
        assert max(b["frame"]) > max(a["frame"]) + 10, "the plotted frames do not advance"
        browser.save_screenshot(str(tmp_path / "dashboard.png"))
    finally:
        stop.set()
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
        sock.close()
    assert (tmp_path / "dashboard.png").stat().st_size > 10_000
    # the plotted frames are the datagrams' frames: same time, same values (display units)
    matched = 0
    moving, slewing = set(), False
    for i, k in enumerate(b["frame"]):
        k = int(k)
        if k not in frames:
            continue
        t, st = frames[k]
        assert b["time"][i] == t, (k, b["time"][i], t)
        for j, name in enumerate(STATES):
            assert b[name][i] == pytest.approx(st[j] * SHOWN[name], rel=1e-12, abs=1e-300), \
                (k, name)
        moving.add(b["crane.payload.swing.y"][i])
        slewing = slewing or b["crane.slew.rate"][i] == pytest.approx(0.03 * DEG, rel=1e-3)
        matched += 1
    assert matched >= 50, matched
    # the commands acted: the slew rate reached the command, the payload swings
    assert slewing and len(moving) > 10, (slewing, len(moving))
    # the dashboard's server process ended with the bench
    end = time.monotonic() + 20
    while any(Path(f"/proc/{c}").exists() for c in ours) and time.monotonic() < end:
        time.sleep(0.2)
    assert not any(Path(f"/proc/{c}").exists() for c in ours)


def test_browser_view_of_a_finished_run_shows_its_csv(ssp, tmp_path, browser):
    pytest.importorskip("bokeh")
    r = subprocess.run([*EXE, "run", "--ssp", ssp, "--stop", "12", "--out", str(tmp_path),
                        "--no-plots", "--no-progress"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    csv = tmp_path / "paper-slew-50t.csv"
    data = read_csv(csv)
    p = subprocess.Popen([*EXE, "view", str(csv), "--ssp", ssp, "--dashboard", "127.0.0.1:0",
                          "--duration", "200"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        m = re.search(r"on (http://127\.0\.0\.1:\d+/)", p.stdout.readline())
        assert m, p.stderr.read()
        browser.get(m.group(1))
        cols = ["time", "crane.payload.swing.y", "crane.rope.tension", "crane.slew.rate.cmd"]
        got = _page_data(browser, cols, time.monotonic() + 180)
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
    assert got["time"] == data["time"].tolist()
    np.testing.assert_allclose(got["crane.payload.swing.y"], data["crane.payload.swing.y"] * DEG,
                               rtol=1e-12)
    np.testing.assert_allclose(got["crane.rope.tension"], data["crane.rope.tension"] / 1e3,
                               rtol=1e-12)
    np.testing.assert_allclose(got["crane.slew.rate.cmd"],
                               data["crane.slew.rate.cmd"] * DEG, rtol=1e-12, atol=1e-300)
    assert max(got["crane.slew.rate.cmd"]) > 1.0     # the paper's slew signal from 10 s, deg/s


def test_ci_installs_the_browser():
    """The browser tests skip only without chromium; CI (.ci/run) installs it."""
    text = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    assert re.search(r"apt-get install -y [^\n]*chromium chromium-driver", text)


def test_users_file_serves_https_behind_a_log_in(ssp, tmp_path):
    """--dashboard-users: HTTPS only, the certificate the one printed, nothing without a
    log-in, a wrong password refused, the right one let in (HTTP client; no browser)."""
    pytest.importorskip("bokeh")
    import hashlib
    import http.client
    import ssl
    import urllib.parse

    users = tmp_path / "users.txt"
    subprocess.run([sys.executable, "-m", "crane_cosim.hil.opcua", "adduser", str(users),
                    "alice"], input="s3cret\n", text=True, check=True, capture_output=True)
    csv = tmp_path / "r.csv"
    csv.write_text("time,crane.payload.swing.x\n0.0,0.0\n0.1,0.01\n")
    p = subprocess.Popen([*EXE, "view", str(csv), "--ssp", ssp, "--dashboard", "127.0.0.1:0",
                          "--dashboard-users", str(users), "--duration", "120"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        fp = re.search(r"fingerprint ([0-9A-F:]+)", p.stdout.readline()).group(1)
        port = int(re.search(r"https://127\.0\.0\.1:(\d+)/", p.stdout.readline()).group(1))
        ctx = ssl.create_default_context()
        ctx.check_hostname, ctx.verify_mode = False, ssl.CERT_NONE   # self-signed: by hand

        def request(method, path, body=None, headers=None):
            c = http.client.HTTPSConnection("127.0.0.1", port, context=ctx, timeout=120)
            c.request(method, path, body=body, headers=headers or {})
            r = c.getresponse()
            got = (r.status, dict(r.getheaders()), r.read(), c.sock.getpeercert(True))
            c.close()
            return got

        status, head, _, der = request("GET", "/")
        assert hashlib.sha256(der).hexdigest().upper() == fp.replace(":", "")
        assert status == 302 and head["Location"].startswith("/login")
        form = {"Content-Type": "application/x-www-form-urlencoded"}
        status, _, _, _ = request("POST", "/login", urllib.parse.urlencode(
            {"username": "alice", "password": "wrong", "next": "/"}), form)
        assert status == 401
        status, head, _, _ = request("POST", "/login", urllib.parse.urlencode(
            {"username": "alice", "password": "s3cret", "next": "/"}), form)
        assert status == 302 and "Secure" in head["Set-Cookie"] and \
            "HttpOnly" in head["Set-Cookie"]
        cookie = head["Set-Cookie"].split(";")[0]
        status, _, body, _ = request("GET", "/", headers={"Cookie": cookie})
        assert status == 200 and b"bokeh" in body
        # plain HTTP gets nothing
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        with pytest.raises((http.client.HTTPException, OSError)):
            c.request("GET", "/")
            c.getresponse().read()
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
