"""The build: ``Crane.fmu``, ``Wind.fmu``, ``CraneWind.ssp``, and ``CraneWind.fmu`` with
``CraneWindOne.ssp`` (docs/cranewind.md), from the installed packages.

``python build_fmus.py [--out DIR]``, ``crane-cosim build`` and ``python -m crane_cosim.build`` are
the same job, with the same options (:func:`add_arguments`). One module per step:

* :mod:`.sources` -- where the inputs are (packages, slave scripts, the native layer's C
  sources and the SSP sources, all package data) and their digest;
* :mod:`.accelerate` -- mypyc compiles the crane's hot path from the same sources;
* :mod:`.fmus` -- stage, build with pythonfmu, complete, install the native layer, check;
* :mod:`.fmi2_model_description` -- the FMI 2.0 modelDescription.xml completed from the
  variable table (units, initial unknowns, default experiment, capability flags);
* :mod:`.fmi3` and :mod:`.fmi3_model_description` -- the FMI 3.0 FMUs (``--fmi 3``, into
  ``<out>/fmi3/``) made from the FMI 2.0 ones: the FMI 3.0 face of the native layer, the
  FMI 3.0 model description (docs/fmi3.md);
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
from pathlib import Path

__all__ = ["main", "build_all", "add_arguments", "build_argv", "is_default_build",
           "HelpFormatter", "build_key", "current_build", "KEY_FILE", "fmi3_from_fmi2"]


def build_all(out: Path, names=None, check: bool = True, stock_binary: bool = False,
              quiet: bool = False, host_python: bool = False,
              stock_win64: bool = False, fmi=(2,)) -> dict[str, Path]:
    """Build the FMUs ``names`` (default all) into ``out``, and the SSP when all are built;
    returns ``{name: path}`` with ``"SSP"`` for the package (and ``"SSP1"`` for the
    one-component CraneWindOne.ssp when CraneWind.fmu is built). The FMUs are portable (each
    carries its own Python runtime, :mod:`.runtime`) unless ``host_python`` (or no native
    layer, or a Python without a shared libpython: then with a warning). ``stock_win64``
    keeps pythonfmu's stock win64 binary (docs/fmus-metadata.md: untested, needs an installed
    Python, none of the native layer's state machine). ``fmi``: the FMI versions to build
    (``3``: the FMI 3.0 FMUs and SSPs into ``out/fmi3/``, made from FMI 2.0 ones built
    beside, or in a temporary folder without ``2``; keys ``"<name>@3"``, ``"SSP@3"``,
    ``"SSP1@3"``). The stages and their times go to stderr (:mod:`.progress`)."""
    from .fmus import build_fmu, check_fmu
    from .native import compile_native
    from .progress import Progress
    from .runtime import check_embeddable
    from .sources import FMUS
    from .ssp import SSP_FMUS, check_ssp, pack_ssp

    full = names is None or set(names) == set(FMUS)
    key = build_key() if full and check and 2 in set(fmi) \
        and not (stock_binary or host_python or stock_win64) \
        else None                       # taken before the build reads its inputs
    names = list(FMUS) if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise ValueError(f"unknown FMU(s) {unknown}; valid: {list(FMUS)}")
    fmi = sorted(set(fmi))
    if not fmi or not set(fmi) <= {2, 3}:
        raise ValueError(f"--fmi {fmi}: the FMI versions are 2 and 3")
    if 3 in fmi and stock_binary:
        raise ValueError("--fmi 3 needs the native FMI layer: not with --stock-binary")
    packs = (set(SSP_FMUS) <= set(names)) + ("CraneWind" in names)
    n3 = (len(names) * (1 + check) + (1 + check) * packs) if 3 in fmi else 0
    progress = Progress(1 + len(names) * (4 + check) + (1 + check) * packs * (2 in fmi) + n3,
                        quiet=quiet)
    final, out = Path(out), Path(out)
    built: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="crane_cosim_native_") as work:
        if 2 not in fmi:                  # the FMI 2.0 FMUs the FMI 3.0 ones are made of
            out = Path(work) / "fmi2"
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
        if 3 in fmi:
            if native is None:
                raise RuntimeError("--fmi 3: the native FMI layer could not be compiled "
                                   "(see the warning above); no FMI 3.0 FMU can be built")
            built.update(_build_fmi3(final, built, native, check, progress))
        if 2 not in fmi:
            built = {k: v for k, v in built.items() if k.endswith("@3")}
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
    names = [str(p.relative_to(final)) if p.is_relative_to(final) else p.name
             for p in built.values()]
    progress.done(f"built {', '.join(names)} into {final}")
    return built


def _build_fmi3(out: Path, built: dict, native, check: bool, progress) -> dict[str, Path]:
    """The FMI 3.0 FMUs of the FMI 2.0 FMUs ``built`` into ``out/fmi3/``, and their SSPs."""
    from .fmi3 import FMI3_FOLDER, check_fmu3, fmi3_fmu
    from .ssp import SSP_FMUS, check_ssp, pack_ssp
    from .ssp_one import pack_one_ssp

    folder = out / FMI3_FOLDER
    done: dict[str, Path] = {}
    fmus = {k: v for k, v in built.items() if k not in ("SSP", "SSP1")}
    for name, path in fmus.items():
        with progress.stage(f"fmi3/{name}.fmu: FMI 3.0 (the fmi3 face, modelDescription.xml)"):
            done[name] = fmi3_fmu(path, folder / f"{name}.fmu", native)
        if check:
            with progress.stage(f"fmi3/{name}.fmu: check (fmpy validation, a step in a fresh "
                                "process)"):
                check_fmu3(done[name])
    packs = {}
    if set(SSP_FMUS) <= set(done):
        with progress.stage("fmi3/CraneWind.ssp: pack"):
            packs["SSP"] = pack_ssp(folder, done)
    if "CraneWind" in done:
        with progress.stage("fmi3/CraneWindOne.ssp: pack"):
            packs["SSP1"] = pack_one_ssp(folder, done["CraneWind"])
    for ssp in packs.values():
        if check:
            with progress.stage(f"fmi3/{ssp.name}: check"):
                check_ssp(ssp, libcosim=False)      # libcosim imports FMI 1.0 and 2.0 only
    return {f"{k}@3": v for k, v in {**done, **packs}.items()}


def fmi3_from_fmi2(fmi2: Path, out: Path, check: bool = True,
                   quiet: bool = False) -> dict[str, Path]:
    """The FMI 3.0 FMUs and SSPs of an existing FMI 2.0 build in the folder ``fmi2`` (the
    FMUs of it that are there, built with the native layer of these sources) into
    ``out/fmi3/``: the same step as ``--fmi 3``, without building the FMI 2.0 FMUs again."""
    from .native import compile_native
    from .progress import Progress
    from .sources import FMUS

    built = {n: Path(fmi2) / f"{n}.fmu" for n in FMUS if (Path(fmi2) / f"{n}.fmu").is_file()}
    progress = Progress(1 + len(built) * (1 + check) + 2 * (1 + check), quiet=quiet)
    with tempfile.TemporaryDirectory(prefix="crane_cosim_native_") as work:
        with progress.stage("native FMI layer: compile"):
            native = compile_native(Path(work))
        if native is None:
            raise RuntimeError("the native FMI layer could not be compiled: no FMI 3.0 FMU")
        done = _build_fmi3(Path(out), built, native, check, progress)
    progress.done(f"built {', '.join(p.name for p in done.values())} into {out}/fmi3")
    return done


def add_fmi_argument(ap) -> None:
    """The ``--fmi`` option of ``build_fmus.py`` and ``crane-cosim build``."""
    ap.add_argument("--fmi", type=int, choices=(2, 3), action="append",
                    help="the FMI version to build: 2 (the default) or 3 (FMI 3.0 "
                         "Co-Simulation FMUs and their SSPs into OUT/fmi3/); given twice, "
                         "both")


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


#: what ``--help`` of ``build_fmus.py`` and ``python -m crane_cosim.build`` says first
DESCRIPTION = """\
Build Crane.fmu, Wind.fmu, CraneWind.fmu, CraneWind.ssp and CraneWindOne.ssp into --out,
each FMU validated with fmpy and stepped in a fresh process (docs/install.md)."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The build's options, one definition for ``python build_fmus.py``, ``python -m
    crane_cosim.build`` and ``crane-cosim build`` (same names, defaults and help):
    ``--out``, ``--rebuild``, ``--no-check``, ``--stock-binary``, ``--host-python``,
    ``--stock-win64`` and the FMU names."""
    from .sources import FMUS

    ap.add_argument("--out", default="build", metavar="DIR",
                    help="folder for Crane.fmu, Wind.fmu, CraneWind.fmu and the SSPs")
    ap.add_argument("--rebuild", action="store_true",
                    help="build into --out afresh; without it, crane-cosim build copies the "
                         "build of the same inputs (the user cache's, built there if "
                         "missing, or the one the wheel ships). build_fmus.py and python -m "
                         "crane_cosim.build always build afresh; any of the options below "
                         "(a build other than the default one) implies --rebuild")
    ap.add_argument("--no-check", action="store_true",
                    help="skip the fmpy validation and the step in a fresh process")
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
    add_fmi_argument(ap)
    ap.add_argument("names", nargs="*", default=list(FMUS), metavar="FMU",
                    help=f"FMUs to build, of {', '.join(FMUS)} (default: all {len(FMUS)}; "
                         "the SSPs are packed when their FMUs are built)")


def is_default_build(args: argparse.Namespace) -> bool:
    """Whether ``args`` (of :func:`add_arguments`) ask for the default build, the one the
    user cache and the wheel hold: every FMU, checked, native layer, portable."""
    from .sources import FMUS

    return (set(args.names) == set(FMUS) and not args.no_check and not args.stock_binary
            and not args.host_python and not args.stock_win64
            and set(getattr(args, "fmi", None) or [2]) == {2})


def build_argv(args: argparse.Namespace) -> list[str]:
    """The command line of ``python -m crane_cosim.build`` for ``args`` (of
    :func:`add_arguments`): how ``crane-cosim build`` runs a build in its own process."""
    argv = ["--out", str(args.out)]
    argv += [f"--{k.replace('_', '-')}" for k in ("no_check", "stock_binary", "host_python",
                                                  "stock_win64") if getattr(args, k)]
    argv += [f"--fmi={v}" for v in (getattr(args, "fmi", None) or [])]
    return argv + list(args.names)


def main(argv=None) -> int:
    """``python build_fmus.py`` and ``python -m crane_cosim.build``: build afresh into
    ``--out`` (``--rebuild`` is accepted and changes nothing here)."""
    ap = argparse.ArgumentParser(prog="build_fmus.py", description=DESCRIPTION,
                                 formatter_class=HelpFormatter)
    add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        build_all(Path(args.out), args.names, check=not args.no_check,
                  stock_binary=args.stock_binary, host_python=args.host_python,
                  stock_win64=args.stock_win64, fmi=args.fmi or (2,))
    except ValueError as e:
        ap.error(str(e))
    return 0


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter,
                    argparse.RawDescriptionHelpFormatter):
    """Every option's default shown where it has one (not for flags and options whose
    absence is the default), descriptions and epilogs kept as written: the help of the
    build's scripts and of every ``crane-cosim`` command."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.default in (None, False, argparse.SUPPRESS) or "(default" in text
                or "%(default)" in text):
            return text
        return super()._get_help_string(action)
