"""Benchmark: per-step cost of the FMI 3.0 FMUs against the FMI 2.0 ones in the same host.

Issue 25's target: the FMI 3.0 FMU's per-step cost within 5 % of the FMI 2.0 FMU's.

* fmpy (one Python process holding both instances): ``set inputs + doStep + get outputs``
  (CPU time of the calling thread, so that other processes' load counts least)
  through the FMUs' C functions with preallocated ctypes arrays, as the master's hot path
  calls them (``fmi2SetReal/fmi2DoStep/fmi2GetReal`` against
  ``fmi3SetFloat64/fmi3DoStep/fmi3GetFloat64``); the two interfaces alternate block by
  block, so a load change of the machine hits both alike; median over the blocks;
* a C host (``bench/c/fmi_pair.c``, compiled here; no Python in its environment) holding
  both instances in one process: the same step, alternating blocks, CPU time of the thread.

Run: ``python build_fmus.py --fmi 2 --fmi 3 && python bench/fmi3_step.py [--fmus build]``
(the FMI 3.0 FMUs in ``FMUS/fmi3/``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = textwrap.dedent("""
    import json, sys, time
    from ctypes import c_double, c_int, c_uint32, c_bool
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    p2, p3, h, n, blocks = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), \\
        int(sys.argv[5])

    def open_(path, cls):
        md = read_model_description(path)
        s = cls(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.modelName,
                instanceName="bench")
        s.instantiate()
        ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        outs = [v.valueReference for v in md.modelVariables
                if v.causality == "output" and v.type in ("Real", "Float64")]
        return md, s, ins, outs

    md2, s2, ins, outs = open_(p2, FMU2Slave)
    md3, s3, ins3, outs3 = open_(p3, FMU3Slave)
    assert (ins, outs) == (ins3, outs3)
    wind = md2.modelName == "Wind"
    u = [120.0, 60.0] if wind else [0.0314, 0.0, 0.0, 8.1, 4.7, 8.1, 4.7]
    s2.setupExperiment(startTime=0.0); s2.enterInitializationMode(); s2.exitInitializationMode()
    s3.enterInitializationMode(startTime=0.0); s3.exitInitializationMode()
    vin = (c_uint32 * len(ins))(*ins); vout = (c_uint32 * len(outs))(*outs)
    uin = (c_double * len(ins))(*u); yout = (c_double * len(outs))()
    f2, f3 = s2._functions, s3._functions
    set2, step2, get2 = f2["fmi2SetReal"], f2["fmi2DoStep"], f2["fmi2GetReal"]
    set3, get3 = f3["fmi3SetFloat64"], f3["fmi3GetFloat64"]
    # as the master calls it (crane_cosim.engine.slaves.FMU3Slave): the result pointers as
    # addresses of preallocated values
    from ctypes import CFUNCTYPE, addressof, c_void_p, cast
    step3 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, c_void_p, c_void_p,
                      c_void_p, c_void_p)(cast(f3["fmi3DoStep"], c_void_p).value)
    c2, c3 = s2.component, s3.component
    flags = [c_bool(), c_bool(), c_bool(), c_double()]
    refs = [addressof(x) for x in flags]
    ni, no = len(ins), len(outs)
    k2 = k3 = 0
    t2, t3 = [], []
    clock = time.thread_time        # CPU time of this thread: the machine's load aside

    def run2():
        global k2
        t0 = clock()
        for _ in range(n):
            set2(c2, vin, ni, uin); step2(c2, k2 * h, h, 1); get2(c2, vout, no, yout)
            k2 += 1
        return (clock() - t0) / n * 1e6

    def run3():
        global k3
        t0 = clock()
        for _ in range(n):
            set3(c3, vin, ni, uin, ni); step3(c3, k3 * h, h, True, *refs)
            get3(c3, vout, no, yout, no)
            k3 += 1
        return (clock() - t0) / n * 1e6

    run2(); run3()                                   # warm-up
    for b in range(blocks):
        if b % 2:
            t3.append(run3()); t2.append(run2())
        else:
            t2.append(run2()); t3.append(run3())
    assert not flags[1].value
    print(json.dumps({"fmi2": t2, "fmi3": t3, "n_in": ni, "n_out": no}))
""")

#: the C host's inputs: the crane slews, the wind gets its heights (as tests/fmu_host.py);
#: every Real output is read
C_CASES = {"Crane": {"slew.rate.cmd": 0.03},
           "Wind": {"head.height": 120.0, "payload.height": 60.0}}


def c_host(fmus: Path, fmus3: Path, work: Path, blocks: int, steps: int) -> dict:
    """``bench/c/fmi_pair.c``: one C process, no Python in its environment, holding both
    instances (the first boots the embedded runtime, the second uses it), alternating
    blocks, CPU time of the thread."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return {}
    import fmpy
    from fmpy import extract, read_model_description

    exe = work / "fmi_pair"
    subprocess.run([gcc, "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(exe),
                    str(ROOT / "bench" / "c" / "fmi_pair.c"), "-ldl"], check=True)
    out = {}
    for name, ins in C_CASES.items():
        d2 = extract(str(fmus / f"{name}.fmu"), unzipdir=str(work / "fmi2" / name))
        d3 = extract(str(fmus3 / f"{name}.fmu"), unzipdir=str(work / "fmi3" / name))
        md = read_model_description(d2)
        vr = {v.name: str(v.valueReference) for v in md.modelVariables}
        args = [a for k, x in ins.items() for a in ("u", vr[k], repr(x))]
        args += [a for v in md.modelVariables if v.causality == "output" and v.type == "Real"
                 for a in ("o", str(v.valueReference))]
        p = subprocess.run([str(exe), d2, d3, name, md.guid, str(blocks), str(steps), *args],
                           capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                           check=True)
        times = {"fmi2": [], "fmi3": []}
        for ln in p.stdout.splitlines():
            k, v = ln.split()
            times[k].append(float(v))
        out[name] = times
    return out


def line(what: str, t2: list[float], t3: list[float]) -> str:
    """Medians, and the median of the ratios of neighbouring measurements (FMI 3.0 over
    FMI 2.0, taken one right after the other: what a drifting load of the machine changes
    least), judged against the target."""
    m2, m3 = statistics.median(t2), statistics.median(t3)
    paired = statistics.median(b / a for a, b in zip(t2, t3))
    verdict = "met" if paired <= 1.05 else "NOT met"
    return (f"{what:34} FMI 2.0 {m2:7.1f} us  FMI 3.0 {m3:7.1f} us  paired ratio "
            f"{paired:5.3f} (target <= 1.05: {verdict})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", type=Path, default=ROOT / "build",
                    help="the FMI 2.0 FMUs (their FMI 3.0 ones in FMUS/fmi3/)")
    ap.add_argument("--steps", type=int, default=500, help="steps per block")
    ap.add_argument("--blocks", type=int, default=20, help="blocks per interface")
    args = ap.parse_args()
    fmus, fmus3 = args.fmus, args.fmus / "fmi3"
    print(f"python {sys.version.split()[0]}; h = 10 ms; medians")
    for name in ("Crane", "Wind"):
        r = subprocess.run([sys.executable, "-c", _RUN, str(fmus / f"{name}.fmu"),
                            str(fmus3 / f"{name}.fmu"), "0.01", str(args.steps),
                            str(args.blocks)], capture_output=True, text=True, check=True)
        m = json.loads(r.stdout.strip().splitlines()[-1])
        print(line(f"{name}.fmu fmpy ({m['n_in']} in/{m['n_out']} out)", m["fmi2"],
                   m["fmi3"]))
    with tempfile.TemporaryDirectory(prefix="bench-fmi3-") as work:
        for name, t in c_host(fmus, fmus3, Path(work), args.blocks, args.steps).items():
            print(line(f"{name}.fmu C host", t["fmi2"], t["fmi3"]))


if __name__ == "__main__":
    main()
