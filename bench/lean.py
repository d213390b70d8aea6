"""Lean, prebuilt FMUs (issue 19): sizes, start of a run, per-step cost, build reuse.

    python bench/lean.py [--build DIR] [--compare DIR] [--wheel WHEEL] [--steps N]

* sizes of Crane.fmu and Wind.fmu (zipped, unpacked) and CraneWind.ssp in ``--build`` (a
  build folder; default the build ``crane-cosim run`` would use);
* start of a run (load the SSP, instantiate, initialise), the first (cold unpack cache)
  and the median of the next ones, and the cost of one co-simulation step (median of
  repeats), each in a fresh process, for ``--build`` and ``--compare`` (e.g. a build of
  the main branch);
* with ``--wheel``: a fresh venv (third-party packages reached through a .pth to this
  environment), ``pip install --no-deps`` the wheel, ``crane-cosim run`` in an empty folder
  with gcc, cc and the Python headers hidden (``unshare --mount``; needs root).

Numbers are printed, never asserted; the load average is printed beside them (the machine
is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_START = r"""
import json, sys, time
from pathlib import Path
t0 = time.perf_counter()
from crane_cosim.engine.execution import Execution
ex = Execution.from_ssp(Path(sys.argv[1]))
ex.initialize()
t1 = time.perf_counter()
n = int(sys.argv[2])
ex.step()
t2 = time.perf_counter()
for _ in range(n):
    ex.step()
t3 = time.perf_counter()
ex.close()
print(json.dumps({"start": t1 - t0, "step": (t3 - t2) / n}))
"""


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def sizes(folder: Path) -> None:
    for name in ("Crane.fmu", "Wind.fmu"):
        p = folder / name
        with zipfile.ZipFile(p) as z:
            unpacked = sum(i.file_size for i in z.infolist())
        print(f"  {name:14} {p.stat().st_size / 1e6:6.1f} MB zipped {unpacked / 1e6:6.1f} MB "
              f"unpacked   (targets <= 6 / <= 20 MB)")
    ssp = folder / "CraneWind.ssp"
    print(f"  {ssp.name:14} {ssp.stat().st_size / 1e6:6.1f} MB                    "
          f"(target <= 12 MB)")


def start_and_step(folder: Path, runs: int, steps: int, code: Path = ROOT) -> None:
    cache = tempfile.mkdtemp(prefix="crane-cosim-bench-cache-")
    env = {**os.environ, "CRANE_COSIM_CACHE": cache, "PYTHONPATH": str(code)}
    res = []
    try:
        for _ in range(runs):
            r = subprocess.run([sys.executable, "-c", _START, str(folder / "CraneWind.ssp"),
                                str(steps)], env=env, capture_output=True, text=True,
                               timeout=600)
            if r.returncode != 0:
                print("  failed:", r.stderr[-2000:])
                return
            res.append(json.loads(r.stdout.strip().splitlines()[-1]))
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    later = [r["start"] for r in res[1:]] or [res[0]["start"]]
    print(f"  start of a run: first {res[0]['start']:.2f} s, then median "
          f"{statistics.median(later):.2f} s (min {min(later):.2f})   (target <= 0.3 s)")
    print(f"  one co-simulation step: median {statistics.median(r['step'] for r in res) * 1e6:.0f}"
          f" us over {runs} runs of {steps} steps")


def wheel_route(wheel: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_install import without_toolchain

    work = Path(tempfile.mkdtemp(prefix="crane-cosim-bench-wheel-"))
    try:
        t0 = time.perf_counter()
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
        py = venv / "bin" / "python"
        site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                               "['purelib'])"], capture_output=True, text=True,
                              check=True).stdout.strip()
        Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
        subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                        "--no-deps", "--ignore-installed", str(wheel)], check=True)
        t1 = time.perf_counter()
        cwd = work / "empty"
        cwd.mkdir()
        env = {**os.environ, "CRANE_COSIM_CACHE": str(work / "cache")}
        env.pop("PYTHONPATH", None)
        r = subprocess.run(without_toolchain([str(venv / "bin" / "crane-cosim"), "run",
                                              "--no-progress"], work),
                           cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
        t2 = time.perf_counter()
        built = sorted(p.name for p in (work / "cache").iterdir())
        print(f"  install {t1 - t0:.1f} s + first run {t2 - t1:.1f} s = {t2 - t0:.1f} s "
              f"(exit {r.returncode}; cache holds {built}: "
              f"{'built nothing' if built == ['unpacked'] else 'BUILT'})   (target <= 30 s)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def clone_route() -> None:
    """``git clone`` this checkout, ``pip install -e .`` (build isolation: the build
    requirements come from the package index or pip's cache; third-party run-time packages
    through a .pth to this environment) and ``crane-cosim run`` (which builds the FMUs into
    a fresh cache): the time to the first result."""
    work = Path(tempfile.mkdtemp(prefix="crane-cosim-bench-clone-"))
    try:
        t0 = time.perf_counter()
        subprocess.run(["git", "clone", "-q", str(ROOT), str(work / "src")], check=True)
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
        py = venv / "bin" / "python"
        site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                               "['purelib'])"], capture_output=True, text=True,
                              check=True).stdout.strip()
        Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
        subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                        "--no-deps", "--ignore-installed", "-e", str(work / "src")],
                       check=True)
        t1 = time.perf_counter()
        cwd = work / "empty"
        cwd.mkdir()
        env = {**os.environ, "CRANE_COSIM_CACHE": str(work / "cache")}
        env.pop("PYTHONPATH", None)
        r = subprocess.run([str(venv / "bin" / "crane-cosim"), "run", "--no-progress"],
                           cwd=cwd, env=env, capture_output=True, text=True, timeout=1800)
        t2 = time.perf_counter()
        stages = [line for line in r.stderr.splitlines() if line.startswith("[")]
        print("\n".join(f"    {line}" for line in stages))
        print(f"  clone + pip install -e . {t1 - t0:.1f} s + first run (builds) {t2 - t1:.1f} s"
              f" = {t2 - t0:.1f} s (exit {r.returncode})   (target <= 120 s)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", type=Path, help="a build folder (Crane.fmu, Wind.fmu, SSP)")
    ap.add_argument("--compare", type=Path, help="another build folder, e.g. main's")
    ap.add_argument("--compare-code", type=Path, default=ROOT,
                    help="the checkout whose master runs --compare (e.g. /work/main: today's "
                         "master, which unpacks every FMU per run)")
    ap.add_argument("--wheel", type=Path, help="the platform wheel")
    ap.add_argument("--clone", action="store_true",
                    help="also time clone + pip install -e . + the first crane-cosim run")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=2000)
    a = ap.parse_args(argv)
    if a.build is None:
        sys.path.insert(0, str(ROOT))
        from crane_cosim.build.cache import ensure_built

        a.build = ensure_built().parent
    print(f"[{load()}] on {os.cpu_count()} cores")
    for label, folder, code in (("this build", a.build, ROOT),
                                ("compared build", a.compare, a.compare_code)):
        if folder is None:
            continue
        print(f"{label}: {folder} (master of {code})")
        sizes(folder)
        start_and_step(folder, a.runs, a.steps, code)
        print(f"  [{load()}]")
    if a.clone:
        print("checkout route: clone, pip install -e ., crane-cosim run")
        clone_route()
        print(f"  [{load()}]")
    if a.wheel:
        print(f"wheel route: {a.wheel.name}")
        wheel_route(a.wheel)
        print(f"  [{load()}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
