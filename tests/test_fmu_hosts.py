"""Crane.fmu and Wind.fmu in hosts other than fmpy: libcosim (libcosimpy), and a C program
calling the FMI 2.0 C API (``tests/c_host/fmi2_host.c``). Each runs the same scenario as fmpy
(the ``Slave`` helper) and must give the same numbers.

Scenario: 10 ms communication steps; Crane with ``payload.mass`` = 10 t, a slew-rate command
of 0.03 rad/s from step ``K_SLEW`` on; Wind with a 9.35 m/s mean wind, 15 % turbulence and
its onset at 0.5 s. The wind is *not* connected to the crane in the libcosim runs (see
``test_libcosim_runs_crane_and_wind_as_fmpy_does``).
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmu_host import C_CASES, SLEW, WIND_PARAMS, H, Slave, fmpy_reference, run_c_host

NS = 1_000_000_000            # libcosim time unit: integer nanoseconds
H_NS = 10_000_000             # communication step, 10 ms
N = 250                       # steps of the libcosim runs (2.5 s)
K_SLEW = 20                   # the slew command applies from step K_SLEW (t = 0.2 s)
CRANE_PARAMS = {"payload.mass": 10e3}
OBSERVED = {"Crane": ("payload.swing.y", "boom.head.deflection.z"),
            "Wind": ("head.vel.x", "payload.vel.y")}
#: fmpy with its own step arithmetic (t = k * 0.01) against libcosim (t from integer ns):
#: largest allowed difference, relative to the largest magnitude of the signal
REL_TOL = 1e-12


# --- libcosim ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cosim():
    """libcosimpy, its log output cut to warnings before anything else of it runs."""
    from libcosimpy import CosimLogging

    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    return SimpleNamespace(Execution=CosimExecution, LocalSlave=CosimLocalSlave,
                           Observer=CosimObserver, Manipulator=CosimManipulator,
                           REAL=CosimVariableType.REAL)


class StepThreads:
    """Records the thread of every ``do_step`` of the slave classes loaded in this process.

    libcosim runs the FMUs in this interpreter (pythonfmu's binary imports ``crane_slave``
    and ``wind_slave`` here), so wrapping the classes' ``do_step`` sees which thread libcosim
    calls them from. Installed after the slaves are instantiated, removed afterwards."""

    CLASSES = (("crane_slave", "Crane"), ("wind_slave", "Wind"))

    def __init__(self):
        self.calls: list[tuple[int, str]] = []
        self._saved = []

    def install(self):
        for module, name in self.CLASSES:
            cls = getattr(sys.modules[module], name)
            original = cls.do_step              # the shared TableSlave's, inherited
            self._saved.append((cls, cls.__dict__.get("do_step")))

            def do_step(slave, t, h, _original=original):
                self.calls.append((threading.get_ident(), slave.instance_name))
                return _original(slave, t, h)

            cls.do_step = do_step

    def remove(self):
        for cls, own in self._saved:
            if own is None:
                del cls.do_step                 # back to the inherited one
            else:
                cls.do_step = own
        self._saved.clear()


def run_libcosim(cs, fmus, slaves, n=N, spy=None):
    """Run ``slaves`` ({instance name: (FMU name, {variable: initial value})}) in one
    execution of fixed 10 ms steps for ``n`` steps; every crane gets the slew command from
    step ``K_SLEW`` on through an override. Returns {instance: {variable: samples at
    t = k * H, k = 1..n}} of the ``OBSERVED`` variables."""
    ex = cs.Execution.from_step_size(step_size=H_NS)
    for inst, (fmu, _) in slaves.items():
        ex.add_local_slave(cs.LocalSlave(fmu_path=str(fmus[fmu]), instance_name=inst))
    idx = {inst: ex.slave_index_from_instance_name(inst) for inst in slaves}
    assert sorted(i for i in idx.values() if i is not None) == list(range(len(slaves))), idx
    vr = {inst: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
          for inst, i in idx.items()}
    for inst, (_, init) in slaves.items():
        for name, value in init.items():
            set_initial = ex.integer_initial_value if isinstance(value, int) \
                else ex.real_initial_value
            assert set_initial(idx[inst], vr[inst][name], value), (inst, name)
    ts = cs.Observer.create_time_series()
    assert ex.add_observer(ts)
    for inst, (fmu, _) in slaves.items():
        for name in OBSERVED[fmu]:
            assert ts.start_time_series(idx[inst], vr[inst][name], cs.REAL)
    override = cs.Manipulator.create_override()
    assert ex.add_manipulator(override)
    if spy is not None:
        spy.install()
    try:
        assert ex.step(K_SLEW)
        # an override set now applies from the next step on (step K_SLEW, from t = 0.2 s)
        for inst, (fmu, _) in slaves.items():
            if fmu == "Crane":
                assert override.slave_real_values(idx[inst], [vr[inst]["slew.rate.cmd"]],
                                                  [SLEW])
        assert ex.step(n - K_SLEW)
    finally:
        if spy is not None:
            spy.remove()
    assert ex.status().current_time == n * H_NS
    out = {}
    for inst, (fmu, _) in slaves.items():
        out[inst] = {}
        for name in OBSERVED[fmu]:
            # from step 1: libcosimpy 0.0.6 drops one sample of a series read from step 0
            t, steps, x = ts.time_series_real_samples(idx[inst], vr[inst][name], from_step=1,
                                                      sample_count=n)
            assert list(steps) == list(range(1, n + 1))
            assert list(t) == [k * H_NS for k in range(1, n + 1)]      # integer ns
            out[inst][name] = np.array(x)
    return out


def libcosim_times(k):
    """The (time, step size) libcosim passes to fmi2DoStep for step k: both from integer
    nanoseconds, the step size as the difference of the two converted times."""
    t0, t1 = k * H_NS / NS, (k + 1) * H_NS / NS
    return t0, t1 - t0


def fmpy_times(k):
    return k * H, H


def run_fmpy(path, fmu, init, times, n=N, slew_from=K_SLEW):
    """The libcosim scenario of one slave through fmpy: initial values set in initialisation
    mode, the slew command (Crane) set before step ``slew_from`` and after."""
    names = OBSERVED[fmu]
    s = Slave(path, name=f"fmpy-{fmu}").init(
        reals={k: v for k, v in init.items() if not isinstance(v, int)},
        ints={k: v for k, v in init.items() if isinstance(v, int)})
    try:
        rows = []
        for k in range(n):
            if fmu == "Crane":
                s.set({"slew.rate.cmd": SLEW if k >= slew_from else 0.0})
            t, h = times(k)
            s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            rows.append(s.get(*names))
        assert s.errors() == ""
    finally:
        s.close()
    return {name: np.array(col) for name, col in zip(names, zip(*rows))}


def rel_diff(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))


def test_libcosim_runs_crane_and_wind_as_fmpy_does(cosim, fmus):
    """Crane and Wind as local slaves of one libcosim execution, uncoupled, against fmpy.

    The wind is not connected to the crane: libcosim reads the Wind's outputs in
    initialisation mode, where the FMU has not computed them yet, and the crane would be
    initialised with -1 m/s winds (see the report with this test file).

    Input timing: an override set between ``step()`` calls applies from the next step, so
    the command set after step K_SLEW acts in the step from t = 0.2 s, as fmpy's
    ``set`` before ``doStep(0.2, 0.01)``. Step times: libcosim passes
    ``t = k * 10_000_000 / 1e9`` and ``h = t(k + 1) - t(k)``. fmpy with exactly those
    doubles gives bitwise the same histories; fmpy with its own ``t = k * 0.01, h = 0.01``
    differs in the last bits only (measured 2e-15 relative), checked against 1e-12
    relative to the signal's largest magnitude. Applying the command one step later
    differs by far more, so the tolerance does pin the timing."""
    init = {"crane": ("Crane", CRANE_PARAMS), "wind": ("Wind", WIND_PARAMS)}
    lc = run_libcosim(cosim, fmus, {"wind": init["wind"], "crane": init["crane"]})
    swing = lc["crane"]["payload.swing.y"]
    # at rest until the command acts, then swinging out of the luffing plane
    assert np.all(swing[:K_SLEW] == 0.0) and swing[K_SLEW] != 0.0
    assert np.max(np.abs(swing)) > 0.02
    head = lc["wind"]["head.vel.x"]
    assert np.all(head[:49] == 0.0) and np.all(head[50:] > 5.0)   # onset at t = 0.5 s

    for inst, (fmu, params) in init.items():
        same = run_fmpy(fmus[fmu], fmu, params, libcosim_times)
        own = run_fmpy(fmus[fmu], fmu, params, fmpy_times)
        for name in OBSERVED[fmu]:
            np.testing.assert_array_equal(lc[inst][name], same[name], err_msg=name)
            assert rel_diff(lc[inst][name], own[name]) <= REL_TOL, name
    late = run_fmpy(fmus["Crane"], "Crane", CRANE_PARAMS, fmpy_times, slew_from=K_SLEW + 1)
    for name in OBSERVED["Crane"]:
        assert rel_diff(lc["crane"][name], late[name]) > 1e-6, name


def test_libcosim_two_cranes_two_winds_in_worker_threads(cosim, fmus):
    """Two instances of each FMU in one execution, stepped by libcosim's worker threads
    (its default fixed-step algorithm runs the slaves' steps in a thread pool): no error,
    the two cranes (10 t and 30 t payloads) differ, and every instance gives bitwise the
    history of its own execution alone. Added in an order that is not their index order
    on purpose; everything is looked up by instance name."""
    slaves = {
        "wind2": ("Wind", {**WIND_PARAMS, "mean.speed": 12.0, "seed": 7}),
        "crane1": ("Crane", {"payload.mass": 10e3}),
        "wind1": ("Wind", WIND_PARAMS),
        "crane2": ("Crane", {"payload.mass": 30e3}),
    }
    spy = StepThreads()
    together = run_libcosim(cosim, fmus, slaves, spy=spy)

    per_instance = {}
    for ident, inst in spy.calls:
        per_instance.setdefault(inst, []).append(ident)
    assert {k: len(v) for k, v in per_instance.items()} == {inst: N for inst in slaves}
    if (os.cpu_count() or 1) > 1:           # a pool of hardware_concurrency - 1 workers
        assert threading.get_ident() not in {ident for ident, _ in spy.calls}

    for name in OBSERVED["Crane"]:
        assert rel_diff(together["crane1"][name], together["crane2"][name]) > 1e-3, name
    for name in OBSERVED["Wind"]:
        assert rel_diff(together["wind1"][name], together["wind2"][name]) > 1e-2, name
    for inst, spec in slaves.items():
        alone = run_libcosim(cosim, fmus, {inst: spec})[inst]
        for name in OBSERVED[spec[0]]:
            np.testing.assert_array_equal(together[inst][name], alone[name],
                                          err_msg=f"{inst} {name}")


# --- C host ------------------------------------------------------------------------------

@pytest.mark.parametrize("fmu", ["Crane", "Wind"])
def test_c_host_steps_the_fmu_as_fmpy_does(c_host, fmus, tmp_path, fmu):
    """The extracted FMU loaded by a C program through the FMI 2.0 C API (dlopen,
    fmi2Instantiate, parameters in initialisation mode, the same inputs set before every
    step, fmi2DoStep(k * h, h), fmi2GetReal, fmi2Terminate, fmi2FreeInstance, exit) against
    fmpy doing the same calls: every Real output equal **bitwise**. Same Python code, same
    numpy/scipy and the same doubles (``t = k * h`` in both, values passed as ``repr`` and
    read back with ``atof``, printed with ``%.17g``), so nothing may differ.

    The host's environment holds nothing but PATH: no LD_PRELOAD, PYTHONHOME or PYTHONPATH
    (the FMU's native FMI layer loads the Python recorded at build time), and the process
    must end with exactly 0 after a normal return from main (no ``_exit``: Python is never
    finalized, so nothing runs at exit that could crash). Any other exit (a load error 2, a
    failed FMI call 3, a crash) fails."""
    n, params, inputs = C_CASES[fmu]
    unzipped = Path(extract(str(fmus[fmu]), unzipdir=str(tmp_path / fmu)))
    md = read_model_description(str(unzipped))
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]

    r, lines, c_out = run_c_host(c_host, unzipped, md, n, params, inputs, outputs)
    report = f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr[-3000:]}"
    assert lines and lines[0] == "fmi version 2.0", report
    assert lines[-1] == "done rc 0", report
    assert r.returncode == 0, report
    assert set(c_out) == set(outputs), report

    ref = fmpy_reference(fmus[fmu], params, inputs, n)
    assert c_out == {name: ref[name] for name in outputs}
    if fmu == "Crane":                       # the run went somewhere
        assert c_out["slew.angle"] == pytest.approx(SLEW * n * H, rel=0.01)
        assert abs(c_out["payload.swing.y"]) > 1e-3
    else:
        assert c_out["head.vel.x"] > 5.0 and c_out["payload.vel.y"] != 0.0
