"""FMUs unpacked once per content, in the user cache, and reused by every later run.

:func:`unpacked_fmu` returns the folder an FMU is unpacked in:
``<cache>/unpacked/<BLAKE2b of the FMU file>/`` (``<cache>`` is :func:`cache_root`). The
folder is made under an exclusive ``flock`` on ``<hash>.lock``, into a temporary folder
renamed into place, with ``.crane-cosim-manifest.json`` -- every unpacked file's size and
BLAKE2b hash -- written last. On every use the manifest is checked against the files (sizes,
then hashes): a folder without a manifest, or with a missing, truncated or altered file, is
never used; it is unpacked anew. (BLAKE2b, not SHA-256: the same strength, and about 1.6
times as fast here, where every run hashes every unpacked file.) An SSP package goes the
same way (:mod:`.system`). Files an FMU writes into its folder when it runs (bytecode
caches) are not in the manifest and do not matter. Every use sets the folder's modification
time (:func:`touch`): its last use, which ``crane-cosim cache list`` shows.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path

__all__ = ["cache_root", "unpacked_fmu", "file_digest", "touch", "MANIFEST"]

#: the manifest of an unpacked FMU, written last
MANIFEST = ".crane-cosim-manifest.json"
_CHUNK = 1 << 20


def cache_root() -> Path:
    """The user cache: ``$CRANE_COSIM_CACHE`` if set, else ``$XDG_CACHE_HOME/crane-cosim``,
    else ``~/.cache/crane-cosim``."""
    env = os.environ.get("CRANE_COSIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "crane-cosim"


def _hash():
    return hashlib.blake2b(digest_size=20)


#: files this process found intact in a checked unpack: path -> (size, mtime_ns, digest);
#: an FMU inside an unpacked SSP is then keyed without hashing it a second time
_CHECKED: dict[str, tuple[int, int, str]] = {}


def file_digest(path) -> str:
    st = os.stat(path)
    known = _CHECKED.get(os.path.abspath(path))
    if known and known[:2] == (st.st_size, st.st_mtime_ns):
        return known[2]
    h = _hash()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _valid(folder: Path) -> bool:
    """Whether ``folder`` holds a complete, undamaged unpack (its manifest's files, each of
    the recorded size and hash)."""
    try:
        entries = json.loads((folder / MANIFEST).read_text())["files"]
        stats = {}
        for rel, (size, _) in entries.items():
            stats[rel] = st = os.stat(folder / rel)
            if st.st_size != size:
                return False
        for rel, (size, digest) in entries.items():
            path = os.path.abspath(folder / rel)
            _CHECKED.pop(path, None)
            if file_digest(path) != digest:
                return False
            _CHECKED[path] = (size, stats[rel].st_mtime_ns, digest)
        return True
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _unpack(fmu: Path, target: Path) -> None:
    """Unpack ``fmu`` into the new folder ``target`` (modes kept), manifest last."""
    files = {}
    with zipfile.ZipFile(fmu) as z:
        for info in z.infolist():
            name = info.filename
            if name.startswith("/") or ".." in Path(name).parts or "\\" in name:
                raise zipfile.BadZipFile(f"illegal member name {name!r}")
            if name.endswith("/"):
                continue
            dst = target / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            h = _hash()
            size = 0
            with z.open(info) as src, open(dst, "wb") as out:
                while chunk := src.read(_CHUNK):
                    h.update(chunk)
                    size += len(chunk)
                    out.write(chunk)
            mode = (info.external_attr >> 16) & 0o777
            if mode:
                os.chmod(dst, mode | 0o400)
            files[name] = [size, h.hexdigest()]
    tmp = target / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"fmu": fmu.name, "files": files}, indent=0))
    tmp.replace(target / MANIFEST)


def touch(folder: Path) -> None:
    """Record a use of the cache folder ``folder``: its modification time is set to now
    (``crane-cosim cache list`` shows it as the last use; ``cache prune --older-than``
    reads it). One system call; a read-only cache is left as it is."""
    try:
        os.utime(folder)
    except OSError:
        pass


def unpacked_fmu(fmu_path, root: Path | None = None) -> Path:
    """The folder ``fmu_path`` is unpacked in, keyed by its content (unpacked now if no
    valid unpack of that content exists). Raises ``zipfile.BadZipFile``/``OSError`` for a
    file that cannot be unpacked."""
    fmu = Path(fmu_path)
    base = (root or cache_root()) / "unpacked"
    folder = base / file_digest(fmu)
    if _valid(folder):
        touch(folder)
        return folder
    base.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if _valid(folder):                        # unpacked by another process meanwhile
            touch(folder)
            return folder
        tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            tmp.mkdir()
            _unpack(fmu, tmp)
            if folder.exists():                   # damaged or incomplete: made anew
                old = folder.with_name(f"{folder.name}.old-{os.getpid()}")
                folder.rename(old)
                shutil.rmtree(old, ignore_errors=True)
            tmp.rename(folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return folder
