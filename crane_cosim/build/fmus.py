"""Build one FMU: stage its packages and slave script, compile the hot path (mypyc), build it
with pythonfmu, complete its modelDescription.xml, install the native FMI layer; and check a
built FMU (fmpy's validation and a step in a fresh process).

Run the build as its own process: pythonfmu imports the slave module into the building
process, and an FMU loaded later in that process would run that copy, not the bundled one.
"""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
import tempfile
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .accelerate import COMPILED_MODULES, compile_modules
from .fmi2_model_description import patch_model_description
from .native import NativeLayer, install_native
from .progress import Progress
from .runtime import build_prefixes, collect_runtime, discover_modules, shared_library
from .sources import FMUS, package_dir
from ..engine.files import rewrite_zip

__all__ = ["build_fmu", "check_fmu", "PLATFORMS"]


#: the platforms an FMU lists (``binaries/<platform>/``): the ones built and tested
PLATFORMS = ("linux64",)


def build_fmu(name: str, out: Path, native: NativeLayer | None = None, portable: bool = False,
              progress: Progress | None = None, stock_win64: bool = False) -> Path:
    """Build and patch one FMU, with the native FMI layer unless ``native`` is None, and
    (``portable``) its own embedded Python runtime (:mod:`.runtime`: the interpreter and
    the modules its code is found to import) or else using the host's Python; returns its
    path. ``progress`` shows the stages (4 per FMU).

    The FMU lists linux64 only: pythonfmu's other prebuilt binaries (win64) are dropped
    unless ``stock_win64``, which keeps its stock win64 DLL (untested here: it needs an
    installed Python on the Windows host and has none of the native layer's state machine
    and refusals)."""
    from pythonfmu import FmuBuilder

    from crane_cosim_fmi.table import DESCRIPTION_MAX, UNITS

    from .sources import version

    progress = progress or Progress(4, quiet=True)
    script_pkg, script, packages, table_module = FMUS[name]
    table = importlib.import_module(table_module).VARIABLES
    with tempfile.TemporaryDirectory() as stage_dir:
        stage = Path(stage_dir)
        with progress.stage(f"{name}.fmu: stage the sources, compile the hot path (mypyc)"):
            bundled = []
            for pkg in packages:
                dst = stage / pkg
                shutil.copytree(package_dir(pkg), dst,
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so"))
                bundled.append(dst)
            shutil.copy(package_dir(script_pkg) / script, stage / script)
            mypyc_runtime, warning = compile_modules(stage, COMPILED_MODULES.get(name, []))
            if warning:
                print(f"warning: {name}.fmu: {warning}", file=sys.stderr)
            bundled += mypyc_runtime           # mypyc's shared runtime, at the resources root
            for so in stage.rglob("*.so"):     # mypyc's: no build path, no debug info
                so.write_bytes(shared_library(so.read_bytes(), stage, so.name + ".strip",
                                              build_prefixes()))
        with progress.stage(f"{name}.fmu: pythonfmu, modelDescription.xml"):
            fmu = Path(FmuBuilder.build_FMU(stage / script, dest=stage / "out",
                                            project_files=bundled, canGetAndSetFMUstate=True,
                                            canSerializeFMUstate=True))
            with zipfile.ZipFile(fmu) as z:
                md = z.read("modelDescription.xml")
            md = patch_model_description(md, table, UNITS,
                                         generation_tool=f"crane-cosim {version()}",
                                         needs_execution_tool=not (native is not None
                                                                   and portable),
                                         description_max=DESCRIPTION_MAX)
            _drop_platforms(fmu, PLATFORMS + (("win64",) if stock_win64 else ()))
            rewrite_zip(fmu, {"modelDescription.xml": md})
        runtime = None
        root = ET.fromstring(md)
        model_id = root.find("CoSimulation").get("modelIdentifier")
        if native is not None and portable:
            with progress.stage(f"{name}.fmu: find its imports, collect its runtime"):
                with zipfile.ZipFile(fmu) as z:
                    z.extractall(stage / "unzipped", [n for n in z.namelist()
                                                      if n.startswith("resources/")])
                resources = stage / "unzipped" / "resources"
                slave_module = (resources / "slavemodule.txt").read_text().strip()
                found = discover_modules(resources, slave_module, model_id)
                runtime = collect_runtime(stage / "runtime", found)
                progress.note(f"{len(found.stdlib)} standard-library modules, "
                              f"{len(found.dynload)} extension modules, packages "
                              f"{sorted(found.packages) or 'none'} (numpy {runtime.numpy}); "
                              f"runtime {runtime.size / 1e6:.1f} MB")
        else:
            progress.n += 1                    # (no runtime stage)
        with progress.stage(f"{name}.fmu: native FMI layer, write"):
            if native is not None:
                install_native(fmu, model_id, root.get("guid"), native, runtime)
            out.mkdir(parents=True, exist_ok=True)
            target = out / f"{name}.fmu"
            tmp = target.with_suffix(".fmu.tmp")
            shutil.copy(fmu, tmp)
            tmp.replace(target)
    return target


def _drop_platforms(fmu: Path, keep) -> None:
    """Remove ``binaries/<platform>/`` of every platform not in ``keep``."""
    tmp = fmu.with_suffix(".drop")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            parts = item.filename.split("/")
            if parts[0] == "binaries" and len(parts) > 2 and parts[1] not in keep:
                continue
            zout.writestr(item, zin.read(item.filename), zipfile.ZIP_DEFLATED)
    tmp.replace(fmu)


_SMOKE = textwrap.dedent("""
    import sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave
    path = sys.argv[1]
    md = read_model_description(path)
    import shutil, tempfile
    d = extract(path, unzipdir=tempfile.mkdtemp(prefix="crane-cosim-smoke-"))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="smoke")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode(); s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    vals = s.getReal(outs)
    s.terminate(); s.freeInstance()
    shutil.rmtree(d, ignore_errors=True)
    assert all(v == v for v in vals), vals
    print(len(vals), "outputs ok")
""")


def check_fmu(path: Path) -> None:
    """Validate with fmpy and take one step in a fresh process; raise on any problem."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        raise RuntimeError(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    r = subprocess.run([sys.executable, "-c", _SMOKE, str(path)], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"{path.name} failed its smoke run:\n{r.stdout}\n{r.stderr}")


