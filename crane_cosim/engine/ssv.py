"""SSP 1.0 parameter-values files (``.ssv``): the one reader and the one writer.

:func:`read_parameter_set` reads a ``ssv:ParameterSet`` (Real, Integer, Boolean and String
values, each as its Python type); :func:`parameter_set_text` writes one, values with
``repr`` (shortest round-trip), so a set written and read back is bitwise the same.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

__all__ = ["read_parameter_set", "parameter_set_text", "SSV_NS"]

#: the namespace of SSP 1.0 parameter values
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_NS = {"ssv": SSV_NS}


def _boolean(text: str) -> bool:
    if text in ("true", "1"):
        return True
    if text in ("false", "0"):
        return False
    raise ValueError(f"{text!r} is not an xs:boolean")


_KINDS = {"Real": float, "Integer": int, "Boolean": _boolean, "String": str}


def read_parameter_set(path: str | Path) -> tuple[str, dict[str, object]]:
    """``(name, {parameter: value})`` of an SSP parameter-values file (Real, Integer,
    Boolean, String values, each as its own Python type). Anything else -- not XML, not a
    ParameterSet, a parameter without exactly one typed value, a value that does not parse
    -- is a ``ValueError`` naming the file and the parameter."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"{path.name}: not well-formed XML ({e})") from None
    if root.tag != f"{{{SSV_NS}}}ParameterSet":
        raise ValueError(f"{path.name}: not an SSP ParameterSet (root element {root.tag!r})")
    values: dict[str, object] = {}
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", _NS):
        name = p.get("name")
        typed = list(p)
        if not name or len(typed) != 1 or not typed[0].tag.startswith(f"{{{SSV_NS}}}"):
            raise ValueError(f"{path.name}: parameter {name!r} must have a name and exactly one "
                             "ssv:Real, ssv:Integer, ssv:Boolean or ssv:String value")
        kind = typed[0].tag.split("}")[1]
        raw = typed[0].get("value")
        if kind not in _KINDS or raw is None:
            raise ValueError(f"{path.name}: parameter {name!r}: unsupported value "
                             f"{kind!r} (or no value attribute)")
        if name in values:
            raise ValueError(f"{path.name}: parameter {name!r} is given twice")
        try:
            values[name] = _KINDS[kind](raw.strip() if kind != "String" else raw)
        except ValueError:
            raise ValueError(f"{path.name}: parameter {name!r}: {raw!r} is not a valid "
                             f"{kind}") from None
    return root.get("name") or path.stem, values


def _typed(v) -> str:
    if isinstance(v, bool):
        return f'<ssv:Boolean value="{"true" if v else "false"}"/>'
    if isinstance(v, int):
        return f'<ssv:Integer value="{v}"/>'
    if isinstance(v, str):
        return f"<ssv:String value={quoteattr(v)}/>"
    return f'<ssv:Real value="{float(v)!r}"/>'


def parameter_set_text(name: str, values: dict, comment: str = "") -> str:
    """An SSP 1.0 ParameterSet named ``name`` with ``values`` (bare variable name -> value),
    with an XML comment ``comment`` if given."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if comment:
        lines.append(f"<!-- {comment.replace('--', '-')} -->")
    lines.append(f'<ssv:ParameterSet xmlns:ssv="{SSV_NS}" version="1.0" name={quoteattr(name)}>')
    lines.append("  <ssv:Parameters>")
    for k, v in values.items():
        lines.append(f"    <ssv:Parameter name={quoteattr(k)}>{_typed(v)}</ssv:Parameter>")
    lines.append("  </ssv:Parameters>")
    lines.append("</ssv:ParameterSet>")
    return "\n".join(lines) + "\n"
