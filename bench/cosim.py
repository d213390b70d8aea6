"""Benchmark: the coupled co-simulation beside the FMI floor and a peer.

Prints, from one run on one machine (medians over repeats, each in a fresh process):

1. the real-time factor (simulated s per wall s) of ``paper-wind-10t`` over 300 s through
   the master, at 10 ms and 1 ms communication steps (the whole ``crane_cosim.run`` call: loading,
   initialisation, stepping, recording to CSV and memory every 50 ms);
2. the FMI floor: the same master loop and SSP with two trivial pythonfmu FMUs that have
   the same variables (names, numbers of inputs and outputs) and do nothing in ``do_step``;
3. a peer: DNV's py-crane ``MobileCrane`` (component_model) stepped by fmpy at 10 ms
   (``bench/peer_pycrane.py``; needs ``pip install -e '.[bench]'``);
4. the peak memory (max RSS) of each run's process.

Run: ``python bench/cosim.py [--repeats 3] [--stop 300]`` (builds what is missing).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_RUN = textwrap.dedent("""
    import json, resource, sys, tempfile
    from crane_cosim import run
    ssp, h, stop = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    with tempfile.TemporaryDirectory() as out:
        r = run("paper-wind-10t", ssp=ssp, stop_time=stop, step=h, out_dir=out,
                progress=False)
    assert r.ok, r.error
    print(json.dumps({"wall": r.wall_time, "steps": r.steps,
                      "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
""")

_FLOOR_SLAVE = '''
"""Trivial slave for the FMI-floor benchmark: the variables of {name}.fmu, no physics."""
from crane_cosim_fmi.slave import TableSlave
from crane_cosim_fmi.table import Var


class Floor{name}(TableSlave):
    VARIABLES = [Var(*row) for row in {rows!r}]
    STATE_MAGIC = "floor"

    def _problems(self):
        return []

    def _start(self):
        self._model = True

    def _advance(self, t, h):
        pass
'''


def build_floor_ssp(real_ssp: Path, work: Path) -> Path:
    """The real SSP with each FMU replaced by a trivial one of the same variables."""
    import importlib

    from pythonfmu import FmuBuilder  # noqa: F401  (fail early if missing)

    floor_fmus = {}
    for name, module in (("Crane", "crane_fmu.interface"), ("Wind", "wind_fmu.interface")):
        table = importlib.import_module(module).VARIABLES
        script = work / f"floor_{name.lower()}_slave.py"
        script.write_text(_FLOOR_SLAVE.format(name=name, rows=[tuple(v) for v in table]))
        pkg = work / "crane_cosim_fmi"
        if not pkg.exists():
            shutil.copytree(ROOT / "crane_cosim_fmi", pkg,
                            ignore=shutil.ignore_patterns("__pycache__"))
        code = (f"from pythonfmu import FmuBuilder; print(FmuBuilder.build_FMU({str(script)!r}, "
                f"dest={str(work)!r}, project_files=[{str(pkg)!r}]))")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=work, check=True)
        floor_fmus[name] = Path(r.stdout.strip().splitlines()[-1])
    floor = work / "Floor.ssp"
    with zipfile.ZipFile(real_ssp) as zin, zipfile.ZipFile(floor, "w") as zout:
        for item in zin.infolist():
            stem = Path(item.filename).stem
            if item.filename.startswith("resources/") and item.filename.endswith(".fmu"):
                zout.write(floor_fmus[stem], item.filename)
            else:
                zout.writestr(item, zin.read(item.filename))
    return floor


def measure(ssp: Path, h: float, stop: float, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        r = subprocess.run([sys.executable, "-c", _RUN, str(ssp), str(h), str(stop)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"run failed:\n{r.stdout}\n{r.stderr}")
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    wall = statistics.median(x["wall"] for x in runs)
    return {"rtf": stop / wall, "us_per_step": wall / runs[0]["steps"] * 1e6,
            "maxrss_mb": max(x["maxrss_mb"] for x in runs)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stop", type=float, default=300.0)
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args()
    from crane_cosim.app.run import default_ssp

    ssp = default_ssp()
    print(f"python {sys.version.split()[0]}; paper-wind-10t, {a.stop:g} s; median of "
          f"{a.repeats} runs, each in a fresh process")
    with tempfile.TemporaryDirectory() as work:
        floor = build_floor_ssp(ssp, Path(work))
        res = {}
        for label, path in (("crane-cosim", ssp), ("FMI floor", floor)):
            for h in (0.01, 0.001):
                res[label, h] = measure(path, h, a.stop, a.repeats)
    peer = None
    if not a.no_peer:
        r = subprocess.run([sys.executable, str(ROOT / "bench" / "peer_pycrane.py"), "--json",
                            "--repeats", str(a.repeats)], capture_output=True, text=True)
        if r.returncode == 0:
            peer = json.loads(r.stdout.strip().splitlines()[-1])
        else:
            print(f"peer not measured: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    print(f"{'':24s} {'step':>6s} {'RTF':>8s} {'us/step':>9s} {'x floor':>8s} "
          f"{'max RSS MB':>11s}")
    for (label, h), m in res.items():
        ratio = m["us_per_step"] / res["FMI floor", h]["us_per_step"]
        print(f"{label:24s} {h * 1e3:4.0f}ms {m['rtf']:8.1f} {m['us_per_step']:9.1f} "
              f"{ratio:8.2f} {m['maxrss_mb']:11.0f}")
    if peer:
        print(f"{'py-crane MobileCrane':24s} {10:4d}ms {peer['rtf']:8.1f} "
              f"{peer['us_per_step']:9.1f} {'':8s} {'':11s}")
        ours = res["crane-cosim", 0.01]["us_per_step"]
        print(f"crane-cosim is {peer['us_per_step'] / ours:.0f} times faster per 10 ms "
              "communication step than the peer (which is a single FMU, ours is two)")
    print("targets: RTF >= 150 at 10 ms, >= 30 at 1 ms; <= 2.5 x floor; >= 30 x faster than "
          "the peer; max RSS < 300 MB")


if __name__ == "__main__":
    main()
