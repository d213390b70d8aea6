"""The package as users get it: the platform wheel (built once, carrying Crane.fmu,
Wind.fmu and CraneWind.ssp) installed (not editable) into a fresh venv, then
``crane-cosim run`` in an empty folder on a machine view without a C compiler or Python
headers: it builds nothing (the cache holds only the FMUs' unpacked folders, made once per
content and reused; a damaged one is made anew) and writes its results under ./results.

The wheel is built as CI builds it (``python -m build --wheel``, isolated), or taken from
``$CRANE_COSIM_TEST_WHEEL`` (a wheel built from the same sources, e.g. CI's ``dist/``)."""

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TAG = f"cp{sys.version_info.major}{sys.version_info.minor}"


def _hidden_toolchain() -> list[str]:
    """Paths to hide: the C compilers and this Python's headers."""
    paths = [shutil.which(c) for c in ("gcc", "cc")]
    paths += [str(Path(p).resolve()) for p in paths if p]
    return sorted({p for p in paths if p} | {sysconfig.get_paths()["include"]})


def without_toolchain(cmd: list[str], empty: Path) -> list[str]:
    """``cmd`` run in a mount namespace where gcc, cc and the Python headers are empty."""
    (empty / "dir").mkdir(exist_ok=True)
    (empty / "file").write_bytes(b"")
    binds = " ".join(f"mount --bind {empty / ('dir' if os.path.isdir(p) else 'file')} {p} &&"
                     for p in _hidden_toolchain())
    probe = (f"! gcc --version >/dev/null 2>&1 && ! cc --version >/dev/null 2>&1 && "
             f"test ! -e {sysconfig.get_paths()['include']}/Python.h &&")
    return ["unshare", "--mount", "sh", "-c", f"{binds} {probe} exec \"$0\" \"$@\"", *cmd]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv with the wheel installed; third-party dependencies are the test venv's
    (reached through a .pth, which adds the folder but runs none of its .pth files, so the
    checkout's editable install stays invisible)."""
    work = tmp_path_factory.mktemp("install")
    given = os.environ.get("CRANE_COSIM_TEST_WHEEL")
    if given:
        wheel = Path(given)
    else:
        r = subprocess.run([sys.executable, "-m", "build", "-q", "--wheel", "--outdir",
                            str(work / "dist"), str(ROOT)], capture_output=True, text=True,
                           timeout=1200)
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
                        "--no-deps", "--ignore-installed", str(wheel)],
                       capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "no such option: --python" in r.stderr:
        pytest.skip("this pip cannot install into another interpreter")
    assert r.returncode == 0, r.stdout + r.stderr
    # (--ignore-installed: the test venv may hold an editable install of the same version,
    # which the .pth makes visible; pip must install the wheel anyway, and touch nothing
    # of the test venv)
    assert (venv / "bin" / "crane-cosim").is_file(), r.stdout + r.stderr
    return wheel, venv


def test_the_wheel_is_a_platform_wheel_carrying_the_built_fmus(installed):
    wheel, _ = installed
    assert re.fullmatch(rf"crane_cosim-[^-]+-{TAG}-{TAG}-manylinux_2_\d+_x86_64\.whl",
                        wheel.name), wheel.name
    z = zipfile.ZipFile(wheel)
    names = set(z.namelist())
    for member in ("crane_cosim/_fmus/Crane.fmu", "crane_cosim/_fmus/Wind.fmu",
                   "crane_cosim/_fmus/CraneWind.ssp", "crane_cosim/_fmus/CraneWind.fmu",
                   "crane_cosim/_fmus/CraneWindOne.ssp",
                   "crane_cosim/_ssp/SystemStructure.ssd",
                   "crane_cosim/_ssp/paper-wind-10t.wind.ssv",
                   "crane_cosim/_ssp/calibrated/paper-fit.crane.ssv",
                   "crane_cosim/build/native/ccn_loader.c", "crane_cosim/build/native/ccn_api.h",
                   "crane_cosim/build/native/fmi3_face.c",
                   "crane_fmu/crane_slave.py", "wind_fmu/wind_slave.py",
                   "crane_cosim_fmi/slave.py", "crane_drives/__init__.py",
                   "crane_cosim/cli/__init__.py", "crane_cosim/engine/execution.py"):
        assert member in names, member
    assert not [n for n in names if n.startswith(("tests/", "bench/", "examples/", "docs/"))]
    meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    requires = [line for line in meta.splitlines() if line.startswith("Requires-Dist:")
                and "extra ==" not in line]
    assert not [r for r in requires if re.search(r"\b(mypy|setuptools)\b", r)], requires


def test_run_without_a_compiler_builds_nothing_and_reuses_its_unpacks(installed, tmp_path):
    """Two first runs at once, then a third, then one after a cached unpack was damaged."""
    _, venv = installed
    exe = venv / "bin" / "crane-cosim"
    cache = tmp_path / "cache"
    env = {**os.environ, "CRANE_COSIM_CACHE": str(cache)}
    env.pop("PYTHONPATH", None)
    cwd = tmp_path / "empty"
    cwd.mkdir()
    run = without_toolchain([str(exe), "run", "--stop", "3", "--no-progress", "--no-plots"],
                            tmp_path)

    def unpacks():
        return {d.name: (d / ".crane-cosim-manifest.json").stat().st_mtime_ns
                for d in (cache / "unpacked").iterdir() if d.is_dir()}

    procs = [subprocess.Popen(run, cwd=cwd, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    try:
        outs = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "peak swing, slewing plane" in out          # the summary
        assert "building" not in err, err
    assert sorted(p.name for p in cache.iterdir()) == ["unpacked"]   # built nothing
    first = unpacks()
    assert len(first) == 3                 # the SSP, Crane.fmu, Wind.fmu: each unpacked once
    r = subprocess.run(run, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert unpacks() == first                             # reused, not unpacked again
    # a truncated file in a cached unpack: detected by the manifest and made anew
    victim = max((cache / "unpacked").glob("*/binaries/linux64/*-python.so"),
                 key=lambda p: p.stat().st_size)
    size = victim.stat().st_size
    with open(victim, "r+b") as f:
        f.truncate(size // 3)
    r = subprocess.run(run, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert victim.stat().st_size == size
    again = unpacks()
    assert again.keys() == first.keys()
    assert sum(again[k] != first[k] for k in first) == 1   # that one made anew, only
    assert (cwd / "results" / "paper-slew-50t.csv").is_file()


def test_crane_cosim_build_from_the_wheel_reuses_the_shipped_build(installed, tmp_path):
    _, venv = installed
    env = {**os.environ, "CRANE_COSIM_CACHE": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)
    for _ in range(2):
        r = subprocess.run(without_toolchain([str(venv / "bin" / "crane-cosim"), "build",
                                              "--out", str(tmp_path / "out")], tmp_path),
                           env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert "nothing built" in r.stdout, r.stdout
    # the artefacts, and the build-key that names the inputs they were built from
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "Crane.fmu", "CraneWind.fmu", "CraneWind.ssp", "CraneWindOne.ssp", "Wind.fmu",
        "build-key"]
    assert not (tmp_path / "cache").exists()


def test_crane_cosim_run_from_an_empty_folder_keeps_a_held_result_name(installed, tmp_path):
    _, venv = installed
    exe = venv / "bin" / "crane-cosim"
    env = {**os.environ, "CRANE_COSIM_CACHE": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)
    cwd = tmp_path / "empty"
    cwd.mkdir()
    r = subprocess.run([str(exe), "run", "--stop", "3", "--no-progress"], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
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
                        "import crane_cosim, crane_fmu; "
                        "print(crane_cosim.__file__, crane_fmu.__file__)"],
                       capture_output=True, text=True, env=env, cwd=cwd, timeout=60)
    assert r.returncode == 0 and str(ROOT) not in r.stdout, r.stdout + r.stderr
