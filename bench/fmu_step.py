"""Benchmark: cost of one communication step of Crane.fmu and Wind.fmu through fmpy.

Median microseconds per step of ``setReal(inputs) + doStep + getReal(outputs)`` through
``fmpy.fmi2.FMU2Slave``, paper preset, 10 ms communication step (and 1 ms), each FMU in its
own fresh process. Targets (issue 4): Crane <= 60 us, Wind <= 15 us at 10 ms.

Run: ``python build_fmus.py && python bench/fmu_step.py [--fmus build]``.
"""

import argparse
import json
import statistics
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = textwrap.dedent("""
    import json, sys, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, h, n, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    md = read_model_description(path)
    d = extract(path)
    ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    wind = md.modelName == "Wind"
    times = []
    for r in range(repeats):
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.modelName,
                      instanceName="bench")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        if wind:
            s.setReal([v.valueReference for v in md.modelVariables
                       if v.name == "mean.speed"], [9.35])
        s.exitInitializationMode()
        u = [120.0, 60.0] if wind else [0.0314, 0.0, 0.0, 8.1, 4.7, 8.1, 4.7]
        t0 = time.perf_counter()
        for k in range(n):
            s.setReal(ins, u)
            s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            s.getReal(outs)
        times.append((time.perf_counter() - t0) / n * 1e6)
        s.terminate(); s.freeInstance()
    print(json.dumps({"us": times, "n_in": len(ins), "n_out": len(outs)}))
""")


def measure(path, h, n, repeats=5):
    r = subprocess.run([sys.executable, "-c", _RUN, str(path), str(h), str(n), str(repeats)],
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", type=Path, default=ROOT / "build")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}; median of 5 runs; set inputs + doStep + get outputs")
    for name, target in (("Crane", 60.0), ("Wind", 15.0)):
        for h, n in ((0.01, 3000), (0.001, 3000)):
            m = measure(args.fmus / f"{name}.fmu", h, n)
            med = statistics.median(m["us"])
            flag = f" (target <= {target:g} us)" if h == 0.01 else ""
            print(f"{name}.fmu  h = {h * 1e3:4.0f} ms  {m['n_in']} in / {m['n_out']} out: "
                  f"{med:6.1f} us per step{flag}")


if __name__ == "__main__":
    main()
