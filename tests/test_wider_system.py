"""Plugging the FMUs into a user's wider system: an SSP of their own with a third FMU (a
slew controller the test builds with pythonfmu) that drives the crane's slew command from
the crane's slew angle, run with ``crane-cosim run --ssp their.ssp --stop T`` and through
the execution core, with no change to the project's code."""

import re
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from crane_cosim.engine import Execution, MemoryRecorder, read_csv

from fmu_host import EXE

TARGET, GAIN, RATE_MAX = 0.2, 0.5, 0.03          # rad, 1/s, rad/s

CONTROLLER = textwrap.dedent(f'''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
    from pythonfmu.enums import Fmi2Initial


    class SlewController(Fmi2Slave):
        """P control of the slew angle to a target, rate-limited."""
        author = "a user"
        description = "slew-angle P controller"

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.target = {TARGET!r}
            self.gain = {GAIN!r}
            self.angle = 0.0
            self.cmd = 0.0
            self.register_variable(Real("target", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
            self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
            self.register_variable(Real("angle", causality=Fmi2Causality.input))
            self.register_variable(Real("cmd", causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))

        def do_step(self, t, h):
            u = self.gain * (self.target - self.angle)
            self.cmd = max(-{RATE_MAX!r}, min({RATE_MAX!r}, u))
            return True
''')


@pytest.fixture(scope="module")
def their_ssp(fmus, tmp_path_factory):
    from pythonfmu import FmuBuilder

    work = tmp_path_factory.mktemp("their")
    script = work / "slew_controller.py"
    script.write_text(CONTROLLER)
    r = subprocess.run([sys.executable, "-c", "import sys; from pythonfmu import FmuBuilder; "
                        "FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2])",
                        str(script), str(work)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    del FmuBuilder
    controller = work / "SlewController.fmu"
    with zipfile.ZipFile(fmus["SSP"]) as z:
        ssd = z.read("SystemStructure.ssd").decode()
        members = {n: z.read(n) for n in z.namelist() if n != "SystemStructure.ssd"}
    comp = textwrap.dedent('''
      <ssd:Component name="pilot" source="resources/SlewController.fmu"
                     type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="angle" kind="input"><ssc:Real unit="rad"/></ssd:Connector>
          <ssd:Connector name="cmd" kind="output"><ssc:Real unit="rad/s"/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    ''')
    ssd = ssd.replace("</ssd:Elements>", comp + "</ssd:Elements>")
    ssd = ssd.replace('<ssd:Connector name="boom.head.pos.z" kind="output">',
                      '<ssd:Connector name="slew.angle" kind="output"><ssc:Real unit="rad"/>'
                      '</ssd:Connector>\n<ssd:Connector name="boom.head.pos.z" kind="output">')
    ssd = ssd.replace("</ssd:Connections>", textwrap.dedent('''
      <ssd:Connection startElement="pilot" startConnector="cmd"
                      endElement="crane" endConnector="slew.rate.cmd"/>
      <ssd:Connection startElement="crane" startConnector="slew.angle"
                      endElement="pilot" endConnector="angle"/>
    ''') + "</ssd:Connections>")
    ssd = re.sub(r'name="CraneWind"', 'name="TheirSite"', ssd)
    path = work / "their.ssp"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for n, data in members.items():
            z.writestr(n, data)
        z.write(controller, "resources/SlewController.fmu")
    return path


def _check_slewed(t, angle, cmd):
    assert angle[0] == 0.0 and abs(angle[-1] - TARGET) < 1e-3, angle[-1]
    assert np.max(np.abs(cmd)) == pytest.approx(RATE_MAX, rel=1e-12)   # it saturated first
    assert np.all(np.diff(angle) >= -1e-9)                               # no overshoot back


def test_their_ssp_runs_through_the_execution_core(their_ssp):
    with Execution.from_ssp(their_ssp) as ex:
        assert sorted(ex.slaves) == ["crane", "pilot", "wind"]
        rec = MemoryRecorder()
        ex.add_observer(rec, ["crane.slew.angle", "pilot.cmd", "crane.payload.swing.y"], 10)
        ex.simulate_until(40.0)
    d = rec.arrays()
    _check_slewed(d["time"], d["crane.slew.angle"], d["pilot.cmd"])
    assert np.max(np.abs(d["crane.payload.swing.y"])) > 1e-4       # the payload felt it


def test_their_ssp_runs_from_the_command_line_which_records_and_plots_its_variables(
        their_ssp, tmp_path):
    r = subprocess.run([*EXE, "run", "--ssp", str(their_ssp),
                        "--stop", "40", "--out", str(tmp_path), "--no-progress"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    csv = tmp_path / "run.csv"
    d = read_csv(csv)
    # every output of every component is recorded, the pilot's included
    assert {"pilot.cmd", "crane.slew.angle", "wind.head.speed"} <= set(d)
    _check_slewed(d["time"], d["crane.slew.angle"], d["pilot.cmd"])
    assert (tmp_path / "run.png").stat().st_size > 10_000
    r = subprocess.run([*EXE, "list", "variables", "--ssp",
                        str(their_ssp)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "pilot.cmd" in r.stdout, r.stderr
