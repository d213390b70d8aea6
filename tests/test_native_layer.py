"""The project's native FMI layer (``native/``, put into both FMUs by ``build_fmus.py``):
what the FMUs carry, C hosts with no Python environment set up, error reporting, the
lifecycle edges of the FMI 2.0 API, memory (valgrind, leaks per instantiate/free cycle),
per-step cost against pythonfmu's stock binary, and the fallback to that binary.

Most runs happen in subprocesses (C host, fmpy scripts): a crash there is a failed
assertion here, not a dead test session. The stock-binary FMU these tests compare against
is built by the fallback test's fixture (``CC=/nonexistent``), so it is the fallback itself.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import pytest
from fmpy.fmi1 import FMICallException

from fmu_host import C_CASES, C_ENV, ROOT, H, Slave, fmpy_reference, read_record, run_c_host

RUNS = 20                       # repetitions the issue asks for
RECORD = "resources/crane_cosim_python.cfg"


def pythonfmu_binary(platform: str) -> bytes:
    """pythonfmu's stock binary, from the installed distribution (not ``import pythonfmu``:
    in this process that may be a copy bundled in an FMU loaded earlier)."""
    from importlib.metadata import distribution

    dist = distribution("pythonfmu")
    f = next(f for f in dist.files if f"resources/binaries/{platform}/" in str(f)
             and f.suffix in (".so", ".dll"))
    return Path(dist.locate_file(f)).read_bytes()


# --- what the FMUs carry -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_fmus_carry_the_native_layer_and_the_python_record(fmus, unzipped, name):
    """binaries/linux64/<id>.so is our loader (not pythonfmu's binary), beside it the
    implementation; no other platform (pythonfmu's win64 DLL is dropped unless the build
    asks for it with --stock-win64); the record names this Python."""
    with zipfile.ZipFile(fmus[name]) as z:
        names = set(z.namelist())
        loader = z.read(f"binaries/linux64/{name}.so")
        assert f"binaries/linux64/{name}-python.so" in names
        assert loader != pythonfmu_binary("linux64")
        assert not any(n.startswith("binaries/win64/") for n in names)
        rec = read_record(z.read(RECORD).decode())
    md = unzipped[name][1]
    assert rec["version"] == [f"{sys.version_info.major}.{sys.version_info.minor}"]
    assert rec["guid"] == [md.guid]
    if rec.get("kind") == ["portable"]:      # issue 10: the embedded runtime, relative paths
        # (a site folder only where packages are carried: the lean FMUs carry none)
        for key in ("home", "libpython", "stdlib", *(["site"] if "site" in rec else [])):
            assert rec[key] and not any(v.startswith("/") for v in rec[key]), rec
        assert "numpy" not in rec.get("package", [""])[0], rec
        assert (unzipped[name][0] / "resources" / rec["libpython"][0]).is_file()
    else:                                    # --host-python: the build's own Python
        assert rec["home"] == [sys.base_prefix]
        assert sysconfig.get_paths()["purelib"] in rec["site"]
        assert Path(rec["libpython"][0]).is_file()
    assert md.coSimulation.canInterpolateInputs in (False, None)


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_loader_has_no_python_symbols_and_nothing_links_libpython(unzipped, name):
    """A library with undefined Python symbols cannot be dlopen()ed by a C host; a
    DT_NEEDED libpython would give a statically linked Python host a second copy."""
    if not (shutil.which("nm") and shutil.which("readelf")):
        pytest.skip("no binutils")
    d = unzipped[name][0] / "binaries" / "linux64"
    loader, impl = d / f"{name}.so", d / f"{name}-python.so"
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(loader)],
                               capture_output=True, text=True, check=True).stdout
    assert not re.search(r"\b_?Py", undefined), undefined
    exported = subprocess.run(["nm", "-D", "--defined-only", str(loader)],
                              capture_output=True, text=True, check=True).stdout
    fmi = set(re.findall(r"\b(fmi2\w+)", exported))
    stock = {"fmi2" + n for n in """GetTypesPlatform GetVersion SetDebugLogging Instantiate
        FreeInstance SetupExperiment EnterInitializationMode ExitInitializationMode Terminate
        Reset GetReal GetInteger GetBoolean GetString SetReal SetInteger SetBoolean SetString
        GetFMUstate SetFMUstate FreeFMUstate SerializedFMUstateSize SerializeFMUstate
        DeSerializeFMUstate GetDirectionalDerivative SetRealInputDerivatives
        GetRealOutputDerivatives DoStep CancelStep GetStatus GetRealStatus GetIntegerStatus
        GetBooleanStatus GetStringStatus""".split()}
    assert fmi == stock
    impl_exports = subprocess.run(["nm", "-D", "--defined-only", str(impl)],
                                  capture_output=True, text=True, check=True).stdout
    assert re.findall(r" [A-Z] (\w+)", impl_exports) == ["crane_cosim_fmi2_api"]
    for lib in (loader, impl):
        dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True,
                             check=True).stdout
        assert "libpython" not in dyn, dyn


# --- C hosts without any Python set-up -----------------------------------------------------

def _c_runs(c_host, unzipped, name, runs, workers=2):
    d, md = unzipped[name]
    n, params, inputs = C_CASES[name]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    with ThreadPoolExecutor(workers) as pool:
        results = list(pool.map(
            lambda _: run_c_host(c_host, d, md, n, params, inputs, outputs), range(runs)))
    return results, outputs, n, params, inputs


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_c_host_twenty_runs_exit_0_with_fmpys_outputs(c_host, fmus, unzipped, name):
    """20 processes (two at a time), each: dlopen, instantiate, initialise, the case's steps
    (1000 for the crane), terminate, free, return from main. Environment: PATH only (no
    LD_PRELOAD, PYTHONHOME, PYTHONPATH). Every run exits 0 and gives bitwise fmpy's
    outputs. (pythonfmu's stock binary cannot even be loaded like this: undefined symbol
    _Py_NoneStruct; with LD_PRELOAD it aborts at exit.)"""
    results, outputs, n, params, inputs = _c_runs(c_host, unzipped, name, RUNS)
    codes = [r.returncode for r, _, _ in results]
    print(f"{name}: exit codes over {RUNS} runs: {codes}")
    bad = [(r.returncode, r.stderr[-2000:]) for r, lines, _ in results
           if r.returncode != 0 or not lines or lines[-1] != "done rc 0"]
    assert not bad, bad[0]
    ref = fmpy_reference(fmus[name], params, inputs, n)
    want = {k: ref[k] for k in outputs}
    for _, _, values in results:
        assert values == want


def test_c_host_without_its_python_fails_cleanly_with_a_message(c_host, unzipped, tmp_path):
    """A missing libpython, a missing home and a wrong version in the record:
    fmi2Instantiate returns NULL (host exit 3) with the reason in the log; no crash. A
    wrong site path does not matter to an FMU that carries no third-party package."""
    d, md = unzipped["Wind"]
    n, params, inputs = C_CASES["Wind"]

    def run(env, folder=d):
        r, _, _ = run_c_host(c_host, folder, md, 5, params, inputs, [], env={**C_ENV, **env})
        assert r.returncode == 3, (r.returncode, r.stderr)
        assert "fmi2Instantiate failed" in r.stderr
        return r.stderr

    err = run({"CRANE_COSIM_PYTHON_LIB": "/nonexistent/libpython3.so"})
    assert "cannot load the Python library '/nonexistent/libpython3.so'" in err
    assert "CRANE_COSIM_PYTHON_LIB" in err
    err = run({"CRANE_COSIM_PYTHON_HOME": "/nonexistent"})
    assert "Python home '/nonexistent' has no standard library" in err
    # a wrong site path: the lean FMU imports nothing from one (no numpy), so it runs
    r, _, _ = run_c_host(c_host, d, md, 5, params, inputs, [],
                         env={**C_ENV, "CRANE_COSIM_PYTHON_PATH": "/nonexistent"})
    assert r.returncode == 0, (r.returncode, r.stderr)
    copy = tmp_path / "Wind"
    shutil.copytree(d, copy)
    cfg = copy / RECORD
    cfg.write_text(re.sub(r"(?m)^version=.*$", "version=3.1", cfg.read_text()))
    err = run({}, copy)
    assert "built for Python 3.1 but the process runs Python " \
           f"{sys.version_info.major}.{sys.version_info.minor}" in err


def _counts(stdout: str, key: str) -> dict[int, int]:
    return {int(m[0]): int(m[1]) for m in re.findall(rf"(?m)^{key} (\d+) (-?\d+)", stdout)}


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_no_leak_per_instantiate_free_cycle(c_host, unzipped, name):
    """2000 cycles of instantiate, initialise, 5 steps (inputs set before each), get,
    terminate, free in one C host process. After a full garbage collection, the number of
    Python objects alive and the malloc heap in use must not grow from cycle 1000 to 2000:
    less than one object per 10 cycles, less than 16 bytes per cycle. (The stock binary:
    191 objects and 4.5 kB per cycle.)"""
    d, md = unzipped[name]
    _, params, inputs = C_CASES[name]
    r, _, _ = run_c_host(c_host, d, md, 5, params, inputs, [], extra=["--cycles", "2000"],
                         timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    blocks, heap = _counts(r.stdout, "pyblocks"), _counts(r.stdout, "heap")
    assert set(blocks) == set(heap) == {1, 200, 1000, 2000}, r.stdout
    per_cycle = (blocks[2000] - blocks[1000]) / 1000, (heap[2000] - heap[1000]) / 1000
    print(f"{name}: per cycle over 1000 cycles: {per_cycle[0]} Python objects, "
          f"{per_cycle[1]} heap bytes")
    assert per_cycle[0] < 0.1 and per_cycle[1] < 16, r.stdout


def _valgrind_errors(log: str, ours: str):
    """The Invalid read/write/free errors of a memcheck log, and those attributed to the
    library files whose path contains ``ours``: one of the first 6 frames of the error, or
    of the first 8 frames where the block was freed, is in them."""
    errors, mine = [], []
    for block in re.split(r"(?m)^==\d+== \n", log):
        lines = [ln.split("== ", 1)[-1] for ln in block.splitlines()]
        head = next((i for i, ln in enumerate(lines) if ln.startswith("Invalid ")), None)
        if head is None:
            continue
        errors.append("\n".join(lines[head:head + 12]))
        frames = [ln for ln in lines[head + 1:head + 7] if re.match(r"\s*(at|by) 0x", ln)]
        freed = next((i for i, ln in enumerate(lines) if "free'd" in ln), None)
        if freed is not None:
            frames += lines[freed + 1:freed + 9]
        if any(ours in f for f in frames):
            mine.append("\n".join(lines[head:]))
    return errors, mine


def test_valgrind_memcheck_of_the_c_host(c_host, unzipped):
    """The C host under valgrind memcheck, Crane and Wind at the same time: 3 cycles of
    instantiate .. free, each with 20 steps and an fmi2GetReal of a value reference that
    does not exist (a Python exception: fmi2Error, the instance goes on). No invalid read,
    write or free attributed to our libraries. Python runs with PYTHONMALLOC=malloc so that
    memcheck sees its objects. (The stock binary: after its fatal, 14 invalid reads of
    blocks it freed.)"""
    vg = shutil.which("valgrind")
    if vg is None:
        pytest.skip("no valgrind")

    def run(name):
        d, md = unzipped[name]
        _, params, inputs = C_CASES[name]
        args = [vg, "--tool=memcheck", "--error-limit=no", "--num-callers=30",
                str(c_host.exe), str(d), name, md.guid, "20", repr(H)]
        vr = {v.name: v.valueReference for v in md.modelVariables}
        for k, v in inputs.items():
            args += ["u", str(vr[k]), repr(float(v))]
        args += ["--bad-vr", "--cycles", "3"]
        return subprocess.run(args, env={**C_ENV, "PYTHONMALLOC": "malloc"},
                              capture_output=True, text=True, timeout=600, cwd=d)

    with ThreadPoolExecutor(2) as pool:
        results = dict(zip(["Crane", "Wind"], pool.map(run, ["Crane", "Wind"])))
    for name, r in results.items():
        summary = re.findall(r"ERROR SUMMARY: .*", r.stderr)
        errors, mine = _valgrind_errors(r.stderr, "/binaries/linux64/")
        print(f"{name}: {summary[-1] if summary else '?'}; invalid accesses {len(errors)}, "
              f"attributed to our libraries {len(mine)}")
        assert r.returncode == 0, r.stderr[-3000:]
        assert r.stdout.count("bad vr status 3") == 3, r.stdout     # fmi2Error, not fatal
        assert r.stdout.splitlines()[-1] == "done rc 0"
        assert not mine, mine[0]
        assert summary


# --- Python hosts ---------------------------------------------------------------------------

_BAD_THEN_GOOD = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[2])
    from fmpy.fmi1 import FMICallException
    from fmu_host import Slave
    bad = Slave(sys.argv[1], name="bad", logging=False)      # errors arrive even so
    try:
        bad.init(reals={"payload.mass": -5.0})
    except FMICallException as e:
        status = e.status
    else:
        status = 0
    print("exit_initialization status", status)
    print("log:", bad.errors().replace("\\n", " | "))
    bad.close()                                   # terminate and free after the error
    ok = Slave(sys.argv[1], name="ok").init(reals={"payload.mass": 10e3})
    for k in range(1000):
        ok.set({"slew.rate.cmd": 0.03})
        ok.fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
    print("slew.angle", ok.get("slew.angle"))
    assert ok.errors() == "", ok.errors()
    ok.close()
""")


def test_fmpy_bad_parameter_is_an_error_at_initialisation_then_a_valid_run(fmus):
    """20 fmpy processes (two at a time): ``payload.mass = -5`` makes
    fmi2ExitInitializationMode return fmi2Error (3), with the parameter and its value in the
    log although logging is off; terminate and free work; a valid instance in the same
    process then runs 1000 steps; the process exits 0."""
    def run(_):
        return subprocess.run([sys.executable, "-c", _BAD_THEN_GOOD, str(fmus["Crane"]),
                               str(ROOT / "tests")], capture_output=True, text=True,
                              timeout=300)

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(run, range(RUNS)))
    print("exit codes over", RUNS, "runs:", [r.returncode for r in results])
    for r in results:
        assert r.returncode == 0, r.stdout + r.stderr[-3000:]
        assert "exit_initialization status 3" in r.stdout, r.stdout
        log = r.stdout.split("log:", 1)[1]
        assert "payload.mass" in log and "-5.0" in log, log
        assert float(r.stdout.split("slew.angle")[1]) == pytest.approx(0.3, rel=0.01)


def test_an_unknown_value_reference_is_an_error_and_the_instance_goes_on(fmus):
    """A value reference that does not exist is fmi2Error, refused by the native layer
    before the slave's code runs (it used to be a Python IndexError with its traceback);
    the instance keeps working, is terminated and freed, and the next instance is fine.
    (Stock: fmi2Fatal, then a segfault at the next fmi2Instantiate.)"""
    s = Slave(fmus["Crane"]).init()
    try:
        before = s.out()
        with pytest.raises(FMICallException) as e:
            s.fmu.getReal([4_000_000])
        assert e.value.status == 3
        log = s.errors()
        assert "fmi2GetReal: value reference 4000000 is not a variable of this FMU" in log
        assert "Traceback" not in log
        assert s.out() == before
        s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    finally:
        s.close()
    again = Slave(fmus["Crane"], name="again").init()
    try:
        again.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        assert again.errors() == ""
    finally:
        again.close()


def test_unsupported_calls_status_queries_and_reset(fmus):
    s = Slave(fmus["Crane"]).init(reals={"payload.mass": 10e3})
    f = s.fmu
    try:
        for call in (lambda: f.setRealInputDerivatives([s.vr["slew.rate.cmd"]], [1], [0.1]),
                     lambda: f.getRealOutputDerivatives([s.vr["slew.angle"]], [1]),
                     f.cancelStep):
            with pytest.raises(FMICallException) as e:
                call()
            assert e.value.status == 3
        assert "fmi2SetRealInputDerivatives: not supported" in s.errors()
        assert "canInterpolateInputs" in s.errors()
        for k in range(3):
            f.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        assert f.getRealStatus(2) == pytest.approx(3 * H)         # fmi2LastSuccessfulTime
        assert f.getStatus(0) == 0                                 # fmi2DoStepStatus: ok
        assert f.getBooleanStatus(3) is False                      # fmi2Terminated
        s.set({"slew.rate.cmd": float("nan")})
        with pytest.raises(FMICallException):
            f.doStep(currentCommunicationPoint=3 * H, communicationStepSize=H)
        assert f.getStatus(0) == 2                                 # discard
        assert f.getRealStatus(2) == pytest.approx(3 * H)
        f.reset()                                                  # a fresh slave
        s.log.clear()
        s.init()
        assert s.get("payload.mass") == 50e3
        s.set({"slew.rate.cmd": 0.0})
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
        assert s.errors() == ""
    finally:
        s.close()


def test_guid_mismatch_is_refused(unzipped):
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    d, md = unzipped["Wind"]
    log = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg:
                                       log.append((status, msg.decode())))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    f = FMU2Slave(guid="{not-this-fmu}", unzipDirectory=str(d), modelIdentifier="Wind",
                  instanceName="wrong")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(callbacks=cb)
    f.freeLibrary()
    assert log and log[0][0] == 3
    assert "GUID '{not-this-fmu}' does not match" in log[0][1] and md.guid in log[0][1]


def test_fmu_state_through_the_c_api_overwrite_and_free(fmus):
    """fmi2GetFMUstate into an existing state overwrites it; serialisation is cached and
    consistent; fmi2FreeFMUstate clears the pointer; a foreign pointer is refused."""
    s = Slave(fmus["Wind"]).init(reals={"mean.speed": 9.35, "onset.time": 0.0},
                                 inputs={"head.height": 120.0, "payload.height": 60.0})
    f, lib, c = s.fmu, s.fmu.dll, s.fmu.component
    P = ctypes.c_void_p
    lib.fmi2GetFMUstate.argtypes = lib.fmi2FreeFMUstate.argtypes = [P, ctypes.POINTER(P)]
    lib.fmi2SetFMUstate.argtypes = [P, P]
    lib.fmi2SerializedFMUstateSize.argtypes = [P, P, ctypes.POINTER(ctypes.c_size_t)]
    try:
        state = P()
        assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == 0 and state.value
        first = state.value
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
        at_h = s.out()
        size0 = ctypes.c_size_t()
        assert lib.fmi2SerializedFMUstateSize(c, state, ctypes.byref(size0)) == 0
        assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == 0     # overwrite in place
        assert state.value == first
        blob = f.serializeFMUstate(state)
        for k in range(1, 20):
            f.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        assert lib.fmi2SetFMUstate(c, state) == 0
        assert s.out() == at_h
        restored = f.deSerializeFMUstate(blob)
        f.setFMUState(restored)
        assert s.out() == at_h
        f.freeFMUState(restored)
        assert lib.fmi2FreeFMUstate(c, ctypes.byref(state)) == 0 and state.value is None
        junk = ctypes.create_string_buffer(64)
        assert lib.fmi2SetFMUstate(c, ctypes.cast(junk, P)) == 3
        assert "not an FMU state of this FMU" in s.errors()
    finally:
        s.close()


def test_python_threads_step_instances_concurrently(fmus):
    """fmpy releases the GIL in every FMI call; instances stepped from several Python
    threads at once give the histories they give alone. (libcosim's worker threads, which
    Python has never seen, are in test_fmu_hosts.py.)"""
    def history(name, seed):
        s = Slave(fmus["Wind"], name=name).init(
            reals={"mean.speed": 9.35, "onset.time": 0.0}, ints={"seed": seed},
            inputs={"head.height": 120.0, "payload.height": 60.0})
        try:
            out = []
            for k in range(200):
                s.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
                out.append(s.get("head.vel.x"))
            assert s.errors() == ""
            return out
        finally:
            s.close()

    alone = [history(f"alone{i}", i) for i in range(3)]
    got = [None] * 3

    def work(i):
        got[i] = history(f"thread{i}", i)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == alone and alone[0] != alone[1]


_LIBCOSIM_THREADS = textwrap.dedent("""
    import ctypes, gc, sys
    from libcosimpy import CosimLogging
    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    api = ctypes.pythonapi
    api.PyInterpreterState_Main.restype = ctypes.c_void_p
    api.PyInterpreterState_ThreadHead.restype = ctypes.c_void_p
    api.PyInterpreterState_ThreadHead.argtypes = [ctypes.c_void_p]
    api.PyThreadState_Next.restype = ctypes.c_void_p
    api.PyThreadState_Next.argtypes = [ctypes.c_void_p]
    def thread_states():
        n, t = 0, api.PyInterpreterState_ThreadHead(api.PyInterpreterState_Main())
        while t:
            n, t = n + 1, api.PyThreadState_Next(t)
        return n
    print("before", thread_states())
    for rep in range(3):
        ex = CosimExecution.from_step_size(step_size=10_000_000)
        for fmu in sys.argv[1:]:
            for i in range(2):
                ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name=f"{fmu[-8:]}{i}"))
        assert ex.step(50)
        print("during", thread_states())
        del ex
        gc.collect()
        print("after", thread_states())
""")


def test_libcosim_worker_threads_get_thread_states_that_go_with_them(fmus):
    """Two instances of each FMU stepped by libcosim's worker threads, three executions in
    a row: every step succeeds, the workers get Python thread states while they live and
    those are deleted when the workers exit (nothing accumulates per execution)."""
    if (os.cpu_count() or 1) < 2:
        pytest.skip("libcosim uses no worker thread on one core")
    r = subprocess.run([sys.executable, "-c", _LIBCOSIM_THREADS, str(fmus["Crane"]),
                        str(fmus["Wind"])], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    counts = [(k, int(v)) for k, v in re.findall(r"(before|during|after) (\d+)", r.stdout)]
    before = counts[0][1]
    assert all(v > before for k, v in counts if k == "during"), counts
    assert all(v == before for k, v in counts if k == "after"), counts


# --- fallback, and cost against the stock binary -------------------------------------------

@pytest.fixture(scope="module")
def stock_wind(tmp_path_factory):
    """Wind.fmu built with no C compiler (CC=/nonexistent): the fallback."""
    out = tmp_path_factory.mktemp("stock")
    r = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--out", str(out),
                        "--no-check", "Wind"], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "CC": "/nonexistent/cc"})
    return SimpleNamespace(result=r, fmu=out / "Wind.fmu")


def test_without_a_compiler_the_build_keeps_the_stock_binary_and_warns(stock_wind, tmp_path):
    r = stock_wind.result
    assert r.returncode == 0, r.stdout + r.stderr
    assert "WARNING: native FMI layer not built" in r.stderr
    assert "C compiler '/nonexistent/cc' not found" in r.stderr
    with zipfile.ZipFile(stock_wind.fmu) as z:
        assert z.read("binaries/linux64/Wind.so") == pythonfmu_binary("linux64")
        assert "binaries/linux64/Wind-python.so" not in z.namelist()
        assert RECORD not in z.namelist()
    # a compiler that fails: the same fallback
    r2 = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--out", str(tmp_path),
                         "--no-check", "Wind"], capture_output=True, text=True, timeout=300,
                        env={**os.environ, "CC": "false"})
    assert r2.returncode == 0 and "WARNING: native FMI layer not built" in r2.stderr
    assert "failed" in r2.stderr
    with zipfile.ZipFile(tmp_path / "Wind.fmu") as z:
        assert z.read("binaries/linux64/Wind.so") == pythonfmu_binary("linux64")
