"""FMI 2.0 modelDescription.xml: complete a pythonfmu build from the variable table.

The FMI 2 vocabulary of the build lives here (element order, ``initial``, units, initial
unknowns, capability flags); an FMI 3.0 sibling would stand beside this module.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = ["patch_model_description"]

_ORDER = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
          "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
          "ModelStructure"]


def _num(x) -> str:
    return repr(float(x))


def patch_model_description(xml_bytes: bytes, table, units, generation_tool: str | None = None,
                            needs_execution_tool: bool | None = None,
                            description_max: int | None = None) -> bytes:
    """The modelDescription.xml of a pythonfmu build completed from the variable table:
    ``initial``, units, ``min``/``max``/``nominal`` of every bounded variable, initial
    unknowns, capability flags; ``generation_tool`` replaces pythonfmu's
    ``generationTool``, ``needs_execution_tool`` sets the CoSimulation flag (False: the FMU
    carries everything it runs with); a description longer than ``description_max`` is an
    error."""
    root = ET.fromstring(xml_bytes)
    if generation_tool is not None:
        root.set("generationTool", generation_tool)
    if description_max is not None:
        long = [(e.get("name") or "the model", len(e.get("description") or ""))
                for e in [root, *root.iter("ScalarVariable")]
                if len(e.get("description") or "") > description_max]
        if long:
            raise RuntimeError(f"descriptions longer than {description_max} characters: "
                               f"{long}")
    svs = root.find("ModelVariables").findall("ScalarVariable")
    names = [sv.get("name") for sv in svs]
    if names != [v.name for v in table]:
        raise RuntimeError(f"registered variables differ from the table: {names}")
    used = set()
    for sv, var in zip(svs, table):
        if sv.get("description") != var.description:
            raise RuntimeError(f"{var.name}: description lost in the build")
        if var.initial is not None:
            sv.set("initial", var.initial)
        elem = sv.find(var.type)
        if var.initial == "calculated":
            elem.attrib.pop("start", None)
        for attr in ("min", "max", "nominal"):
            bound = getattr(var, attr)
            if bound is not None and var.type in ("Real", "Integer"):
                elem.set(attr, _num(bound) if var.type == "Real" else str(int(bound)))
        if var.type == "Real":
            if var.unit not in units:
                raise RuntimeError(f"{var.name}: unit {var.unit!r} has no definition")
            elem.set("unit", var.unit)
            used.add(var.unit)
            if var.display:
                if var.display not in [d[0] for d in units[var.unit][1]]:
                    raise RuntimeError(f"{var.name}: no display unit {var.display!r} "
                                       f"defined for {var.unit!r}")
                elem.set("displayUnit", var.display)
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    ud = ET.SubElement(root, "UnitDefinitions")
    for name in sorted(used):
        exps, displays = units[name]
        u = ET.SubElement(ud, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
        for dname, factor, offset in displays:
            d = ET.SubElement(u, "DisplayUnit", name=dname, factor=_num(factor))
            if offset:
                d.set("offset", _num(offset))
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canInterpolateInputs", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    if needs_execution_tool is not None:
        cs.set("needsExecutionTool", "true" if needs_execution_tool else "false")
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outs = ET.SubElement(ms, "Outputs")
    iu = ET.SubElement(ms, "InitialUnknowns")
    for idx, var in enumerate(table, start=1):
        if var.causality == "output":
            ET.SubElement(outs, "Unknown", index=str(idx))
            if var.initial == "calculated":
                ET.SubElement(iu, "Unknown", index=str(idx))
    if root.find("DefaultExperiment") is None:
        raise RuntimeError("the slave class declares no default experiment")
    children = sorted(root, key=lambda e: _ORDER.index(e.tag))
    for c in list(root):
        root.remove(c)
    root.extend(children)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)

