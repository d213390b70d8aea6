"""HIL soak (issue 13): two hours of simulated time at --factor 50 with the reference
controller attached; prints the bench's RSS after the first simulated minute and at the
end, overruns, lateness and compute percentiles, whether a garbage collection ran in an
overrun frame, and the RSS over the run (ten rows, sampled once a second).

    python bench/hil_soak.py [--hours 2] [--factor 50]

(tests/test_hil.py::test_soak_short_nothing_accumulates is the 5-minute version.)
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from bench_common import EXE


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        return next(int(l.split()[1]) for l in f if l.startswith("VmRSS:"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--factor", type=float, default=50.0)
    ap.add_argument("--ssp")
    a = ap.parse_args()
    seconds = a.hours * 3600
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    out = Path(tempfile.mkdtemp(prefix="hil-soak-"))
    ctl = subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port}", "--anti-sway",
                            "--idle-timeout", "60", "--duration", str(seconds)],
                           stdout=subprocess.DEVNULL)
    bench = subprocess.Popen([*EXE, "hil", *(["--ssp", a.ssp] if a.ssp else []), "--listen",
                              f"127.0.0.1:{port}", "--factor", str(a.factor), "--duration",
                              str(seconds), "--max-overruns", "0", "--quiet",
                              "--output-interval", "1", "--command-timeout", "5",
                              "--out", str(out), "--stats-json", str(out / "stats.json")],
                             stdout=subprocess.DEVNULL)
    try:
        warm_at = time.monotonic() + 60 / a.factor + 5
        warm = peak = None
        start, series = time.monotonic(), []
        while bench.poll() is None:
            try:
                r = rss_kb(bench.pid)
            except (OSError, StopIteration):         # the bench exited meanwhile
                break
            series.append((time.monotonic() - start, r))
            if time.monotonic() >= warm_at and warm is None:
                warm = peak = r
            if warm is not None:
                peak = max(peak, r)
            time.sleep(1)
        st = json.loads((out / "stats.json").read_text())
        print(f"{seconds:g} s simulated at factor {a.factor:g}: {st['frames']} frames, "
              f"overruns {st['overruns']}, GC collections {st['gc_collections']} (in an "
              f"overrun frame {st['gc_in_overrun']}); RSS after warm-up {warm} kB, peak "
              f"{peak} kB, growth {(peak - warm) / 1024:.2f} MB")
        lat, comp = st["lateness"], st["compute"]
        print(f"lateness p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max "
              f"{lat['max_us']:.0f} us; compute p50 {comp['p50_us']:.0f} us, p99 "
              f"{comp['p99_us']:.0f} us, max {comp['max_us']:.0f} us")
        print("wall s   simulated s   RSS kB")
        for i in range(0, len(series), max(1, len(series) // 10)):
            w, r = series[i]
            print(f"{w:6.0f}   {w * a.factor:11.0f}   {r}")
    finally:
        for p in (bench, ctl):
            if p.poll() is None:
                p.kill()
                p.wait()


if __name__ == "__main__":
    main()
