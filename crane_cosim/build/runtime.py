"""The embedded Python runtime of a portable FMU: what ``resources/python/`` holds, collected
from the Python the build runs in (see ``native/README.md``, "Portable FMUs").

Layout (relative to the FMU's ``resources/``)::

    python/lib/libpython3.11.so.1.0           the interpreter (stripped, build prefix erased)
    python/lib/<dep>.so.N                     non-glibc libraries the runtime's extension
                                              modules need (libffi, libz, ...), preloaded
    python/lib/python311.zip                  the standard-library modules the FMU imports,
                                              compiled (.pyc only)
    python/lib/python3.11/lib-dynload/*.so    the extension modules among them
    python/site-packages/<pkg>[, <pkg>.libs]  third-party packages the FMU imports (numpy,
                                              if its code imports numpy), without tests,
                                              typing stubs, headers; with .pyc files that
                                              are never revalidated (unchecked hash)

What an FMU imports is found, not listed (:func:`discover_modules`): its slave is run
through an FMI life cycle in a fresh, isolated interpreter (``-I -S -X frozen_modules=off``)
and every module loaded there is recorded: the interpreter's start-up modules, the slave's
imports and theirs. The same process also imports the standard-library modules named by
any import statement of the FMU's own code (also those inside functions, on paths the life
cycle did not take, e.g. error paths) and by the native layer's C sources, with what they
import in turn. Third-party packages are carried only when the life cycle loaded them (a
lazy ``scipy`` import of a test helper is not). Each FMU carries its own set.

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
import zlib
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Runtime", "Found", "discover_modules", "collect_runtime", "RUNTIME_DIR",
           "glibc_minimum", "STDLIB_EXCLUDED", "shared_library", "build_prefixes"]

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
    numpy: str                       # "none" when the FMU does not import numpy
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


#: standard-library packages carried whole: their modules are imported by computed names
#: (``encodings``: the codec of the host's locale, unknown until the FMU runs there)
WHOLE_PACKAGES = ("encodings",)

#: the FMI life cycle the discovery runs the slave through, in a fresh interpreter (the
#: calls the native layer makes, fmi2_python.c), then the imports of the standard-library
#: modules named in ``extra``: argv = resources, module, class, extra (JSON), site dirs
_TRACE = r"""
import importlib, json, sys
resources, module, cls_name, extra = sys.argv[1:5]
sys.path[:0] = [resources]
sys.path += sys.argv[5:]
errors = []
def attempt(what, f, *a):
    try:
        return f(*a)
    except Exception as e:
        errors.append(f"{what}: {type(e).__name__}: {e}")
s = getattr(importlib.import_module(module), cls_name)(
    instance_name="discovery", resources=resources, visible=False)
kinds = {}
for v in s.vars.values():
    kinds.setdefault(type(v).__name__.lower(), []).append(v.value_reference)
attempt("setup_experiment", s.setup_experiment, 0.0, None, None)
attempt("enter_initialization_mode", s.enter_initialization_mode)
attempt("exit_initialization_mode", s.exit_initialization_mode)
for k in range(3):
    attempt("do_step", s.do_step, 0.01 * k, 0.01)
for kind, vrs in kinds.items():
    values = attempt("get_" + kind, getattr(s, "get_" + kind), vrs)
st = attempt("_get_fmu_state", s._get_fmu_state)
data = attempt("_fmu_state_to_bytes", s._fmu_state_to_bytes, st)
st = attempt("_fmu_state_from_bytes", s._fmu_state_from_bytes, data)
attempt("_set_fmu_state", s._set_fmu_state, st)
attempt("do_step", s.do_step, 0.03, 0.01)
attempt("terminate", s.terminate)
traced = len(sys.modules)
for name in json.loads(extra):
    if name.split(".")[0] in sys.stdlib_module_names:
        try:
            importlib.import_module(name)
        except Exception:
            pass
mods = {n: getattr(m, "__file__", None) for n, m in list(sys.modules.items())}
print(json.dumps({"modules": mods, "traced": traced, "errors": errors}))
"""


@dataclass
class Found:
    """What an FMU's code imports: standard-library files (relative to the standard
    library folder), extension modules of lib-dynload, third-party top-level packages."""
    stdlib: set[str] = field(default_factory=set)
    dynload: set[str] = field(default_factory=set)
    packages: set[str] = field(default_factory=set)
    traced: int = 0                  # modules the life cycle loaded
    errors: list[str] = field(default_factory=list)


def _native_imports() -> list[str]:
    """The modules the native layer imports from C (``PyImport_ImportModule("...")``)."""
    from .sources import NATIVE_SOURCE

    names: list[str] = []
    for c in sorted(NATIVE_SOURCE.glob("*.c")):
        names += re.findall(r'PyImport_ImportModule\("([\w.]+)"\)', c.read_text())
    return sorted(set(names))


def _named_imports(folder: Path) -> list[str]:
    """Every absolute module name an import statement of a ``.py`` file under ``folder``
    names (module level or inside functions); ``from a import b`` names ``a`` and ``a.b``."""
    import ast

    names: set[str] = set()
    for py in sorted(folder.rglob("*.py")):
        if RUNTIME_DIR in py.relative_to(folder).parts[:1]:
            continue
        try:
            tree = ast.parse(py.read_bytes(), str(py))
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names.add(node.module)
                names.update(f"{node.module}.{a.name}" for a in node.names if a.name != "*")
    return sorted(names)


def _classify(found: Found, files, stdlib: Path, resources: Path) -> None:
    """Sort module files into the standard library, lib-dynload and third-party packages;
    the FMU's own files (under ``resources``) and built-in modules need nothing."""
    dynload = stdlib / "lib-dynload"
    sites = [Path(p).resolve() for p in {sysconfig.get_paths()["purelib"],
                                         sysconfig.get_paths()["platlib"]}]
    for f in files:
        if not f:
            continue
        f = Path(f).resolve()
        if f.is_relative_to(resources):
            continue
        site = next((s for s in sites if f.is_relative_to(s)), None)
        if f.parent == dynload:
            found.dynload.add(f.name)
        elif site is not None:
            top = f.relative_to(site).parts[0]
            found.packages.add(top[:-3] if top.endswith(".py") else top)
        elif f.is_relative_to(stdlib) and f.suffix == ".py":
            found.stdlib.add(f.relative_to(stdlib).as_posix())


def discover_modules(resources: Path, module: str, cls_name: str) -> Found:
    """Every module an FMU whose ``resources/`` folder is ``resources`` needs beyond its own
    files, found in a fresh isolated interpreter: the start-up modules, what an FMI life
    cycle of its slave ``module.cls_name`` loads, and the standard-library modules its
    code's import statements and the native layer name, with their imports."""
    import json

    resources = resources.resolve()
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    sites = list(dict.fromkeys([sysconfig.get_paths()["purelib"],
                                sysconfig.get_paths()["platlib"]]))
    extra = sorted(set(_named_imports(resources)) | set(_native_imports()))
    r = subprocess.run([sys.executable, "-I", "-S", "-X", "frozen_modules=off", "-c", _TRACE,
                        str(resources), module, cls_name, json.dumps(extra), *sites],
                       capture_output=True, text=True, timeout=300, cwd=resources)
    if r.returncode != 0:
        raise RuntimeError(f"tracing the imports of {module}.{cls_name} failed:\n"
                           f"{r.stderr.strip()[-2000:]}")
    traced = json.loads(r.stdout.strip().splitlines()[-1])
    found = Found(traced=traced["traced"], errors=traced["errors"])
    _classify(found, traced["modules"].values(), stdlib, resources)
    # packages whose modules are imported by a computed name, whole: the codec of the host's
    # locale (the file-system encoding at start-up, any text I/O) is looked up by name
    for pkg in WHOLE_PACKAGES:
        found.stdlib.update(p.relative_to(stdlib).as_posix()
                            for p in sorted((stdlib / pkg).rglob("*.py")))
    return found


def _stdlib_zip(stdlib: Path, files) -> bytes:
    """The standard library's modules ``files`` (relative paths), compiled, in a zip (stored:
    the FMU's own zip compresses it; an uncompressed member imports faster)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        for rel in sorted(files):
            info = zipfile.ZipInfo(str(Path(rel).with_suffix(".pyc")),
                                   date_time=(1980, 1, 1, 0, 0, 0))
            z.writestr(info, _pyc((stdlib / rel).read_bytes(), f"<stdlib>/{rel}"))
    return buf.getvalue()


def _package_files(name: str) -> tuple[str, dict[str, bytes]]:
    """A third-party package's version and files (``site-packages/...`` -> bytes: sources
    with unchecked-hash .pyc beside them, its ``<name>.libs`` folder of shared libraries),
    without tests, stubs, headers and build tools."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    site = next(Path(p) for p in dict.fromkeys([sysconfig.get_paths()["purelib"],
                                                sysconfig.get_paths()["platlib"]])
                if (Path(p) / name).exists() or (Path(p) / f"{name}.py").exists())
    try:
        ver = installed(name)
    except PackageNotFoundError:
        ver = "?"
    files: dict[str, bytes] = {}
    roots = [d for d in (site / name, site / f"{name}.libs") if d.is_dir()] or \
        [site / f"{name}.py"]
    for root in roots:
        for p in sorted(root.rglob("*")) if root.is_dir() else [root]:
            rel = p.relative_to(site)
            if not p.is_file() or set(rel.parts[1:-1]) & NUMPY_EXCLUDED_DIRS \
                    or p.name == "conftest.py" or p.name.endswith(NUMPY_EXCLUDED_SUFFIXES) \
                    or re.match(r"_(\w+_tests|simd)\.", p.name):
                continue
            data = p.read_bytes()
            files[f"site-packages/{rel.as_posix()}"] = data
            if p.suffix == ".py":
                cache = Path(_bx.cache_from_source(rel.as_posix()))
                code = compile(data, rel.as_posix(), "exec", dont_inherit=True)
                files[f"site-packages/{cache.as_posix()}"] = bytes(
                    _bx._code_to_hash_pyc(code, _bx._imp.source_hash(
                        _bx._RAW_MAGIC_NUMBER, data), checked=False))
    return ver, files


def glibc_minimum(blobs) -> str:
    """The highest ``GLIBC_x.y`` symbol version named in the given ELF images: the oldest
    glibc they can run on ("" if none)."""
    best = (0, 0)
    for data in blobs:
        for m in re.finditer(rb"GLIBC_(\d+)\.(\d+)", data):
            best = max(best, (int(m.group(1)), int(m.group(2))))
    return f"{best[0]}.{best[1]}" if best != (0, 0) else ""


#: shared libraries already stripped and erased in this process (path -> bytes): the
#: runtimes of the two FMUs share the interpreter and most extension modules
_LIBS: dict[str, bytes] = {}


def _library(path: Path, work: Path, name: str, prefixes: list[str]) -> bytes:
    key = str(path)
    if key not in _LIBS:
        _LIBS[key] = shared_library(path.read_bytes(), work, name, prefixes)
    return _LIBS[key]


def check_embeddable() -> None:
    """Raise RuntimeError (naming what is missing) when this Python cannot be embedded."""
    stdlib = Path(sysconfig.get_paths()["stdlib"])
    if not (stdlib / "os.py").is_file() or not (stdlib / "lib-dynload").is_dir():
        raise RuntimeError(f"the build Python's standard library is incomplete "
                           f"(no {stdlib / 'os.py'} or {stdlib / 'lib-dynload'})")
    _libpython()


def collect_runtime(work: Path, found: Found) -> Runtime:
    """Collect the embedded runtime of one FMU from the running Python: the interpreter and
    what ``found`` (:func:`discover_modules`) names; raise RuntimeError (naming what is
    missing) when it cannot be embedded."""
    check_embeddable()
    work.mkdir(parents=True, exist_ok=True)
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    tag = f"python{ver}"
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    dynload = stdlib / "lib-dynload"
    prefixes = build_prefixes()
    lib = f"{RUNTIME_DIR}/lib"
    libpython = _libpython()
    rt_files: dict[str, bytes] = {}
    soname = sysconfig.get_config_var("INSTSONAME") or libpython.name
    rt_files[f"{lib}/{soname}"] = _library(libpython, work, soname, prefixes)
    rt_files[f"{lib}/python{sys.version_info.major}{sys.version_info.minor}.zip"] = \
        _stdlib_zip(stdlib, found.stdlib)
    scanned = [libpython]
    for name in sorted(found.dynload):
        p = dynload / name
        rt_files[f"{lib}/{tag}/lib-dynload/{name}"] = _library(p, work, name, prefixes)
        scanned.append(p)
    versions = {}
    for pkg in sorted(found.packages):
        versions[pkg], files = _package_files(pkg)
        for k, v in files.items():
            rt_files[f"{RUNTIME_DIR}/{k}"] = v
    # non-glibc libraries of the interpreter and the carried extension modules (numpy
    # brings its own in numpy.libs, found through its RUNPATH)
    deps: dict[str, str] = {}
    todo = list(scanned)
    while todo:
        for name, path in _needed(todo.pop()):
            if name not in deps:
                deps[name] = path
                todo.append(Path(path))
    for name, path in deps.items():
        rt_files[f"{lib}/{name}"] = _library(Path(path), work, name, prefixes)
    np_version = versions.get("numpy", "none")
    record = [
        "kind=portable",
        f"version={ver}",
        f"python={sys.version.split()[0]}",
        f"numpy={np_version}",
        *[f"package={k}=={v}" for k, v in versions.items()],
        f"libpython={lib}/{soname}",
        f"stdlib={lib}/python{sys.version_info.major}{sys.version_info.minor}.zip",
        f"stdlib={lib}/{tag}/lib-dynload",
        # (a site folder only when packages are carried: the loader checks every path)
        *([f"site={RUNTIME_DIR}/site-packages"] if versions else []),
        f"home={RUNTIME_DIR}",
        # leaves first: a library is loaded after those it needs
        *[f"preload={lib}/{n}" for n in reversed(list(deps))],
        # the manifest the loader checks before it loads anything (ccn_loader.c
        # check_manifest): every file with its size and CRC-32 (zlib's, as a zip's)
        *[f"file={len(data)} {zlib.crc32(data):08x} {rel}"
          for rel, data in sorted(rt_files.items())],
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
        platform = ("x86_64-linux" if md.get("fmiVersion", "").startswith("3.")   # FMI 3.0
                    else "linux64")
        elf = [n for n in names if n.startswith((f"binaries/{platform}/", "resources/"))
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
        numpy = (f"{one('numpy', '?')} (embedded; a Python {ver} host's own numpy comes first)"
                 if one("numpy", "?") != "none" else "none (the FMU's code imports no numpy)")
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
                 f"{md.get('fmiVersion', '?')}, guid "
                 f"{md.get('guid', md.get('instantiationToken', '?'))})",
        "runtime": kind,
        "python": python,
        "numpy": numpy,
        "size": f"{path.stat().st_size / 1e6:.1f} MB zipped, {unpacked / 1e6:.1f} MB unpacked"
                + (f" (runtime {runtime / 1e6:.1f} MB)" if runtime else ""),
        "glibc": f">= {glibc} ({platform})" if glibc else "unknown",
        "mode": mode,
        "here": (f"Python {here}: " + ("in process" if ver == here or not rec
                                        else "out of process")),
    }
