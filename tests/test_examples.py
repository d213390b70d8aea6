"""Every script in examples/ runs against the session's FMUs and SSP (the ``fmus`` fixture),
in a fresh process, in bounded time, and leaves no process behind."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(script: str, arg: Path, tmp_path: Path, timeout: float) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    r = subprocess.run([sys.executable, str(EXAMPLES / script), str(arg)], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{script} exited {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r.stdout


def _benches(ssp: Path) -> set[int]:
    """Processes running a bench (``crane_cosim.cli hil``) on this session's SSP: only the
    examples' own, whatever else runs on the machine."""
    found = set()
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                cmd = (p / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"crane_cosim.cli" in cmd and b"hil" in cmd and str(ssp).encode() in cmd:
                found.add(int(p.name))
    return found


def test_every_example_has_a_test():
    tested = {"fmpy_simulate.py", "execution_core.py", "hil_udp_peer.py", "opcua_client.py",
              "sweep.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_fmpy_simulate(fmus, tmp_path):
    out = _run("fmpy_simulate.py", fmus["Crane"].parent, tmp_path, 300)
    assert "Crane.fmu:" in out and "Wind.fmu:" in out


def test_execution_core(fmus, tmp_path):
    out = _run("execution_core.py", fmus["SSP"], tmp_path, 300)
    assert "crane.slew.rate          peak 0.03140" in out and "ran to t = 60.00 s" in out


@pytest.mark.parametrize("script", ["hil_udp_peer.py", "opcua_client.py"])
def test_hil_peers(fmus, tmp_path, script):
    if script == "opcua_client.py":
        pytest.importorskip("asyncua")
    assert not _benches(fmus["SSP"])
    out = _run(script, fmus["SSP"], tmp_path, 400)
    assert "bench exit" in out
    assert not _benches(fmus["SSP"]), "a bench was left running"


def test_sweep(fmus, tmp_path):
    pytest.importorskip("pyarrow")
    out = _run("sweep.py", fmus["SSP"], tmp_path, 600)
    assert out.count("refused false") == 4
