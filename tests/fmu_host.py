"""fmpy host helpers for the FMU tests: build once per session, open slaves with a logger
that records every message, step with integer step counts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from ctypes import byref
from pathlib import Path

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

ROOT = Path(__file__).resolve().parents[1]


def build_fmus(out: Path) -> dict[str, Path]:
    """Run ``build_fmus.py`` in its own process (it must not share ours) into ``out``: the
    FMUs and the SSP. ``$CRANE_COSIM_TEST_FMUS`` names a folder of FMUs built from the same
    sources to take instead (to rerun a few tests without building)."""
    names = ("Crane.fmu", "Wind.fmu", "CraneWind.ssp")
    given = os.environ.get("CRANE_COSIM_TEST_FMUS")
    if given and all((Path(given) / n).is_file() for n in names):
        import shutil

        Path(out).mkdir(parents=True, exist_ok=True)
        for n in names:
            shutil.copy(Path(given) / n, Path(out) / n)
        return {"Crane": out / "Crane.fmu", "Wind": out / "Wind.fmu",
                "SSP": out / "CraneWind.ssp"}
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"build_fmus.py failed:\n{r.stdout}\n{r.stderr}")
    return {"Crane": out / "Crane.fmu", "Wind": out / "Wind.fmu", "SSP": out / "CraneWind.ssp"}


#: the command line, run as a user would (in a fresh process)
EXE = [sys.executable, "-m", "crane_cosim.cli"]


def crane_cosim(*args, check=True, timeout=300):
    """Run ``crane-cosim ARGS``; with ``check``, it must exit 0."""
    r = subprocess.run(EXE + [str(a) for a in args], capture_output=True, text=True,
                       timeout=timeout)
    if check:
        assert r.returncode == 0, r.stderr
    return r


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
