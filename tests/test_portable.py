"""Portable FMUs (issue 10): Crane.fmu and Wind.fmu carry their Python runtime and run
wherever they are copied.

* What they carry: no path of the build machine anywhere, a record of relative paths, the
  embedded interpreter, standard library and numpy (``fmu-info`` prints it).
* A C host on a machine without any Python (a mount namespace hiding every installation,
  the build environment and the checkout): both FMUs, 1000 steps, bitwise the outputs of the
  same run outside; out of process too; with nothing writable.
* A Python host of the build's version runs the model in its own interpreter: with the
  host's numpy where it has one, else the FMU's.
* A Python host of another version (fmpy on 3.10, 3.12, 3.13 in venvs holding only fmpy and
  numpy): the model runs out of process; the paper-slew case as in the build Python, state
  get/set/serialize round trips, refusals and log messages with their statuses.
* The worker never outlives its instance (SIGKILL of the host, idle or stepping); a worker
  that dies or hangs mid-step is fmi2Error with a message, never a hang; a damaged runtime
  is fmi2Instantiate NULL naming the missing file.

Every run is a subprocess with a timeout. Venvs for the other Python versions are created
once and cached (``$CRANE_COSIM_TEST_VENVS``, default ``<tmp>/crane-cosim-test-venvs``);
a version that is not installed, or whose venv cannot be made, is skipped with the reason.
"""

from __future__ import annotations

import fcntl
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmu_host import C_CASES, C_ENV, ROOT, read_record

PY = f"{sys.version_info.major}.{sys.version_info.minor}"
RECORD = "resources/crane_cosim_python.cfg"
TESTS = Path(__file__).resolve().parent
STEPS = 1000
OTHER_VERSIONS = [v for v in ("3.10", "3.12", "3.13") if v != PY]


def build_paths() -> list[str]:
    """Paths of the build machine no FMU may contain: this Python's installation, the build
    venv and the checkout."""
    ps = {sys.base_prefix, sys.prefix, str(ROOT)}
    ps |= {str(Path(p).resolve()) for p in list(ps)}
    return sorted(p for p in ps if len(p) > 4)


def outputs_of(md):
    return [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def c_run(bare_c_host, u, name, env=None, n=STEPS, prefix=(), timeout=120, cwd="/"):
    """The C host on one FMU (run through ``prefix``, e.g. the mount namespace), its
    environment PATH and ``env`` only: (process, {output: value})."""
    r, _, vals = _wrapped(bare_c_host, u, name, list(prefix), {**C_ENV, **(env or {})}, n, timeout,
                          cwd)
    return r, vals


def _wrapped(bare_c_host, u, name, prefix, env, n, timeout, cwd="/"):
    _, params, inputs = C_CASES[name]
    vr = {v.name: v.valueReference for v in u.md.modelVariables}
    outs = outputs_of(u.md)
    args = [*prefix, str(bare_c_host.exe), str(u.dir), u.md.coSimulation.modelIdentifier, u.md.guid,
            str(n), repr(0.01)]
    for kind, values in (("p", params), ("u", inputs)):
        for k, v in values.items():
            args += [kind, str(vr[k]), repr(float(v))]
    for k in outs:
        args += ["o", str(vr[k])]
    r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout,
                       cwd=cwd)
    name_of = {str(vr[k]): k for k in outs}
    vals = {}
    for line in r.stdout.splitlines():
        key, _, value = line.partition(" ")
        if key in name_of:
            vals[name_of[key]] = float(value)
    return r, None, vals


def report(r) -> str:
    return f"exit {r.returncode}\nstdout:\n{r.stdout[-2000:]}\nstderr:\n{r.stderr[-3000:]}"


# --- what the FMUs carry ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_no_path_of_the_build_machine_anywhere_in_the_fmu(unzipped, name):
    """Every byte of every unzipped file (the stdlib zip's members are stored, so they are
    searched too) is free of the build Python's prefix, the build venv and the checkout."""
    paths = [p.encode() for p in build_paths()]
    found = []
    for f in sorted(unzipped[name].dir.rglob("*")):
        if f.is_file():
            data = f.read_bytes()
            found += [f"{f.relative_to(unzipped[name].dir)}: {p.decode()}" for p in paths
                      if p in data]
    assert not found, "\n".join(found[:20])


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_the_record_names_the_embedded_runtime_by_relative_paths(fmus, unzipped, name):
    import numpy

    with zipfile.ZipFile(fmus[name]) as z:
        rec = read_record(z.read(RECORD).decode())
        names = set(z.namelist())
    assert rec["kind"] == ["portable"] and rec["version"] == [PY]
    assert rec["python"] == [sys.version.split()[0]]
    # numpy only if the FMU's code is found to import it (the lean FMUs do not)
    carries = "resources/python/site-packages/numpy/__init__.py" in names
    assert rec["numpy"] == [numpy.__version__ if carries else "none"]
    assert rec["guid"] == [unzipped[name].md.guid]
    for key in ("libpython", "home", "stdlib", "site", "preload"):
        for v in rec.get(key, []):
            assert not v.startswith("/"), (key, v)
            assert (unzipped[name].dir / "resources" / v).exists(), (key, v)
    for suffix in (".so", "-python.so", "-embed.so", "-worker"):
        assert f"binaries/linux64/{name}{suffix}" in names
    assert not any("/tests/" in n or "idlelib" in n or "tkinter" in n for n in names)
    assert (unzipped[name].dir / "resources/python/lib" / f"python{PY.replace('.', '')}.zip"
            ).is_file()


def test_fmu_info_prints_runtime_versions_sizes_glibc_and_mode(fmus):
    import numpy

    from crane_cosim.build.runtime import glibc_minimum

    r = subprocess.run([sys.executable, "-c", "import sys; from crane_cosim.cli import main; "
                        "sys.exit(main(sys.argv[1:]))", "fmu-info", str(fmus["Crane"])],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, report(r)
    info = dict(line.split(None, 1) for line in r.stdout.splitlines())
    assert info["runtime:"] == "portable"
    assert info["python:"].startswith(sys.version.split()[0])
    with zipfile.ZipFile(fmus["Crane"]) as z:
        carries = "resources/python/site-packages/numpy/__init__.py" in z.namelist()
    assert info["numpy:"].startswith(numpy.__version__ if carries else "none")
    assert re.match(r"\d+\.\d MB zipped, \d+\.\d MB unpacked \(runtime", info["size:"])
    with zipfile.ZipFile(fmus["Crane"]) as z:
        want = glibc_minimum(z.read(n) for n in z.namelist()
                             if n.startswith(("binaries/linux64/", "resources/"))
                             and (".so" in n or n.endswith("-worker")))
    assert info["glibc:"] == f">= {want} (linux64)" and want >= "2.17"
    assert "out of process" in info["mode:"] and info["here:"] == f"Python {PY}: in process"
    bad = subprocess.run([sys.executable, "-c", "import sys; from crane_cosim.cli import main; "
                          "sys.exit(main(sys.argv[1:]))", "fmu-info", "/nonexistent.fmu"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, report(bad)
    assert "/nonexistent.fmu" in bad.stderr


# --- a machine without Python ----------------------------------------------------------------

def _hidden_paths() -> tuple[list[str], list[str]]:
    """(folders, files) to cover: every Python installation, the venvs, the checkout."""
    dirs = {"/root/.pyenv", "/work", sys.base_prefix, sys.prefix, str(ROOT)}
    dirs |= set(glob.glob("/usr/lib/python3*")) | set(glob.glob("/usr/local/lib/python3*"))
    dirs |= set(glob.glob("/opt/python*")) | set(glob.glob("/usr/local/python*"))
    files = set()
    for pat in ("/usr/lib/*/libpython3*", "/usr/lib/libpython3*", "/usr/local/lib/libpython3*",
                "/usr/bin/python3*", "/usr/local/bin/python3*"):
        files |= {f for f in glob.glob(pat) if os.path.isfile(f) and not os.path.islink(f)}
    dirs = {d for d in dirs if os.path.isdir(d)}
    # an inner folder of a hidden one is hidden with it
    dirs = {d for d in dirs if not any(d != o and d.startswith(o + "/") for o in dirs)}
    return sorted(dirs), sorted(files)


@pytest.fixture(scope="module")
def no_python(tmp_path_factory):
    """A command prefix that runs a program in a mount namespace where every Python
    installation, the build venv and the checkout are covered by an empty folder (single
    libpython and python files by /dev/null). Skips where unshare is not permitted."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) on this machine")
    probe = subprocess.run(["unshare", "--mount", "true"], capture_output=True, text=True,
                           timeout=30)
    if probe.returncode != 0:
        pytest.skip(f"unshare --mount is not permitted here: {probe.stderr.strip()}")
    empty = tmp_path_factory.mktemp("empty")
    dirs, files = _hidden_paths()
    tmp = tempfile.gettempdir()
    for d in dirs:
        assert not tmp.startswith(d + "/") and tmp != d, f"the tests' tmp dir is under {d}"
    script = ["set -e", "mount --make-rprivate /"]
    script += [f"mount --bind {empty} '{d}'" for d in dirs]
    script += [f"mount --bind /dev/null '{f}'" for f in files]
    script += ['if [ -n "$RO_DIR" ]; then mount --bind "$RO_DIR" "$RO_DIR"; '
               'mount -o remount,bind,ro "$RO_DIR"; fi',
               # the proof: no Python left to find
               "for p in python3 python; do if command -v $p >/dev/null 2>&1 && "
               "$p -c pass 2>/dev/null; then echo \"python still runs: $p\" >&2; exit 97; fi; "
               "done",
               'exec "$@"']
    wrapper = empty.parent / "no_python.sh"
    wrapper.write_text("\n".join(script) + "\n")
    return SimpleNamespace(prefix=["unshare", "--mount", "sh", str(wrapper)], dirs=dirs,
                           files=files)


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_c_host_on_a_machine_without_python_runs_bitwise_as_outside(bare_c_host, unzipped,
                                                                   no_python, name):
    """Both FMUs in the C host, 1000 steps: outside, then in the namespace with nothing of
    Python left (in process: the embedded runtime; and out of process: the worker), exit 0
    and every Real output bitwise equal."""
    outside, ref = c_run(bare_c_host, unzipped[name], name)
    assert outside.returncode == 0 and "done rc 0" in outside.stdout, report(outside)
    assert set(ref) == set(outputs_of(unzipped[name].md))
    for env in ({}, {"CRANE_COSIM_OUT_OF_PROCESS": "1"}):
        r, vals = c_run(bare_c_host, unzipped[name], name, env=env, prefix=no_python.prefix)
        assert r.returncode == 0 and r.stdout.splitlines()[-1] == "done rc 0", report(r)
        assert vals == ref, (env, {k: (vals.get(k), ref[k]) for k in ref
                                   if vals.get(k) != ref[k]})


def test_nothing_needs_to_be_writable(bare_c_host, unzipped, no_python, tmp_path):
    """The unzipped FMU on a read-only mount and TMPDIR naming a folder that does not exist:
    the FMU writes nothing (no .pyc files, no temporary files, a socketpair to its worker),
    so it runs, in process and out of process."""
    u = unzipped["Wind"]
    ro = tmp_path / "ro"
    shutil.copytree(u.dir, ro)
    ro_u = SimpleNamespace(dir=ro, md=u.md)
    _, ref = c_run(bare_c_host, u, "Wind", n=50)
    for env in ({}, {"CRANE_COSIM_OUT_OF_PROCESS": "1"}):
        r, vals = c_run(bare_c_host, ro_u, "Wind", n=50, prefix=no_python.prefix,
                        env={**env, "RO_DIR": str(ro), "TMPDIR": "/nonexistent/tmp"})
        assert r.returncode == 0, report(r)
        assert vals == ref


def test_the_embedded_start_ignores_python_variables_and_the_current_folder(bare_c_host, unzipped,
                                                                           tmp_path):
    """Isolated: PYTHONHOME naming nothing, PYTHONPATH and the current folder holding a numpy
    that raises on import, PYTHONSTARTUP, PYTHONNOUSERSITE unset: the C host runs as
    without them (bitwise), in process and out of process."""
    trap = tmp_path / "trap"
    (trap / "numpy").mkdir(parents=True)
    (trap / "numpy" / "__init__.py").write_text("raise ImportError('the trap numpy')\n")
    (trap / "startup.py").write_text("raise SystemExit('PYTHONSTARTUP ran')\n")
    _, ref = c_run(bare_c_host, unzipped["Crane"], "Crane", n=100)
    bad = {"PYTHONHOME": "/nonexistent", "PYTHONPATH": str(trap),
           "PYTHONSTARTUP": str(trap / "startup.py"), "PYTHONSAFEPATH": "",
           "PYTHONWARNINGS": "error"}
    for env in ({}, {"CRANE_COSIM_OUT_OF_PROCESS": "1"}):
        r, vals = c_run(bare_c_host, unzipped["Crane"], "Crane", n=100, env={**bad, **env},
                        cwd=trap)
        assert r.returncode == 0, report(r)
        assert vals == ref


# --- a damaged runtime, a missing worker -------------------------------------------------------

@pytest.mark.parametrize("missing", ["resources/python/lib/python311.zip",
                                     "resources/python/lib/libpython3.11.so.1.0",
                                     "resources/python/lib/python3.11/lib-dynload",
                                     "binaries/linux64/Wind-embed.so"])
def test_a_damaged_runtime_is_refused_naming_what_is_missing(bare_c_host, unzipped, tmp_path,
                                                             missing):
    """In process and out of process (the worker's message reaches the host's logger):
    fmi2Instantiate returns NULL (the host's exit 3) with the missing path in an error
    message; no crash, no hang."""
    if PY != "3.11":
        missing = missing.replace("311", PY.replace(".", "")).replace("3.11", PY)
    copy = tmp_path / "Wind"
    shutil.copytree(unzipped["Wind"].dir, copy)
    target = copy / missing
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    u = SimpleNamespace(dir=copy, md=unzipped["Wind"].md)
    for env in ({}, {"CRANE_COSIM_OUT_OF_PROCESS": "1"}):
        r, _ = c_run(bare_c_host, u, "Wind", env=env, n=5, timeout=60)
        assert r.returncode == 3 and "fmi2Instantiate failed" in r.stderr, report(r)
        assert re.search(r"status 3 logStatusError\] fmi2Instantiate: .*embedded Python "
                         r"runtime is damaged: " + re.escape(str(target)) + " is missing",
                         r.stderr), report(r)


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_runtime_file_is_refused_naming_it(bare_c_host, unzipped, tmp_path, damage):
    """Issue 22 item 10: an extension module of the embedded runtime cut to 1000 bytes
    killed a C host with SIGBUS and no message; a bit flipped in the standard library's zip
    could load wrong code. fmi2Instantiate checks every runtime file against the record's
    manifest (size and CRC-32) first: NULL with the file named, in process and out of
    process, no crash."""
    copy = tmp_path / "Wind"
    shutil.copytree(unzipped["Wind"].dir, copy)
    lib = copy / "resources" / "python" / "lib"
    if damage == "truncate":
        target = sorted((lib / f"python{PY}" / "lib-dynload").glob("*.so"))[0]
        target.write_bytes(target.read_bytes()[:1000])
        why = "has 1000 bytes"
    else:
        target = lib / f"python{PY.replace('.', '')}.zip"
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0x10
        target.write_bytes(bytes(data))
        why = "differs from what the build wrote"
    u = SimpleNamespace(dir=copy, md=unzipped["Wind"].md)
    for env in ({}, {"CRANE_COSIM_OUT_OF_PROCESS": "1"}):
        r, _ = c_run(bare_c_host, u, "Wind", env=env, n=5, timeout=60)
        assert r.returncode == 3 and "fmi2Instantiate failed" in r.stderr, report(r)
        assert re.search(r"embedded Python runtime is damaged: " + re.escape(str(target))
                         + " " + why, r.stderr), report(r)


def test_a_missing_worker_program_is_refused_naming_it(bare_c_host, unzipped, tmp_path):
    copy = tmp_path / "Wind"
    shutil.copytree(unzipped["Wind"].dir, copy)
    (copy / "binaries/linux64/Wind-worker").unlink()
    r, _ = c_run(bare_c_host, SimpleNamespace(dir=copy, md=unzipped["Wind"].md), "Wind", n=5,
                 env={"CRANE_COSIM_OUT_OF_PROCESS": "1"}, timeout=60)
    assert r.returncode == 3, report(r)
    assert "CRANE_COSIM_OUT_OF_PROCESS is set, so the model must run out of process, but the " \
           f"FMU's worker program {copy}/binaries/linux64/Wind-worker is missing" in r.stderr


# --- Python hosts of the build's version: the fast path ----------------------------------------

_NUMPY_PROBE = textwrap.dedent("""
    import ctypes, json, sys
    d, mid, guid, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    params, inputs, outs = json.loads(sys.argv[5]), json.loads(sys.argv[6]), json.loads(sys.argv[7])
    before = "numpy" in sys.modules
    lib = ctypes.CDLL(f"{d}/binaries/linux64/{mid}.so")
    LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_char_p)
    logs = []
    logger = LOG(lambda e, i, s, c, m: logs.append((s, m.decode())))
    class CB(ctypes.Structure):
        _fields_ = [("logger", LOG), ("alloc", ctypes.c_void_p), ("free", ctypes.c_void_p),
                    ("step", ctypes.c_void_p), ("env", ctypes.c_void_p)]
    libc = ctypes.CDLL(None)
    cb = CB(logger, ctypes.cast(libc.calloc, ctypes.c_void_p),
            ctypes.cast(libc.free, ctypes.c_void_p), None, None)
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    c = lib.fmi2Instantiate(b"probe", 1, guid.encode(), f"file://{d}/resources".encode(),
                            ctypes.byref(cb), 0, 0)
    assert c, logs
    c = ctypes.c_void_p(c)
    def reals(pairs):
        vr = (ctypes.c_uint * len(pairs))(*[p[0] for p in pairs])
        v = (ctypes.c_double * len(pairs))(*[p[1] for p in pairs])
        return vr, len(pairs), v
    assert lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0), ctypes.c_double(0), 0,
                                   ctypes.c_double(0)) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0
    assert lib.fmi2SetReal(c, *reals(params)) == 0
    assert lib.fmi2ExitInitializationMode(c) == 0
    for k in range(n):
        assert lib.fmi2SetReal(c, *reals(inputs)) == 0
        assert lib.fmi2DoStep(c, ctypes.c_double(k * 0.01), ctypes.c_double(0.01), 1) == 0, logs
    vr, m, v = reals([(o, 0.0) for o in outs])
    assert lib.fmi2GetReal(c, vr, m, v) == 0
    numpy = sys.modules.get("numpy")      # (an FMU that carries no numpy imports none)
    print(json.dumps({"numpy_before": before, "numpy": numpy and numpy.__file__,
                      "last": sys.path[-1],
                      "values": list(v), "errors": [m for s, m in logs if s >= 2]}))
    lib.fmi2Terminate(c); lib.fmi2FreeInstance(c)
""")


def _probe(python_args, u, name, n=200):
    _, params, inputs = C_CASES[name]
    vr = {v.name: v.valueReference for v in u.md.modelVariables}
    outs = outputs_of(u.md)
    r = subprocess.run([*python_args, "-c", _NUMPY_PROBE, str(u.dir),
                        u.md.coSimulation.modelIdentifier, u.md.guid, str(n),
                        json.dumps([[vr[k], v] for k, v in params.items()]),
                        json.dumps([[vr[k], v] for k, v in inputs.items()]),
                        json.dumps([vr[k] for k in outs])],
                       capture_output=True, text=True, timeout=120, env={**C_ENV})
    assert r.returncode == 0, report(r)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res["values"] = dict(zip(outs, res["values"]))
    return res


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_same_version_python_host_uses_its_own_numpy_first_else_the_fmus(bare_c_host, unzipped,
                                                                         name):
    """A Python host of the build's version runs the model in its own interpreter. With a
    numpy of its own (this venv) the model uses that one and nothing of the FMU's but its
    resources folder enters sys.path; without (the base interpreter with -I -S: no
    site-packages at all) it uses the FMU's embedded copy, appended at the end of sys.path.
    Same outputs, bitwise, as the C host (embedded runtime)."""
    u = unzipped[name]
    _, ref = c_run(bare_c_host, u, name, n=200)
    site = str(u.dir / "resources" / "python" / "site-packages")
    carries = (Path(site) / "numpy").is_dir()
    own = _probe([sys.executable, "-I"], u, name)
    assert own["errors"] == [] and own["last"] != site     # nothing of the FMU's added
    if carries:
        assert Path(own["numpy"]).is_relative_to(Path(np.__file__).parents[1]), own["numpy"]
    else:                                                  # a lean FMU: no numpy at all
        assert own["numpy"] is None, own["numpy"]
    assert own["values"] == ref
    base = Path(sys.base_prefix) / "bin" / f"python{PY}"
    r = subprocess.run([str(base), "-I", "-S", "-c", "import numpy"], capture_output=True,
                       timeout=60)
    if r.returncode == 0:
        pytest.skip(f"{base} -I -S has a numpy of its own")
    bare = _probe([str(base), "-I", "-S"], u, name)
    assert bare["errors"] == [] and not bare["numpy_before"]
    if carries:
        assert Path(bare["numpy"]).is_relative_to(site), bare["numpy"]
    else:
        assert bare["numpy"] is None, bare["numpy"]
    assert bare["values"] == ref


# --- Python hosts of other versions: out of process --------------------------------------------

VENVS = Path(os.environ.get("CRANE_COSIM_TEST_VENVS",
                            Path(tempfile.gettempdir()) / "crane-cosim-test-venvs"))


def _find_python(version: str) -> str | None:
    cands = [shutil.which(f"python{version}")]
    cands += sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{version}.*/bin/"
                                                 f"python{version}")), reverse=True)
    cands += [f"/usr/bin/python{version}", f"/usr/local/bin/python{version}"]
    for c in cands:
        if not c or not os.path.isfile(c):
            continue
        r = subprocess.run([c, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                           capture_output=True, text=True, timeout=60)
        if r.returncode == 0 and r.stdout.strip() == version:
            return c
    return None


def other_python(version: str) -> str:
    """A venv of Python ``version`` with only fmpy and numpy, created once (cached, under a
    lock for suites running at once); skips if that Python is missing or pip fails."""
    exe = _find_python(version)
    if exe is None:
        pytest.skip(f"no Python {version} on this machine")
    VENVS.mkdir(parents=True, exist_ok=True)
    venv = VENVS / f"fmpy-numpy-{version}"
    py = venv / "bin" / "python"
    with open(VENVS / f"{version}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (venv / "ready").is_file():
            shutil.rmtree(venv, ignore_errors=True)
            steps = [[exe, "-m", "venv", str(venv)],
                     [str(py), "-m", "pip", "install", "-q", "fmpy", "numpy"]]
            for cmd in steps:
                r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
                if r.returncode != 0:
                    pytest.skip(f"cannot make a Python {version} venv with fmpy and numpy "
                                f"({' '.join(cmd[-3:])}): {r.stderr.strip()[-500:]}")
            (venv / "ready").write_text(exe + "\n")
    return str(py)


_PAPER_SLEW = textwrap.dedent("""
    import json, sys
    import numpy as np
    from fmpy import read_model_description, simulate_fmu
    fmu, out, params, stop = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), float(sys.argv[4])
    md = read_model_description(fmu)
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    w = 1.8 * np.pi / 180          # the paper's slew signal 1, linear ramps: 9-11 s, 70-75 s
    cmd = np.array([(0, 0.0), (9, 0.0), (11, w), (70, w), (75, 0.0), (max(stop, 76), 0.0)],
                   dtype=[("time", float), ("slew.rate.cmd", float)])
    res = simulate_fmu(fmu, stop_time=stop, step_size=0.01, output_interval=0.01, input=cmd,
                       start_values=params, output=outs)
    np.save(out, np.stack([res[k] for k in ["time"] + outs]))
    print(json.dumps(outs))
""")


def _paper_slew_params():
    import xml.etree.ElementTree as ET

    from crane_cosim.build.sources import SSP_SOURCE

    root = ET.parse(SSP_SOURCE / "paper-slew-50t.crane.ssv").getroot()
    ns = {"ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    return {p.get("name"): float(p.find("ssv:Real", ns).get("value"))
            for p in root.iterfind(".//ssv:Parameter", ns)}


def _run_paper_slew(python, fmu, out: Path, stop=20.0, env=None):
    r = subprocess.run([python, "-c", _PAPER_SLEW, str(fmu), str(out),
                        json.dumps(_paper_slew_params()), str(stop)],
                       capture_output=True, text=True, timeout=300, cwd=out.parent,
                       env={**os.environ, **(env or {})})
    assert r.returncode == 0, report(r)
    return np.load(out)


@pytest.fixture(scope="module")
def paper_slew_reference(fmus, tmp_path_factory):
    """The paper-slew case (50 t, slew signal 1, 20 s) through fmpy in the build Python."""
    return _run_paper_slew(sys.executable, fmus["Crane"],
                           tmp_path_factory.mktemp("slew") / "ref.npy")


def _close(got, ref):
    assert got.shape == ref.shape
    scale = np.maximum(np.abs(ref).max(axis=1, keepdims=True), 1e-300)
    return float((np.abs(got - ref) / scale).max())


@pytest.mark.parametrize("posted", ["0", "1"])
def test_out_of_process_in_the_build_python_matches_in_process(fmus, paper_slew_reference,
                                                               tmp_path, posted):
    """The proxy and worker (forced by CRANE_COSIM_OUT_OF_PROCESS; setters with replies, and
    posted) give the paper-slew case bitwise as in process."""
    got = _run_paper_slew(sys.executable, fmus["Crane"], tmp_path / "oop.npy",
                          env={"CRANE_COSIM_OUT_OF_PROCESS": "1",
                               "CRANE_COSIM_WORKER_POST_SETS": posted})
    assert np.array_equal(got, paper_slew_reference)


@pytest.mark.parametrize("version", OTHER_VERSIONS)
def test_fmpy_on_another_python_runs_the_paper_slew_case_out_of_process(
        fmus, paper_slew_reference, tmp_path, version):
    py = other_python(version)
    got = _run_paper_slew(py, fmus["Crane"], tmp_path / "got.npy")
    err = _close(got, paper_slew_reference)
    print(f"Python {version}: largest difference {err:.3g} of the peak")
    assert err <= 1e-12
    assert np.abs(paper_slew_reference[1:]).max() > 0


_STATES = textwrap.dedent("""
    import json, os, sys
    sys.path.insert(0, sys.argv[1])
    from fmu_host import Slave
    from fmpy.fmi1 import FMICallException
    crane, wind = sys.argv[2], sys.argv[3]
    out = {"pid": os.getpid()}
    def run(s, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            s.set({"slew.rate.cmd": 0.02 if k < 60 else -0.01, "wind.head.vel.x": 3.0})
            s.fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            rows.append(list(s.out().values()))
        return rows
    a = Slave(crane, name="a").init(reals={"payload.mass": 2e4}, ints={"rope.falls": 6})
    run(a, 0, 50)
    st = a.fmu.getFMUstate()
    first = run(a, 50, 30)
    a.fmu.setFMUstate(st)
    again = run(a, 50, 30)
    out["set_get"] = first == again
    blob = a.fmu.serializeFMUstate(st)
    b = Slave(crane, name="b").init()
    st_b = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(st_b)
    out["serialize"] = run(b, 50, 30) == first
    out["ints"] = a.fmu.getInteger([a.vr["rope.falls"]])
    out["bools"] = a.fmu.getBoolean([a.vr["rope.slack"]])
    a.fmu.freeFMUstate(st); b.fmu.freeFMUstate(st_b)
    out["terminated"] = a.fmu.getBooleanStatus(3)  # fmi2Terminated
    out["last_time"] = a.fmu.getRealStatus(2)      # fmi2LastSuccessfulTime
    a.close(); b.close()
    # a refusal with its status: a bad parameter refused at fmi2ExitInitializationMode
    c = Slave(crane, name="c")
    try:
        c.init(reals={"payload.mass": -5.0})
        out["refused"] = None
    except FMICallException as e:
        out["refused"] = str(e)
    out["refusal_log"] = [(s, m) for s, m in c.log if s >= 3]
    c.fmu.freeInstance()
    # the info messages come through with logging on, with their status
    out["info_log"] = [(s, m) for s, m in a.log if s == 0][:3]
    w = Slave(wind, name="w").init(reals={"mean.speed": 8.0, "onset.time": 0.0})
    w.set({"head.height": 100.0, "payload.height": 50.0})
    w.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    out["wind"] = w.get("head.speed")
    w.close()
    print(json.dumps(out))
""")


@pytest.mark.parametrize("version", OTHER_VERSIONS + [PY])
def test_state_refusals_and_logging_out_of_process(fmus, version):
    """Get/set state and serialize/deserialize into a fresh instance replay bitwise; Integer
    and Boolean getters and status queries work; a bad parameter is refused by
    fmi2ExitInitializationMode with fmi2Error and its message logged at fmi2Error; info
    messages arrive with logging on. ``version`` = the build's: forced out of process."""
    py = sys.executable if version == PY else other_python(version)
    env = {**os.environ, **({"CRANE_COSIM_OUT_OF_PROCESS": "1"} if version == PY else {})}
    r = subprocess.run([py, "-c", _STATES, str(TESTS), str(fmus["Crane"]), str(fmus["Wind"])],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, report(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["set_get"] and out["serialize"], out
    assert out["ints"] == [6] and out["bools"] == [False]
    assert out["terminated"] is False and abs(out["last_time"] - 0.8) < 1e-12
    assert out["refused"] and "fmi2ExitInitializationMode" in out["refused"], out
    assert any("payload.mass" in m for s, m in out["refusal_log"]), out["refusal_log"]
    assert any("out of process" in m for s, m in out["info_log"]), out["info_log"]
    assert out["wind"] > 0


_TURNS = textwrap.dedent("""
    import glob, json, os, sys
    sys.path.insert(0, sys.argv[1])
    from fmu_host import Slave
    vals = []
    for i in range(6):      # fmpy dlclose()s the FMU's library after every fmi2FreeInstance
        s = Slave(sys.argv[2], name=f"turn{i}").init()
        for k in range(20):
            s.set({"slew.rate.cmd": 0.02})
            s.fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
        vals.append(s.out())
        s.close()
    left = [x for f in glob.glob(f"/proc/{os.getpid()}/task/*/children")
            for x in open(f).read().split()]
    print(json.dumps({"same": all(v == vals[0] for v in vals), "left": left}))
""")


def test_instances_in_turn_with_the_library_unloaded_between_them(fmus):
    """fmpy unloads the FMU's library after each fmi2FreeInstance and loads it again for the
    next instance: out of process, six instances in turn give the same outputs and leave
    no worker (the loader stays mapped once its spawner thread exists)."""
    py, env = _host_python()
    r = subprocess.run([py, "-c", _TURNS, str(TESTS), str(fmus["Crane"])],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, report(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out == {"same": True, "left": []}


# --- the worker never outlives its instance -------------------------------------------------

_HOST = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, sys.argv[1])
    from fmu_host import Slave
    s = Slave(sys.argv[2], name="kill-me").init()
    print("ready", flush=True)
    k = 0
    while True:
        if sys.argv[3] == "busy":
            s.fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            k += 1
        else:
            time.sleep(0.05)
""")


def children(pid: int) -> set[int]:
    out = set()
    for f in glob.glob(f"/proc/{pid}/task/*/children"):
        try:
            out |= {int(x) for x in Path(f).read_text().split()}
        except OSError:
            pass
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"      # a zombie no longer runs


def _host_python():
    """A Python of another version if one is available, else the build's forced out of
    process: (python, env)."""
    for v in OTHER_VERSIONS:
        if _find_python(v):
            try:
                return other_python(v), dict(os.environ)
            except pytest.skip.Exception:
                continue
    return sys.executable, {**os.environ, "CRANE_COSIM_OUT_OF_PROCESS": "1"}


@pytest.mark.parametrize("activity", ["idle", "busy"])
def test_sigkill_of_the_host_leaves_no_worker_after_2_s(fmus, activity):
    py, env = _host_python()
    host = subprocess.Popen([py, "-c", _HOST, str(TESTS), str(fmus["Crane"]), activity],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = host.stdout.readline()
        assert line.strip() == "ready", host.stderr.read() if host.poll() is not None else line
        workers = children(host.pid)
        assert len(workers) == 1 and all(alive(w) for w in workers), workers
        time.sleep(0.2)
        host.kill()
        host.wait(timeout=30)
        deadline = time.monotonic() + 2.0
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not any(alive(w) for w in workers), f"worker(s) {workers} outlived the host"
    finally:
        if host.poll() is None:
            host.kill()
            host.wait(timeout=30)


_DYING = textwrap.dedent("""
    import glob, json, os, signal, sys, threading, time
    sys.path.insert(0, sys.argv[1])
    from fmu_host import Slave
    from fmpy.fmi1 import FMICallException
    def worker_of_me():
        kids = set()
        for f in glob.glob(f"/proc/{os.getpid()}/task/*/children"):
            kids |= {int(x) for x in open(f).read().split()}
        new = kids - seen
        seen.update(kids)
        return new.pop()
    seen = set()
    out = {}
    # 1. killed while stepping
    s = Slave(sys.argv[2], name="dies").init()
    pid = worker_of_me()
    threading.Timer(0.2, os.kill, (pid, signal.SIGKILL)).start()
    t0 = time.monotonic()
    try:
        k = 0
        while time.monotonic() - t0 < 30:
            s.fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            k += 1
        out["died"] = None
    except FMICallException as e:
        out["died"] = str(e)
    out["died_log"] = [m for st, m in s.log if st >= 3]
    try:
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        out["after"] = "ok"
    except FMICallException as e:
        out["after"] = str(e)
    s.fmu.freeInstance()
    # 2. a worker that stops answering: bounded by CRANE_COSIM_WORKER_TIMEOUT
    h = Slave(sys.argv[2], name="hangs").init()
    pid = worker_of_me()
    os.kill(pid, signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        h.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        out["hung"] = None
    except FMICallException as e:
        out["hung"] = str(e)
    out["hung_seconds"] = time.monotonic() - t0
    out["hung_log"] = [m for st, m in h.log if st >= 3]
    h.fmu.freeInstance()
    out["left"] = sorted(int(x) for f in glob.glob(f"/proc/{os.getpid()}/task/*/children")
                         for x in open(f).read().split())
    print(json.dumps(out))
""")


def test_a_worker_that_dies_or_hangs_mid_step_is_fmi2error_never_a_hang(fmus):
    py, env = _host_python()
    env["CRANE_COSIM_WORKER_TIMEOUT"] = "1"
    r = subprocess.run([py, "-c", _DYING, str(TESTS), str(fmus["Crane"])],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, report(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["died"] and "fmi2DoStep" in out["died"], out
    assert any(re.search(r"fmi2DoStep: the model's worker process \(pid \d+\) ended "
                         r"unexpectedly \(it was killed by signal 9", m)
               for m in out["died_log"]), out["died_log"]
    assert out["after"] != "ok"
    assert out["hung"] and any("did not answer within 1 s (CRANE_COSIM_WORKER_TIMEOUT)" in m
                               for m in out["hung_log"]), out
    assert out["left"] == [], out      # both workers reaped


# --- the small FMUs that use the host's Python -------------------------------------------------

def test_host_python_build_keeps_the_small_fmu(tmp_path, bare_c_host):
    """``build_fmus.py --host-python`` builds today's FMU: no embedded runtime, the record of
    the build's Python (absolute paths, kind host-python), a few hundred kB; it runs in a C
    host of this machine."""
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--host-python",
                        "--no-check", "--out", str(tmp_path), "Wind"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, report(r)
    fmu = tmp_path / "Wind.fmu"
    assert fmu.stat().st_size < 2e6
    with zipfile.ZipFile(fmu) as z:
        rec = read_record(z.read(RECORD).decode())
        assert not any(n.startswith("resources/python/") for n in z.namelist())
    assert rec["kind"] == ["host-python"] and rec["home"] == [sys.base_prefix]
    d = Path(extract(str(fmu), unzipdir=str(tmp_path / "x")))
    u = SimpleNamespace(dir=d, md=read_model_description(str(d)))
    res, vals = c_run(bare_c_host, u, "Wind", n=50)
    assert res.returncode == 0 and vals, report(res)
