"""Where the master finds its FMUs and SSP when no SSP is named: the build shipped in the
installed wheel, else the user cache, built there once per build key.

Shipped: a platform wheel (``python -m build``, ``setup.py``) carries ``Crane.fmu``,
``Wind.fmu`` and ``CraneWind.ssp`` as package data in ``crane_cosim/_fmus/``, built from the
same sources it installs; :func:`ensure_built` takes them first, so an installed wheel never
builds and needs no compiler.

Cache: ``$CRANE_COSIM_CACHE`` if set, else ``$XDG_CACHE_HOME/crane-cosim``, else
``~/.cache/crane-cosim``; inside, one folder per build key ``<version>-<digest>`` (the digest
covers every build input, the Python ABI and the platform, :func:`.sources.inputs_digest`),
so an upgrade or an edited source builds anew and never runs stale FMUs, and an unchanged
checkout reuses its build (``crane-cosim build`` too).

Concurrency: the build runs under an exclusive ``flock`` on ``<key>.lock``, into a temporary
folder renamed into place when complete, so two first runs started at once build once and
neither ever sees a half-written FMU.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

from ..engine.unpack import cache_root
from .ssp import SSP_NAME

__all__ = ["cache_root", "cached_ssp", "shipped_ssp", "ensure_built", "ensure_build",
           "SHIPPED", "ARTEFACTS"]

#: the folder of the build a platform wheel ships (package data)
SHIPPED = Path(__file__).resolve().parents[1] / "_fmus"
#: what a complete build folder holds
ARTEFACTS = ("Crane.fmu", "Wind.fmu", "CraneWind.fmu", SSP_NAME, "CraneWindOne.ssp")


def shipped_ssp() -> Path | None:
    """The SSP the installed wheel ships, or None (a checkout, an sdist or a pure wheel)."""
    if all((SHIPPED / a).is_file() for a in ARTEFACTS):
        return SHIPPED / SSP_NAME
    return None


def cached_ssp() -> Path:
    """Where the SSP of the current build inputs lives in the cache (built or not)."""
    from . import build_key

    return cache_root() / build_key() / SSP_NAME


def ensure_build(quiet: bool = False) -> tuple[Path, bool]:
    """``(SSP, built)``: the shipped SSP, else the cached one of the current build key,
    built (in a separate process, its stages shown on stderr unless ``quiet``) if missing;
    ``built`` says whether this call built it."""
    shipped = shipped_ssp()
    if shipped is not None:
        return shipped, False
    target = cached_ssp()
    if target.is_file():
        return target, False
    folder = target.parent
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.is_file():                       # built by another process meanwhile
            return target, False
        if not quiet:
            print(f"building the FMUs and the SSP into {folder} (once) ...", file=sys.stderr,
                  flush=True)
        tmp = folder.with_name(folder.name + f".tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            r = subprocess.run([sys.executable, "-m", "crane_cosim.build", "--out", str(tmp)],
                               stdout=subprocess.PIPE, text=True,
                               stderr=subprocess.PIPE if quiet else None)
            if r.returncode != 0:
                raise RuntimeError(f"building the FMUs failed:\n{r.stdout}\n{r.stderr or ''}")
            shutil.rmtree(folder, ignore_errors=True)
            tmp.rename(folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return target, True


def ensure_built(quiet: bool = False) -> Path:
    """The shipped ``CraneWind.ssp``, else the cached one, built if missing."""
    return ensure_build(quiet)[0]
