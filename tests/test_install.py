"""The package as users get it: a built wheel installed (not editable) into a fresh venv,
then ``crane-cosim run`` in an empty folder: it builds the FMUs into the user cache (two
first runs at once build once) and writes its results under ./results."""

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv with the wheel installed; third-party dependencies are the test venv's
    (reached through a .pth, which adds the folder but runs none of its .pth files, so the
    checkout's editable install stays invisible)."""
    work = tmp_path_factory.mktemp("install")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                        str(work / "dist"), str(ROOT)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = (work / "dist").glob("crane_cosim-*.whl")
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True,
                          check=True).stdout.strip()
    deps = sysconfig.get_paths()["purelib"]
    Path(site, "test-deps.pth").write_text(deps + "\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                        "--no-deps", str(wheel)], capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "no such option: --python" in r.stderr:
        pytest.skip("this pip cannot install into another interpreter")
    assert r.returncode == 0, r.stdout + r.stderr
    return wheel, venv


def test_the_wheel_carries_the_build_inputs(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for member in ("crane_cosim/_ssp/SystemStructure.ssd",
                   "crane_cosim/_ssp/paper-wind-10t.wind.ssv",
                   "crane_cosim/_ssp/calibrated/paper-fit.crane.ssv",
                   "crane_cosim/build/native/fmi2_loader.c", "crane_cosim/build/native/ccn_api.h",
                   "crane_fmu/crane_slave.py", "wind_fmu/wind_slave.py",
                   "crane_cosim_fmi/slave.py", "crane_drives/__init__.py",
                   "crane_cosim/cli/__init__.py", "crane_cosim/engine/execution.py"):
        assert member in names, member
    assert not [n for n in names if n.startswith(("tests/", "bench/", "examples/", "docs/"))]


def test_crane_cosim_run_from_an_empty_folder_two_first_runs_at_once(installed, tmp_path):
    _, venv = installed
    exe = venv / "bin" / "crane-cosim"
    env = {**os.environ, "CRANE_COSIM_CACHE": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)
    cwd = tmp_path / "empty"
    cwd.mkdir()
    procs = [subprocess.Popen([str(exe), "run", "--stop", "5", "--no-progress"], cwd=cwd,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=600))
    finally:
        for p in procs:
            p.kill()
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "peak swing, slewing plane" in out          # the summary
    assert sum("building the FMUs" in err for _, err in outs) == 1    # one build, locked
    builds = [d for d in (tmp_path / "cache").iterdir() if d.is_dir()]
    assert len(builds) == 1 and (builds[0] / "CraneWind.ssp").is_file()
    assert (cwd / "results" / "paper-slew-50t.csv").is_file()
    assert (cwd / "results" / "paper-slew-50t.png").is_file()
    # a run while another one writes the same result name gets a name of its own
    from crane_cosim.engine.observers import CsvRecorder

    before = (cwd / "results" / "paper-slew-50t.csv").read_bytes()
    existing = set((cwd / "results").glob("*.csv"))       # (the two runs may have overlapped)
    other = CsvRecorder(cwd / "results" / "paper-slew-50t.csv")     # holds the name
    try:
        r = subprocess.run([str(exe), "run", "--stop", "2", "--no-progress", "--no-plots"],
                           cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    finally:
        other.finish()                                   # recorded nothing: replaces nothing
    assert r.returncode == 0, r.stderr
    (mine,) = set((cwd / "results").glob("*.csv")) - existing
    assert mine.name.startswith("paper-slew-50t-")
    assert f"results: results/{mine.name}" in r.stdout
    assert (cwd / "results" / "paper-slew-50t.csv").read_bytes() == before
    # the installed copy ran, not the checkout
    r = subprocess.run([str(venv / "bin" / "python"), "-c",
                        "import crane_cosim, crane_fmu; print(cosim.__file__, crane_fmu.__file__)"],
                       capture_output=True, text=True, env=env, cwd=cwd, timeout=60)
    assert r.returncode == 0 and str(ROOT) not in r.stdout, r.stdout + r.stderr
