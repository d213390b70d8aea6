"""``crane-cosim ssp``: an SSP whose SSD binds another of its parameter sets.

SSP 1.0 applies every ``ssd:ParameterBinding`` of a component, in order: a binding is not an
alternative a tool could pick, so the SSD can bind one set only. Each set of the project's
SSP is made reachable by any SSP tool (libcosim, fmpy, an SSP editor) by writing a copy whose
SSD binds that set (docs/fmus-metadata.md):

    crane-cosim ssp --parameter-set paper-wind-10t -o paper-wind-10t.ssp [--ssp SOURCE.ssp]

Every member of the source SSP is copied; each component's binding is replaced by one to
``resources/<set>.<component>.ssv``, or removed where the set has no file for the component
(it then runs with its FMU's defaults, as the master runs that set).
"""

from __future__ import annotations

import io
import os
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ._common import UsageError

__all__ = ["bind_parameter_set", "add_parsers"]

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
       "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}


def _rebind(ssd: bytes, name: str, members: set[str]) -> bytes:
    for prefix, uri in _NS.items():       # libcosim needs these prefixes
        ET.register_namespace(prefix, uri)
    root = ET.fromstring(ssd, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    system = root.find("ssd:System", _NS)
    for comp in system.iterfind("ssd:Elements/ssd:Component", _NS):
        bindings = comp.find("ssd:ParameterBindings", _NS)
        if bindings is not None:
            comp.remove(bindings)
        source = f"resources/{name}.{comp.get('name')}.ssv"
        if source in members:
            bindings = ET.Element(f"{{{_NS['ssd']}}}ParameterBindings")
            ET.SubElement(bindings, f"{{{_NS['ssd']}}}ParameterBinding", source=source)
            # ParameterBindings follow Connectors, ElementGeometry (and precede Annotations)
            tags = [c.tag.split("}")[-1] for c in comp]
            at = sum(1 for t in tags if t in ("Connectors", "ElementGeometry"))
            comp.insert(at, bindings)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def bind_parameter_set(source: Path, name: str, dest: Path) -> Path:
    """Write ``dest``: the SSP zip ``source`` with its SSD binding the parameter set ``name``
    (``KeyError`` listing the sets when it has none of that name)."""
    from ..engine.system import load_system

    system = load_system(source)
    try:
        sets = sorted(system.parameter_sets)
    finally:
        system.close()
    if name not in sets:
        raise KeyError(f"unknown parameter set {name!r}; valid: {sets}")
    buf = io.BytesIO()
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        members = set(src.namelist())
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = _rebind(data, name, members)
            z.writestr(info, data)
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.part-{os.getpid()}")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, dest)
    return dest


def _cmd_ssp(a) -> int:
    from ..app.run import default_ssp
    from ..engine.files import readable_file, writable_file

    source = Path(a.ssp) if a.ssp else default_ssp()
    if source.is_dir():
        raise UsageError(f"--ssp {source}: is a folder; ssp copies an SSP file (a .ssp zip)")
    readable_file(source, "--ssp")
    out = Path(a.output)
    if out.resolve() == source.resolve():
        raise UsageError("-o must not be the source SSP")
    if out.parent.exists():               # (a missing folder is made, as before)
        writable_file(out, "-o")
    print(bind_parameter_set(source, a.parameter_set, out))
    return 0


def add_parsers(sub) -> None:
    s = sub.add_parser("ssp", help="write an SSP whose SSD binds a parameter set of the SSP")
    s.add_argument("--parameter-set", required=True, metavar="NAME",
                   help="the set to bind (`crane-cosim list parameter-sets`)")
    s.add_argument("-o", "--output", required=True, metavar="FILE.ssp", help="the SSP written")
    s.add_argument("--ssp", help="source SSP (default: the project's, from the user cache)")
    s.set_defaults(func=_cmd_ssp)
