"""Per-step cost of the project's native FMI layer against pythonfmu 0.7.0's stock binary.

``python bench/native_vs_stock.py [--steps 5000] [--repeat 3]`` builds both variants of
Crane.fmu and Wind.fmu into temporary folders (``build_fmus.py`` and
``build_fmus.py --stock-binary``) and measures, each measurement in a fresh process:

* fmpy host, raw ctypes calls (``fmi2SetReal`` of every input, ``fmi2DoStep``,
  ``fmi2GetReal`` of every Real output; arrays allocated once): median time per round trip;
* C host (``tests/c_host/fmi2_host.c``; set inputs + doStep, wall time per step). The stock
  binary needs LD_PRELOAD/PYTHONHOME there; the native layer needs nothing.

Prints one row per (FMU, host) with both costs in microseconds and their ratio.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import textwrap
from pathlib import Path

from bench_common import ROOT, build_fmus

_FMPY = textwrap.dedent("""
    import ctypes, sys, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, n = sys.argv[1], int(sys.argv[2])
    md = read_model_description(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    ins = [v.valueReference for v in md.modelVariables
           if v.causality == "input" and v.type == "Real"]
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    U = ctypes.c_uint * len(ins); O = ctypes.c_uint * len(outs)
    D = ctypes.c_double
    vi, vo = U(*ins), O(*outs)
    xi = (D * len(ins))(*[0.0] * len(ins))
    xo = (D * len(outs))()
    set_real = s.dll.fmi2SetReal; get_real = s.dll.fmi2GetReal; do_step = s.dll.fmi2DoStep
    do_step.argtypes = [ctypes.c_void_p, D, D, ctypes.c_int]
    set_real.argtypes = get_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                             ctypes.c_void_p]
    c = s.component
    if "Wind" in path:
        xi[0], xi[1] = 120.0, 60.0
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        set_real(c, vi, len(ins), xi)
        rc = do_step(c, k * 0.01, 0.01, 1)
        get_real(c, vo, len(outs), xo)
        times.append(time.perf_counter() - t0)
        assert rc == 0, rc
    times.sort()
    print(1e6 * times[len(times) // 2])
    s.terminate(); s.freeInstance()
""")


def build(out: Path, stock: bool) -> dict[str, Path]:
    return build_fmus(out, *(["--stock-binary"] if stock else []))


def fmpy_cost(fmu: Path, steps: int) -> float:
    r = subprocess.run([sys.executable, "-c", _FMPY, str(fmu), str(steps)], check=True,
                       capture_output=True, text=True)
    return float(r.stdout.split()[-1])


def c_host_cost(exe: Path, fmu: Path, steps: int, stock: bool, work: Path) -> float:
    from fmpy import extract, read_model_description

    d = Path(extract(str(fmu), unzipdir=str(work / f"{fmu.stem}-{'stock' if stock else 'native'}")))
    md = read_model_description(str(d))
    args = [str(exe), str(d), md.coSimulation.modelIdentifier, md.guid, str(steps), "0.01"]
    if fmu.stem == "Wind":
        vr = {v.name: v.valueReference for v in md.modelVariables}
        args += ["u", str(vr["head.height"]), "120", "u", str(vr["payload.height"]), "60"]
    env = {"PATH": "/usr/bin:/bin"}
    if stock:
        paths = sysconfig.get_paths()
        env.update(LD_PRELOAD=os.path.join(sysconfig.get_config_var("LIBDIR"),
                                           sysconfig.get_config_var("LDLIBRARY")),
                   PYTHONHOME=sys.base_prefix,
                   PYTHONPATH=os.pathsep.join(dict.fromkeys([paths["purelib"],
                                                             paths["platlib"]])))
        args.append("--quick-exit")            # the stock binary may crash at exit
    r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    for line in r.stdout.splitlines():
        if line.startswith("us_per_step "):
            return float(line.split()[1])
    raise RuntimeError(f"C host failed ({r.returncode}):\n{r.stdout}\n{r.stderr[-2000:]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3, help="processes per measurement")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        native, stock = build(tmp / "native", False), build(tmp / "stock", True)
        exe = None
        if shutil.which("gcc"):
            import fmpy

            exe = tmp / "fmi2_host"
            subprocess.run(["gcc", "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o",
                            str(exe), str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-ldl"],
                           check=True)
        print(f"{'FMU':6} {'host':6} {'native us':>10} {'stock us':>10} {'ratio':>6}")
        for name in ("Crane", "Wind"):
            rows = [("fmpy", lambda f, st: fmpy_cost(f, args.steps))]
            if exe is not None:
                rows.append(("C", lambda f, st: c_host_cost(exe, f, args.steps, st, tmp)))
            for host, measure in rows:
                a = statistics.median(measure(native[name], False) for _ in range(args.repeat))
                b = statistics.median(measure(stock[name], True) for _ in range(args.repeat))
                print(f"{name:6} {host:6} {a:10.2f} {b:10.2f} {a / b:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
