"""Layering: the physics imports no FMI code; drive profiles are exact; the simulator's
drive model and refusals behave as documented."""

import math
import subprocess
import sys

import numpy as np
import pytest

from crane_cosim_fmi.component import Refusal
from crane_fmu import PAPER, PiecewiseLinearRate, QuadraticSegment, SmoothRate
from crane_fmu.simulator import ROPE_LENGTH_MIN, CraneSimulator


def test_physics_packages_import_no_fmi_code():
    code = ("import sys, crane_fmu, crane_fmu.interface, crane_fmu.simulator, wind_fmu, "
            "wind_fmu.interface, crane_cosim_fmi.table\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pythonfmu', 'fmpy', 'libcosimpy'))\n"
            "print(bad)\nassert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("profile", [
    SmoothRate(q0=0.3, v0=0.01, ramps=[(1.0, 2.0, 0.05), (4.0, 3.0, -0.08)]),
    PiecewiseLinearRate([0.5, 1.5, 4.0, 6.0], [0.0, 0.2, 0.2, -0.1], q0=2.0),
    QuadraticSegment(1.0, 0.5, 0.1, -0.03),
])
def test_drive_profiles_are_consistent_integrals(profile):
    """Position is the integral of the rate, and the rate of the acceleration."""
    t = np.linspace(0.0, 8.0, 8001)
    q, v, a = np.array([profile(tt) for tt in t]).T
    dq = np.diff(q) / np.diff(t)
    assert np.max(np.abs(dq - 0.5 * (v[1:] + v[:-1]))) < 1e-6 * max(1.0, np.abs(v).max())
    # acceleration at the interval midpoints (it may jump at knots, which lie on the grid)
    a_mid = np.array([profile(tt)[2] for tt in 0.5 * (t[1:] + t[:-1])])
    assert np.max(np.abs(np.diff(v) - a_mid * np.diff(t))) < 1e-9


def test_smooth_ramp_reaches_its_rate():
    r = SmoothRate(ramps=[(10.0, 2.0, math.radians(1.8))])
    assert r(9.0) == (0.0, 0.0, 0.0)
    q, v, a = r(12.0)
    assert v == pytest.approx(math.radians(1.8)) and a == pytest.approx(0.0, abs=1e-15)
    assert r(11.0)[2] == pytest.approx(2 * math.radians(1.8) / 2.0)       # peak acceleration
    assert r(20.0)[0] == pytest.approx(math.radians(1.8) * (20.0 - 11.0))


def test_simulator_drive_reaches_each_command_at_the_end_of_the_step():
    sim = CraneSimulator(PAPER)
    sim.initialize()
    h = 0.01
    for k, cmd in enumerate([0.01, 0.03, 0.03, 0.0]):
        sim.step(k * h, h, [cmd, -0.002, 0.1], [0.0] * 4)
        out = sim.output_dict()
        assert out["slew.rate"] == cmd and out["luff.rate"] == -0.002
        assert out["rope.rate"] == 0.1
    # positions are the exact integrals of the piecewise-linear rates
    rates = [0.0, 0.01, 0.03, 0.03, 0.0]
    assert sim.output_dict()["slew.angle"] == pytest.approx(
        sum(0.5 * (a + b) * h for a, b in zip(rates, rates[1:])), rel=1e-12)
    assert sim.time == pytest.approx(4 * h)


def test_simulator_refusals_leave_the_state_alone():
    sim = CraneSimulator(PAPER.replace(rope_length_start=ROPE_LENGTH_MIN + 0.005))
    sim.initialize()
    before = sim.get_state()
    for cmd, wind, why in (([0.0, 0.0, -2.0], [0.0] * 4, "hook block"),
                           ([0.0, 300.0, 0.0], [0.0] * 4, "luffing angle"),
                           ([0.0, 0.0, 0.0], [0.0, math.nan, 0.0, 0.0], "not finite")):
        with pytest.raises(Refusal, match=why):
            sim.step(0.0, 0.01, cmd, wind)
        assert sim.get_state() == before
    with pytest.raises(Refusal, match="step size"):
        sim.step(0.0, 0.0, [0.0] * 3, [0.0] * 4)
    assert sim.get_state() == before
    bad = CraneSimulator(PAPER.replace(payload_mass=0.0), max_step=-1.0)
    probs = bad.problems()
    assert any("payload.mass" in p for p in probs) and any("solver.max_step" in p for p in probs)
    with pytest.raises(ValueError, match="payload.mass"):
        bad.initialize()


def test_docs_variable_tables_match_the_fmus():
    """docs/fmus.md holds exactly what ``python docs/variable_tables.py`` prints."""
    from pathlib import Path

    from crane_cosim_fmi.table import markdown_table
    from crane_fmu.interface import VARIABLES as crane
    from wind_fmu.interface import VARIABLES as wind

    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "fmus.md").read_text()
    assert markdown_table(crane) in page, "run python docs/variable_tables.py"
    assert markdown_table(wind) in page, "run python docs/variable_tables.py"
    run = "import runpy; runpy.run_path('docs/variable_tables.py', run_name='__main__')"
    printed = subprocess.run([sys.executable, "-c", run], cwd=root, capture_output=True,
                             text=True, timeout=60, check=True).stdout
    assert printed.strip() in page, "run python docs/variable_tables.py"


def test_the_master_imports_no_physics_package():
    """A process that imports crane_fmu makes every Crane.fmu it loads run that copy (one
    package name per process), so no module of the master (engine, application with its
    summary, build) imports a package the FMUs bundle."""
    code = ("import sys, pkgutil, importlib, crane_cosim\n"
            "for m in pkgutil.walk_packages(crane_cosim.__path__, 'crane_cosim.'):\n"
            "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('crane_fmu', "
            "'wind_fmu', 'crane_cosim_fmi'))\nprint(bad)\nassert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_fmu_side_of_crane_fmu_does_not_load_the_drive_profiles():
    """crane_drives is the one package the master and Crane.fmu both know; the FMU's code
    path (slave, simulator) must not import it, so the two never share a copy."""
    code = ("import sys, crane_fmu, crane_fmu.interface, crane_fmu.simulator\n"
            "assert 'crane_drives' not in sys.modules, sorted(sys.modules)\n"
            "from crane_fmu import SmoothRate\n"
            "assert 'crane_drives' in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
