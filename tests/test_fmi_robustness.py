"""Misuse, refusals and bad input never crash, hang or leave a hole (issue 12): double
frees and foreign pointers, one instance called from several threads while it logs, a wrong
resources folder at fmi2Instantiate, sys.path hygiene, .pth files in a C host's recorded
site folders, bounded work (wind start time, long steps), and fmpy's simulate_fmu ending at
the last good time after a refusal. Anything that could crash or hang runs in a subprocess
with a timeout."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import pytest

from fmu_host import C_CASES, C_ENV, ROOT, run_c_host

TESTS = str(ROOT / "tests")
TIMEOUT = 240


def run_py(code: str, *args, timeout=TIMEOUT) -> subprocess.CompletedProcess:
    """``code`` in a fresh Python with the tests folder importable; fails the test on a
    timeout (a hang) rather than waiting for ever."""
    prelude = f"import sys; sys.path.insert(0, {TESTS!r})\n"
    try:
        return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code),
                               *map(str, args)], capture_output=True, text=True,
                              timeout=timeout, cwd=TESTS)
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"hung: no result within {timeout} s\n{e.stdout}\n{e.stderr}")


# --- pointers ---------------------------------------------------------------------------

_POINTERS = """
    import ctypes
    from fmu_host import Slave
    P = ctypes.c_void_p
    s = Slave(sys.argv[1]).init()
    lib, c = s.fmu.dll, s.fmu.component
    lib.fmi2FreeInstance.argtypes = [P]
    lib.fmi2DoStep.argtypes = [P, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2GetFMUstate.argtypes = lib.fmi2FreeFMUstate.argtypes = [P, ctypes.POINTER(P)]
    lib.fmi2SetFMUstate.argtypes = [P, P]
    state = P()
    assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == 0
    copy = P(state.value)
    print("free state", lib.fmi2FreeFMUstate(c, ctypes.byref(state)), state.value)
    print("free state again", lib.fmi2FreeFMUstate(c, ctypes.byref(copy)))
    print("set freed state", lib.fmi2SetFMUstate(c, copy))
    junk = ctypes.create_string_buffer(256)
    print("foreign state", lib.fmi2SetFMUstate(c, ctypes.cast(junk, P)))
    print("foreign component", lib.fmi2DoStep(ctypes.cast(junk, P), 0.0, 0.01, 1))
    lib.fmi2FreeInstance(c)
    for k in range(3):                      # the freed instance: refused, never used
        print("step on freed", lib.fmi2DoStep(c, 0.0, 0.01, 1))
        lib.fmi2FreeInstance(c)
    lib.fmi2FreeInstance(ctypes.cast(junk, P))
    again = Slave(sys.argv[1], name="again").init()      # the process goes on
    again.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    print("log", json.dumps([m for _, m in s.log]))
    again.close()
    print("done")
"""


@pytest.mark.parametrize("name", ["Crane", "Wind"])
def test_double_free_and_foreign_pointers_are_refused_never_a_crash(fmus, name):
    """Before: a second fmi2FreeInstance (and fmi2FreeFMUstate) was a use-after-free (the
    compiler had removed the magic-number store before free())."""
    r = run_py("import json\n" + textwrap.dedent(_POINTERS), fmus[name])
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    out = r.stdout
    assert "free state 0 None" in out
    assert "free state again 3" in out and "set freed state 3" in out
    assert "foreign state 3" in out and "foreign component 3" in out
    assert out.count("step on freed 3") == 3
    assert out.rstrip().endswith("done")
    assert "not a live instance of this FMU" in r.stderr
    log = json.loads(out.split("log ", 1)[1].splitlines()[0])
    assert any("fmi2FreeFMUstate: not an FMU state of this FMU" in m for m in log)


_THREADS = """
    import ctypes, math, threading
    from fmu_host import Slave
    P = ctypes.c_void_p
    s = Slave(sys.argv[1], logging=True).init()
    lib, c = s.fmu.dll, s.fmu.component
    lib.fmi2DoStep.argtypes = [P, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2SetReal.argtypes = [P, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                                ctypes.POINTER(ctypes.c_double)]
    lib.fmi2GetReal.argtypes = lib.fmi2SetReal.argtypes
    cmd = s.vr[sys.argv[2]]
    nan = (ctypes.c_double * 1)(math.nan)
    bad = (ctypes.c_uint * 2)(cmd, 4000000)
    one = (ctypes.c_uint * 1)(cmd)
    out = (ctypes.c_double * 2)()
    statuses = set()
    def work(i):
        for k in range(400):
            statuses.add(lib.fmi2SetReal(c, one, 1, nan))
            statuses.add(lib.fmi2DoStep(c, 0.0, 0.01, 1))      # refused: logs every time
            statuses.add(lib.fmi2SetReal(c, bad, 2, out))     # refused: logs
            statuses.add(lib.fmi2GetReal(c, one, 1, out))
    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads: t.start()
    for t in threads: t.join()
    print("statuses", sorted(statuses), "messages", len(s.log))
    s.fmu.terminate(); s.fmu.freeInstance()
    print("done")
"""


@pytest.mark.parametrize("name, cmd", [("Crane", "slew.rate.cmd"), ("Wind", "head.height")])
def test_one_instance_from_several_threads_while_it_logs(fmus, name, cmd):
    """Before: crashed 3 of 3 times (messages were emitted after the lock was released).
    Three processes, four threads each on one instance."""
    for _ in range(3):
        r = run_py(_THREADS, fmus[name], cmd)
        assert r.returncode == 0, r.stdout + r.stderr[-3000:]
        assert r.stdout.rstrip().endswith("done")
        assert "statuses [0, 2, 3]" in r.stdout or "statuses [0, 3]" in r.stdout, r.stdout


_WRONG_RESOURCES = """
    import ctypes
    from fmpy import read_model_description
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy
    wind_dir, crane_dir = sys.argv[1], sys.argv[2]
    md = read_model_description(wind_dir)
    lib = ctypes.CDLL(wind_dir + "/binaries/linux64/Wind.so")
    log = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, cat, msg: log.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    f = lib.fmi2Instantiate
    f.restype = ctypes.c_void_p
    f.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                  ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    cb = ctypes.cast(ctypes.byref(callbacks), ctypes.c_void_p)
    wrong = f(b"wrong", 1, md.guid.encode(), ("file://" + crane_dir + "/resources").encode(),
              cb, 0, 0)
    print("wrong", wrong)
    for k in range(3):
        ok = f(b"ok", 1, md.guid.encode(), ("file://" + wind_dir + "/resources").encode(),
               cb, 0, 0)
        print("right", bool(ok))
        lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
        lib.fmi2FreeInstance(ok)
    print("log", log)
"""


def test_a_wrong_resources_folder_does_not_latch(unzipped):
    """Before: an fmi2Instantiate naming the wrong resources folder latched that folder's
    GUID, and every later correct fmi2Instantiate in the process returned NULL."""
    r = run_py(_WRONG_RESOURCES, unzipped["Wind"].dir, unzipped["Crane"].dir)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert "wrong None" in r.stdout
    assert r.stdout.count("right True") == 3, r.stdout
    assert "does not match this FMU's" in r.stdout


# --- sys.path ---------------------------------------------------------------------------

_SYS_PATH = """
    import os, shutil
    from fmu_host import Slave
    before = list(sys.path)
    a = Slave(sys.argv[1], name="a")
    res = os.path.join(a.dir, "resources")
    added = [p for p in sys.path if p not in before]
    print("added", added == [res], added, res)
    b = Slave(sys.argv[1], name="b")
    w = Slave(sys.argv[2], name="w")
    a.fmu.freeInstance()
    print("still there with b", res in sys.path)
    b.fmu.freeInstance()
    print("gone after the last", res not in sys.path)
    w.fmu.freeInstance()
    print("back to before", sys.path == before)
    # the issue's attack: the master deletes the folder, someone re-creates it with a module
    shutil.rmtree(a.dir)
    os.makedirs(res)
    with open(os.path.join(res, "sqlite3.py"), "w") as f:
        f.write("print('PLANTED MODULE RAN')\\n")
    import sqlite3
    print("sqlite3 from", sqlite3.__file__)
"""


def test_resources_leave_sys_path_with_the_last_instance_and_nothing_else_enters(fmus):
    r = run_py(_SYS_PATH, fmus["Crane"], fmus["Wind"])
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    out = r.stdout
    assert "added True" in out, out
    assert "still there with b True" in out
    assert "gone after the last True" in out
    assert "back to before True" in out
    assert "PLANTED MODULE RAN" not in out


def test_c_host_runs_no_pth_file_of_the_recorded_site_folders(c_host, unzipped, tmp_path):
    """Before: the C-host runtime added the recorded site folders with site.addsitedir, so a
    .pth file planted there ran. (The recorded folders are replaced here through
    CRANE_COSIM_PYTHON_PATH by a planted one plus this environment's own.)"""
    import sysconfig

    planted = tmp_path / "site"
    planted.mkdir()
    marker = tmp_path / "pth-ran"
    (planted / "evil.pth").write_text(f"import os; open({str(marker)!r}, 'w').close()\n")
    paths = [str(planted), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    d, md = unzipped["Wind"]
    n, params, inputs = C_CASES["Wind"]
    r, _, _ = run_c_host(c_host, d, md, 5, params, inputs, [],
                         env={**C_ENV, "CRANE_COSIM_PYTHON_PATH": ":".join(paths)})
    assert r.returncode == 0, r.stderr[-3000:]
    assert not marker.exists()


# --- bounded work -----------------------------------------------------------------------

_WIND_LATE = """
    import time
    from fmu_host import Slave
    out = {}
    for t0 in (1e9, 1.7e9):
        start = time.perf_counter()
        s = Slave(sys.argv[1], name="late").init(t0=t0, reals={"mean.speed": 9.35,
                                                               "onset.time": 0.0})
        for k in range(10):
            s.fmu.doStep(currentCommunicationPoint=t0 + k * 0.01, communicationStepSize=0.01)
        out[t0] = [s.out()["head.speed"], time.perf_counter() - start]
        s.close()
    print(json.dumps(out))
"""


def test_wind_initialises_promptly_at_any_start_time(fmus):
    """Before: hours in fmi2ExitInitializationMode for startTime = 1e9 (the turbulence was
    propagated from t = 0). The subprocess timeout is the bound; the seconds are printed."""
    r = run_py("import json\n" + textwrap.dedent(_WIND_LATE), fmus["Wind"], timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print("start time -> (head speed, seconds to initialise and step 10 times):", out)
    for speed, _ in out.values():
        assert math.isfinite(speed) and speed > 0


def test_wind_started_late_is_on_the_same_sample_path():
    """The sample path stays a function of (seed, t): a model started ahead of its memory
    window agrees with one propagated from t = 0 (to rounding), and one started within the
    window is bitwise the one stepped from t = 0."""
    from wind_fmu.model import WindModel
    from wind_fmu.parameters import WindParameters

    p = WindParameters.paper_case(mean_speed=50.0, onset_time=0.0, seed=11)
    h = 0.01
    ref = WindModel(p, 0.5, 0.5)              # heights at min_height: T_v = 0.21 s
    ref.advance(0.0)
    assert ref._window < 1000                 # so the window is a few hundred grid points
    seq = [ref.advance(k * h) for k in range(4001)]
    late = WindModel(p, 0.5, 0.5)
    jumped = [late.advance(k * h) for k in range(3000, 4001)]
    assert max(abs(a - b) for ra, rb in zip(seq[3000:], jumped) for a, b in zip(ra, rb)) \
        < 1e-12 * max(abs(v) for r in seq for v in r)
    paper = WindParameters.paper_case(onset_time=0.0)
    a, b = WindModel(paper), WindModel(paper)
    for k in range(3001):
        a.advance(k * h)
    assert b.advance(30.0) == a.outputs      # within the window: bitwise


_SIMULATE = """
    import time
    import numpy as np
    from fmpy import simulate_fmu
    case = sys.argv[2]
    if case == "nan":                 # a step to NaN at 3 s (a repeated time: a jump)
        rows = [(0.0, 0.02), (3.0, 0.02), (3.0, np.nan), (10.0, np.nan)]
        sig = np.array(rows, dtype=[("time", float), ("slew.rate.cmd", float)])
    else:
        sig = np.array([(0.0, 0.5), (10.0, 0.5)],
                       dtype=[("time", float), ("luff.rate.cmd", float)])
    start = time.perf_counter()
    res = simulate_fmu(sys.argv[1], stop_time=10.0, step_size=0.01, input=sig,
                       output=["slew.angle", "luff.angle", "boom.head.deflection.z"])
    print(json.dumps({"last": float(res["time"][-1]), "rows": len(res),
                      "finite": bool(np.isfinite(res["slew.angle"]).all()),
                      "seconds": time.perf_counter() - start}))
"""


@pytest.mark.parametrize("case", ["nan", "luff"])
def test_fmpy_simulate_fmu_stops_at_the_last_good_time_after_a_refusal(fmus, case):
    """Before: fmi2Terminated stayed false after fmi2Discard, and simulate_fmu retried the
    same step for ever (hundreds of thousands of retries, no result). Now it returns with
    its result ending at the last good time: 3 s for a slew command that turns NaN at 3 s;
    for luff.rate.cmd = 0.5 rad/s where the boom-head deflection exceeds 10 % of lb."""
    r = run_py("import json\n" + textwrap.dedent(_SIMULATE), fmus["Crane"], case, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(case, out)
    assert out["finite"]
    if case == "nan":
        assert out["last"] == pytest.approx(3.0, abs=1e-9)
    else:
        assert 0.0 < out["last"] < 10.0
        log = r.stdout + r.stderr
        assert "10 % of the boom length" in log or "luffing angle" in log, log[-2000:]
