"""The embedded Python runtime of a portable FMU: what ``resources/python/`` holds, collected
from the Python the build runs in (see ``native/README.md``, "Portable FMUs").

Layout (relative to the FMU's ``resources/``)::

    python/lib/libpython3.11.so.1.0           the interpreter (stripped, build prefix erased)
    python/lib/<dep>.so.N                     non-glibc libraries the runtime's extension
                                              modules need (libffi, libz, ...), preloaded
    python/lib/python311.zip                  the standard library, compiled (.pyc only),
                                              without tests, idlelib, tkinter, ensurepip, ...
    python/lib/python3.11/lib-dynload/*.so    the standard library's extension modules
    python/site-packages/numpy[, numpy.libs]  numpy of the build environment, without tests,
                                              typing stubs, headers, f2py; with .pyc files
                                              that are never revalidated (unchecked hash)

Nothing in it names the build machine: code objects carry relative file names, and the
build prefix compiled into libpython is overwritten with NUL bytes (the native layer always
sets the home and the module search path explicitly, so the compiled-in defaults are never
used). ``collect_runtime`` returns the files and the record lines the loader reads.
"""

from __future__ import annotations

import importlib._bootstrap_external as _bx
import io
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Runtime", "collect_runtime", "RUNTIME_DIR", "glibc_minimum", "STDLIB_EXCLUDED",
           "shared_library", "build_prefixes"]

#: the runtime's folder inside ``resources/``
RUNTIME_DIR = "python"

#: top-level standard-library names never bundled (tests, GUIs, installers, build tools, and
#: modules whose native libraries are not bundled)
STDLIB_EXCLUDED = frozenset({
    "test", "idlelib", "tkinter", "turtledemo", "turtle.py", "ensurepip", "lib2to3",
    "pydoc_data", "distutils", "venv", "site-packages", "dist-packages", "__pycache__",
    "sqlite3", "curses", "dbm", "__phello__", "msilib", "lib-dynload", "antigravity.py",
    "this.py", "_pydecimal.py", "pydoc.py",
})
#: extension modules of lib-dynload never bundled (tests; GUIs; OpenSSL, sqlite, readline,
#: curses, gdbm: hashlib falls back to its built-in hashes)
DYNLOAD_EXCLUDED = re.compile(
    r"^(_test|_xxtest|xx|_ctypes_test|_tkinter|_curses|readline|_dbm|_gdbm|nis|_ssl|"
    r"_hashlib|_sqlite3|_crypt|_lsprof|_testmultiphase|_testimportmultiple|ossaudiodev|"
    r"spwd|audioop|_decimal)")
#: numpy parts never bundled
NUMPY_EXCLUDED_DIRS = frozenset({"tests", "f2py", "_pyinstaller", "distutils", "doc",
                                 "include", "__pycache__", "lib" + os.sep + "tests"})
NUMPY_EXCLUDED_SUFFIXES = (".pyi", ".pxd", ".h", ".a", ".c", ".cpp", ".pyc", ".typed",
                           ".f", ".f90", ".pyf", ".txt", ".toml", ".cfg", ".ini")
#: libraries of glibc itself: never bundled (the FMU needs the host's)
_GLIBC = re.compile(r"^(libc|libm|libdl|libpthread|librt|libutil|libresolv|libnsl|"
                    r"libcrypt|ld-linux[-\w]*)\.so")


@dataclass
class Runtime:
    """The embedded runtime: ``files`` maps a path under ``resources/`` to its bytes."""
    python: str                      # "3.11"
    numpy: str
    files: dict[str, bytes] = field(default_factory=dict)
    record: list[str] = field(default_factory=list)   # lines of crane_cosim_python.cfg

    @property
    def size(self) -> int:
        return sum(len(b) for b in self.files.values())


def _strip(data: bytes, work: Path, name: str) -> bytes:
    """``strip --strip-unneeded`` a copy of a shared library (unchanged without strip)."""
    strip = shutil.which("strip")
    if not strip:
        return data
    p = work / name
    p.write_bytes(data)
    r = subprocess.run([strip, "--strip-unneeded", str(p)], capture_output=True, timeout=120)
    out = p.read_bytes() if r.returncode == 0 else data
    p.unlink()
    return out


def _erase(data: bytes, paths: list[str]) -> bytes:
    """Overwrite every occurrence of ``paths`` (UTF-8 and UTF-32, as compiled into C
    strings) with NUL bytes, keeping the length and the last path component: the linker
    merges string literals by their tails, so "3.11.7" (the version) may be the end of
    "/prefix/versions/3.11.7" and must survive."""
    for p in sorted({p.rstrip("/") for p in paths if p and len(p) > 1}, key=len,
                    reverse=True):
        head = p[: len(p) - len(os.path.basename(p))]
        for enc in ("utf-8", "utf-32-le"):
            b, k = p.encode(enc), len(head.encode(enc))
            data = data.replace(b, b"\0" * k + b[k:])
    return data


def _set_runpath(data: bytes, value: bytes = b"$ORIGIN") -> bytes:
    """An ELF64 shared library with its DT_RUNPATH / DT_RPATH string overwritten in place by
    ``value`` (NUL-padded; unchanged if shorter than ``value``): a build prefix there would
    name the build machine, an emptied one would search the current folder."""
    import struct

    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:     # ELF64 little endian
        return data
    out = bytearray(data)
    e_shoff, = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize)
                for i in range(e_shnum)]
    for sh in sections:
        if sh[1] != 6:                                                # SHT_DYNAMIC
            continue
        strtab = sections[sh[6]]                                      # sh_link: .dynstr
        for off in range(sh[4], sh[4] + sh[5], 16):
            tag, val = struct.unpack_from("<qQ", data, off)
            if tag in (15, 29):                                       # DT_RPATH, DT_RUNPATH
                at = strtab[4] + val
                end = data.index(b"\0", at)
                if end - at >= len(value):
                    out[at:end] = value + b"\0" * (end - at - len(value))
    return bytes(out)


def shared_library(data: bytes, work: Path, name: str, prefixes: list[str]) -> bytes:
    """A shared library as the FMU carries it: stripped, its run path ``$ORIGIN``, and the
    build prefixes erased from its strings."""
    return _erase(_set_runpath(_strip(data, work, name)), prefixes)


def build_prefixes() -> list[str]:
    """The paths of the build machine that must not appear in an FMU: this Python's
    installation and environment."""
    ps = [sys.base_prefix, sys.prefix, sys.exec_prefix, sys.base_exec_prefix]
    ps += [str(Path(p).resolve()) for p in ps]
    return sorted(set(ps))


def _libpython() -> Path:
    from .native import _libpython as find

    cv = sysconfig.get_config_var
    if not cv("Py_ENABLE_SHARED"):
        raise RuntimeError(
            f"the build Python ({sys.executable}) has no shared libpython (it was not "
            "configured with --enable-shared), so it cannot be embedded in a portable FMU: "
            "build with a shared Python, or use --host-python")
    p = find()
    if not p:
        raise RuntimeError(f"the shared libpython of {sys.executable} "
                           f"({cv('INSTSONAME')} in {cv('LIBDIR')}) is missing")
    return Path(p)


def _needed(path: Path) -> list[tuple[str, str]]:
    """(soname, resolved path) of the non-glibc libraries ``path`` needs (ldd)."""
    try:
        r = subprocess.run(["ldd", str(path)], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return []
    out = []
    for line in r.stdout.splitlines():
        m = re.match(r"\s*(\S+) => (\S+)", line)
        if m and not _GLIBC.match(m.group(1)) and "python" not in m.group(1) \
                and os.path.isfile(m.group(2)):
            out.append((m.group(1), m.group(2)))
    return out


def _pyc(source: bytes, filename: str) -> bytes:
    code = compile(source, filename, "exec", dont_inherit=True)
    return bytes(_bx._code_to_timestamp_pyc(code, 0, 0))


def _stdlib_zip(stdlib: Path) -> bytes:
    """The standard library's pure modules, compiled, in a zip (stored: the FMU's own zip
    compresses it; an uncompressed member imports faster)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for p in sorted(stdlib.rglob("*.py")):
            rel = p.relative_to(stdlib)
            if rel.parts[0] in STDLIB_EXCLUDED or rel.parts[0].startswith("config-") \
                    or rel.name.startswith("_sysconfigdata") \
                    or {"test", "tests", "idle_test"} & set(rel.parts[:-1]):
                continue
            name = rel.with_suffix(".pyc").as_posix()
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            z.writestr(info, _pyc(p.read_bytes(), f"<stdlib>/{rel.as_posix()}"))
    return buf.getvalue()


def _numpy_files(work: Path) -> tuple[str, dict[str, bytes], list[Path]]:
    """numpy's version, its files (``site-packages/...`` -> bytes: sources with unchecked-
    hash .pyc beside them) and its shared libraries (for the dependency scan)."""
    import numpy

    pkg = Path(numpy.__file__).resolve().parent
    site = pkg.parent
    files: dict[str, bytes] = {}
    libs: list[Path] = []
    roots = [pkg] + [d for d in (site / "numpy.libs",) if d.is_dir()]
    for root in roots:
        for p in sorted(root.rglob("*")):
            rel = p.relative_to(site)
            if not p.is_file() or set(rel.parts[1:-1]) & NUMPY_EXCLUDED_DIRS \
                    or p.name == "conftest.py" or p.name.endswith(NUMPY_EXCLUDED_SUFFIXES) \
                    or re.match(r"_(\w+_tests|simd)\.", p.name):
                continue
            data = p.read_bytes()
            key = f"site-packages/{rel.as_posix()}"
            files[key] = data
            if p.suffix == ".py":
                cache = Path(_bx.cache_from_source(rel.as_posix()))
                code = compile(data, rel.as_posix(), "exec", dont_inherit=True)
                files[f"site-packages/{cache.as_posix()}"] = bytes(
                    _bx._code_to_hash_pyc(code, _bx._imp.source_hash(
                        _bx._RAW_MAGIC_NUMBER, data), checked=False))
            elif ".so" in p.name:
                libs.append(p)
    return numpy.__version__, files, libs


def glibc_minimum(blobs) -> str:
    """The highest ``GLIBC_x.y`` symbol version named in the given ELF images: the oldest
    glibc they can run on ("" if none)."""
    best = (0, 0)
    for data in blobs:
        for m in re.finditer(rb"GLIBC_(\d+)\.(\d+)", data):
            best = max(best, (int(m.group(1)), int(m.group(2))))
    return f"{best[0]}.{best[1]}" if best != (0, 0) else ""


def collect_runtime(work: Path) -> Runtime:
    """Collect the embedded runtime from the running Python; raise RuntimeError (naming
    what is missing) when it cannot be embedded."""
    work.mkdir(parents=True, exist_ok=True)
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    tag = f"python{ver}"
    stdlib = Path(sysconfig.get_paths()["stdlib"])
    dynload = stdlib / "lib-dynload"
    if not (stdlib / "os.py").is_file() or not dynload.is_dir():
        raise RuntimeError(f"the build Python's standard library is incomplete "
                           f"(no {stdlib / 'os.py'} or {dynload})")
    prefixes = build_prefixes()
    lib = f"{RUNTIME_DIR}/lib"
    libpython = _libpython()
    rt_files: dict[str, bytes] = {}
    soname = sysconfig.get_config_var("INSTSONAME") or libpython.name
    rt_files[f"{lib}/{soname}"] = shared_library(libpython.read_bytes(), work, soname,
                                                 prefixes)
    rt_files[f"{lib}/python{sys.version_info.major}{sys.version_info.minor}.zip"] = \
        _stdlib_zip(stdlib)
    scanned = [libpython]
    for p in sorted(dynload.glob("*.so")):
        if DYNLOAD_EXCLUDED.match(p.name):
            continue
        rt_files[f"{lib}/{tag}/lib-dynload/{p.name}"] = shared_library(
            p.read_bytes(), work, p.name, prefixes)
        scanned.append(p)
    np_version, np_files, np_libs = _numpy_files(work)
    for k, v in np_files.items():
        rt_files[f"{RUNTIME_DIR}/{k}"] = v
    # non-glibc libraries of the interpreter and the standard library's extension modules
    # (numpy brings its own in numpy.libs, found through its RUNPATH)
    deps: dict[str, str] = {}
    todo = list(scanned)
    while todo:
        for name, path in _needed(todo.pop()):
            if name not in deps:
                deps[name] = path
                todo.append(Path(path))
    for name, path in deps.items():
        rt_files[f"{lib}/{name}"] = shared_library(Path(path).read_bytes(), work, name,
                                                   prefixes)
    del np_libs
    record = [
        "kind=portable",
        f"version={ver}",
        f"python={sys.version.split()[0]}",
        f"numpy={np_version}",
        f"libpython={lib}/{soname}",
        f"stdlib={lib}/python{sys.version_info.major}{sys.version_info.minor}.zip",
        f"stdlib={lib}/{tag}/lib-dynload",
        f"site={RUNTIME_DIR}/site-packages",
        f"home={RUNTIME_DIR}",
        # leaves first: a library is loaded after those it needs
        *[f"preload={lib}/{n}" for n in reversed(list(deps))],
    ]
    return Runtime(ver, np_version, rt_files, record)


def fmu_info(path) -> dict[str, str]:
    """What an FMU needs to run, read from the zip alone (nothing is loaded): its runtime
    kind, Python and numpy versions, sizes, the oldest glibc its linux64 binaries accept
    and how it runs in which host. Raises OSError, zipfile.BadZipFile or KeyError (not an
    FMU) with a message."""
    import xml.etree.ElementTree as ET

    path = Path(path)
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        if "modelDescription.xml" not in names:
            raise KeyError(f"{path} is not an FMU (no modelDescription.xml)")
        md = ET.fromstring(z.read("modelDescription.xml"))
        cs = md.find("CoSimulation")
        mid = cs.get("modelIdentifier") if cs is not None else "?"
        rec: dict[str, list[str]] = {}
        cfg = "resources/crane_cosim_python.cfg"
        if cfg in names:
            for line in z.read(cfg).decode().splitlines():
                if line and not line.startswith("#") and "=" in line:
                    k, _, v = line.partition("=")
                    rec.setdefault(k, []).append(v)
        elf = [n for n in names if n.startswith(("binaries/linux64/", "resources/"))
               and (n.endswith((".so", "-worker")) or ".so." in n)]
        glibc = glibc_minimum(z.read(n) for n in elf)
        unpacked = sum(i.file_size for i in z.infolist())
        runtime = sum(i.file_size for i in z.infolist()
                      if i.filename.startswith(f"resources/{RUNTIME_DIR}/"))
    one = lambda k, d="": rec.get(k, [d])[0]                       # noqa: E731
    kind = one("kind", "host-python" if rec else "")
    if not rec:
        kind = "stock pythonfmu binary (no native layer)"
    ver = one("version", "?")
    if kind == "portable":
        python = f"{one('python', ver)} (embedded)"
        numpy = f"{one('numpy', '?')} (embedded; a Python {ver} host's own numpy comes first)"
        mode = (f"in process in a C host (embedded runtime) and in a Python {ver} host (its "
                f"interpreter); out of process (a worker running the embedded runtime) in "
                f"any other Python")
    elif rec:
        python = f"{ver} (the host's; in a C host {one('libpython', '?')})"
        numpy = "the host's (not bundled)"
        mode = (f"in process in a Python {ver} host and in a C host (loads the recorded "
                f"libpython); out of process in any other Python (needs the recorded one)")
    else:
        python, numpy = "the host's", "the host's (not bundled)"
        mode = "in process in a Python host only (C hosts need LD_PRELOAD etc.)"
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    return {
        "file": str(path),
        "model": f"{md.get('modelName', '?')} (modelIdentifier {mid}, FMI "
                 f"{md.get('fmiVersion', '?')}, guid {md.get('guid', '?')})",
        "runtime": kind,
        "python": python,
        "numpy": numpy,
        "size": f"{path.stat().st_size / 1e6:.1f} MB zipped, {unpacked / 1e6:.1f} MB unpacked"
                + (f" (runtime {runtime / 1e6:.1f} MB)" if runtime else ""),
        "glibc": f">= {glibc} (linux64)" if glibc else "unknown",
        "mode": mode,
        "here": (f"Python {here}: " + ("in process" if ver == here or not rec
                                        else "out of process")),
    }
