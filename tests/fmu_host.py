"""The tests' helpers that are not fixtures (those are in ``conftest.py``): build the FMUs,
run the command line, open FMUs in fmpy with a logger that records every message, compile
and run the C host (``tests/c_host/fmi2_host.c``), free ports. No test module imports
another test module: what two of them share is here."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from ctypes import byref
from pathlib import Path
from typing import NamedTuple

from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from crane_cosim.build import current_build
from crane_cosim.build.cache import ARTEFACTS

ROOT = Path(__file__).resolve().parents[1]
#: the communication step of the C host's runs, s
H = 0.01
SLEW = 0.03                   # rad/s, the slew-rate command of the host comparisons
WIND_PARAMS = {"mean.speed": 9.35, "turbulence.intensity": 0.15, "onset.time": 0.5}


def build_fmus(out: Path) -> dict[str, Path]:
    """Run ``build_fmus.py`` in its own process (it must not share ours) into ``out``: the
    FMUs and the SSP, or a copy of ``./build`` where that is a complete, checked build of the
    current inputs (its ``build-key``). ``CRANE_COSIM_TEST_BUILD=DIR`` takes an existing
    build in DIR instead (for a developer's quick re-runs; never set in CI)."""
    prebuilt = os.environ.get("CRANE_COSIM_TEST_BUILD")
    if prebuilt:
        out = Path(prebuilt).resolve()
    elif current_build(ROOT / "build"):
        # ./build holds a complete, checked build of exactly these inputs (CI builds it just
        # before the tests; crane_cosim.build.current_build): a copy of it is a fresh build
        for name in ARTEFACTS:
            shutil.copy2(ROOT / "build" / name, out / name)
        prebuilt = str(out)
    r = None if prebuilt else subprocess.run(
        [sys.executable, str(ROOT / "build_fmus.py"), "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    if r is not None and r.returncode != 0:
        raise RuntimeError(f"build_fmus.py failed:\n{r.stdout}\n{r.stderr}")
    return {"Crane": out / "Crane.fmu", "Wind": out / "Wind.fmu", "SSP": out / "CraneWind.ssp",
            "CraneWind": out / "CraneWind.fmu", "SSP1": out / "CraneWindOne.ssp"}


#: the command line, run as a user would (in a fresh process; ``python -m crane_cosim.cli``
#: is the console script's ``entry()``)
EXE = [sys.executable, "-m", "crane_cosim.cli"]


def crane_cosim(*args, check=True, timeout=300):
    """Run ``crane-cosim ARGS``; with ``check``, it must exit 0."""
    r = subprocess.run(EXE + [str(a) for a in args], capture_output=True, text=True,
                       timeout=timeout)
    if check:
        assert r.returncode == 0, r.stderr
    return r


class BenchProcess:
    """What a test's ``crane-cosim hil`` process (``.p``, ``.out``, ``.timeout``) answers:
    its exit, its statistics file, a kill."""

    def wait(self):
        out, err = self.p.communicate(timeout=self.timeout)
        self.stdout, self.stderr = out, err
        return self.p.returncode

    def stats(self):
        import json

        return json.loads((Path(self.out) / "stats.json").read_text())

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port of 127.0.0.1 free now (UDP by default; ``socket.SOCK_STREAM`` for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Unzipped(NamedTuple):
    """An extracted FMU: its folder and model description."""
    dir: Path
    md: object


def unzip(fmu: Path, folder: Path) -> Unzipped:
    d = Path(extract(str(fmu), unzipdir=str(folder)))
    return Unzipped(d, read_model_description(str(d)))


def read_record(text: str) -> dict[str, list[str]]:
    """The ``key=value`` lines of an FMU's runtime record (repeatable keys as lists)."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            k, _, v = line.partition("=")
            out.setdefault(k, []).append(v)
    return out


class Slave:
    """An fmpy FMU2Slave with its model description, value references and log."""

    _unzipped: dict[str, str] = {}

    def __init__(self, path, name="instance", logging=True):
        key = str(path)
        if key not in Slave._unzipped:
            Slave._unzipped[key] = extract(key, unzipdir=tempfile.mkdtemp(prefix="fmu_"))
        self.dir = Slave._unzipped[key]
        self.md = read_model_description(self.dir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(env, instance, status, category, message):
            self.log.append((status, (message or b"").decode(errors="replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._cb, self._logger = cb, logger          # keep both alive
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging)
        self.outputs = [v.name for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self._out_vr = [self.vr[n] for n in self.outputs]

    def init(self, t0=0.0, reals=None, ints=None, inputs=None):
        f = self.fmu
        f.setupExperiment(startTime=t0)
        f.enterInitializationMode()
        for k, v in {**(reals or {}), **(inputs or {})}.items():
            f.setReal([self.vr[k]], [v])
        for k, v in (ints or {}).items():
            f.setInteger([self.vr[k]], [v])
        f.exitInitializationMode()
        return self

    def set(self, values: dict):
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def get(self, *names):
        vals = self.fmu.getReal([self.vr[n] for n in names])
        return vals[0] if len(names) == 1 else vals

    def out(self) -> dict:
        return dict(zip(self.outputs, self.fmu.getReal(self._out_vr)))

    def errors(self) -> str:
        return "\n".join(m for s, m in self.log if s >= 2)

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


def cleanup():
    for d in Slave._unzipped.values():
        shutil.rmtree(d, ignore_errors=True)
    Slave._unzipped.clear()


# --- the C host ----------------------------------------------------------------------------

C_HOST = Path(__file__).resolve().parent / "c_host" / "fmi2_host.c"
#: everything the C host gets from its environment: no LD_PRELOAD, no PYTHONHOME, no
#: PYTHONPATH. The FMU's native FMI layer finds and loads the Python it was built with.
C_ENV = {"PATH": "/usr/bin:/bin"}

C_CASES = {
    # FMU: (steps, Real parameters, constant Real inputs)
    "Crane": (1000, {"payload.mass": 10e3, "rope.length.start": 42.0},
              {"slew.rate.cmd": SLEW, "wind.head.vel.x": 5.0, "wind.payload.vel.y": 3.0}),
    "Wind": (300, WIND_PARAMS, {"head.height": 120.0, "payload.height": 60.0}),
}


def compile_c_host(out_dir: Path) -> Path:
    """``tests/c_host/fmi2_host.c`` compiled into ``out_dir`` (skips without gcc)."""
    import pytest

    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc to compile the C host")
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    exe = out_dir / "fmi2_host"
    r = subprocess.run([gcc, "-O2", "-Wall", f"-I{headers}", "-o", str(exe), str(C_HOST),
                        "-ldl"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return exe


def run_c_host(c_host, unzipped, md, n, params, inputs, outputs, fast_exit=False, env=None,
               extra=(), timeout=120):
    """Run the C host on the extracted FMU; returns (process, stdout lines, {output: value})."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(c_host.exe), str(unzipped), md.coSimulation.modelIdentifier, md.guid, str(n),
            repr(H)]
    for kind, values in (("p", params), ("u", inputs)):
        for name, value in values.items():
            args += [kind, str(vr[name]), repr(float(value))]
    for name in outputs:
        args += ["o", str(vr[name])]
    if fast_exit:
        args.append("--quick-exit")
    args += list(extra)
    r = subprocess.run(args, env=c_host.env if env is None else env, capture_output=True,
                       text=True, timeout=timeout, cwd=unzipped)
    lines = r.stdout.splitlines()
    name_of = {str(vr[name]): name for name in outputs}
    values = {}
    for line in lines:
        key, _, value = line.partition(" ")
        if key in name_of:
            values[name_of[key]] = float(value)
    return r, lines, values


def fmpy_reference(path, params, inputs, n):
    """Every Real output after the C host's scenario, run through fmpy."""
    s = Slave(path, name="fmpy-reference").init(reals=params)
    try:
        for k in range(n):
            s.set(inputs)
            s.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        ref = s.out()
        assert s.errors() == ""
    finally:
        s.close()
    return ref
