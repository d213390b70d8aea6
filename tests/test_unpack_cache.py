"""The master unpacks an FMU once per content into the user cache and reuses the folder;
a damaged unpack (truncated, altered, missing file, no manifest) is detected by its
manifest and made anew, never used; two processes unpacking at once unpack once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from crane_cosim.engine.unpack import MANIFEST, unpacked_fmu

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def fmu(tmp_path):
    path = tmp_path / "Toy.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        info = zipfile.ZipInfo("binaries/linux64/Toy.so")
        info.external_attr = 0o755 << 16
        z.writestr(info, b"\x7fELF" + bytes(range(256)) * 400)
        z.writestr("resources/data.txt", "x" * 5000)
    return path


def test_unpacked_once_per_content_and_reused(fmu, tmp_path):
    cache = tmp_path / "cache"
    d = unpacked_fmu(fmu, cache)
    assert (d / "modelDescription.xml").read_text() == "<fmiModelDescription/>"
    assert os.stat(d / "binaries/linux64/Toy.so").st_mode & 0o111    # modes kept
    manifest = json.loads((d / MANIFEST).read_text())["files"]
    assert set(manifest) == {"modelDescription.xml", "binaries/linux64/Toy.so",
                             "resources/data.txt"}
    stamp = (d / MANIFEST).stat().st_mtime_ns
    copy = tmp_path / "elsewhere.fmu"                   # same content, other name: same unpack
    copy.write_bytes(fmu.read_bytes())
    assert unpacked_fmu(copy, cache) == d
    assert (d / MANIFEST).stat().st_mtime_ns == stamp   # not unpacked again
    (d / "resources" / "__pycache__").mkdir()           # what a run may write: harmless
    assert unpacked_fmu(fmu, cache) == d and (d / MANIFEST).stat().st_mtime_ns == stamp
    with zipfile.ZipFile(fmu, "a") as z:                # other content: its own folder
        z.writestr("resources/more.txt", "y")
    assert unpacked_fmu(fmu, cache) != d


@pytest.mark.parametrize("damage", ["truncate", "alter", "delete", "no-manifest"])
def test_a_damaged_unpack_is_made_anew(fmu, tmp_path, damage):
    cache = tmp_path / "cache"
    d = unpacked_fmu(fmu, cache)
    so = d / "binaries/linux64/Toy.so"
    good = so.read_bytes()
    if damage == "truncate":
        so.write_bytes(good[: len(good) // 2])
    elif damage == "alter":                              # same size, other bytes
        so.write_bytes(good[:-1] + b"!")
    elif damage == "delete":
        so.unlink()
    else:
        (d / MANIFEST).unlink()
    again = unpacked_fmu(fmu, cache)
    assert again == d and so.read_bytes() == good and (d / MANIFEST).is_file()
    assert not [p for p in d.parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def test_two_processes_at_once_unpack_once(fmu, tmp_path):
    cache = tmp_path / "cache"
    code = ("import sys; from pathlib import Path; from crane_cosim.engine.unpack import "
            "unpacked_fmu; d = unpacked_fmu(sys.argv[1], Path(sys.argv[2])); "
            "print(d, (d / '.crane-cosim-manifest.json').stat().st_mtime_ns)")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", code, str(fmu), str(cache)], env=env,
                              stdout=subprocess.PIPE, text=True) for _ in range(3)]
    outs = {p.communicate(timeout=60)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    assert len(outs) == 1                                # one folder, one manifest: once
    assert len([p for p in (cache / "unpacked").iterdir() if p.is_dir()]) == 1
