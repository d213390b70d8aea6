"""Print the parameter tables of docs/model.md section 10 from the parameter metadata.

    python docs/parameter_tables.py

The tables are generated from :func:`crane_fmu.parameters.parameter_info`,
:data:`crane_fmu.interface.SOLVER_DEFAULTS` and :func:`wind_fmu.parameters.parameter_info`
(the single source of every name, value, unit and provenance); ``tests/test_docs.py`` checks
that docs/model.md contains exactly what this prints.
"""

from __future__ import annotations

import math


def _provenance(source: str) -> str:
    """The class of a provenance line: paper, calibrated, standard or assumed."""
    s = source.strip().lower()
    for word in ("paper", "calibrated", "assumed"):
        if s.startswith(word):
            return word
    if s.startswith("gb/t"):
        return "standard"
    raise ValueError(f"provenance {source!r} starts with none of paper / calibrated / "
                     "assumed / GB/T")


def _value(v, unit: str) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    text = f"{v:.6g}"
    if unit == "rad" and v != 0.0:
        text += f" ({math.degrees(v):.6g} deg)"
    elif unit == "kg" and v >= 1000.0:
        text += f" ({v / 1000.0:.6g} t)"
    return text


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _range(low, high, low_open, high_open) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return (f"{'(' if low_open or low is None else '['}{lo}, "
            f"{hi}{')' if high_open or high is None else ']'}")


def _table(rows) -> str:
    lines = ["| name | FMU name | value | unit | valid range | provenance | why |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, fmu, value, unit, rng, source in rows:
        lines.append(f"| `{name}` | {'`' + fmu + '`' if fmu else '(library only)'} | "
                     f"{_value(value, unit)} | {unit} | {rng} | {_provenance(source)} | "
                     f"{_cell(source)} |")
    return "\n".join(lines)


def crane_table() -> str:
    from crane_fmu.parameters import parameter_info

    return _table((i.name, i.fmu_name, i.default, i.unit,
                   _range(i.low, i.high, i.low_open, i.high_open), i.source)
                  for i in parameter_info())


def solver_table() -> str:
    from crane_fmu.interface import SOLVER_DEFAULTS

    lines = ["| FMU name | value | unit | what |", "| --- | --- | --- | --- |"]
    for name, (value, unit, desc, (lo, hi), why) in SOLVER_DEFAULTS.items():
        lines.append(f"| `{name}` | {value:g} | {unit} | {_cell(desc)} [range "
                     f"[{lo:g}, {hi:g}] {unit}: {_cell(why)}] |")
    return "\n".join(lines)


def wind_table() -> str:
    from wind_fmu.parameters import parameter_info

    return _table((i.name, i.fmu_name, i.default, i.unit,
                   _range(i.low, i.high, i.low_open, i.high_open), i.source)
                  for i in parameter_info())


def tables() -> dict[str, str]:
    """``{marker: table}``: each table stands in docs/model.md between
    ``<!-- begin <marker> -->`` and ``<!-- end <marker> -->``."""
    return {"crane-parameters": crane_table(), "crane-solver": solver_table(),
            "wind-parameters": wind_table()}


def write(path) -> None:
    """Replace the tables in ``path`` (docs/model.md) between their markers."""
    import re
    from pathlib import Path

    text = Path(path).read_text()
    for marker, table in tables().items():
        text, n = re.subn(rf"(<!-- begin {marker} -->\n).*?(\n<!-- end {marker} -->)",
                          lambda m, t=table: m.group(1) + t + m.group(2), text, flags=re.S)
        if n != 1:
            raise SystemExit(f"{path}: no single table marked {marker!r}")
    Path(path).write_text(text)


if __name__ == "__main__":
    import sys
    from pathlib import Path

    if sys.argv[1:] == ["--write"]:             # python docs/parameter_tables.py --write
        write(Path(__file__).with_name("model.md"))
    else:
        for marker, text in tables().items():
            print(f"<!-- begin {marker} -->\n{text}\n<!-- end {marker} -->\n")
