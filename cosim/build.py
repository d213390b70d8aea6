"""Build and check the project's FMUs and the SSP: ``python build_fmus.py [--out build]``
(the same as ``crane-cosim build`` and ``python -m cosim.build``).

For each FMU (``Crane.fmu`` from ``crane_fmu/``, ``Wind.fmu`` from ``wind_fmu/``):

1. stage the packages it bundles (its own package and ``crane_cosim_fmi``, without caches)
   and build it with pythonfmu (FMI 2.0 Co-Simulation; pythonfmu's linux64 and win64
   binaries; numpy and scipy come from the host's Python environment);
2. put the project's native FMI layer (``native/``, compiled once per run with the system C
   compiler, ``$CC`` or gcc or cc) in place of pythonfmu's linux64 binary:
   ``binaries/linux64/<id>.so`` (the loader) and ``<id>-python.so`` (the calls on the
   slave), plus ``resources/crane_cosim_python.cfg``, the record of the Python this build
   runs in (version, libpython, home, site-packages) that lets a C host load the FMU with
   no LD_PRELOAD or PYTHONPATH. Without a working compiler (or with ``--stock-binary``) the
   stock binary stays, with a warning. The win64 binary is always pythonfmu's;
3. patch ``modelDescription.xml`` from the FMU's variable table: SI ``unit`` and
   ``displayUnit`` on every Real, ``<UnitDefinitions>`` for every unit used,
   ``<InitialUnknowns>`` for the calculated outputs, a default experiment, and the honest
   capability flags (FMU state get/set and serialization on; no input interpolation);
4. check it: ``fmpy.validation.validate_fmu`` must report nothing, and a fresh process must
   load it, initialise it and take a step.

Then it packs ``CraneWind.ssp``: ``ssp/SystemStructure.ssd`` at the root, the FMUs and the
parameter files ``ssp/<set>.<component>.ssv`` under ``resources/``, and checks that it
validates against the SSP 1.0 schemas (``fmpy.ssp.ssd.read_ssd``), that every connector and
parameter names a variable of its FMU with the right causality, and that libcosim loads it.

Run it as its own process: pythonfmu imports the slave module into the building process,
and an FMU loaded later in that process would run that copy, not the bundled one.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import textwrap
import time
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from cosim.accelerate import COMPILED_MODULES, compile_modules

ROOT = Path(__file__).resolve().parents[1]
SSP_SOURCE = ROOT / "ssp"
NATIVE_SOURCE = ROOT / "native"
#: the record of the build's Python in the FMU (read by native/fmi2_loader.c)
PYTHON_RECORD = "resources/crane_cosim_python.cfg"
#: the implementation library beside binaries/linux64/<id>.so (CCN_IMPL_SUFFIX in C)
IMPL_SUFFIX = "-python.so"

#: name -> (slave script, bundled packages, table module)
FMUS = {
    "Crane": ("crane_fmu/crane_slave.py", ["crane_fmu", "crane_drives", "crane_cosim_fmi"],
              "crane_fmu.interface"),
    "Wind": ("wind_fmu/wind_slave.py", ["wind_fmu", "crane_cosim_fmi"], "wind_fmu.interface"),
}

_ORDER = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
          "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
          "ModelStructure"]


def _num(x) -> str:
    return repr(float(x))


def patch_model_description(xml_bytes: bytes, table, units) -> bytes:
    """The modelDescription.xml of a pythonfmu build completed from the variable table."""
    root = ET.fromstring(xml_bytes)
    svs = root.find("ModelVariables").findall("ScalarVariable")
    names = [sv.get("name") for sv in svs]
    if names != [v.name for v in table]:
        raise RuntimeError(f"registered variables differ from the table: {names}")
    used = set()
    for sv, var in zip(svs, table):
        if sv.get("description") != var.description:
            raise RuntimeError(f"{var.name}: description lost in the build")
        if var.initial is not None:
            sv.set("initial", var.initial)
        elem = sv.find(var.type)
        if var.initial == "calculated":
            elem.attrib.pop("start", None)
        if var.type == "Real":
            if var.unit not in units:
                raise RuntimeError(f"{var.name}: unit {var.unit!r} has no definition")
            elem.set("unit", var.unit)
            used.add(var.unit)
            if var.display:
                if var.display not in [d[0] for d in units[var.unit][1]]:
                    raise RuntimeError(f"{var.name}: no display unit {var.display!r} "
                                       f"defined for {var.unit!r}")
                elem.set("displayUnit", var.display)
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    ud = ET.SubElement(root, "UnitDefinitions")
    for name in sorted(used):
        exps, displays = units[name]
        u = ET.SubElement(ud, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
        for dname, factor, offset in displays:
            d = ET.SubElement(u, "DisplayUnit", name=dname, factor=_num(factor))
            if offset:
                d.set("offset", _num(offset))
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canInterpolateInputs", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outs = ET.SubElement(ms, "Outputs")
    iu = ET.SubElement(ms, "InitialUnknowns")
    for idx, var in enumerate(table, start=1):
        if var.causality == "output":
            ET.SubElement(outs, "Unknown", index=str(idx))
            if var.initial == "calculated":
                ET.SubElement(iu, "Unknown", index=str(idx))
    if root.find("DefaultExperiment") is None:
        raise RuntimeError("the slave class declares no default experiment")
    children = sorted(root, key=lambda e: _ORDER.index(e.tag))
    for c in list(root):
        root.remove(c)
    root.extend(children)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _rewrite_zip(zip_path: Path, replace: dict[str, bytes], add: dict[str, bytes] | None = None
                 ) -> None:
    """Rewrite ``zip_path`` with the members in ``replace`` changed and those in ``add``
    appended (shared libraries get mode 755)."""
    tmp = zip_path.with_suffix(".tmp")
    missing = set(replace)
    with zipfile.ZipFile(zip_path) as zin, \
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename in replace:
                missing.discard(item.filename)
                zout.writestr(item, replace[item.filename], zipfile.ZIP_DEFLATED)
            elif item.filename not in (add or {}):
                zout.writestr(item, zin.read(item.filename), zipfile.ZIP_DEFLATED)
        for name, data in (add or {}).items():
            info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            zout.writestr(info, data, zipfile.ZIP_DEFLATED)
    if missing:
        tmp.unlink()
        raise RuntimeError(f"{zip_path.name} has no member(s) {sorted(missing)}")
    tmp.replace(zip_path)


def _rewrite_member(zip_path: Path, member: str, data: bytes) -> None:
    _rewrite_zip(zip_path, {member: data})


# --- the native FMI layer ------------------------------------------------------------------

@dataclass(frozen=True)
class NativeLayer:
    """The compiled native FMI layer (see native/README.md): the loader installed as
    ``binaries/linux64/<id>.so`` and the implementation as ``<id>-python.so``."""
    loader: Path
    impl: Path
    compiler: str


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
              "exceptions become fmi2Fatal and a C host may crash at exit (README: Native "
              "FMI layer)", file=sys.stderr)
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
    work.mkdir(parents=True, exist_ok=True)
    loader, impl = work / "loader.so", work / "impl.so"
    flags = ["-O2", "-shared", "-fPIC", "-Wall", "-Wextra", "-fvisibility=hidden",
             f"-I{NATIVE_SOURCE}", f"-I{headers}", "-Wl,-Bsymbolic", "-pthread"]
    steps = [
        cmd0 + flags + [str(NATIVE_SOURCE / "fmi2_loader.c"), "-o", str(loader), "-ldl"],
        cmd0 + flags + [f"-I{include}", "-Wl,-z,nodelete",
                        str(NATIVE_SOURCE / "fmi2_python.c"), "-o", str(impl)],
    ]
    for cmd in steps:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except OSError as e:
            return give_up(f"{cmd0[0]} could not run: {e}")
        if r.returncode != 0:
            return give_up(f"{' '.join(cmd)} failed:\n{r.stderr.strip()}")
        if r.stderr.strip():                   # warnings: show them, the build goes on
            print(r.stderr.strip(), file=sys.stderr)
    return NativeLayer(loader, impl, cmd0[0])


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


def python_record(guid: str) -> str:
    """The text of ``resources/crane_cosim_python.cfg``: the Python the FMU is built with,
    for the native layer to load in a C host (overridable: CRANE_COSIM_PYTHON_LIB,
    CRANE_COSIM_PYTHON_HOME, CRANE_COSIM_PYTHON_PATH)."""
    paths = sysconfig.get_paths()
    sites = list(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    lines = ["# written by cosim/build.py: the Python this FMU was built with",
             f"# by {sys.executable}",
             f"version={sys.version_info.major}.{sys.version_info.minor}",
             f"libpython={_libpython()}",
             f"home={sys.base_prefix}",
             *[f"site={p}" for p in sites],
             f"guid={guid}"]
    return "\n".join(lines) + "\n"


def install_native(fmu: Path, model_identifier: str, guid: str, native: NativeLayer) -> None:
    """Put the native layer and the Python record into the built FMU ``fmu``."""
    so = f"binaries/linux64/{model_identifier}.so"
    _rewrite_zip(fmu, {so: native.loader.read_bytes()},
                 {f"binaries/linux64/{model_identifier}{IMPL_SUFFIX}": native.impl.read_bytes(),
                  PYTHON_RECORD: python_record(guid).encode()})


def build_fmu(name: str, out: Path, native: NativeLayer | None = None) -> Path:
    """Build and patch one FMU, with the native FMI layer unless ``native`` is None;
    returns its path."""
    import importlib

    from pythonfmu import FmuBuilder

    from crane_cosim_fmi.table import UNITS

    script, packages, table_module = FMUS[name]
    table = importlib.import_module(table_module).VARIABLES
    with tempfile.TemporaryDirectory() as stage:
        stage = Path(stage)
        bundled = []
        for pkg in packages:
            dst = stage / pkg
            shutil.copytree(ROOT / pkg, dst,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            bundled.append(dst)
        shutil.copy(ROOT / script, stage / Path(script).name)
        runtime, warning = compile_modules(stage, COMPILED_MODULES.get(name, []))
        if warning:
            print(f"warning: {name}.fmu: {warning}", file=sys.stderr)
        bundled += runtime                     # mypyc's shared runtime, at the resources root
        fmu = Path(FmuBuilder.build_FMU(stage / Path(script).name, dest=stage / "out",
                                        project_files=bundled, canGetAndSetFMUstate=True,
                                        canSerializeFMUstate=True))
        with zipfile.ZipFile(fmu) as z:
            md = z.read("modelDescription.xml")
        md = patch_model_description(md, table, UNITS)
        _rewrite_member(fmu, "modelDescription.xml", md)
        if native is not None:
            root = ET.fromstring(md)
            install_native(fmu, root.find("CoSimulation").get("modelIdentifier"),
                           root.get("guid"), native)
        out.mkdir(parents=True, exist_ok=True)
        target = out / f"{name}.fmu"
        shutil.copy(fmu, target)
    return target


_SMOKE = textwrap.dedent("""
    import sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave
    path = sys.argv[1]
    md = read_model_description(path)
    d = extract(path)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="smoke")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode(); s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    vals = s.getReal(outs)
    s.terminate(); s.freeInstance()
    assert all(v == v for v in vals), vals
    print(len(vals), "outputs ok")
""")


def check_fmu(path: Path) -> None:
    """Validate with fmpy and take one step in a fresh process; raise on any problem."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        raise RuntimeError(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    r = subprocess.run([sys.executable, "-c", _SMOKE, str(path)], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"{path.name} failed its smoke run:\n{r.stdout}\n{r.stderr}")


def pack_ssp(out: Path, fmus: dict[str, Path]) -> Path:
    """Zip the SSD, the FMUs and the parameter sets into ``out/CraneWind.ssp``."""
    target = out / "CraneWind.ssp"
    tmp = target.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(SSP_SOURCE / "SystemStructure.ssd", "SystemStructure.ssd")
        for ssv in sorted(SSP_SOURCE.glob("*.ssv")):
            z.write(ssv, f"resources/{ssv.name}")
        for name, path in fmus.items():
            z.write(path, f"resources/{name}.fmu")
    tmp.replace(target)
    return target


_LIBCOSIM = textwrap.dedent("""
    import sys
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    ex = CosimExecution.from_ssp_file(sys.argv[1])
    assert ex.num_slaves() == 2, ex.num_slaves()
    assert ex.step(2), "libcosim could not step the system"
    print("libcosim ok")
""")


def check_ssp(path: Path) -> None:
    """Schema-validate the SSP, check its names against the FMUs, and load it in libcosim."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd

    from cosim.system import load_system

    read_ssd(str(path))                                   # validates against the SSP 1.0 XSDs
    system = load_system(path)
    try:
        for comp in system.components.values():
            md = read_model_description(str(comp.fmu))
            causality = {v.name: v.causality for v in md.modelVariables}
            for conn, kind in comp.connectors.items():
                if causality.get(conn) != kind:
                    raise RuntimeError(f"SSP connector {comp.name}.{conn} ({kind}) is "
                                       f"{causality.get(conn, 'not a variable')} in the FMU")
            for pset in system.parameter_sets.values():
                for var in pset.get(comp.name, {}):
                    if causality.get(var) != "parameter":
                        raise RuntimeError(f"parameter set value {comp.name}.{var} is not a "
                                           "parameter of the FMU")
    finally:
        system.close()
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        print("libcosimpy not installed: skipped the libcosim load check")
        return
    r = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(path)], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0 or "libcosim ok" not in r.stdout:
        raise RuntimeError(f"libcosim could not run {path.name}:\n{r.stdout}\n{r.stderr}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "build", help="output folder")
    ap.add_argument("--no-check", action="store_true", help="skip validation and smoke runs")
    ap.add_argument("--stock-binary", action="store_true",
                    help="keep pythonfmu's stock linux64 binary instead of compiling the "
                         "native FMI layer (for comparisons)")
    ap.add_argument("names", nargs="*", default=list(FMUS),
                    help=f"FMUs to build {list(FMUS)} (the SSP is packed when all are)")
    args = ap.parse_args(argv)
    unknown = [n for n in args.names if n not in FMUS]
    if unknown:
        ap.error(f"unknown FMU(s) {unknown}; valid: {list(FMUS)}")
    built = {}
    with tempfile.TemporaryDirectory(prefix="crane_cosim_native_") as work:
        native = None
        if args.stock_binary:
            print("--stock-binary: the FMUs keep pythonfmu's stock linux64 binary")
        else:
            t0 = time.perf_counter()
            native = compile_native(Path(work))
            if native is not None:
                print(f"native FMI layer compiled with {native.compiler} for Python "
                      f"{sys.version_info.major}.{sys.version_info.minor} in "
                      f"{time.perf_counter() - t0:.1f} s")
        for name in args.names:
            t0 = time.perf_counter()
            built[name] = path = build_fmu(name, args.out, native)
            if not args.no_check:
                check_fmu(path)
            print(f"{path} built{'' if args.no_check else ' and checked'} "
                  f"in {time.perf_counter() - t0:.1f} s")
    if set(built) == set(FMUS):
        t0 = time.perf_counter()
        ssp = pack_ssp(args.out, built)
        if not args.no_check:
            check_ssp(ssp)
        print(f"{ssp} packed{'' if args.no_check else ' and checked'} "
              f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
