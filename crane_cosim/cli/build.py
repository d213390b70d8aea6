"""``crane-cosim build``, ``cache`` and ``fmu-info``: the FMUs and the SSP, where the cached build
is, and what an FMU carries."""

from __future__ import annotations

import subprocess
import sys


def _cmd_build(a) -> int:
    """Build into the cache (or take the shipped or cached build of the same inputs) and
    copy the FMUs and the SSP into ``--out``; ``--rebuild`` builds into ``--out`` afresh."""
    import filecmp
    import shutil
    from pathlib import Path

    from ..build.cache import ARTEFACTS, ensure_build

    fmi = [f"--fmi={v}" for v in (getattr(a, "fmi", None) or [])]
    if a.rebuild or fmi not in ([], ["--fmi=2"]):    # FMI 3.0: a fresh build into --out
        return subprocess.call([sys.executable, "-m", "crane_cosim.build", "--out", a.out,
                                *fmi])
    try:
        ssp, built = ensure_build()
    except RuntimeError as e:
        print(e, file=sys.stderr)
        return 1
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in ARTEFACTS:
        src, dst = ssp.parent / name, out / name
        if not (dst.is_file() and filecmp.cmp(src, dst, shallow=False)):
            tmp = dst.with_name(dst.name + ".tmp")
            shutil.copyfile(src, tmp)
            tmp.replace(dst)
    if built:
        print(f"built {', '.join(ARTEFACTS)} into {ssp.parent}; copied to {out}")
    else:
        print(f"reused the build in {ssp.parent} (every input unchanged): nothing built; "
              f"{', '.join(ARTEFACTS)} in {out}")
    return 0


def _cmd_cache(a) -> int:
    from ..build.cache import cached_ssp, ensure_built, shipped_ssp

    path = ensure_built() if a.build else (shipped_ssp() or cached_ssp())
    if a.json:
        _print_json({"schema": CACHE_SCHEMA, "ssp": str(path), "built": path.is_file(),
                     "shipped": shipped_ssp() is not None})
    else:
        print(path)
    return 0


def _cmd_fmu_info(a) -> int:
    import zipfile
    from pathlib import Path

    from ..build.runtime import fmu_info

    path = Path(a.fmu)
    if not path.is_file():
        raise ValueError(f"fmu-info {path}: no such file")
    try:
        info = fmu_info(path)
    except zipfile.BadZipFile:
        raise ValueError(f"fmu-info {path}: not an FMU (not a zip file)") from None
    except KeyError as e:
        raise ValueError(f"fmu-info {e.args[0] if e.args else path}") from None
    if a.json:
        _print_json({"schema": FMU_INFO_SCHEMA, "fmu": str(path), **info})
        return 0
    for k, v in info.items():
        print(f"{k + ':':9} {v}")
    return 0


#: the layouts of ``--json``
CACHE_SCHEMA = "crane-cosim/cache/1"
FMU_INFO_SCHEMA = "crane-cosim/fmu-info/1"


def _print_json(doc: dict) -> None:
    import json

    print(json.dumps(doc, indent=1, default=str))


def add_parsers(sub) -> None:
    b = sub.add_parser("build", help="build the FMUs and the SSP")
    b.add_argument("--out", default="build", help="folder for Crane.fmu, Wind.fmu, "
                   "CraneWind.fmu and the SSPs")
    b.add_argument("--rebuild", action="store_true",
                   help="build into --out afresh instead of reusing the build of the same "
                        "inputs (the cache's, or the one the wheel ships)")
    from ..build import add_fmi_argument

    add_fmi_argument(b)
    b.set_defaults(func=_cmd_build)
    c = sub.add_parser("cache", help="print where the cached SSP is (--build: build it)")
    c.add_argument("--build", action="store_true", help="build it if it is missing")
    c.add_argument("--json", action="store_true", help=f"print as JSON ({CACHE_SCHEMA})")
    c.set_defaults(func=_cmd_cache)
    fi = sub.add_parser("fmu-info", help="what an FMU carries and needs: runtime, Python and "
                                         "numpy versions, sizes, minimum glibc, mode")
    fi.add_argument("fmu", help="an FMU file (e.g. build/Crane.fmu)")
    fi.add_argument("--json", action="store_true", help=f"print as JSON ({FMU_INFO_SCHEMA})")
    fi.set_defaults(func=_cmd_fmu_info)
