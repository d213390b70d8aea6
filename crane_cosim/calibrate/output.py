"""The calibration's products as SSP 1.0 parameter sets.

* ``<name>.<component>.ssv``: the fitted values alone, one file per component that has a
  fitted parameter (bare variable names, as the project's parameter sets): the part a user
  merges into their own sets;
* ``<set>.<component>.ssv`` for each ``[output] sets`` entry: the base set of the SSP (every
  component) with the fitted values on top: complete, runnable parameter sets
  (``crane-cosim run SCENARIO --parameter-set <set>`` with the SSP that carries them);
* :func:`ssp_with_sets`: a copy of the SSP (zip) with those files added under
  ``resources/`` (replacing files of the same name), so the sets travel with the system.

Values are written with ``repr`` (shortest round-trip) so a set reproduces the fit bitwise.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

__all__ = ["ssv_text", "parameter_files", "write_files", "ssp_with_sets"]

_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def _typed(v) -> str:
    if isinstance(v, bool):
        return f'<ssv:Boolean value="{"true" if v else "false"}"/>'
    if isinstance(v, int):
        return f'<ssv:Integer value="{v}"/>'
    if isinstance(v, str):
        return f"<ssv:String value={quoteattr(v)}/>"
    return f'<ssv:Real value="{float(v)!r}"/>'


def ssv_text(name: str, values: dict, comment: str = "") -> str:
    """An SSP 1.0 ParameterSet named ``name`` with ``values`` (bare variable name -> value)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if comment:
        lines.append(f"<!-- {comment.replace('--', '-')} -->")
    lines.append(f'<ssv:ParameterSet xmlns:ssv="{_NS}" version="1.0" name={quoteattr(name)}>')
    lines.append("  <ssv:Parameters>")
    for k, v in values.items():
        lines.append(f"    <ssv:Parameter name={quoteattr(k)}>{_typed(v)}</ssv:Parameter>")
    lines.append("  </ssv:Parameters>")
    lines.append("</ssv:ParameterSet>")
    return "\n".join(lines) + "\n"


def parameter_files(spec, system, fitted: dict, note: str) -> dict[str, str]:
    """``{file name: text}``: the fitted-only set and the ``[output] sets``."""
    per: dict[str, dict] = {}
    for key, v in fitted.items():
        comp, _, var = key.partition(".")
        per.setdefault(comp, {})[var] = v
    files = {}
    for comp, vals in per.items():
        files[f"{spec.name}.{comp}.ssv"] = ssv_text(
            spec.name, vals, f"calibrated by crane-cosim calibrate ({spec.name}): the fitted "
            f"values of the {comp} component only. {note}")
    for new, base in spec.sets.items():
        for comp in system.components:
            vals = dict(system.parameters(base).get(comp, {}))
            vals.update(per.get(comp, {}))
            files[f"{new}.{comp}.ssv"] = ssv_text(
                new, vals, f"the parameter set {base} with the values calibrated by crane-cosim "
                f"calibrate ({spec.name}): the {comp} component. {note}")
    return files


def _atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.part-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_files(files: dict[str, str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in files.items():
        _atomic(out / name, text.encode())
        paths.append(out / name)
    return paths


def ssp_with_sets(ssp: Path, root: Path, files: dict[str, str], dest: Path) -> Path:
    """Write a copy of the SSP ``ssp`` (a zip, or a folder ``root``) to ``dest`` with
    ``files`` added as ``resources/<name>``, replacing members of the same name."""
    import io

    from ..ensemble.engine import _ssp_bytes

    src = zipfile.ZipFile(io.BytesIO(_ssp_bytes(ssp, root)))
    add = {f"resources/{n}": t.encode() for n, t in files.items()}
    buf = io.BytesIO()
    with src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            if info.filename not in add:
                z.writestr(info, src.read(info.filename))
        for n, data in add.items():
            z.writestr(n, data)
    dest.parent.mkdir(parents=True, exist_ok=True)
    _atomic(dest, buf.getvalue())
    return dest
