"""The FMU side imports no numpy: every module the slave scripts load, imported and run in a
process where numpy (and scipy) cannot be imported, as in the lean FMU runtime."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = textwrap.dedent("""
    import importlib, importlib.abc, json, sys

    class NoNumpy(importlib.abc.MetaPathFinder):
        hits = []

        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("numpy", "scipy"):
                NoNumpy.hits.append(name)
                raise ImportError(f"{name} is not in the FMU's runtime (blocked by the test)")
            return None

    sys.meta_path.insert(0, NoNumpy())
    # what the slave scripts import (they are the FMUs' entry points), and the rest of the
    # FMU-side packages' modules that the FMUs carry
    modules = ["crane_fmu.crane_slave", "wind_fmu.wind_slave",
               "crane_fmu", "crane_fmu.interface", "crane_fmu.simulator", "crane_fmu.model",
               "crane_fmu.integrate", "crane_fmu.parameters", "crane_fmu.equilibrium",
               "crane_fmu.drives", "crane_drives",
               "wind_fmu", "wind_fmu.interface", "wind_fmu.model", "wind_fmu.noise",
               "wind_fmu.parameters",
               "crane_cosim_fmi", "crane_cosim_fmi.component", "crane_cosim_fmi.slave",
               "crane_cosim_fmi.table"]
    files = {m: importlib.import_module(m).__file__ for m in modules}

    from crane_fmu import PAPER
    from crane_fmu.simulator import CraneSimulator
    from wind_fmu import WindModel, WindParameters, wind_pressure

    sim = CraneSimulator(PAPER.replace(payload_mass=10e3))
    sim.initialize(wind=[3.0, 1.0, 3.0, 1.0])
    for k in range(200):
        sim.step(k * 0.01, 0.01, [0.02, 0.0, 0.1 if k > 100 else 0.0], [3.0, 1.0, 3.0, 1.0])
    crane = [float(v) for v in sim.output_values()]

    wind = WindModel(WindParameters.paper_case(onset_time=0.0, seed=11), 125.0, 65.0)
    rows = [wind.advance(k * 0.5) for k in range(500)]      # 250 s: crosses a noise block
    ahead = WindModel(WindParameters.paper_case(onset_time=0.0, seed=11), 125.0, 65.0)
    far = ahead.advance(1e6)                                 # start ahead of the OU's memory
    state = wind.get_state()
    again = WindModel(WindParameters.paper_case(onset_time=0.0, seed=11))
    again.set_state(state)
    assert again.advance(250.5) == wind.advance(250.5)
    p = wind_pressure(9.35)

    lazy = {}
    for name, call in (("crane_fmu.simulate_reference",
                        lambda: __import__("crane_fmu").simulate_reference),
                       ("wind_pressure(list)", lambda: wind_pressure([1.0, 2.0]))):
        try:
            call()
            lazy[name] = "no error"
        except ImportError as exc:
            lazy[name] = str(exc)
    print(json.dumps({"files": files, "crane": crane, "wind": rows[-1], "far": far,
                      "pressure": p, "lazy": lazy, "hits": NoNumpy.hits,
                      "loaded": sorted(m for m in sys.modules
                                       if m.split(".")[0] in ("numpy", "scipy"))}))
""")


def test_fmu_side_modules_import_and_run_without_numpy():
    r = subprocess.run([sys.executable, "-c", _RUN], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for mod, path in res["files"].items():                   # this tree's sources, not a copy
        assert Path(path).resolve().is_relative_to(ROOT), (mod, path)
    assert res["loaded"] == []
    assert all(v == v for v in res["crane"]) and len(res["crane"]) > 10
    assert all(v == v for v in res["wind"] + res["far"]) and res["wind"][4] > 0.0
    assert res["pressure"] == 0.5 * 1.25 * 9.35 ** 2
    # the library-only helpers do need numpy, and say so only when called
    assert all("blocked by the test" in v for v in res["lazy"].values()), res["lazy"]
    assert {h.split(".")[0] for h in res["hits"]} <= {"numpy", "scipy"}
