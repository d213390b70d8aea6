"""FMI 3.0 modelDescription.xml of an FMU, from its completed FMI 2.0 one (the sibling of
:mod:`.fmi2_model_description`): the same variables, value references, units, display
units, ranges, start values and default experiment, in FMI 3.0's vocabulary.

Types: FMI 2.0 ``Real`` is ``Float64``; ``Integer`` is ``Int32``, except seeds
(:data:`UNSIGNED`), which are ``UInt64``; ``Boolean`` stays ``Boolean``. The FMI 3.0 face of
the native layer (``native/fmi3_face.c``) reads the same types from
``resources/crane_cosim_fmi3.cfg`` (:func:`types_record`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = ["model_description3", "types_record", "fmi3_type", "UNSIGNED", "TYPES_RECORD",
           "PLATFORM", "TIME"]

#: the FMI 3.0 platform tuple of the binaries (``binaries/x86_64-linux/``)
PLATFORM = "x86_64-linux"
#: the record of the variables' FMI 3.0 types, read by native/fmi3_face.c
TYPES_RECORD = "resources/crane_cosim_fmi3.cfg"
#: last name segments of the Integer variables that are UInt64 in FMI 3.0 (a seed is a
#: non-negative count of nothing: the wind's seed)
UNSIGNED = ("seed",)
#: the name of FMI 3.0's independent variable (FMI 2.0 has none), not readable through the
#: face (hosts have the time of their calls)
TIME = "time"

_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
_ATTRS = ("start", "min", "max", "nominal", "unit", "displayUnit")


def fmi3_type(fmi2_type: str, name: str) -> str:
    """The FMI 3.0 type of an FMI 2.0 variable ``name`` of type ``fmi2_type``."""
    if fmi2_type == "Integer" and name.rsplit(".", 1)[-1] in UNSIGNED:
        return "UInt64"
    return _TYPES[fmi2_type]


def _variables(root2):
    for sv in root2.find("ModelVariables").findall("ScalarVariable"):
        elem = next(iter(sv))
        yield sv, elem, fmi3_type(elem.tag, sv.get("name"))


def _time_vr(root2) -> int:
    """The value reference of FMI 3.0's independent variable ``time``: after the others."""
    return 1 + max(int(sv.get("valueReference")) for sv, _, _ in _variables(root2))


def types_record(md2: bytes) -> str:
    """The text of ``resources/crane_cosim_fmi3.cfg``: ``VR TYPE NAME`` per variable (the
    independent variable ``time`` with the type ``Independent``)."""
    root = ET.fromstring(md2)
    lines = ["# the FMI 3.0 type of every variable (value reference, type, name), read by the "
             "native layer's FMI 3.0 face"]
    lines += [f"{sv.get('valueReference')} {t} {sv.get('name')}" for sv, _, t in
              _variables(root)]
    lines.append(f"{_time_vr(root)} Independent {TIME}")
    return "\n".join(lines) + "\n"


def model_description3(md2: bytes, generation_tool: str | None = None) -> bytes:
    """The FMI 3.0 Co-Simulation modelDescription.xml of the FMU whose completed FMI 2.0
    modelDescription.xml is ``md2`` (its GUID becomes the instantiation token)."""
    r2 = ET.fromstring(md2)
    if r2.get("fmiVersion") != "2.0":
        raise RuntimeError("model_description3 needs an FMI 2.0 modelDescription.xml")
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    for attr in ("modelName", "description", "author", "version", "copyright", "license",
                 "generationTool", "generationDateAndTime", "variableNamingConvention"):
        if r2.get(attr) is not None:
            root.set(attr, r2.get(attr))
    root.set("instantiationToken", r2.get("guid"))
    if generation_tool is not None:
        root.set("generationTool", generation_tool)
    cs2 = r2.find("CoSimulation")
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": cs2.get("modelIdentifier"),
        "needsExecutionTool": cs2.get("needsExecutionTool", "false"),
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "canHandleVariableCommunicationStepSize": "true",
        "hasEventMode": "false",
        "providesIntermediateUpdate": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false",
        # a refused step returns early (at its start) when the importer allows it
        "mightReturnEarlyFromDoStep": "true",
    })
    ud2 = r2.find("UnitDefinitions")
    if ud2 is not None:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u2 in ud2:
            u = ET.SubElement(ud, "Unit", name=u2.get("name"))
            for child in u2:
                ET.SubElement(u, child.tag, dict(child.attrib))
    lc2 = r2.find("LogCategories")
    if lc2 is not None:
        lc = ET.SubElement(root, "LogCategories")
        for c in lc2:
            d = (c.get("description") or "").replace("fmi2", "fmi3")
            ET.SubElement(lc, "Category", name=c.get("name"), description=d)
    de2 = r2.find("DefaultExperiment")
    if de2 is not None:
        ET.SubElement(root, "DefaultExperiment", dict(de2.attrib))
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", name=TIME, valueReference=str(_time_vr(r2)),
                  causality="independent", variability="continuous", unit="s",
                  description="simulation time")
    outputs, initial_unknowns = [], []
    for sv, elem, t in _variables(r2):
        v = ET.SubElement(mv, t, name=sv.get("name"), valueReference=sv.get("valueReference"))
        for attr in ("description", "causality", "variability", "initial"):
            if sv.get(attr) is not None:
                v.set(attr, sv.get(attr))
        for attr in _ATTRS:
            if elem.get(attr) is not None:
                v.set(attr, elem.get(attr))
        if t == "Boolean" and v.get("start") is not None:
            v.set("start", "true" if v.get("start") in ("true", "1") else "false")
        if sv.get("causality") == "output":
            outputs.append(sv.get("valueReference"))
            if sv.get("initial") in ("calculated", "approx"):
                initial_unknowns.append(sv.get("valueReference"))
    ms = ET.SubElement(root, "ModelStructure")
    for vr in outputs:
        ET.SubElement(ms, "Output", valueReference=vr)
    for vr in initial_unknowns:
        ET.SubElement(ms, "InitialUnknown", valueReference=vr)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
