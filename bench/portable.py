"""Costs of the portable FMUs (issue 10) against the small FMUs that use the host's Python.

``python bench/portable.py [--steps 3000] [--repeat 3] [--fmus DIR]`` builds both kinds
(``build_fmus.py`` and ``build_fmus.py --host-python``) into a temporary folder (or takes
``DIR/portable`` and ``DIR/host-python``) and prints, each measurement a fresh process,
medians over ``--repeat`` processes:

* size of each FMU, zipped;
* Crane.fmu set (7 inputs) + doStep + get (25 outputs), median per step, fmpy with raw
  ctypes calls: the host-python FMU, the portable one in process (same Python: the fast
  path) and out of process (``CRANE_COSIM_OUT_OF_PROCESS=1``, also with
  ``CRANE_COSIM_WORKER_POST_SETS=1``, and fmpy on another Python version where a venv with
  fmpy exists, e.g. the tests' cache);
* the same loop in the C host (``tests/c_host/fmi2_host.c``: set + doStep): embedded runtime
  in process, and out of process;
* cold start: fmi2Instantiate to the end of the first fmi2DoStep (fmpy, in the process),
  and the whole C host process with one step.
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from bench_common import ROOT, build_fmus

OOP = {"CRANE_COSIM_OUT_OF_PROCESS": "1"}
POSTED = {**OOP, "CRANE_COSIM_WORKER_POST_SETS": "1"}

_FMPY = textwrap.dedent("""
    import ctypes, sys, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, n = sys.argv[1], int(sys.argv[2])
    md = read_model_description(path)
    d = extract(path)
    t0 = time.perf_counter()
    s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    cold = time.perf_counter() - t0
    ins = [v.valueReference for v in md.modelVariables
           if v.causality == "input" and v.type == "Real"]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    D = ctypes.c_double
    vi, vo = (ctypes.c_uint * len(ins))(*ins), (ctypes.c_uint * len(outs))(*outs)
    xi, xo = (D * len(ins))(*[0.0] * len(ins)), (D * len(outs))()
    xi[0] = 0.01
    set_real, get_real, do_step = s.dll.fmi2SetReal, s.dll.fmi2GetReal, s.dll.fmi2DoStep
    do_step.argtypes = [ctypes.c_void_p, D, D, ctypes.c_int]
    set_real.argtypes = get_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                             ctypes.c_void_p]
    c = s.component
    times = []
    for k in range(1, n + 1):
        t = time.perf_counter()
        set_real(c, vi, len(ins), xi)
        rc = do_step(c, k * 0.01, 0.01, 1)
        get_real(c, vo, len(outs), xo)
        times.append(time.perf_counter() - t)
        assert rc == 0, rc
    times.sort()
    print(1e6 * times[len(times) // 2], cold)
    s.terminate(); s.freeInstance()
""")


def build(out: Path, host_python: bool) -> dict[str, Path]:
    return build_fmus(out, *(["--host-python"] if host_python else []))


def fmpy_run(python: str, fmu: Path, steps: int, env=None) -> tuple[float, float]:
    r = subprocess.run([python, "-c", _FMPY, str(fmu), str(steps)], capture_output=True,
                       text=True, timeout=600, env={**os.environ, **(env or {})})
    if r.returncode != 0:
        raise RuntimeError(f"fmpy run failed:\n{r.stderr[-2000:]}")
    us, cold = r.stdout.split()[-2:]
    return float(us), float(cold)


def c_run(exe: Path, unzipped: Path, steps: int, env=None) -> tuple[float, float]:
    from fmpy import read_model_description

    md = read_model_description(str(unzipped))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(exe), str(unzipped), md.coSimulation.modelIdentifier, md.guid, str(steps),
            "0.01", "u", str(vr["slew.rate.cmd"]), "0.01"]
    t0 = time.perf_counter()
    r = subprocess.run(args, env={"PATH": "/usr/bin:/bin", **(env or {})},
                       capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    for line in r.stdout.splitlines():
        if line.startswith("us_per_step "):
            return float(line.split()[1]), wall
    raise RuntimeError(f"C host failed ({r.returncode}):\n{r.stdout}\n{r.stderr[-2000:]}")


def other_pythons() -> dict[str, str]:
    """Pythons of other versions with fmpy: the tests' venv cache."""
    base = os.environ.get("CRANE_COSIM_TEST_VENVS",
                          os.path.join(tempfile.gettempdir(), "crane-cosim-test-venvs"))
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    out = {}
    for d in sorted(glob.glob(os.path.join(base, "fmpy-numpy-*"))):
        v = d.rsplit("-", 1)[1]
        if v != here and os.path.isfile(os.path.join(d, "ready")):
            out[v] = os.path.join(d, "bin", "python")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3, help="processes per measurement")
    ap.add_argument("--fmus", type=Path, help="folder with portable/ and host-python/ builds")
    args = ap.parse_args(argv)
    med = statistics.median
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = args.fmus or tmp
        if args.fmus is None:
            t0 = time.perf_counter()
            build(tmp / "portable", False)
            t1 = time.perf_counter()
            build(tmp / "host-python", True)
            print(f"build (no checks): portable {t1 - t0:.0f} s, host-python "
                  f"{time.perf_counter() - t1:.0f} s")
        portable = {n: base / "portable" / f"{n}.fmu" for n in ("Crane", "Wind")}
        small = {n: base / "host-python" / f"{n}.fmu" for n in ("Crane", "Wind")}
        for n in ("Crane", "Wind"):
            print(f"size {n}.fmu: portable {portable[n].stat().st_size / 1e6:.1f} MB, "
                  f"host-python {small[n].stat().st_size / 1e6:.2f} MB")

        # variants measured in turns, ``--repeat`` rounds: a load that drifts hits all alike
        variants = [("host-python FMU, in process", sys.executable, small["Crane"], None),
                    ("portable, in process (fast path)", sys.executable, portable["Crane"], None),
                    ("portable, out of process (forced)", sys.executable, portable["Crane"], OOP),
                    ("portable, out of process, posted sets", sys.executable, portable["Crane"],
                     POSTED)]
        variants += [(f"portable, fmpy on Python {v} (out of process)", py, portable["Crane"],
                      None) for v, py in other_pythons().items()]
        runs = {v[0]: [] for v in variants}
        for _ in range(args.repeat):
            for label, py, fmu, env in variants:
                runs[label].append(fmpy_run(py, fmu, args.steps, env))
        print("\nCrane.fmu set+doStep+get, fmpy (median us per step; cold start "
              "instantiate..first doStep)")
        ref = med(r[0] for r in runs[variants[0][0]])
        for label, rs in runs.items():
            us, cold = med(r[0] for r in rs), med(r[1] for r in rs)
            print(f"  {label:48} {us:8.1f} us  x{us / ref:4.2f}   cold {cold:5.2f} s")

        if shutil.which("gcc"):
            import fmpy
            from fmpy import extract

            exe = tmp / "fmi2_host"
            subprocess.run(["gcc", "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o",
                            str(exe), str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-ldl"],
                           check=True)
            dirs = {k: Path(extract(str(f), unzipdir=str(tmp / f"c-{k}")))
                    for k, f in (("small", small["Crane"]), ("portable", portable["Crane"]))}
            cvariants = [("host-python FMU", dirs["small"], None),
                         ("portable, in process (embedded runtime)", dirs["portable"], None),
                         ("portable, out of process", dirs["portable"], OOP),
                         ("portable, out of process, posted sets", dirs["portable"], POSTED)]
            cruns = {v[0]: ([], []) for v in cvariants}
            for _ in range(args.repeat):
                for label, d, env in cvariants:
                    cruns[label][0].append(c_run(exe, d, args.steps, env)[0])
                    cruns[label][1].append(c_run(exe, d, 1, env)[1])
            print("\nCrane.fmu set+doStep, C host (us per step; whole process with 1 step)")
            cref = med(cruns[cvariants[0][0]][0])
            for label, (us, wall) in cruns.items():
                print(f"  {label:48} {med(us):8.1f} us  x{med(us) / cref:4.2f}   "
                      f"process {med(wall):5.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
