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

    if a.rebuild:
        return subprocess.call([sys.executable, "-m", "crane_cosim.build", "--out", a.out])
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

    print(ensure_built() if a.build else (shipped_ssp() or cached_ssp()))
    return 0


def _cmd_fmu_info(a) -> int:
    from ..build.runtime import fmu_info

    for k, v in fmu_info(a.fmu).items():
        print(f"{k + ':':9} {v}")
    return 0


def add_parsers(sub) -> None:
    b = sub.add_parser("build", help="build the FMUs and the SSP")
    b.add_argument("--out", default="build")
    b.add_argument("--rebuild", action="store_true",
                   help="build into --out afresh instead of reusing the build of the same "
                        "inputs (the cache's, or the one the wheel ships)")
    b.set_defaults(func=_cmd_build)
    c = sub.add_parser("cache", help="print where the cached SSP is (--build: build it)")
    c.add_argument("--build", action="store_true")
    c.set_defaults(func=_cmd_cache)
    fi = sub.add_parser("fmu-info", help="what an FMU carries and needs: runtime, Python and "
                                         "numpy versions, sizes, minimum glibc, mode")
    fi.add_argument("fmu")
    fi.set_defaults(func=_cmd_fmu_info)
