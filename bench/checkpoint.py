"""Benchmark: the cost of a checkpoint of ``crane-cosim run``.

Prints, on this machine:

1. the checkpoint file's size and its write time (median and max over ``--writes``
   writes of the same execution, each one atomic: temporary file, fsync, rename, folder
   fsync), split into the state capture (``fmi2GetFMUstate`` + ``fmi2SerializeFMUstate`` of
   both FMUs) and the rest (JSON header, zip, fsync);
2. the one-off identity cost per run (SHA-256 of the FMU files and the SSD);
3. the read + verify + restore time of a checkpoint into a fresh execution;
4. the wall time of a whole ``crane-cosim run paper-wind-10t --stop 150`` without and with
   ``--checkpoint-every 1`` (150 checkpoints), each in a fresh process.

The execution is ``paper-wind-10t`` with the wind from 20 s (turbulence live), the paper's
slew signal 2 and two faults with state (noise, delay), stepped to 60 s.

Run: ``python bench/checkpoint.py [--writes 50]`` (builds what is missing).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_common import EXE

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _execution(ssp):
    from crane_cosim.app.profiles import paper_slew_signal
    from crane_cosim.engine import Execution, InputProfiles
    from crane_cosim.faults import build_manipulators, parse_schedule, system_interface

    ex = Execution.from_ssp(ssp, parameter_set="paper-wind-10t",
                            overrides={"wind.onset.time": 20.0})
    ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"): paper_slew_signal(2)},
                                     look_ahead=True))
    sched = parse_schedule({"fault": [
        {"kind": "noise", "start": 30.0, "end": 90.0, "target": "crane.payload.swing.y",
         "sigma": 0.001, "seed": 1},
        {"kind": "delay", "start": 30.0, "end": 90.0, "target": "crane.slew.angle",
         "frames": 20}]})
    for m in build_manipulators(sched, *system_interface(ssp)):
        ex.add_manipulator(m)
    return ex


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--writes", type=int, default=50)
    a = ap.parse_args()
    from crane_cosim.app.run import default_ssp
    from crane_cosim.engine.checkpoint import (
        execution_identity,
        read_checkpoint,
        restore_checkpoint,
        write_checkpoint,
    )

    ssp = default_ssp(quiet=True)
    with tempfile.TemporaryDirectory() as tmp:
        ck = Path(tmp) / "ck"
        with _execution(ssp) as ex:
            ex.simulate_until(60.0)
            t = time.perf_counter()
            ident = execution_identity(ex)
            t_ident = time.perf_counter() - t
            writes, captures = [], []
            for _ in range(a.writes):
                t = time.perf_counter()
                st = ex.save_state()
                ex.serialize_state(st)
                ex.free_state(st)
                captures.append(time.perf_counter() - t)
                t = time.perf_counter()
                size = write_checkpoint(ck, ex, ident, {"recorder": None})
                writes.append(time.perf_counter() - t)
        with _execution(ssp) as ex2:
            ex2.initialize()
            t = time.perf_counter()
            restore_checkpoint(ex2, read_checkpoint(ck))
            t_restore = time.perf_counter() - t
    ms = 1e3
    print(f"checkpoint size: {size} bytes ({size / 1024:.1f} KiB), paper-wind-10t at 60 s")
    print(f"write (atomic, fsynced): median {statistics.median(writes) * ms:.2f} ms, max "
          f"{max(writes) * ms:.2f} ms over {a.writes}; of which state capture median "
          f"{statistics.median(captures) * ms:.2f} ms")
    print(f"identity per run (hash of FMUs and SSD): {t_ident * ms:.1f} ms")
    print(f"read + verify + restore: {t_restore * ms:.2f} ms")
    exe = [*EXE, "run", "paper-wind-10t", "--stop", "150",
           "--no-plots", "--no-progress", "--set", "wind.onset.time=20"]
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("without", []), ("with --checkpoint-every 1",
                                                ["--checkpoint", f"{tmp}/ck",
                                                 "--checkpoint-every", "1"])):
            t = time.perf_counter()
            subprocess.run(exe + ["--out", tmp] + extra, check=True, capture_output=True,
                           timeout=600)
            walls[label] = time.perf_counter() - t
    base = walls["without"]
    for label, w in walls.items():
        print(f"crane-cosim run paper-wind-10t --stop 150, {label}: {w:.2f} s wall")
    print(f"  -> {(walls['with --checkpoint-every 1'] - base) / 150 * ms:.2f} ms per "
          "checkpoint in a whole run (one process each, noisy on a shared machine)")


if __name__ == "__main__":
    main()
