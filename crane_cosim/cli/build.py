"""``crane-cosim build``, ``cache`` and ``fmu-info``: the FMUs and the SSP, where the cached build
is, and what an FMU carries."""

from __future__ import annotations

import subprocess
import sys


def _cmd_build(a) -> int:
    return subprocess.call([sys.executable, "-m", "crane_cosim.build", "--out", a.out])


def _cmd_cache(a) -> int:
    from ..build.cache import cached_ssp, ensure_built

    print(ensure_built() if a.build else cached_ssp())
    return 0


def _cmd_fmu_info(a) -> int:
    from ..build.runtime import fmu_info

    for k, v in fmu_info(a.fmu).items():
        print(f"{k + ':':9} {v}")
    return 0


def add_parsers(sub) -> None:
    b = sub.add_parser("build", help="build the FMUs and the SSP")
    b.add_argument("--out", default="build")
    b.set_defaults(func=_cmd_build)
    c = sub.add_parser("cache", help="print where the cached SSP is (--build: build it)")
    c.add_argument("--build", action="store_true")
    c.set_defaults(func=_cmd_cache)
    fi = sub.add_parser("fmu-info", help="what an FMU carries and needs: runtime, Python and "
                                         "numpy versions, sizes, minimum glibc, mode")
    fi.add_argument("fmu")
    fi.set_defaults(func=_cmd_fmu_info)
