"""The coupled system in two engines: ``CraneWind.ssp`` run by our master (``crane_cosim.run``)
and by libcosim (``CosimExecution.from_ssp_file``) must give the same swing histories.

The issue's check: "The same ``.ssp`` run by libcosim gives the master's swing histories
within 1 % of the peak." Scenario ``paper-slew-50t``: the SSD's default parameter binding
(``paper-slew-50t.crane.ssv`` and ``.wind.ssv``: 50 t payload, no wind), slew signal 1,
10 ms steps, 150 s.

How libcosim is driven so that it sees what our master's crane sees:

* step size: from the SSD's ``osp:FixedStepAlgorithm baseStepSize="0.01"`` (no step size is
  passed to ``from_ssp_file``); checked through libcosim's clock.
* the slew command: an override manipulator sets ``crane.slew.rate.cmd`` before every
  ``ex.step(1)``. libcosim applies a value set between two ``step()`` calls in the next step
  (checked by ``test_libcosim_override_acts_in_the_next_step``), so for the step
  ``[t_k, t_k + h]`` it is set to ``rate(t_k + h)``, as our master's ``InputProfiles``
  (``look_ahead=True``) does, with the same floating-point expression.
* the histories: a time-series observer (step 0 is the initialised state).

Measured (libcosimpy 0.0.6): the swing histories agree to ~1e-14 of the peak, i.e. to
rounding. A command one step late or early differs by 0.4 % (x) and 0.5 % (y) of the
peak, *inside* the issue's 1 % -- so the test also pins the agreement at ``TIGHT`` to make
the input timing part of what it checks. Running libcosim with the 50 t and the master with
the 10 t parameter set differs by 50-60 %.

Parameters: each component binds its own parameter file (``<set>.<component>.ssv``, bare
names), which libcosim applies as it is (it does not implement binding prefixes);
``test_libcosim_applies_the_ssd_parameter_binding`` checks it with a non-default set.
"""

from __future__ import annotations

import math
import time
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

import crane_cosim
from crane_cosim.app.profiles import paper_slew_signal
from crane_cosim.app.scenarios import SCENARIOS
from crane_cosim.engine.system import load_system

SCENARIO = "paper-slew-50t"
H = 0.01                      # s, the communication step of both engines
H_NS = 10_000_000             # the same in libcosim's integer nanoseconds
STOP = SCENARIOS[SCENARIO].stop_time
N = round(STOP / H)           # 15000 steps
SWINGS = ("payload.swing.x", "payload.swing.y")
OBSERVED = (*SWINGS, "boom.head.deflection.z", "slew.rate.cmd")
#: the crane's parameters in paper-slew-50t.crane.ssv
PARAMS_50T = {"payload.mass": 50000.0, "luff.angle.start": 1.3089969389957472,
              "rope.length.start": 60.0}
DEFLECTION_Z_STATIC = -1.7673      # m, boom head at rest with 50 t (paper Sect. 4.2)
ISSUE_TOL = 0.01              # the issue: within 1 % of the peak
#: the same co-simulation in two engines: rounding only (measured ~1e-14); a one-step
#: shift of the command gives ~4e-3
TIGHT = 1e-9


@pytest.fixture(scope="module")
def cs():
    """libcosimpy, its log output cut to warnings before anything else of it runs."""
    from libcosimpy import CosimLogging

    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    return SimpleNamespace(Execution=CosimExecution, Observer=CosimObserver,
                           Manipulator=CosimManipulator, REAL=CosimVariableType.REAL)


class LibcosimRun:
    """An execution of an SSP file with a time-series observer on ``observed`` crane
    variables, a last-value observer and an override manipulator."""

    def __init__(self, cs, ssp, observed=OBSERVED, n=N):
        self.cs = cs
        self.ex = ex = cs.Execution.from_ssp_file(str(ssp))      # step from the SSD
        assert ex.num_slaves() == 2
        self.idx = {name: ex.slave_index_from_instance_name(name) for name in ("crane", "wind")}
        assert sorted(self.idx.values()) == [0, 1], self.idx
        self.vr = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
                   for name, i in self.idx.items()}
        self.ts = cs.Observer.create_time_series(buffer_size=n + 16)
        assert ex.add_observer(self.ts)
        self.last = cs.Observer.create_last_value()
        assert ex.add_observer(self.last)
        self.override = cs.Manipulator.create_override()
        assert ex.add_manipulator(self.override)
        self.observed = list(observed)
        for name in self.observed:
            assert self.ts.start_time_series(self.idx["crane"], self.vr["crane"][name],
                                             cs.REAL)

    def set_crane(self, name, value):
        assert self.override.slave_real_values(self.idx["crane"], [self.vr["crane"][name]],
                                               [value])

    def values(self, component, names):
        """Last values (after the last step) of any Real variables, parameters included."""
        return dict(zip(names, self.last.last_real_values(
            self.idx[component], [self.vr[component][n] for n in names])))

    def now(self) -> int:
        return self.ex.status().current_time

    def histories(self, n):
        """{variable: samples at steps 0..n} and the sample times in s."""
        out, times = {}, None
        ic = self.idx["crane"]
        for name in self.observed:
            ref = self.vr["crane"][name]
            # step 0 on its own: libcosimpy 0.0.6 trims a read by the number of zero step
            # numbers, so the step-0 sample costs the read its last one (2 asked, 1 given)
            t0, s0, x0 = self.ts.time_series_real_samples(ic, ref, from_step=0, sample_count=2)
            t, steps, x = self.ts.time_series_real_samples(ic, ref, from_step=1, sample_count=n)
            assert list(s0) + list(steps) == list(range(n + 1)), name
            assert list(t0) + list(t) == [k * H_NS for k in range(n + 1)], name
            out[name] = np.array(list(x0) + list(x))
            times = np.array(list(t0) + list(t)) / 1e9
        return times, out


def test_libcosim_override_acts_in_the_next_step(cs, fmus):
    """A value set through libcosim's override manipulator between two ``step()`` calls is
    the input of the next step: set at t = K h, it acts in ``[K h, (K + 1) h]``. Seen in
    the crane's slew rate, which reaches its command exactly at the end of a step: zero up
    to t = K h, the command at t = (K + 1) h. And the SSD's OSP annotation gives the step:
    10 ms per ``step(1)``."""
    K, W = 3, 0.02
    system = load_system(fmus["SSP"])
    try:
        assert system.base_step == H                   # what the SSD says
    finally:
        system.close()
    run = LibcosimRun(cs, fmus["SSP"], observed=["slew.rate", "slew.rate.cmd"], n=K + 2)
    for k in range(K):
        assert run.ex.step(1)
        assert run.now() == (k + 1) * H_NS             # what libcosim does with it
    run.set_crane("slew.rate.cmd", W)
    assert run.ex.step(2)
    _, x = run.histories(K + 2)
    assert list(x["slew.rate.cmd"]) == [0.0] * (K + 1) + [W, W]
    assert list(x["slew.rate"]) == [0.0] * (K + 1) + [W, W]


def test_libcosim_gives_the_masters_swing_histories(cs, fmus):
    """The issue's check, and tighter: ``paper-slew-50t`` in our master and in libcosim,
    the same command in the same steps; the swing angles agree at every recorded time
    (0.05 s) within 1 % of the master's peak (the issue) and within ``TIGHT`` (the same
    co-simulation, so rounding only). Both runs swing (peak > 1 deg), start from the 50 t
    static equilibrium, and libcosim's crane has the 50 t set's parameter values (equal to
    the FMU's start values; see the module docstring)."""
    profile = paper_slew_signal(1)
    assert profile(0.0) == 0.0          # both engines initialise with a zero command

    t_wall = time.perf_counter()
    res = crane_cosim.run(SCENARIO, ssp=fmus["SSP"], out_dir=None, progress=False,
                    record=[f"crane.{v}" for v in OBSERVED])
    t_master = time.perf_counter() - t_wall
    res.raise_for_error()
    assert res.steps == N and res.reached == pytest.approx(STOP, abs=1e-9)
    assert res.parameters["crane"] == PARAMS_50T

    t_wall = time.perf_counter()
    run = LibcosimRun(cs, fmus["SSP"])
    for k in range(N):
        t = 0.0 + k * H                 # the master's t_k and its look-ahead t_k + h
        run.set_crane("slew.rate.cmd", profile(t + H))
        assert run.ex.step(1)
    t_lc = time.perf_counter() - t_wall
    assert run.now() == N * H_NS        # 10 ms per step from the SSD's annotation
    lc_t, lc = run.histories(N)
    params = run.values("crane", list(PARAMS_50T))
    assert params == PARAMS_50T, params

    m = res.data
    steps = np.round(m["time"] / H).astype(int)
    assert steps[0] == 0 and steps[-1] == N and np.all(np.diff(steps) == 5)
    np.testing.assert_allclose(lc_t[steps], m["time"], rtol=0, atol=1e-12)

    # the same command in the same steps (set by the two engines from the same expression)
    np.testing.assert_array_equal(lc["slew.rate.cmd"][steps], m["crane.slew.rate.cmd"])
    assert np.max(m["crane.slew.rate.cmd"]) == pytest.approx(math.radians(1.8), rel=1e-12)

    for name, series in (("master", m["crane.boom.head.deflection.z"][0]),
                         ("libcosim", lc["boom.head.deflection.z"][0])):
        assert abs(series - DEFLECTION_Z_STATIC) <= 1e-6, (name, series)

    report = []
    for v in SWINGS:
        ref, other = m[f"crane.{v}"], lc[v][steps]
        peak = np.max(np.abs(ref))
        assert math.degrees(peak) > 1.0, (v, math.degrees(peak))
        assert math.degrees(np.max(np.abs(lc[v]))) > 1.0, v
        rel = float(np.max(np.abs(other - ref)) / peak)
        report.append(f"{v}: peak {math.degrees(peak):.3f} deg, max |libcosim - master| = "
                      f"{rel:.2e} of the peak")
        assert rel <= ISSUE_TOL, report[-1]
        assert rel <= TIGHT, report[-1]
    print(f"\n{SCENARIO}, {N} steps: master {t_master:.1f} s, libcosim {t_lc:.1f} s\n  "
          + "\n  ".join(report))


def test_libcosim_applies_the_ssd_parameter_binding(cs, fmus, tmp_path):
    """The SSP with its default bindings pointed at the ``paper-wind-10t`` files (10 t,
    9.35 m/s mean wind): libcosim's crane has a 10 t payload and its wind a 9.35 m/s mean
    speed (the FMUs' start values are 50 t and 0 m/s)."""
    ssp = tmp_path / "CraneWind-wind-10t.ssp"
    with zipfile.ZipFile(fmus["SSP"]) as zin, zipfile.ZipFile(ssp, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                for comp in ("crane", "wind"):
                    old = f'source="resources/paper-slew-50t.{comp}.ssv"'
                    assert text.count(old) == 1
                    text = text.replace(old, f'source="resources/paper-wind-10t.{comp}.ssv"')
                data = text.encode()
            zout.writestr(item, data)
    run = LibcosimRun(cs, ssp, n=1)
    assert run.ex.step(1)
    got = {**run.values("crane", ["payload.mass"]), **run.values("wind", ["mean.speed"])}
    assert got == {"payload.mass": 10000.0, "mean.speed": 9.35}, got
