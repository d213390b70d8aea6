"""Where the build's inputs are: the FMUs' packages and slave scripts, the native FMI layer's
C sources and the SSP sources, all found through the installed packages (so a wheel or a
non-editable install builds as a checkout does), and a digest of all of them that keys the
build cache."""

from __future__ import annotations

import hashlib
import re
import sys
from pathlib import Path

__all__ = ["FMUS", "NATIVE_SOURCE", "SSP_SOURCE", "ssp_parameter_files", "package_dir",
           "input_files",
           "inputs_digest", "version"]

_HERE = Path(__file__).resolve().parent
#: the C sources of the native FMI layer (package data)
NATIVE_SOURCE = _HERE / "native"


def _ssp_source() -> Path:
    """``SystemStructure.ssd`` and the parameter sets: ``crane_cosim/_ssp/`` in an installed
    wheel (copied there by ``setup.py``), the checkout's top-level ``ssp/`` otherwise."""
    packaged = _HERE.parent / "_ssp"
    return packaged if (packaged / "SystemStructure.ssd").is_file() else _HERE.parents[1] / "ssp"


#: ``SystemStructure.ssd``, the paper's parameter sets ``<set>.<component>.ssv`` and, in
#: ``calibrated/``, the sets ``crane-cosim calibrate`` wrote (docs/paper-fit.md)
SSP_SOURCE = _ssp_source()


def ssp_parameter_files() -> list[Path]:
    """Every parameter file the SSP carries: the paper's sets, then the calibrated ones."""
    return sorted(SSP_SOURCE.glob("*.ssv")) + sorted((SSP_SOURCE / "calibrated").glob("*.ssv"))


def ssp_profile_files() -> list[Path]:
    """The drive profiles the calibrated sets carry (``calibrated/<set>.profiles.toml``,
    :func:`crane_cosim.app.wiring.set_profiles`), packed beside the sets."""
    return sorted((SSP_SOURCE / "calibrated").glob("*.profiles.toml"))

#: FMU name -> (package of the slave script, slave script file, bundled packages,
#: variable-table module)
FMUS = {
    "Crane": ("crane_fmu", "crane_slave.py", ["crane_fmu", "crane_drives", "crane_cosim_fmi"],
              "crane_fmu.interface"),
    "Wind": ("wind_fmu", "wind_slave.py", ["wind_fmu", "crane_cosim_fmi"],
             "wind_fmu.interface"),
    # the crane and the wind coupled in one FMU (docs/cranewind.md)
    "CraneWind": ("cranewind_fmu", "cranewind_slave.py",
                  ["cranewind_fmu", "crane_fmu", "wind_fmu", "crane_drives", "crane_cosim_fmi"],
                  "cranewind_fmu.interface"),
}


def version() -> str:
    """The crane-cosim release: ``__version__`` of ``crane_cosim_fmi`` (its one source; read,
    not imported, since the master must not import a package its FMUs bundle)."""
    text = (package_dir("crane_cosim_fmi") / "__init__.py").read_text()
    m = re.search(r'^__version__ = "([^"]+)"', text, re.M)
    if not m:
        raise RuntimeError("crane_cosim_fmi/__init__.py has no __version__")
    return m.group(1)


#: the folder the project's packages are installed in side by side (site-packages, or the
#: checkout for an editable install)
_PACKAGES = _HERE.parents[1]


def package_dir(name: str) -> Path:
    """The folder of the project's package ``name``, found beside ``crane_cosim`` (one
    distribution installs them together), never through the import system: a process whose
    FMUs have run has the FMUs' bundled copies in ``sys.modules``, and importing
    ``crane_fmu`` in the master would make later FMUs use that copy."""
    d = _PACKAGES / name
    if not (d / "__init__.py").is_file():
        raise FileNotFoundError(f"package {name!r} is not installed beside crane_cosim in "
                                f"{_PACKAGES} (pip install crane-cosim)")
    return d


def input_files() -> list[Path]:
    """Every file the build reads, in a stable order."""
    files: list[Path] = []
    pkgs = sorted({p for _, _, bundled, _ in FMUS.values() for p in bundled})
    for pkg in pkgs:
        files += sorted(package_dir(pkg).rglob("*.py"))
    files += sorted(p for p in _HERE.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    files += [SSP_SOURCE / "SystemStructure.ssd", *ssp_parameter_files(), *ssp_profile_files()]
    return files


def inputs_digest() -> str:
    """A digest of the build inputs, the Python (major.minor, ABI), the platform and the
    numpy the portable FMUs carry: two builds with the same digest make the same FMUs."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        numpy = installed("numpy")          # a portable FMU carries the build's numpy
    except PackageNotFoundError:
        numpy = "none"
    h = hashlib.sha256()
    h.update(f"{sys.implementation.cache_tag} {sys.platform} {version()} numpy {numpy}"
             .encode())
    for f in input_files():
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]
