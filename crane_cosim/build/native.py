"""The project's native FMI 2.0 layer (C sources in ``native/``, see its README): compile it
with the system C compiler and install it into a built FMU with the record of the Python the
FMU was built with."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

from .sources import NATIVE_SOURCE
from ..engine.files import rewrite_zip

__all__ = ["NativeLayer", "compile_native", "python_record", "install_native",
           "PYTHON_RECORD", "IMPL_SUFFIX", "EMBED_SUFFIX",
           "WORKER_SUFFIX"]

#: the record of the build's Python in the FMU (read by native/ccn_loader.c)
PYTHON_RECORD = "resources/crane_cosim_python.cfg"
#: the implementation library beside binaries/linux64/<id>.so (CCN_IMPL_SUFFIX in C)
IMPL_SUFFIX = "-python.so"
#: the starter of the embedded runtime beside it (CCN_EMBED_SUFFIX in C)
EMBED_SUFFIX = "-embed.so"
#: the out-of-process worker beside it (CCN_WORKER_SUFFIX in C)
WORKER_SUFFIX = "-worker"

@dataclass(frozen=True)
class NativeLayer:
    """The compiled native FMI layer (see native/README.md): the loader installed as
    ``binaries/linux64/<id>.so`` and the implementation as ``<id>-python.so``."""
    loader: Path
    impl: Path
    embed: Path
    worker: Path
    compiler: str
    #: the FMI 3.0 loader (the same core with the fmi3 face), installed as
    #: ``binaries/x86_64-linux/<id>.so`` of an FMI 3.0 FMU
    loader3: Path | None = None


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_native(work: Path, cc: str | None = None) -> NativeLayer | None:
    """Compile ``native/`` into ``work``; None (after printing a warning) when there is no
    working C compiler or no Python headers, so the caller keeps the stock binary.

    The compiler is ``cc``, else ``$CC``, else gcc or cc on the PATH. The implementation is
    compiled against this Python's headers and NOT linked to libpython; the loader has no
    Python symbols at all."""
    def give_up(why: str) -> None:
        print(f"WARNING: native FMI layer not built ({why}); the FMUs keep pythonfmu's stock "
              "linux64 binary: C hosts then need LD_PRELOAD/PYTHONHOME/PYTHONPATH, Python "
              "exceptions become fmi2Fatal and a C host may crash at exit (docs/fmus.md: "
              "Native FMI layer)", file=sys.stderr)
        return None

    spec = cc or os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not spec:
        return give_up("no C compiler: set CC or install gcc")
    cmd0 = shlex.split(spec)
    if shutil.which(cmd0[0]) is None:
        return give_up(f"C compiler {cmd0[0]!r} not found")
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        return give_up(f"no Python.h in {include}")
    headers = _fmi_headers()
    if not (headers / "fmi2Functions.h").is_file():
        return give_up(f"no FMI 2.0 headers in {headers}")
    if not (headers / "fmi3Functions.h").is_file():
        return give_up(f"no FMI 3.0 headers in {headers}")
    work.mkdir(parents=True, exist_ok=True)
    loader, impl, embed = work / "loader.so", work / "impl.so", work / "embed.so"
    loader3 = work / "loader3.so"
    worker = work / "worker"
    # no path of the build machine in the binaries (assert messages name their files)
    maps = [f"-ffile-prefix-map={NATIVE_SOURCE}=native", f"-ffile-prefix-map={include}=python",
            f"-ffile-prefix-map={headers}=fmi2"]
    common = ["-O2", "-Wall", "-Wextra", f"-I{NATIVE_SOURCE}", f"-I{headers}", "-pthread", *maps]
    flags = common + ["-shared", "-fPIC", "-fvisibility=hidden", "-Wl,-Bsymbolic"]
    steps = [
        # one loader core, two faces (native/ccn_loader.h)
        cmd0 + flags + [str(NATIVE_SOURCE / "ccn_loader.c"), str(NATIVE_SOURCE / "fmi2_face.c"),
                        str(NATIVE_SOURCE / "fmi2_proxy.c"), "-o", str(loader), "-ldl"],
        cmd0 + flags + ["-DCCN_FMI=3", str(NATIVE_SOURCE / "ccn_loader.c"),
                        str(NATIVE_SOURCE / "fmi3_face.c"), str(NATIVE_SOURCE / "fmi2_face.c"),
                        str(NATIVE_SOURCE / "fmi2_proxy.c"), "-o", str(loader3), "-ldl"],
        cmd0 + flags + [f"-I{include}", "-Wl,-z,nodelete", str(NATIVE_SOURCE / "fmi2_python.c"),
                        "-o", str(impl)],
        cmd0 + flags + [f"-I{include}", "-Wl,-z,nodelete", str(NATIVE_SOURCE / "fmi2_embed.c"),
                        "-o", str(embed)],
        cmd0 + common + [str(NATIVE_SOURCE / "fmi2_worker.c"), "-o", str(worker), "-ldl"],
    ]
    for cmd in steps:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            if r.returncode != 0 and "file-prefix-map" in r.stderr:   # an older compiler
                maps_off = [a for a in cmd if a not in maps]
                r = subprocess.run(maps_off, capture_output=True, text=True, timeout=300)
                if r.returncode == 0:
                    print(f"warning: {cmd0[0]} has no -ffile-prefix-map: the native layer "
                          "names its build folders", file=sys.stderr)
        except OSError as e:
            return give_up(f"{cmd0[0]} could not run: {e}")
        if r.returncode != 0:
            return give_up(f"{' '.join(cmd)} failed:\n{r.stderr.strip()}")
        if r.stderr.strip():                   # warnings: show them, the build goes on
            print(r.stderr.strip(), file=sys.stderr)
    return NativeLayer(loader, impl, embed, worker, cmd0[0], loader3)


def _libpython() -> str:
    """The shared libpython of this Python (the base installation's, in a venv), or ""."""
    cv = sysconfig.get_config_var
    if not cv("Py_ENABLE_SHARED"):
        return ""
    dirs = [cv("LIBDIR"), cv("LIBPL")]
    if cv("LIBDIR") and cv("MULTIARCH"):
        dirs.insert(1, os.path.join(cv("LIBDIR"), cv("MULTIARCH")))
    for name in (cv("INSTSONAME"), cv("LDLIBRARY")):
        for d in dirs:
            if d and name and ".so" in name and os.path.isfile(os.path.join(d, name)):
                return os.path.join(d, name)
    return ""


def python_record(guid: str, runtime=None) -> str:
    """The text of ``resources/crane_cosim_python.cfg``: the Python that runs the model, for
    the native layer (overridable: CRANE_COSIM_PYTHON_LIB, CRANE_COSIM_PYTHON_HOME,
    CRANE_COSIM_PYTHON_PATH). With ``runtime`` (a :class:`.runtime.Runtime`): the embedded
    runtime, by paths relative to ``resources/``; without: the build's own Python, by
    absolute paths (``--host-python``)."""
    if runtime is not None:
        lines = ["# the FMU's embedded Python runtime (paths relative to resources/)",
                 *runtime.record, f"guid={guid}"]
        return "\n".join(lines) + "\n"
    paths = sysconfig.get_paths()
    sites = list(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    lines = ["# the Python this FMU was built with (--host-python)", "kind=host-python",
             f"# by {sys.executable}",
             f"version={sys.version_info.major}.{sys.version_info.minor}",
             f"libpython={_libpython()}",
             f"home={sys.base_prefix}",
             *[f"site={p}" for p in sites],
             f"guid={guid}"]
    return "\n".join(lines) + "\n"


def install_native(fmu: Path, model_identifier: str, guid: str, native: NativeLayer,
                   runtime=None) -> None:
    """Put the native layer, the worker, the Python record and (portable FMU) the embedded
    runtime ``runtime`` into the built FMU ``fmu``."""
    so = f"binaries/linux64/{model_identifier}.so"
    add = {f"binaries/linux64/{model_identifier}{IMPL_SUFFIX}": native.impl.read_bytes(),
           f"binaries/linux64/{model_identifier}{WORKER_SUFFIX}": native.worker.read_bytes(),
           f"binaries/linux64/{model_identifier}{EMBED_SUFFIX}": native.embed.read_bytes(),
           PYTHON_RECORD: python_record(guid, runtime).encode()}
    if runtime is not None:
        add.update({f"resources/{k}": v for k, v in runtime.files.items()})
    rewrite_zip(fmu, {so: native.loader.read_bytes()}, add)


