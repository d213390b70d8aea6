"""The build cache the master uses when no SSP is named: ``crane-cosim run`` in any folder
builds the FMUs and the SSP once into a user-writable folder and reuses them.

Where: ``$CRANE_COSIM_CACHE`` if set, else ``$XDG_CACHE_HOME/crane-cosim``, else
``~/.cache/crane-cosim``; inside, one folder per build key ``<version>-<digest>`` (the digest
covers every build input, the Python ABI and the platform, :func:`.sources.inputs_digest`),
so an upgrade or an edited source builds anew and never runs stale FMUs.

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

from .sources import inputs_digest, version
from .ssp import SSP_NAME

__all__ = ["cache_root", "cached_ssp", "ensure_built"]


def cache_root() -> Path:
    env = os.environ.get("CRANE_COSIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "crane-cosim"


def cached_ssp() -> Path:
    """Where the SSP of the current build inputs lives (built or not)."""
    return cache_root() / f"{version()}-{inputs_digest()}" / SSP_NAME


def ensure_built(quiet: bool = False) -> Path:
    """The cached ``CraneWind.ssp``, built (in a separate process) if missing."""
    target = cached_ssp()
    if target.is_file():
        return target
    folder = target.parent
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.is_file():                       # built by another process meanwhile
            return target
        if not quiet:
            print(f"building the FMUs and the SSP into {folder} (once) ...", file=sys.stderr)
        tmp = folder.with_name(folder.name + f".tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            r = subprocess.run([sys.executable, "-m", "crane_cosim.build", "--out", str(tmp)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"building the FMUs failed:\n{r.stdout}\n{r.stderr}")
            shutil.rmtree(folder, ignore_errors=True)
            tmp.rename(folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return target
