"""Benchmark: CraneWind.fmu (crane and wind in one FMU) against the two-FMU system in the
project's master and against Crane.fmu alone (issue 21). Printed, never asserted.

Each measurement runs in its own fresh process, median of ``--repeats``; the case is
paper-wind-10t's parameters with the wind on from the start (turbulence on) and a slew
command of 0.03 rad/s, ``--steps`` steps:

1. CraneWind.fmu through fmpy ``FMU2Slave``: ``setReal(3 commands) + doStep(10 ms) +
   getReal(every Real output)`` per step;
2. the same with a 50 ms communication step and ``coupling.step`` = 10 ms (5 coupling
   steps per ``doStep``): the real-time factor against (1);
3. Crane.fmu alone through fmpy: ``setReal(7 inputs) + doStep(10 ms) + getReal(outputs)``;
4. the two-FMU system (CraneWind.ssp) in the master (``Execution``, fixed-step Jacobi,
   10 ms), recording the same outputs every step (and bare, recording nothing).

Targets: (1) <= 0.6 x (4), (1) <= 1.2 x (3), RTF(2) >= 2.5 x RTF(1).
Run: ``python build_fmus.py && python bench/cranewind.py [--fmus build]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PARAMS = {"crane.payload.mass": 10e3, "crane.luff.angle.start": 1.3089969389957472,
          "crane.rope.length.start": 60.0, "wind.mean.speed": 9.35,
          "wind.mean.direction": 0.5235987755982988, "wind.onset.time": 0.0}

_FMPY = textwrap.dedent("""
    import json, sys, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, h, n, params, coupling = (sys.argv[1], float(sys.argv[2]), int(sys.argv[3]),
                                    json.loads(sys.argv[4]), sys.argv[5])
    md = read_model_description(path)
    d = extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    crane = md.coSimulation.modelIdentifier == "Crane"
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for k, v in params.items():
        k = k.split(".", 1)[1] if crane else k
        if k in vr:
            s.setReal([vr[k]], [v])
    if coupling != "-":
        s.setReal([vr["coupling.step"]], [float(coupling)])
    s.exitInitializationMode()
    u = [0.03, 0.0, 0.0, 8.1, 4.7, 8.1, 4.7] if crane else [0.03, 0.0, 0.0]
    t0 = time.perf_counter()
    for k in range(n):
        s.setReal(ins, u)
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        s.getReal(outs)
    wall = time.perf_counter() - t0
    s.terminate(); s.freeInstance()
    print(json.dumps({"us_per_step": wall / n * 1e6, "rtf": n * h / wall}))
""")

_MASTER = textwrap.dedent("""
    import json, sys, time
    from crane_cosim.engine.execution import Execution
    from crane_cosim.engine.manipulators import InputProfiles
    from crane_cosim.engine.observers import MemoryRecorder
    ssp, n, params, record = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4]
    ex = Execution.from_ssp(ssp, step=0.01, parameter_set="paper-wind-10t", overrides=params)
    ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"): lambda t: 0.03},
                                     look_ahead=True))
    if record == "1":
        cols = [f"{c}.{v}" for c, s in ex.slaves.items()
                for v, (caus, typ) in s.variables().items() if caus == "output" and typ == "Real"]
        ex.add_observer(MemoryRecorder(), cols, 1)
    ex.initialize()
    t0 = time.perf_counter()
    ex.simulate_until(n * 0.01)
    wall = time.perf_counter() - t0
    ex.close()
    print(json.dumps({"us_per_step": wall / n * 1e6, "rtf": n * 0.01 / wall}))
""")


def _run(code, *args):
    # the fmpy runs need no project package on the path (an FMU must import its bundled
    # crane_fmu, compiled, not a checkout's); the master needs crane_cosim
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if code is _MASTER:
        env["PYTHONPATH"] = str(ROOT)
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def median(repeats, code, *args):
    runs = [_run(code, *args) for _ in range(repeats)]
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", type=Path, default=ROOT / "build")
    ap.add_argument("--steps", type=int, default=3000, help="10 ms steps per run")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    p = json.dumps(PARAMS)
    n = a.steps
    print(f"python {sys.version.split()[0]}; load average {os.getloadavg()[0]:.2f} "
          f"{os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}; {os.cpu_count()} cores; "
          f"median of {a.repeats} fresh processes, {n} steps of 10 ms")
    cw10 = median(a.repeats, _FMPY, a.fmus / "CraneWind.fmu", 0.01, n, p, "-")
    cw50 = median(a.repeats, _FMPY, a.fmus / "CraneWind.fmu", 0.05, n // 5, p, 0.01)
    crane = median(a.repeats, _FMPY, a.fmus / "Crane.fmu", 0.01, n, p, "-")
    ov = json.dumps({k: v for k, v in PARAMS.items() if k.startswith("wind.")})
    master = median(a.repeats, _MASTER, a.fmus / "CraneWind.ssp", n, ov, "1")
    bare = median(a.repeats, _MASTER, a.fmus / "CraneWind.ssp", n, ov, "0")
    print(f"CraneWind.fmu, fmpy, 10 ms:                  {cw10['us_per_step']:7.1f} us/step  "
          f"RTF {cw10['rtf']:6.1f}")
    print(f"CraneWind.fmu, fmpy, 50 ms (coupling 10 ms): {cw50['us_per_step'] / 5:7.1f} us per "
          f"10 ms  RTF {cw50['rtf']:6.1f}")
    print(f"Crane.fmu alone, fmpy, 10 ms:                {crane['us_per_step']:7.1f} us/step")
    print(f"two-FMU system in the master, 10 ms:         {master['us_per_step']:7.1f} us/step "
          f"(recording every output every step; {bare['us_per_step']:.1f} us bare)")
    r1 = cw10["us_per_step"] / master["us_per_step"]
    r2 = cw10["us_per_step"] / crane["us_per_step"]
    r3 = cw50["rtf"] / cw10["rtf"]
    ok = lambda c: "met" if c else "NOT met"  # noqa: E731
    print(f"CraneWind / two-FMU master:   {r1:.2f} x  (target <= 0.6: {ok(r1 <= 0.6)}; "
          f"vs bare master {cw10['us_per_step'] / bare['us_per_step']:.2f} x)")
    print(f"CraneWind / Crane.fmu alone:  {r2:.2f} x  (target <= 1.2: {ok(r2 <= 1.2)})")
    print(f"RTF 50 ms / RTF 10 ms:        {r3:.2f} x  (target >= 2.5: {ok(r3 >= 2.5)})")


if __name__ == "__main__":
    main()
