"""Peer benchmark: per-communication-step cost of DNV's py-crane ``MobileCrane`` FMU.

The ``py_crane.mobile_crane.MobileCrane`` class (a component_model / PythonFMU model) is
built into ``MobileCrane.fmu`` with ``component_model.model.Model.build`` in a subprocess
(PythonFMU's builder imports the script into the building process), then stepped through
``fmpy.fmi2.FMU2Slave`` at a 10 ms communication step for 300 s of simulated time
(30000 steps), each repeat in a fresh process with a fresh instance.

Scenario: boom luffed to 45 deg polar angle, 10 m wire with a 1000 kg load; every step
the pedestal slew rate ``der(pedestal.boom[2])`` = 1 deg/s and the boom luffing rate
``der(boom.boom[1])`` = -0.05 deg/s are set (the FMU's angle interface is in degrees),
then ``doStep``, then all Real outputs (force, torque, end points of the three booms)
are read. Timed: ``setReal(inputs) + doStep + getReal(outputs)`` over the whole run.

If a repeat would exceed the time budget (``--budget``, 120 s), it stops early and the
per-step cost of the measured part is reported (scaled to the requested run; flagged).

Run: ``pip install -e '.[bench]'`` (or ``pip install py-crane``), then
``python bench/peer_pycrane.py [--steps N] [--repeats R] [--json]``.
Exit code 2 if py-crane (or component-model / fmpy) is not importable.
"""

import argparse
import importlib.metadata
import importlib.util
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

H = 0.01  # communication step [s]
SCRIPT_TIMEOUT = 3600  # hard limit for one child process [s]

# Build MobileCrane.fmu into argv[1]; print its path as the last line.
_BUILD = textwrap.dedent("""
    import sys
    from pathlib import Path
    import py_crane
    from component_model.model import Model
    pkg = Path(py_crane.__file__).resolve().parent
    fmu = Model.build(script=pkg / "mobile_crane.py", project_files=[pkg], dest=Path(sys.argv[1]))
    print(Path(fmu).resolve())
""")

# Step the FMU once (fresh instance); print one JSON line.
_STEP = textwrap.dedent("""
    import json, shutil, sys, tempfile, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path, h, n, budget = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    init = json.loads(sys.argv[5])      # name -> value, set in initialization mode
    drive = json.loads(sys.argv[6])     # name -> value, set every step
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    ins = [vr[k] for k in drive]
    u = [float(x) for x in drive.values()]
    unzipdir = tempfile.mkdtemp(prefix="pycrane_fmu_")
    try:
        extract(path, unzipdir=unzipdir)
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="peer")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([vr[k] for k in init], [float(x) for x in init.values()])
        s.exitInitializationMode()
        y0 = s.getReal(outs)
        chunk = 500
        done = 0
        t0 = time.perf_counter()
        elapsed = 0.0
        while done < n:
            stop = min(n, done + chunk)
            for k in range(done, stop):
                s.setReal(ins, u)
                s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
                y = s.getReal(outs)
            done = stop
            elapsed = time.perf_counter() - t0
            if elapsed > budget:
                break
        s.terminate()
        s.freeInstance()
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)
    print(json.dumps({"us": elapsed / done * 1e6, "done": done, "n_in": len(ins),
                      "n_out": len(outs), "n_fmu_in": sum(v.causality == "input"
                                                          for v in md.modelVariables),
                      "y0": y0, "y": list(y)}))
""")

INIT = {"boom.boom[1]": 45.0, "wire.boom[0]": 10.0, "wire.mass": 1000.0}
DRIVE = {"der(pedestal.boom[2])": 1.0, "der(boom.boom[1])": -0.05}


def _missing():
    return [m for m in ("py_crane", "component_model", "fmpy")
            if importlib.util.find_spec(m) is None]


def _version(dist):
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def build_fmu(dest):
    r = subprocess.run([sys.executable, "-c", _BUILD, str(dest)], cwd=dest,
                       capture_output=True, text=True, timeout=SCRIPT_TIMEOUT)
    if r.returncode != 0:
        sys.stderr.write(r.stdout + r.stderr)
        raise SystemExit("peer_pycrane: building MobileCrane.fmu failed")
    return Path(r.stdout.strip().splitlines()[-1])


def step_once(fmu, n, budget):
    r = subprocess.run([sys.executable, "-c", _STEP, str(fmu), repr(H), str(n), repr(budget),
                        json.dumps(INIT), json.dumps(DRIVE)],
                       capture_output=True, text=True, timeout=SCRIPT_TIMEOUT)
    if r.returncode != 0:
        sys.stderr.write(r.stdout + r.stderr)
        raise SystemExit("peer_pycrane: stepping MobileCrane.fmu failed")
    return json.loads(r.stdout.strip().splitlines()[-1])


def run(fmu, steps, repeats, budget):
    runs = [step_once(fmu, steps, budget) for _ in range(repeats)]
    if max(abs(a - b) for a, b in zip(runs[0]["y"], runs[0]["y0"])) < 1e-9:
        print("peer_pycrane: warning: outputs did not change, the crane did not move",
              file=sys.stderr)
    us = statistics.median(r["us"] for r in runs)
    done = min(r["done"] for r in runs)
    return {
        "us_per_step": us,
        "rtf": H / (us * 1e-6),
        "steps": steps,
        "measured_steps": done,
        "scaled": done < steps,
        "n_inputs": runs[0]["n_in"],
        "n_outputs": runs[0]["n_out"],
        "n_fmu_inputs": runs[0]["n_fmu_in"],
        "fmu": f"py-crane {_version('py-crane')} MobileCrane.fmu "
               f"(component-model {_version('component-model')}, "
               f"pythonfmu {_version('pythonfmu')})",
        "step_size": H,
        "repeats": repeats,
        "us_per_step_runs": [r["us"] for r in runs],
        "inputs": list(DRIVE),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30000, help="communication steps of 10 ms")
    ap.add_argument("--repeats", type=int, default=3, help="fresh processes; median reported")
    ap.add_argument("--budget", type=float, default=120.0,
                    help="max seconds per repeat; beyond it the run is cut short and scaled")
    ap.add_argument("--fmu", type=Path, help="use this MobileCrane.fmu instead of building one")
    ap.add_argument("--json", action="store_true", help="also print one JSON line (last line)")
    args = ap.parse_args()
    if args.steps < 1 or args.repeats < 1:
        ap.error("--steps and --repeats must be >= 1")

    missing = _missing()
    if missing:
        print(f"peer_pycrane: {', '.join(missing)} not importable in {sys.executable}; "
              "install the optional extra: pip install -e '.[bench]' "
              "(or pip install py-crane fmpy)",
              file=sys.stderr)
        sys.exit(2)

    if args.fmu is not None:
        res = run(args.fmu.resolve(), args.steps, args.repeats, args.budget)
    else:
        with tempfile.TemporaryDirectory(prefix="pycrane_build_") as tmp:
            res = run(build_fmu(Path(tmp)), args.steps, args.repeats, args.budget)

    note = ""
    if res["scaled"]:
        note = (f"; NOTE: only {res['measured_steps']} of {res['steps']} steps measured "
                f"(> {args.budget:g} s budget), per-step cost scaled to the full run")
    print(f"{res['fmu']}: h = {H * 1e3:g} ms, {res['steps']} steps "
          f"({res['steps'] * H:g} s simulated), {res['n_inputs']} in "
          f"({', '.join(res['inputs'])}) / {res['n_outputs']} Real out, "
          f"median of {res['repeats']}: {res['us_per_step']:.1f} us per step, "
          f"RTF {res['rtf']:.2f}{note}")
    if args.json:
        keys = ("us_per_step", "rtf", "steps", "n_inputs", "n_outputs", "fmu",
                "measured_steps", "scaled", "step_size", "repeats", "us_per_step_runs")
        print(json.dumps({k: res[k] for k in keys}))


if __name__ == "__main__":
    main()
