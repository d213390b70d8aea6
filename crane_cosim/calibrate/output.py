"""The calibration's products as SSP 1.0 parameter sets.

* ``<name>.<component>.ssv``: the fitted values alone, one file per component that has a
  fitted parameter (bare variable names, as the project's parameter sets): the part a user
  merges into their own sets;
* ``<set>.<component>.ssv`` for each ``[output] sets`` entry: the base set of the SSP (every
  component) with the fitted values on top: complete, runnable parameter sets
  (``crane-cosim run SCENARIO --parameter-set <set>`` with the SSP that carries them);
* :func:`ssp_with_sets`: a copy of the SSP (zip) with those files added under
  ``resources/`` (replacing files of the same name), so the sets travel with the system.

* ``<set>.profiles.toml`` beside each set's ``.ssv`` when the fit freed drive-profile
  parameters (:func:`profile_files`): the paper signals with the fitted ramps, which a run
  with that set drives instead of the scenario's bare ``paper1``/``paper2``
  (:func:`crane_cosim.app.wiring.set_profiles`).

Values are written with ``repr`` (shortest round-trip, :mod:`crane_cosim.engine.ssv`) so a
set reproduces the fit bitwise; every file is written atomically
(:func:`crane_cosim.engine.files.atomic_write`).
"""

from __future__ import annotations

import io
from pathlib import Path

from ..engine.files import atomic_write, rewrite_zip, zip_bytes
from ..engine.ssv import parameter_set_text

__all__ = ["parameter_files", "write_files", "ssp_with_sets", "profile_files"]


def parameter_files(spec, system, fitted: dict, note: str) -> dict[str, str]:
    """``{file name: text}``: the fitted-only set and the ``[output] sets``."""
    per: dict[str, dict] = {}
    for key, v in fitted.items():
        comp, _, var = key.partition(".")
        per.setdefault(comp, {})[var] = v
    files = {}
    for comp, vals in per.items():
        files[f"{spec.name}.{comp}.ssv"] = parameter_set_text(
            spec.name, vals, f"calibrated by crane-cosim calibrate ({spec.name}): the fitted "
            f"values of the {comp} component only. {note}")
    for new, base in spec.sets.items():
        for comp in system.components:
            vals = dict(system.parameters(base).get(comp, {}))
            vals.update(per.get(comp, {}))
            files[f"{new}.{comp}.ssv"] = parameter_set_text(
                new, vals, f"the parameter set {base} with the values calibrated by crane-cosim "
                f"calibrate ({spec.name}): the {comp} component. {note}")
    return files


def write_files(files: dict[str, str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in files.items():
        atomic_write(out / name, text.encode())
        paths.append(out / name)
    return paths


def ssp_with_sets(ssp: Path, root: Path, files: dict[str, str], dest: Path) -> Path:
    """Write a copy of the SSP ``ssp`` (a zip, or a folder ``root``) to ``dest`` with
    ``files`` added as ``resources/<name>``, replacing members of the same name."""
    add = {f"resources/{n}": t.encode() for n, t in files.items()}
    dest.parent.mkdir(parents=True, exist_ok=True)
    return rewrite_zip(io.BytesIO(zip_bytes(ssp, root)), add=add, dest=dest)


def profile_files(spec, profiles: dict, note: str) -> dict[str, str]:
    """``{"<set>.profiles.toml": text}`` for the fitted-only set and every ``[output] sets``
    entry: ``paper1 = "paper1:accel=...,decel=..."`` per paper signal the fit's runs drove with
    freed ramps (``profiles``: :func:`crane_cosim.calibrate.report.run_profiles`). Empty when
    no profile parameter was fitted."""
    if not profiles:
        return {}
    body = "".join(f'{sig} = "{p["fitted"]}"\n' for sig, p in sorted(profiles.items()))
    files = {}
    for name in [spec.name, *spec.sets]:
        files[f"{name}.profiles.toml"] = (
            f"# the drive profiles of the parameter set {name}, fitted by crane-cosim calibrate "
            f"({spec.name}).\n# A run with this set drives these words instead of the "
            f"scenario's bare paper signal (docs/calibration.md).\n# {note}\n" + body)
    return files
