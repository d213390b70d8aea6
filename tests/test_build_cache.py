"""``crane-cosim build`` from a checkout builds once per build key: the first call builds
into the user cache (its stages shown on stderr), the second, with every input unchanged,
reuses that build, builds nothing and says so."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_crane_cosim_build_twice_the_second_reuses(tmp_path):
    env = {**os.environ, "CRANE_COSIM_CACHE": str(tmp_path / "cache"),
           "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "crane_cosim.cli", "build", "--out", str(tmp_path / "out")]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stderr
    assert first.stdout.startswith("built "), first.stdout
    assert "[1/" in first.stderr and "native FMI layer" in first.stderr   # the stages
    (key,) = [d for d in (tmp_path / "cache").iterdir()      # (beside it: the unpacks the
              if d.is_dir() and d.name != "unpacked"]       # SSP check ran from)
    stamp = (key / "CraneWind.ssp").stat().st_mtime_ns
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert second.returncode == 0, second.stderr
    assert "reused the build" in second.stdout and "nothing built" in second.stdout
    assert "[1/" not in second.stderr
    assert (key / "CraneWind.ssp").stat().st_mtime_ns == stamp
    for name in ("Crane.fmu", "Wind.fmu", "CraneWind.ssp"):
        assert (tmp_path / "out" / name).read_bytes() == (key / name).read_bytes()


def test_current_build_names_exactly_these_inputs(tmp_path):
    """The tests copy ./build instead of building only where its build-key is the current
    one and every artefact is there; a build of other inputs, an incomplete one or one
    without a key is not taken."""
    from crane_cosim.build import KEY_FILE, build_key, current_build
    from crane_cosim.build.cache import ARTEFACTS

    for a in ARTEFACTS:
        (tmp_path / a).write_bytes(b"x")
    assert not current_build(tmp_path)                      # no key: not a default build
    (tmp_path / KEY_FILE).write_text(build_key() + "\n")
    assert current_build(tmp_path)
    (tmp_path / KEY_FILE).write_text(build_key() + "0\n")   # other inputs
    assert not current_build(tmp_path)
    (tmp_path / KEY_FILE).write_text(build_key())
    (tmp_path / ARTEFACTS[-1]).unlink()                     # incomplete
    assert not current_build(tmp_path)
