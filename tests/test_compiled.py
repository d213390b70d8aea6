"""The crane's hot path compiled by mypyc inside Crane.fmu: used, and bitwise identical to
the pure-Python source it was compiled from."""

import json
import subprocess
import sys
import textwrap
import zipfile

import pytest

_RUN = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[1])
    import crane_fmu.model, crane_fmu.simulator
    from crane_fmu import PAPER
    from crane_fmu.simulator import CraneSimulator
    sim = CraneSimulator(PAPER.replace(payload_mass=10e3))
    sim.initialize(wind=[3.0, 1.0, 3.0, 1.0])
    rows = []
    for k in range(3000):
        cmd = [0.05 if k > 50 else 0.0, -0.001 if k > 1000 else 0.0, 0.2 if k > 2000 else 0.0]
        sim.step(k * 0.001, 0.001, cmd, [3.0 + 1e-3 * k, 1.0, 3.0, 1.0])
        if k % 100 == 0:
            rows.append([repr(v) for v in sim.output_values()])
    print(json.dumps({"files": [crane_fmu.model.__file__, crane_fmu.simulator.__file__],
                      "rows": rows}))
""")


def _run(path):
    r = subprocess.run([sys.executable, "-c", _RUN, str(path)], capture_output=True, text=True,
                       timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_compiled_crane_is_used_and_bitwise_equal_to_the_source(fmus, tmp_path):
    with zipfile.ZipFile(fmus["Crane"]) as z:
        names = z.namelist()
        z.extractall(tmp_path)
    compiled = [n for n in names if n.startswith("resources/crane_fmu/") and n.endswith(".so")]
    if not compiled:
        pytest.skip("this Crane.fmu was built without mypyc (pure Python)")
    assert {n.split("/")[-1].split(".")[0] for n in compiled} == {"model", "integrate",
                                                                 "simulator"}
    fast = _run(tmp_path / "resources")
    assert all(f.endswith(".so") for f in fast["files"]), fast["files"]
    from pathlib import Path

    pure = _run(Path(__file__).resolve().parents[1])          # the source tree
    assert all(f.endswith(".py") for f in pure["files"]), pure["files"]
    assert fast["rows"] == pure["rows"]


_WIND = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[1])
    import wind_fmu.noise
    from wind_fmu import WindModel, WindParameters
    from wind_fmu.noise import normal_block, raw_block, stream_key
    key = stream_key(2**31 - 1, 1)
    m = WindModel(WindParameters.paper_case(onset_time=0.0, seed=7), 125.0, 65.0)
    rows = [[repr(v) for v in m.advance(k * 0.5)] for k in range(500)]     # crosses a block
    far = [repr(v) for v in WindModel(WindParameters.paper_case(seed=7)).advance(1e6)]
    print(json.dumps({"file": wind_fmu.noise.__file__, "compiled": wind_fmu.noise.COMPILED,
                      "raw": [raw_block(key, b, 4096) for b in (0, 5, 2**64 + 1)],
                      "normals": [[repr(v) for v in normal_block(key, b)] for b in (0, 5)],
                      "rows": rows, "far": far}))
""")


def test_compiled_wind_noise_is_used_and_bitwise_equal_to_the_source(fmus, tmp_path):
    with zipfile.ZipFile(fmus["Wind"]) as z:
        names = z.namelist()
        z.extractall(tmp_path)
    compiled = [n for n in names if n.startswith("resources/wind_fmu/") and n.endswith(".so")]
    if not compiled:
        pytest.skip("this Wind.fmu was built without mypyc (pure Python)")
    assert {n.split("/")[-1].split(".")[0] for n in compiled} <= {"noise", "noise__mypyc"}

    def run(path):
        r = subprocess.run([sys.executable, "-c", _WIND, str(path)], capture_output=True,
                           text=True, timeout=300, cwd="/")
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    fast = run(tmp_path / "resources")
    assert fast["file"].endswith(".so") and fast["compiled"] is True, fast["file"]
    from pathlib import Path

    pure = run(Path(__file__).resolve().parents[1])          # the source tree
    assert pure["file"].endswith(".py") and pure["compiled"] is False, pure["file"]
    for k in ("raw", "normals", "rows", "far"):               # limb loop == lane-parallel
        assert fast[k] == pure[k], k
