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

Listing and pruning (``crane-cosim cache list|prune``, docs/cli.md): a build folder records
what it belongs to in ``.crane-cosim-build.json`` (:data:`BUILD_RECORD`: the version, the
Python, the digests of its artefacts; a folder built before the record existed is read from
its name and its ``Crane.fmu``), and its last use as its modification time, set on every use
(:func:`..engine.unpack.touch`), as for the unpacked FMUs and SSPs in ``unpacked/``.
:func:`cache_entries` lists them, :func:`prune_plan` picks what ``prune`` removes and
:func:`remove_entry` removes one under its lock.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..engine.unpack import MANIFEST, cache_root, file_digest, touch
from .sources import version
from .ssp import SSP_NAME

__all__ = ["cache_root", "cached_ssp", "shipped_ssp", "ensure_built", "ensure_build",
           "SHIPPED", "ARTEFACTS", "BUILD_RECORD", "CacheEntry", "cache_entries",
           "prune_plan", "remove_entry", "python_version"]

#: the folder of the build a platform wheel ships (package data)
SHIPPED = Path(__file__).resolve().parents[1] / "_fmus"
#: what a complete build folder holds
ARTEFACTS = ("Crane.fmu", "Wind.fmu", "CraneWind.fmu", SSP_NAME, "CraneWindOne.ssp")
#: a build folder's record of what it belongs to (written when the cache builds it)
BUILD_RECORD = ".crane-cosim-build.json"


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
        touch(target.parent)
        return target, False
    folder = target.parent
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.is_file():                       # built by another process meanwhile
            touch(folder)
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
            _write_record(tmp, folder.name)
            shutil.rmtree(folder, ignore_errors=True)
            tmp.rename(folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return target, True


def ensure_built(quiet: bool = False) -> Path:
    """The shipped ``CraneWind.ssp``, else the cached one, built if missing."""
    return ensure_build(quiet)[0]


def python_version() -> str:
    """The running Python as a build belongs to it: ``major.minor``."""
    return f"{sys.version_info.major}.{sys.version_info.minor}"


def _write_record(folder: Path, key: str) -> None:
    """:data:`BUILD_RECORD` into the finished build ``folder`` of the build key ``key``."""
    record = {"key": key, "version": version(), "python": python_version(),
              "implementation": sys.implementation.cache_tag, "platform": sys.platform,
              "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "artefacts": {a: file_digest(folder / a) for a in ARTEFACTS
                            if (folder / a).is_file()}}
    (folder / BUILD_RECORD).write_text(json.dumps(record, indent=1) + "\n")


@dataclass
class CacheEntry:
    """One folder of the cache: a build (``<version>-<digest>``), an unpacked FMU or SSP
    (``unpacked/<hash>``) or a partial one a killed build or unpack left
    (``*.tmp-<pid>``, ``*.old-<pid>``)."""

    path: Path
    kind: str                        # "build", "unpacked" or "partial"
    size: int                        # bytes of its files
    last_use: float                  # seconds since the epoch (the folder's mtime)
    version: str | None = None       # the crane-cosim release it belongs to
    python: str | None = None        # the Python (major.minor) it belongs to
    fmu: str | None = None           # unpacked: the file it is an unpack of
    build: str | None = None         # unpacked: the build folder that holds that file
    in_use: bool = False             # the running installation's build (or an unpack of it)
    current: bool = False            # of the running version and Python
    digests: frozenset = frozenset()  # build: the digests of its artefacts

    def as_dict(self, root: Path) -> dict:
        return {"path": str(self.path), "name": self.path.relative_to(root).as_posix(),
                "kind": self.kind, "bytes": self.size,
                "last_use": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.last_use)),
                "last_use_s": self.last_use, "version": self.version, "python": self.python,
                "fmu": self.fmu, "build": self.build, "in_use": self.in_use,
                "current": self.current}


def _size(folder: Path) -> int:
    total = 0
    for base, _dirs, files in os.walk(folder):
        for f in files:
            try:
                total += os.lstat(os.path.join(base, f)).st_size
            except OSError:
                pass
    return total


_PARTIAL = re.compile(r"\.(tmp|old)-(\d+)$")


def _read_text(path: Path, limit: int = 1 << 16) -> str:
    try:
        with open(path, "rb") as f:
            return f.read(limit).decode("utf-8", "replace")
    except OSError:
        return ""


def _remember(path: Path, ver: str, py: str | None, digests: dict) -> None:
    """Write the record of a build folder built before records existed, found out once (its
    last use, the folder's modification time, kept as it was)."""
    if py is None:
        return
    try:
        st = path.stat()
        record = {"key": path.name, "version": ver, "python": py, "artefacts": digests,
                  "recorded": "by crane-cosim cache list (built before records existed)"}
        tmp = path / f"{BUILD_RECORD}.tmp-{os.getpid()}"
        tmp.write_text(json.dumps(record, indent=1) + "\n")
        tmp.replace(path / BUILD_RECORD)
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    except OSError:
        pass


def _build_entry(path: Path) -> CacheEntry:
    try:
        record = json.loads((path / BUILD_RECORD).read_text())
        ver, py, digests = record["version"], record["python"], record["artefacts"]
    except (OSError, ValueError, KeyError, TypeError):
        # built before the record existed: the version is the key's, the Python the one
        # Crane.fmu's runtime record names, the artefacts' digests computed now
        import zipfile

        ver, py = path.name.rsplit("-", 1)[0], None
        try:
            with zipfile.ZipFile(path / "Crane.fmu") as z:
                cfg = z.read("resources/crane_cosim_python.cfg").decode()
            m = re.search(r"^version=(\S+)$", cfg, re.M)
            py = m.group(1) if m else None
        except (OSError, KeyError, zipfile.BadZipFile):
            pass
        digests = {a: file_digest(path / a) for a in ARTEFACTS if (path / a).is_file()}
        _remember(path, ver, py, digests)
    return CacheEntry(path, "build", _size(path), path.stat().st_mtime, ver, py,
                      digests=frozenset(digests.values()))


def _unpacked_entry(path: Path, owners: dict[str, CacheEntry]) -> CacheEntry:
    try:
        fmu = json.loads((path / MANIFEST).read_text()).get("fmu")
    except (OSError, ValueError, AttributeError):
        fmu = None
    e = CacheEntry(path, "unpacked", _size(path), path.stat().st_mtime, fmu=fmu)
    owner = owners.get(path.name)
    if owner is not None:
        e.build, e.version, e.python = owner.path.name, owner.version, owner.python
    else:                                  # an FMU's own record, where it has one
        m = re.search(r'<fmiModelDescription[^>]*\sversion="([^"]*)"',
                      _read_text(path / "modelDescription.xml", 4096))
        e.version = m.group(1) if m else None
        m = re.search(r"^version=(\S+)$", _read_text(path / "resources" /
                                                     "crane_cosim_python.cfg"), re.M)
        e.python = m.group(1) if m else None
    return e


def cache_entries(root: Path | None = None, in_use: Path | None = None) -> list[CacheEntry]:
    """Every folder of the cache ``root`` (default :func:`cache_root`): the build folders,
    the unpacked FMUs and SSPs, the partial folders; ``in_use`` (default: the folder of
    :func:`cached_ssp`) and the unpacks of its artefacts are marked in use. Newest use
    first within each kind."""
    root = Path(root) if root is not None else cache_root()
    in_use = Path(in_use) if in_use is not None else cached_ssp().parent
    builds, unpacked, partial = [], [], []
    here = (version(), python_version())
    if not root.is_dir():
        return []
    for base in (root, root / "unpacked"):
        if not base.is_dir():
            continue
        for d in sorted(base.iterdir()):
            if not d.is_dir() or d.is_symlink() or d == root / "unpacked":
                continue
            if _PARTIAL.search(d.name):
                partial.append(CacheEntry(d, "partial", _size(d), d.stat().st_mtime))
            elif base == root:
                builds.append(_build_entry(d))
            else:
                unpacked.append(d)
    owners: dict[str, CacheEntry] = {}
    for b in builds:
        b.current = (b.version, b.python) == here
        b.in_use = b.path == in_use
        for digest in b.digests:
            if digest not in owners or b.in_use:
                owners[digest] = b
    entries = [_unpacked_entry(d, owners) for d in unpacked]
    for e in entries:
        owner = owners.get(e.path.name)
        e.in_use = owner is not None and owner.in_use
        e.current = (e.version, e.python) == here
    order = lambda e: -e.last_use                           # noqa: E731
    return sorted(builds, key=order) + sorted(entries, key=order) + sorted(partial, key=order)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                        # another user's process: alive
        return True
    return True


def prune_plan(entries: list[CacheEntry], older_than: float | None = None,
               keep: int | None = None, now: float | None = None) -> list[CacheEntry]:
    """What ``crane-cosim cache prune`` removes of ``entries`` (docs/cli.md):

    * build folders: with ``older_than`` (days), those not used for longer; else, with
      ``keep``, all; else those of another crane-cosim version or Python than the running
      one. ``keep`` spares the ``keep`` most recently used of the build folders, the folder
      in use is never removed;
    * unpacked FMUs and SSPs: the unpacks of a removed build's artefacts and, with
      ``older_than``, any not used for longer; never an unpack of the build in use;
    * partial folders whose process is gone.
    """
    now = time.time() if now is None else now
    builds = [e for e in entries if e.kind == "build"]
    if older_than is not None:
        chosen = [b for b in builds if now - b.last_use > older_than * 86400]
    elif keep is not None:
        chosen = list(builds)
    else:
        chosen = [b for b in builds if not b.current]
    spared = {b.path for b in sorted(builds, key=lambda e: -e.last_use)[:keep or 0]}
    removed = [b for b in chosen if b.path not in spared and not b.in_use]
    gone = {b.path.name for b in removed}
    for e in entries:
        if e.kind == "unpacked" and not e.in_use and (
                e.build in gone or (older_than is not None
                                    and now - e.last_use > older_than * 86400)):
            removed.append(e)
        elif e.kind == "partial":
            m = _PARTIAL.search(e.path.name)
            if not _alive(int(m.group(2))):
                removed.append(e)
    return removed


def remove_entry(entry: CacheEntry) -> bool:
    """Remove the cache folder of ``entry`` under its lock (``<name>.lock``, taken without
    waiting: a folder being built or unpacked now is left, False), renamed aside first so
    no reader sees it half-removed. The (empty) lock file stays: removing it could let two
processes lock different files of the same name."""
    path = entry.path
    lock_path = path.with_name(path.name + ".lock")
    if entry.kind == "partial":
        shutil.rmtree(path, ignore_errors=True)
        return True
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        aside = path.with_name(f"{path.name}.old-{os.getpid()}")
        path.rename(aside)
        shutil.rmtree(aside, ignore_errors=True)
    return True
