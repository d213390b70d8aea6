"""The browser dashboard's cost to the bench, printed (never asserted), and its screenshot.

Runs `crane-cosim hil` at 10 ms frames for ``--frames`` frames (default 3000) with the
reference controller attached (slew signal 1, anti-sway), twice: without a dashboard, and
with ``--dashboard 127.0.0.1:0`` and a headless Chromium (Debian's /usr/bin/chromium driven
by Selenium) showing the page for the whole run; prints lateness p50/p99/max and overruns of
both and the difference of the p99 (issue 24's target: <= 200 us, 0 overruns in 3000
frames, on a quiet machine). ``--screenshot FILE`` also writes the page as the browser shows
it near the end of the run (e.g. ``docs/img/dashboard.png``; a picture made by a command:
not committed).

    python bench/dashboard.py [--frames 3000] [--rate 10] [--screenshot FILE] [--only-screenshot]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench_common import EXE, free_port

STATES = ("crane.slew.angle,crane.slew.rate,crane.payload.pos.x,crane.payload.pos.y,"
          "crane.payload.swing.y,bench.watchdog,bench.status,bench.command.seq")


def _browser(width=1280, height=1560):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    o = webdriver.ChromeOptions()
    o.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--window-size={width},{height}"):
        o.add_argument(a)
    d = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=o)
    d.set_page_load_timeout(300)
    d.set_script_timeout(300)
    return d


def run(ssp, out, frames, dashboard, rate, screenshot=None):
    port = free_port()
    seconds = frames * 0.01
    stats = out / f"bench-{'dash' if dashboard else 'plain'}.json"
    ctl = subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port}", "--anti-sway",
                            "--states", STATES, "--duration", str(seconds),
                            "--idle-timeout", "60"], stdout=subprocess.DEVNULL)
    cmd = [*EXE, "hil", "--ssp", str(ssp), "--listen", f"127.0.0.1:{port}", "--duration",
           str(seconds), "--states", STATES, "--max-overruns", "0", "--quiet", "--no-plots",
           "--out", str(out), "--stats-json", str(stats)]
    if dashboard:
        cmd += ["--dashboard", "127.0.0.1:0", "--dashboard-rate", str(rate)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    driver = None
    shot = {}
    try:
        p.stdout.readline()
        if dashboard:
            m = re.search(r"dashboard on (\S+)", p.stdout.readline())
            if not m:
                raise SystemExit(p.stderr.read())
            driver = _browser()
            driver.get(m.group(1))

            def take():                      # once the page shows data, near the end
                t_end = time.monotonic() + seconds - 3.0
                if not screenshot:
                    return
                try:
                    while time.monotonic() < t_end:
                        n = driver.execute_script(
                            "const d = window.Bokeh && Bokeh.documents[0];"
                            "const s = d && d.get_model_by_name('live');"
                            "return s ? s.data['time'].length : 0")
                        if n:
                            break
                        time.sleep(0.5)
                    time.sleep(max(0.0, t_end - time.monotonic()))
                    driver.save_screenshot(str(screenshot))
                    shot["ok"] = True
                except Exception as e:  # noqa: BLE001 - reported below
                    shot["error"] = str(e)
            th = threading.Thread(target=take, daemon=True)
            th.start()
        rest, err = p.communicate(timeout=seconds * 4 + 300)
        if p.returncode != 0:
            raise SystemExit(err)
        if dashboard:
            th.join(60)
    finally:
        if driver is not None:
            driver.quit()
        for q in (p, ctl):
            if q.poll() is None:
                q.kill()
                q.wait()
    if screenshot and not shot.get("ok"):
        print(f"screenshot: not written ({shot.get('error', 'the run ended first')})")
    elif screenshot:
        print(f"screenshot: {screenshot}")
    return json.loads(stats.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--rate", type=float, default=10.0, help="page updates per second")
    ap.add_argument("--ssp", help="CraneWind.ssp (default: the project's, built on first use)")
    ap.add_argument("--screenshot", metavar="FILE", help="write the page's screenshot here")
    ap.add_argument("--only-screenshot", action="store_true",
                    help="just the run with the browser (for --screenshot)")
    a = ap.parse_args()
    if not (os.path.exists("/usr/bin/chromium") and os.path.exists("/usr/bin/chromedriver")):
        raise SystemExit("needs /usr/bin/chromium and /usr/bin/chromedriver (apt-get install "
                         "chromium chromium-driver)")
    if a.ssp is None:
        from crane_cosim.app.run import default_ssp

        a.ssp = str(default_ssp())
    if a.screenshot:
        Path(a.screenshot).parent.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPUs, load average {load[0]:.1f} {load[1]:.1f} "
          f"{load[2]:.1f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        rows = []
        if not a.only_screenshot:
            rows.append(("without dashboard", run(a.ssp, out, a.frames, False, a.rate)))
        rows.append((f"dashboard + Chromium, {a.rate:g} Hz",
                     run(a.ssp, out, a.frames, True, a.rate, a.screenshot)))
    print(f"{'10 ms frames, ' + str(a.frames) + ' frames':38s} {'p50':>7s} {'p99':>8s} "
          f"{'max':>8s} {'overruns':>8s}")
    for name, s in rows:
        lat = s["lateness"]
        print(f"{name:38s} {lat['p50_us']:7.0f} {lat['p99_us']:8.0f} {lat['max_us']:8.0f} "
              f"{s['overruns']:8d}   (us)")
    if len(rows) == 2:
        d = rows[1][1]["lateness"]["p99_us"] - rows[0][1]["lateness"]["p99_us"]
        ok = d <= 200 and rows[1][1]["overruns"] == 0
        print(f"p99 with the dashboard - without: {d:+.0f} us; target <= +200 us and 0 "
              f"overruns: {'met' if ok else 'NOT met'}")
    load = os.getloadavg()
    print(f"machine: load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} at the end")


if __name__ == "__main__":
    sys.exit(main())
