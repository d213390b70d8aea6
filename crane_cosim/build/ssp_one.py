"""``CraneWindOne.ssp``: the coupled system as one component, ``cranewind`` =
``CraneWind.fmu``, generated from the two-component sources (``ssp/SystemStructure.ssd`` and
the ``<set>.<component>.ssv`` files), so the two packages have one source.

What is generated:

* the SSD: one component ``cranewind`` whose connectors are the two-component SSD's
  connectors that are not connected inside (the drive commands and the outputs), each
  named ``<component>.<connector>`` as CraneWind.fmu names its variables; no connections;
  the same default experiment (with the OSP fixed-step annotation libcosim needs); bound by
  default to the same parameter set;
* one parameter file ``<set>.cranewind.ssv`` per parameter set, the union of
  ``<set>.crane.ssv`` and ``<set>.wind.ssv`` with the names prefixed the same way.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .sources import SSP_SOURCE, ssp_parameter_files

__all__ = ["ONE_SSP_NAME", "ONE_COMPONENT", "one_component_ssd", "one_component_ssv",
           "pack_one_ssp"]

ONE_SSP_NAME = "CraneWindOne.ssp"
#: the one component's instance name
ONE_COMPONENT = "cranewind"
#: the FMU it instantiates
ONE_FMU = "CraneWind"

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
for _p, _u in _NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{_NS[prefix]}}}{tag}"


def one_component_ssd(ssd: bytes) -> bytes:
    """The one-component SSD from the two-component one (module docstring)."""
    root = ET.fromstring(ssd)
    system = root.find("ssd:System", _NS)
    connected = {(c.get("endElement"), c.get("endConnector"))
                 for c in system.iterfind("ssd:Connections/ssd:Connection", _NS)}
    elements = system.find("ssd:Elements", _NS)
    comps = list(elements.iterfind("ssd:Component", _NS))
    binding = None
    connectors = ET.Element(_q("ssd", "Connectors"))
    for comp in comps:
        name = comp.get("name")
        for k in comp.iterfind("ssd:Connectors/ssd:Connector", _NS):
            if (name, k.get("name")) in connected:
                continue                               # connected inside CraneWind.fmu
            k = copy.deepcopy(k)
            k.set("name", f"{name}.{k.get('name')}")
            connectors.append(k)
        b = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", _NS)
        if b is not None and binding is None:
            stem = Path(b.get("source")).name.rsplit(".", 2)[0]
            binding = f"resources/{stem}.{ONE_COMPONENT}.ssv"
        elements.remove(comp)
    one = ET.SubElement(elements, _q("ssd", "Component"), name=ONE_COMPONENT,
                        source=f"resources/{ONE_FMU}.fmu",
                        type="application/x-fmu-sharedlibrary")
    one.append(connectors)
    if binding:
        bs = ET.SubElement(one, _q("ssd", "ParameterBindings"))
        ET.SubElement(bs, _q("ssd", "ParameterBinding"), source=binding)
    conns = system.find("ssd:Connections", _NS)
    if conns is not None:
        system.remove(conns)
    root.set("name", "CraneWindOne")
    system.set("name", "CraneWindOne")
    system.set("description", (system.get("description") or "") +
               " (one component: CraneWind.fmu couples the crane and the wind inside)")
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def one_component_ssv(files: dict[str, Path]) -> bytes:
    """One parameter file from ``{component: <set>.<component>.ssv}`` (names prefixed)."""
    merged = None
    params = None
    for comp, path in files.items():
        root = ET.parse(path).getroot()
        if merged is None:
            merged = ET.Element(root.tag, root.attrib)
            params = ET.SubElement(merged, _q("ssv", "Parameters"))
        for p in root.iterfind("ssv:Parameters/ssv:Parameter", _NS):
            p = copy.deepcopy(p)
            p.set("name", f"{comp}.{p.get('name')}")
            params.append(p)
    ET.indent(merged, space="  ")
    return ET.tostring(merged, encoding="UTF-8", xml_declaration=True)


def _sets() -> dict[tuple[str, str], dict[str, Path]]:
    """``{(folder, set): {component: file}}`` of the two-component parameter files."""
    sets: dict[tuple[str, str], dict[str, Path]] = {}
    for f in ssp_parameter_files():
        stem, _, comp = f.stem.rpartition(".")
        sets.setdefault((str(f.parent), stem), {})[comp] = f
    return sets


def pack_one_ssp(out: Path, fmu: Path) -> Path:
    """Zip the generated SSD, ``CraneWind.fmu`` and the generated parameter sets into
    ``out/CraneWindOne.ssp``."""
    target = out / ONE_SSP_NAME
    tmp = target.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd",
                   one_component_ssd((SSP_SOURCE / "SystemStructure.ssd").read_bytes()))
        for (_, name), files in sorted(_sets().items(), key=lambda kv: kv[0][1]):
            z.writestr(f"resources/{name}.{ONE_COMPONENT}.ssv",
                       one_component_ssv(dict(sorted(files.items()))))
        z.write(fmu, f"resources/{ONE_FMU}.fmu")
    tmp.replace(target)
    return target
