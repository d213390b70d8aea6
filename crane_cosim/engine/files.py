"""File utilities of the master, one home each: atomic writes, zip rewriting, SSP bytes
and TOML input files.

* :func:`atomic_write` -- a temporary file beside the target, flushed and fsynced, renamed
  over it, the folder fsynced: a reader (or a crash) sees the old file or the new one,
  never a torn one;
* :func:`rewrite_zip` -- a zip (an FMU, an SSP) rewritten with members replaced and added,
  atomically;
* :func:`zip_bytes` -- a zip file's bytes, or a folder (an unpacked SSP) zipped in memory;
* :func:`check_stem`, :func:`writable_folder`, :func:`writable_file`, :func:`readable_file`
  -- a result name that stays inside its folder, an output folder and a file location
  checked (not made) before a run starts, an input file that exists, is a file and can be
  read, each problem one line naming the option;
* :func:`read_toml` and :class:`SpecError` -- a TOML input file (a sweep or calibration spec,
  a fault schedule) read into a dict; every problem one line naming the file and, where
  there is one, the line (TOML syntax) or the key (:meth:`SpecError.at`).
"""

from __future__ import annotations

import io
import os
import sys
import time
import zipfile
from pathlib import Path
from typing import IO, Callable

__all__ = ["atomic_write", "rewrite_zip", "zip_bytes", "read_toml", "read_spec",
           "read_spec_table", "SpecError",
           "check_stem", "writable_folder", "writable_file", "readable_file"]


def atomic_write(path: str | Path, data: bytes | Callable[[IO[bytes]], object]) -> None:
    """Write ``data`` (bytes, or a function that writes into the open binary file) to
    ``path`` atomically and durably (see the module docstring). On any error the temporary
    file is removed and ``path`` is untouched."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        fd = os.open(path.parent if str(path.parent) else ".", os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:                                  # a folder that cannot be fsynced
        pass


def rewrite_zip(zip_path: str | Path | IO[bytes], replace: dict[str, bytes] | None = None,
                add: dict[str, bytes] | None = None, dest: str | Path | None = None) -> Path:
    """Rewrite the zip ``zip_path`` (a path or an open binary file) into ``dest`` (default:
    ``zip_path`` itself, atomically) with the members in ``replace`` changed (each must
    exist: ``RuntimeError`` otherwise, nothing written) and those in ``add`` appended,
    replacing members of the same name (shared libraries and the worker program get mode
    755, others 644). Every member is deflated. Returns ``dest``."""
    replace, add = replace or {}, add or {}
    if dest is None:
        if not isinstance(zip_path, (str, Path)):
            raise TypeError("rewrite_zip: give dest when the zip is not a path")
        dest = zip_path
    dest = Path(dest)
    missing = set(replace)
    label = Path(zip_path).name if isinstance(zip_path, (str, Path)) else "the zip"

    def write(f) -> None:
        with zipfile.ZipFile(zip_path) as zin, \
                zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                if item.filename in replace:
                    missing.discard(item.filename)
                    zout.writestr(item, replace[item.filename], zipfile.ZIP_DEFLATED)
                elif item.filename not in add:
                    zout.writestr(item, zin.read(item.filename), zipfile.ZIP_DEFLATED)
            if missing:
                raise RuntimeError(f"{label} has no member(s) {sorted(missing)}")
            for name, data in add.items():
                info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
                executable = name.endswith((".so", "-worker")) or ".so." in name
                info.external_attr = (0o755 if executable else 0o644) << 16
                zout.writestr(info, data, zipfile.ZIP_DEFLATED)

    atomic_write(dest, write)
    return dest


def zip_bytes(path: str | Path, root: str | Path | None = None) -> bytes:
    """The bytes of the zip ``path``; if ``path`` is a folder (an unpacked SSP), the files
    under ``root`` (default ``path``) zipped in memory, in sorted order."""
    path = Path(path)
    if path.is_file():
        return path.read_bytes()
    root = Path(root) if root is not None else path
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(root.rglob("*")):
            if f.is_file():
                z.write(f, f.relative_to(root).as_posix())
    return buf.getvalue()


class SpecError(ValueError):
    """A bad input file (a spec, a schedule): ``str()`` is one line naming the file and the
    line or the key."""

    @classmethod
    def at(cls, where: str, key, msg: str) -> "SpecError":
        """The error for ``key`` of the file (or entry) ``where``: ``where: key: msg``."""
        return cls(f"{where}: {key}: {msg}")


def _tomllib(error: type[SpecError]):
    if sys.version_info >= (3, 11):
        import tomllib
    else:                                          # pragma: no cover - Python 3.10
        try:
            import tomli as tomllib
        except ImportError:
            raise error("reading TOML files on Python 3.10 needs tomli: "
                        "pip install tomli") from None
    return tomllib


def read_toml(path: str | Path, error: type[SpecError] = SpecError) -> dict:
    """The TOML file ``path`` as a dict; ``error`` (a :class:`SpecError`, or a subclass the
    caller names its own problems with) if it cannot be read, is not UTF-8 or not valid
    TOML (the message names the file, and tomllib's line and column)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    try:
        return _tomllib(error).loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise error(f"{path}: not a UTF-8 TOML file") from None
    except SpecError:
        raise
    except Exception as e:  # noqa: BLE001 - tomllib.TOMLDecodeError (or tomli's)
        raise error(f"{path}: not valid TOML ({' '.join(str(e).split())})") from None


def read_spec(source: str | Path | dict, name: str | None = None,
              error: type[SpecError] = SpecError) -> tuple[dict, Path | None, str]:
    """``(data, path, where)`` of a spec given as a TOML file or an already-parsed dict:
    ``path`` is None for a dict, ``where`` what its errors name (the file, else ``name`` or
    ``"spec"``)."""
    if isinstance(source, dict):
        return source, None, name or "spec"
    path = Path(source)
    return read_toml(path, error), path, str(path)


def read_spec_table(source: str | Path | dict, name: str | None, top: set[str],
                    strings: tuple[str, ...], default: str):
    """The common start of a spec's parse: ``(data, path, err, spec name)`` -- the table
    (:func:`read_spec`), ``err(key, msg)`` making the :class:`SpecError` that names the file
    and the key; refused here: a key not in ``top``, a key of ``strings`` that is not a
    non-empty string. The spec's name is its ``name`` key, else ``name``, else the file's
    stem, else ``default``."""
    data, path, where = read_spec(source, name)

    def err(key, msg):
        return SpecError.at(where, key, msg)

    unknown = sorted(set(data) - top)
    if unknown:
        raise err(unknown[0], f"unknown key; valid: {sorted(top)}")
    for key in strings:
        if key in data and not (isinstance(data[key], str) and data[key].strip()):
            raise err(key, f"must be a non-empty string, got {data[key]!r}")
    return data, path, err, str(data.get("name") or name or (path.stem if path else default))


def check_stem(name: str, what: str) -> str:
    """``name`` if it is a plain file stem (letters, digits, ``-``, ``_``, ``.``; not
    starting with ``.``): it then names a file inside its folder, never one outside it
    (``../x``, ``/abs/x``). ValueError naming ``what`` otherwise."""
    if (not isinstance(name, str) or not name or name.startswith(".")
            or not all(c.isalnum() or c in "-_." for c in name)):
        raise ValueError(f"{what} {name!r}: a result name is letters, digits, '-', '_' and "
                         "'.' (not starting with '.'): it names files inside the output "
                         "folder")
    return name


def writable_folder(path: str | Path, what: str) -> Path:
    """``path`` as an output folder, checked and not made (nothing is written before a run
    starts): refused in one line naming ``what`` if it is a file, if a part of it is a
    file, or if it (or, when missing, the nearest folder above it that exists) is not
    writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path}: not a folder")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ValueError(f"{what} {path}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path}: not writable" + ("" if probe == path else
                                                          f" ({probe} is not)"))
    return path


def writable_file(path: str | Path, what: str) -> Path:
    """``path`` as a file to be written later (a checkpoint): its folder exists and is
    writable and it is not a folder; refused in one line naming ``what`` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a folder; give a file name")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        if folder.exists():
            raise ValueError(f"{what} {path}: {folder} is not a folder")
        raise ValueError(f"{what} {path}: no folder {folder}")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists()
                                                     and not os.access(path, os.W_OK)):
        raise ValueError(f"{what} {path}: not writable")
    return path


def readable_file(path: str | Path, what: str) -> Path:
    """``path`` as an input file: it exists, is a file (not a folder) and can be opened for
    reading; refused in one line naming ``what`` otherwise (what the file holds is for its
    reader to check)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{what} {path}: no such file")
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a folder, not a file")
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        raise ValueError(f"{what} {path}: cannot read ({e.strerror})") from None
    return path
