"""Benchmark: from how many samples a sweep on an embedded LocalCluster beats a serial one
(issue 24: "a 4-sample sweep takes 22.7 s on 2 workers against 11.3 s serially").

For sweeps of the example's sample (``paper-wind-10t``, 20 s of simulated time, as
``examples/sweep.toml``) with N samples, N in ``--sizes``, runs ``crane-cosim sweep
--workers 0`` (serially) and ``--workers W`` (W worker processes) in fresh output folders and
prints the wall time and the CPU time (the command and all its processes) of each whole
command. Fits ``wall = start + N * per_sample`` to each mode (least squares) and prints the
break-even ``N* = (start_W - start_0) / (per_sample_0 - per_sample_W)``: below it the
serial run is faster. On a loaded machine wall times say little; the CPU fit gives the
break-even the same runs would have on W idle cores (serial wall = its CPU, W workers' wall
= their CPU / W, the best case for the workers). The sweep's default
(:data:`crane_cosim.ensemble.pool.SERIAL_BELOW`) is printed beside both.

Run: ``python bench/sweep_breakeven.py [--sizes 2,4,8,16] [--workers 2] [--stop 20]``.
Numbers from a loaded 2-core machine vary; what matters is the order of magnitude.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_common import EXE, ROOT

sys.path.insert(0, str(ROOT))

SPEC = """
scenario = "paper-wind-10t"
stop = {stop}
[grid]
"wind.mean.speed" = [12.0]
[set]
"wind.onset.time" = 0.0
[seeds]
count = {n}
"""


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(spec: Path, out: Path, ssp, workers: int) -> tuple[float, float]:
    """(wall, CPU) of the whole command, its worker processes included."""
    c, t = _cpu(), time.perf_counter()
    cmd = [*EXE, "sweep", str(spec), "--out", str(out), "--workers", str(workers),
           "--no-progress", "--dashboard-address", "off"] + (["--ssp", str(ssp)] if ssp else [])
    subprocess.run(cmd, check=True, capture_output=True, timeout=3600)
    return time.perf_counter() - t, _cpu() - c


def breakeven(label, s0, p0, sw, pw, w):
    print(f"{label}: serial start {s0:6.1f} s + {p0:5.2f} s per sample; {w} workers start "
          f"{sw:6.1f} s + {pw:5.2f} s per sample")
    if p0 > pw:
        print(f"{label}: break-even N* = {(sw - s0) / (p0 - pw):.1f} samples (serial below it)")
    else:
        print(f"{label}: no break-even (the workers are no faster per sample)")


def fit(ns, walls):
    per, start = np.polyfit(np.asarray(ns, float), np.asarray(walls, float), 1)
    return start, per


def main() -> None:
    from crane_cosim.ensemble.pool import SERIAL_BELOW

    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="2,4,8,16")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--ssp", help="SSP package (default: the project's)")
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]
    walls = {0: [], a.workers: []}
    cpus = {0: [], a.workers: []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in sizes:
            spec = tmp / f"n{n}.toml"
            spec.write_text(SPEC.format(stop=a.stop, n=n))
            for w in (0, a.workers):                 # interleaved: load drifts hit both
                wall, cpu = run(spec, tmp / f"out-{n}-{w}", a.ssp, w)
                walls[w].append(wall)
                cpus[w].append(cpu)
                print(f"N = {n:3d} samples, --workers {w}: {wall:7.1f} s wall, {cpu:7.1f} s "
                      "CPU", flush=True)
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    breakeven("wall", *fit(sizes, walls[0]), *fit(sizes, walls[a.workers]), a.workers)
    s0, p0 = fit(sizes, cpus[0])
    sw, pw = fit(sizes, cpus[a.workers])
    breakeven(f"CPU (idle {a.workers} cores)", s0, p0, sw / a.workers, pw / a.workers,
              a.workers)
    print(f"SERIAL_BELOW = {SERIAL_BELOW} (crane_cosim/ensemble/pool.py)")


if __name__ == "__main__":
    main()
