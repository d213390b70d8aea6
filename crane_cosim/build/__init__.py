"""The build: ``Crane.fmu``, ``Wind.fmu``, ``CraneWind.ssp``, and ``CraneWind.fmu`` with
``CraneWindOne.ssp`` (docs/cranewind.md), from the installed packages.

``python build_fmus.py [--out DIR]``, ``crane-cosim build`` and ``python -m crane_cosim.build`` are
the same job. One module per step:

* :mod:`.sources` -- where the inputs are (packages, slave scripts, the native layer's C
  sources and the SSP sources, all package data) and their digest;
* :mod:`.accelerate` -- mypyc compiles the crane's hot path from the same sources;
* :mod:`.fmus` -- stage, build with pythonfmu, complete, install the native layer, check;
* :mod:`.fmi2_model_description` -- the FMI 2.0 modelDescription.xml completed from the
  variable table (units, initial unknowns, default experiment, capability flags);
* :mod:`.native` -- compile the native FMI layer (``native/``) and write the Python record;
* :mod:`.runtime` -- collect the embedded Python runtime of a portable FMU (and ``fmu_info``);
* :mod:`.ssp` -- pack and check the SSP;
* :mod:`.cache` -- the user cache the master builds into on first use (locked, keyed by
  version and inputs).

For each FMU: its own package and ``crane_cosim_fmi`` are staged without caches and built
with pythonfmu (FMI 2.0 Co-Simulation); the project's native FMI layer, compiled once per
build with the system C compiler (``$CC``, else gcc or cc), replaces pythonfmu's linux64
binary (without a working compiler, or with ``--stock-binary``, the stock binary stays, with
a warning); ``modelDescription.xml`` is completed; the FMU must validate with fmpy and take a
step in a fresh process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main", "build_all", "build_key", "current_build", "KEY_FILE"]


def build_all(out: Path, names=None, check: bool = True, stock_binary: bool = False,
              quiet: bool = False, host_python: bool = False,
              stock_win64: bool = False) -> dict[str, Path]:
    """Build the FMUs ``names`` (default all) into ``out``, and the SSP when all are built;
    returns ``{name: path}`` with ``"SSP"`` for the package (and ``"SSP1"`` for the
    one-component CraneWindOne.ssp when CraneWind.fmu is built). The FMUs are portable (each
    carries its own Python runtime, :mod:`.runtime`) unless ``host_python`` (or no native
    layer, or a Python without a shared libpython: then with a warning). ``stock_win64``
    keeps pythonfmu's stock win64 binary (docs/fmus-metadata.md: untested, needs an installed
    Python, none of the native layer's state machine). The stages and their times go to
    stderr (:mod:`.progress`)."""
    from .fmus import build_fmu, check_fmu
    from .native import compile_native
    from .progress import Progress
    from .runtime import check_embeddable
    from .sources import FMUS
    from .ssp import SSP_FMUS, check_ssp, pack_ssp

    full = names is None or set(names) == set(FMUS)
    key = build_key() if full and check and not (stock_binary or host_python or stock_win64) \
        else None                       # taken before the build reads its inputs
    names = list(FMUS) if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise ValueError(f"unknown FMU(s) {unknown}; valid: {list(FMUS)}")
    packs = (set(SSP_FMUS) <= set(names)) + ("CraneWind" in names)
    progress = Progress(1 + len(names) * (4 + check) + (1 + check) * packs, quiet=quiet)
    out = Path(out)
    built: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="crane_cosim_native_") as work:
        native = None
        with progress.stage("native FMI layer: compile"):
            if stock_binary:
                progress.note("--stock-binary: the FMUs keep pythonfmu's stock linux64 binary")
            else:
                native = compile_native(Path(work))
                if native is not None:
                    progress.note(f"with {native.compiler} for Python "
                                  f"{sys.version_info.major}.{sys.version_info.minor}")
        portable = native is not None and not host_python
        if portable:
            try:
                check_embeddable()
            except RuntimeError as e:
                print(f"WARNING: {e}; the FMUs use the host's Python (as --host-python)",
                      file=sys.stderr)
                portable = False
        elif host_python:
            progress.note("--host-python: the FMUs use the Python of the process that loads "
                          "them")
        for name in names:
            built[name] = path = build_fmu(name, out, native, portable, progress,
                                           stock_win64)
            if check:
                with progress.stage(f"{name}.fmu: check (fmpy validation, a step in a fresh "
                                    "process)"):
                    check_fmu(path)
    if set(SSP_FMUS) <= set(built):
        with progress.stage("CraneWind.ssp: pack"):
            built["SSP"] = ssp = pack_ssp(out, built)
        if check:
            with progress.stage("CraneWind.ssp: check"):
                check_ssp(ssp)
    if "CraneWind" in built:                # the one-component system (docs/cranewind.md)
        from .ssp_one import pack_one_ssp

        with progress.stage("CraneWindOne.ssp: pack"):
            built["SSP1"] = one = pack_one_ssp(out, built["CraneWind"])
        if check:
            with progress.stage("CraneWindOne.ssp: check"):
                check_ssp(one)
    if key is not None:                 # a complete, checked default build: say of what
        (out / KEY_FILE).write_text(key + "\n")
    elif (out / KEY_FILE).exists():
        (out / KEY_FILE).unlink()
    progress.done(f"built {', '.join(p.name for p in built.values())} into {out}")
    return built


#: the file of a complete, checked default build that names its build key
KEY_FILE = "build-key"


def build_key() -> str:
    """``<version>-<digest of every build input>``: two builds with the same key make the
    same FMUs (the cache's folder name, :mod:`.cache`)."""
    from .sources import inputs_digest, version

    return f"{version()}-{inputs_digest()}"


def current_build(folder: Path) -> bool:
    """Whether ``folder`` holds a complete, checked default build of the current inputs."""
    from .cache import ARTEFACTS

    folder = Path(folder)
    try:
        key = (folder / KEY_FILE).read_text().strip()
    except OSError:
        return False
    return key == build_key() and all((folder / a).is_file() for a in ARTEFACTS)


def main(argv=None) -> int:
    from .sources import FMUS

    ap = argparse.ArgumentParser(prog="build_fmus.py", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("build"),
                    help="output folder (default ./build)")
    ap.add_argument("--no-check", action="store_true", help="skip validation and smoke runs")
    ap.add_argument("--stock-binary", action="store_true",
                    help="keep pythonfmu's stock linux64 binary instead of compiling the "
                         "native FMI layer (for comparisons)")
    ap.add_argument("--host-python", action="store_true",
                    help="small FMUs that use the host's Python (in a C host: the build's "
                         "Python) instead of carrying their own runtime (the default)")
    ap.add_argument("--stock-win64", action="store_true",
                    help="also list win64, with pythonfmu's stock DLL: untested, it needs a "
                         "Python installed on the Windows host and has none of the native "
                         "layer's state machine or refusals (docs/fmus-metadata.md)")
    ap.add_argument("names", nargs="*", default=list(FMUS),
                    help=f"FMUs to build {list(FMUS)} (the SSP is packed when all are)")
    args = ap.parse_args(argv)
    try:
        build_all(args.out, args.names, check=not args.no_check,
                  stock_binary=args.stock_binary, host_python=args.host_python,
                  stock_win64=args.stock_win64)
    except ValueError as e:
        ap.error(str(e))
    return 0
