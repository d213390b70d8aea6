"""Pack and check ``CraneWind.ssp``: ``SystemStructure.ssd`` at the root, the FMUs and the
parameter files ``<set>.<component>.ssv`` under ``resources/``; checked against the SSP 1.0
schemas (``fmpy.ssp.ssd.read_ssd``), against the FMUs' variables, and loaded in libcosim."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .sources import SSP_SOURCE, ssp_parameter_files, ssp_profile_files

__all__ = ["pack_ssp", "check_ssp", "SSP_NAME"]

SSP_NAME = "CraneWind.ssp"
#: the FMUs CraneWind.ssp carries (CraneWind.fmu goes into CraneWindOne.ssp, :mod:`.ssp_one`)
SSP_FMUS = ("Crane", "Wind")

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}


def pack_ssp(out: Path, fmus: dict[str, Path]) -> Path:
    """Zip the SSD, the FMUs and the parameter sets into ``out/CraneWind.ssp``."""
    target = out / SSP_NAME
    tmp = target.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(SSP_SOURCE / "SystemStructure.ssd", "SystemStructure.ssd")
        for ssv in ssp_parameter_files():
            z.write(ssv, f"resources/{ssv.name}")
        for prof in ssp_profile_files():
            z.write(prof, f"resources/{prof.name}")
        for name, path in fmus.items():
            if name in SSP_FMUS:
                z.write(path, f"resources/{name}.fmu")
    tmp.replace(target)
    return target


_LIBCOSIM = textwrap.dedent("""
    import sys
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    ex = CosimExecution.from_ssp_file(sys.argv[1])
    assert ex.num_slaves() == int(sys.argv[2]), ex.num_slaves()
    assert ex.step(2), "libcosim could not step the system"
    print("libcosim ok")
""")


def check_ssp(path: Path, libcosim: bool = True) -> None:
    """Schema-validate the SSP, check its names against the FMUs (every FMU input and output
    a connector, every connector unit in ``ssd:Units``), and (``libcosim``) load it in
    libcosim."""
    from fmpy.ssp.ssd import read_ssd

    from ..engine.system import load_system

    read_ssd(str(path))                                   # validates against the SSP 1.0 XSDs
    system = load_system(path)
    try:
        ssd = ET.parse(system.root / "SystemStructure.ssd").getroot()
        units = {u.get("name") for u in ssd.iterfind("ssd:Units/ssc:Unit", _NS)}
        for c in ssd.iter(f"{{{_NS['ssd']}}}Connector"):
            for typed in c:
                if typed.get("unit") and typed.get("unit") not in units:
                    raise RuntimeError(f"SSP connector {c.get('name')}: unit "
                                       f"{typed.get('unit')!r} is not in ssd:Units")
        variables = system.variables()
        for comp in system.components.values():
            causality = {v.name: v.causality for v in variables.values()
                         if v.component == comp.name}
            missing = [n for n, c in causality.items()
                       if c in ("input", "output") and n not in comp.connectors]
            if missing:
                raise RuntimeError(f"SSP component {comp.name} does not declare the FMU's "
                                   f"{missing} as connectors")
            for conn, kind in comp.connectors.items():
                if causality.get(conn) != kind:
                    raise RuntimeError(f"SSP connector {comp.name}.{conn} ({kind}) is "
                                       f"{causality.get(conn, 'not a variable')} in the FMU")
            for pset in system.parameter_sets.values():
                for var in pset.get(comp.name, {}):
                    if causality.get(var) != "parameter":
                        raise RuntimeError(f"parameter set value {comp.name}.{var} is not a "
                                           "parameter of the FMU")
    finally:
        system.close()
    if not libcosim:
        return
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        print("libcosimpy not installed: skipped the libcosim load check")
        return
    r = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(path), str(len(system.components))],
                       capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0 or "libcosim ok" not in r.stdout:
        raise RuntimeError(f"libcosim could not run {path.name}:\n{r.stdout}\n{r.stderr}")


