"""FMI 3.0 Co-Simulation FMUs beside the FMI 2.0 ones (docs/fmi3.md).

An FMI 3.0 FMU is made from the built FMI 2.0 FMU of the same model, so the two cannot
differ in anything but the interface: the same resources (packages, compiled hot path,
embedded runtime, the Python record) and the same implementation library
(``<id>-python.so``, the native layer's instance core), under ``binaries/x86_64-linux/``;
the loader is the FMI 3.0 one (the loader core with the ``fmi3Functions`` face,
``native/fmi3_face.c``; the core's libraries and worker are this build's native layer,
which the FMI 2.0 FMU of the same build carries too), the model description FMI 3.0's
(:mod:`.fmi3_model_description`), and ``resources/crane_cosim_fmi3.cfg`` records the
variables' FMI 3.0 types for the face.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .fmi3_model_description import PLATFORM, TYPES_RECORD, model_description3, types_record
from .native import EMBED_SUFFIX, IMPL_SUFFIX, WORKER_SUFFIX, NativeLayer

__all__ = ["fmi3_fmu", "check_fmu3", "FMI3_FOLDER"]

#: the folder of the FMI 3.0 build inside the output folder (``build/fmi3/``)
FMI3_FOLDER = "fmi3"


def fmi3_fmu(fmu2: Path, target: Path, native: NativeLayer) -> Path:
    """Write the FMI 3.0 FMU of the FMI 2.0 FMU ``fmu2`` (built with the native layer
    ``native``) to ``target``; returns ``target``."""
    if native is None or native.loader3 is None:
        raise RuntimeError("FMI 3.0 FMUs need the native FMI layer (a C compiler and the "
                           "Python headers): --stock-binary cannot build them")
    fmu2, target = Path(fmu2), Path(target)
    with zipfile.ZipFile(fmu2) as zin:
        md2 = zin.read("modelDescription.xml")
        model_id = ET.fromstring(md2).find("CoSimulation").get("modelIdentifier")
        if f"binaries/linux64/{model_id}-python.so" not in zin.namelist():
            raise RuntimeError(f"{fmu2.name} has no native FMI layer (built with "
                               "--stock-binary?): no FMI 3.0 FMU can be made of it")
        # the native layer of this build: the FMI 3.0 loader and the core's libraries and
        # worker (the FMI 2.0 FMU of the same build carries the same core)
        ours = {f"{model_id}.so": native.loader3, f"{model_id}{IMPL_SUFFIX}": native.impl,
                f"{model_id}{EMBED_SUFFIX}": native.embed,
                f"{model_id}{WORKER_SUFFIX}": native.worker}
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_suffix(".fmu.tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            zout.writestr("modelDescription.xml", model_description3(md2))
            for item in zin.infolist():
                parts = item.filename.split("/")
                if item.filename == "modelDescription.xml":
                    continue
                if parts[0] == "binaries":
                    if len(parts) < 3 or parts[1] != "linux64":
                        continue                 # (pythonfmu's stock win64 DLL: FMI 2.0)
                    name = "/".join(["binaries", PLATFORM, *parts[2:]])
                    data = ours[parts[2]].read_bytes() if parts[2] in ours else zin.read(item)
                else:
                    name, data = item.filename, zin.read(item)
                info = zipfile.ZipInfo(name, item.date_time)
                info.external_attr = item.external_attr
                info.compress_type = zipfile.ZIP_DEFLATED
                zout.writestr(info, data)
            zout.writestr(TYPES_RECORD, types_record(md2))
    tmp.replace(target)
    return target


_SMOKE3 = textwrap.dedent("""
    import shutil, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    path = sys.argv[1]
    md = read_model_description(path)
    d = extract(path, unzipdir=tempfile.mkdtemp(prefix="crane-cosim-smoke3-"))
    s = FMU3Slave(guid=md.guid, unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="smoke")
    s.instantiate()
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    event, terminate, early, last = s.doStep(0.0, 0.01)
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Float64"]
    vals = s.getFloat64(outs)
    s.terminate(); s.freeInstance()
    shutil.rmtree(d, ignore_errors=True)
    assert not terminate and last == 0.01, (terminate, last)
    assert all(v == v for v in vals), vals
    print(len(vals), "outputs ok")
""")


def check_fmu3(path: Path) -> None:
    """Validate the FMI 3.0 FMU with fmpy and take one step in a fresh process; raise on
    any problem."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        raise RuntimeError(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    r = subprocess.run([sys.executable, "-c", _SMOKE3, str(path)], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"{path.name} failed its smoke run:\n{r.stdout}\n{r.stderr}")
