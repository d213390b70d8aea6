"""Benchmark: sweep throughput serially and on an embedded LocalCluster, per-sample
overhead, memory per worker.

Prints, for sweeps of the ``paper-slew-50t`` run (150 s of simulated time, 10 ms steps; the
payload mass varied so every sample is a distinct run):

1. a bare run: the ``crane_cosim.run`` call of the same case in a fresh process, no CSV, nothing
   kept (wall and CPU; median of 3);
2. ``crane-cosim sweep --workers 0`` (serially in one process) and ``--workers 2``
   (LocalCluster, 2 worker processes), each with N and 2N samples: wall time of the whole
   command, samples per minute, the mean sample wall time inside the sweep (``wall_s``);
3. the CPU per extra sample, ``(CPU(2N) - CPU(N)) / N`` over the command and all its
   processes (scheduler, nannies, workers), against the bare run's CPU: the per-sample
   overhead of the sweep without its fixed start-up cost, which is printed apart; CPU
   rather than wall so that it holds on a loaded machine;
4. the speed-up 2 workers / serial, measured (wall) and from CPU per sample on 2 idle
   cores; memory: the largest max RSS of a worker process (``worker_max_rss_mb``).

Run: ``python bench/ensemble.py [--samples 12] [--stop 150]`` (builds what is missing).
Numbers from a loaded 2-core machine vary; run it on a quiet one for the README.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from bench_common import EXE

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_BARE = textwrap.dedent("""
    import json, sys, time
    from crane_cosim import run
    c = time.process_time()
    r = run("paper-slew-50t", ssp=sys.argv[1], stop_time=float(sys.argv[2]), out_dir=None,
            keep=None, progress=False)
    assert r.ok, r.error
    print(json.dumps({"wall": r.wall_time, "cpu": time.process_time() - c}))
""")


def _cpu() -> float:
    """CPU seconds (user + system) of every waited-for descendant so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def bare(ssp: Path, stop: float) -> tuple[float, float]:
    """(wall, CPU) of the run() call."""
    out = subprocess.run([sys.executable, "-c", _BARE, str(ssp), str(stop)], check=True,
                         capture_output=True, text=True, timeout=600).stdout
    d = json.loads(out.strip().splitlines()[-1])
    return d["wall"], d["cpu"]


def sweep(spec: Path, out: Path, ssp: Path, workers: int) -> tuple[float, float]:
    """(wall, CPU of the command and its worker processes)."""
    c = _cpu()
    t = time.perf_counter()
    subprocess.run([*EXE, "sweep", str(spec), "--out",
                    str(out), "--ssp", str(ssp), "--workers", str(workers), "--no-progress"],
                   check=True, capture_output=True, timeout=3600)
    return time.perf_counter() - t, _cpu() - c


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=12, help="N (the sweeps run N and 2N)")
    ap.add_argument("--stop", type=float, default=150.0)
    a = ap.parse_args()
    from crane_cosim.app.run import default_ssp

    ssp = default_ssp()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    bares = [bare(ssp, a.stop) for _ in range(3)]
    b_wall = statistics.median(w for w, _ in bares)
    b_cpu = statistics.median(c for _, c in bares)
    print(f"bare run() of paper-slew-50t, {a.stop:g} s (fresh process, median of 3): "
          f"{b_wall:.3f} s wall, {b_cpu:.3f} s CPU")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        res = {}
        for workers in (0, 2):
            for n in (a.samples, 2 * a.samples):
                masses = [20000.0 + 1000.0 * i for i in range(n)]
                spec = tmp / f"bench{n}.toml"
                spec.write_text(f'scenario = "paper-slew-50t"\nstop = {a.stop}\n[grid]\n'
                                f'"crane.payload.mass" = {masses}\n')
                out = tmp / f"out{workers}-{n}"
                wall, cpu = sweep(spec, out, ssp, workers)
                rows = [json.loads(x) for x in (out / "samples.journal.jsonl").read_text()
                        .splitlines()]
                assert len(rows) == n and not any(r["refused"] for r in rows)
                rss = max((r.get("worker_max_rss_mb", 0) for r in rows), default=0)
                res[workers, n] = (wall, cpu, rss, sum(r["wall_s"] for r in rows) / n)
            (w1, c1, _, _), (w2, c2, rss, inner) = res[workers, a.samples], \
                res[workers, 2 * a.samples]
            n = a.samples
            marginal = (c2 - c1) / n
            label = "serial (--workers 0)" if workers == 0 else f"LocalCluster, {workers} workers"
            print(f"{label}:\n"
                  f"  {2 * n} samples in {w2:.2f} s wall = {60 * 2 * n / w2:.1f} samples/min "
                  f"({n} in {w1:.2f} s); mean sample wall_s {inner:.3f} s")
            print(f"  CPU per extra sample {marginal:.3f} s = bare run() "
                  f"{100 * (marginal - b_cpu) / b_cpu:+.1f} %; fixed cost (start-up, "
                  f"cluster, upload) {c1 - n * marginal:.2f} s CPU"
                  + (f"; worker max RSS {rss:.0f} MB" if rss else ""))
            res[workers, "marginal"] = marginal
        print(f"speed-up, 2 workers / serial, {2 * a.samples} samples: "
              f"{res[0, 2 * a.samples][0] / res[2, 2 * a.samples][0]:.2f}x measured (load "
              f"average now {os.getloadavg()[0]:.2f}); on 2 idle cores, from CPU per sample: "
              f"{2 * res[0, 'marginal'] / res[2, 'marginal']:.2f}x")


if __name__ == "__main__":
    main()
