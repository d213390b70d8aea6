"""``crane-cosim build`` with build_fmus.py's options (one definition), and ``crane-cosim cache
list|prune`` on a cache laid out here (issue 23), through the command in a fresh process. The
cache's build folders carry small stand-in files: listing and pruning read records, sizes and
times, never run an FMU."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from fmu_host import EXE

ROOT = Path(__file__).resolve().parents[1]
DAY = 86400.0


def run(args, env=None, cwd=None, timeout=120):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "100", **(env or {})}
    return subprocess.run([*map(str, args)], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


def options_part(help_text: str) -> str:
    """The arguments' part of a --help (after the usage and the description)."""
    return help_text[help_text.index("positional arguments:"):]


def test_build_fmus_and_crane_cosim_build_offer_the_same_options():
    script = run([sys.executable, ROOT / "build_fmus.py", "--help"])
    module = run([sys.executable, "-m", "crane_cosim.build", "--help"])
    command = run([*EXE, "build", "--help"])
    assert script.returncode == module.returncode == command.returncode == 0
    assert options_part(script.stdout) == options_part(command.stdout) == \
        options_part(module.stdout)
    for option in ("--out DIR", "(default: build)", "--no-check", "--stock-binary",
                   "--host-python", "--stock-win64", "--rebuild", "FMU"):
        assert option in command.stdout, option


def test_the_options_reach_the_build_as_given():
    """``crane-cosim build`` runs ``python -m crane_cosim.build`` with the options it was
    given: parsed by one parser, written back by build_argv and parsed by the other, the
    same namespace."""
    import argparse

    from crane_cosim.build import add_arguments, build_argv, is_default_build

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    for argv in (["--out", "x", "--no-check", "Wind"], ["--host-python", "--stock-win64"],
                 ["--stock-binary", "Crane", "CraneWind"], []):
        a = ap.parse_args(argv)
        b = ap.parse_args(build_argv(a))
        assert vars(a) == vars(b), argv
        assert is_default_build(a) == (argv == [])


@pytest.mark.parametrize("args, words", [
    (["build", "Cran"], ["unknown FMU 'Cran'", "did you mean 'Crane'"]),
    (["build", "--no-chek"], ["--no-chek", "did you mean '--no-check'"]),
])
def test_bad_build_arguments_are_one_line(args, words, tmp_path):
    r = run([*EXE, *args, "--out", tmp_path / "out"])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "out").exists()


def test_build_into_an_out_that_is_a_file_is_refused_before_building(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = run([*EXE, "build", "--no-check", "Wind", "--out", f / "sub"])
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--out" in r.stderr, r.stderr


# --- the cache -------------------------------------------------------------------------

def _digest(path: Path) -> str:
    from crane_cosim.engine.unpack import file_digest

    return file_digest(path)


def _build(cache: Path, name: str, ver: str, py: str | None, age_days: float, size: int,
           record: bool = True, python_cfg: str | None = None) -> Path:
    """A build folder with stand-in artefacts of ``size`` bytes each; a record, or (legacy)
    only a Crane.fmu whose runtime record names the Python ``python_cfg``."""
    folder = cache / name
    folder.mkdir(parents=True)
    for i, a in enumerate(("Wind.fmu", "CraneWind.fmu", "CraneWind.ssp", "CraneWindOne.ssp")):
        (folder / a).write_bytes(name.encode() + bytes([i]) * (size - len(name)))
    with zipfile.ZipFile(folder / "Crane.fmu", "w") as z:
        z.writestr("resources/crane_cosim_python.cfg", f"kind=portable\nversion={python_cfg}\n")
    if record:
        digests = {a.name: _digest(a) for a in folder.iterdir()}
        (folder / ".crane-cosim-build.json").write_text(json.dumps(
            {"key": name, "version": ver, "python": py, "artefacts": digests}))
    t = time.time() - age_days * DAY
    os.utime(folder, (t, t))
    return folder


def _unpacked(cache: Path, of: Path | None, name: str, age_days: float, size: int) -> Path:
    """An unpacked FMU: of the build file ``of`` (its digest names it), else of another."""
    key = _digest(of) if of is not None else "f" * 40
    folder = cache / "unpacked" / key
    folder.mkdir(parents=True)
    (folder / "modelDescription.xml").write_bytes(b" " * size)
    (folder / ".crane-cosim-manifest.json").write_text(json.dumps(
        {"fmu": name, "files": {"modelDescription.xml": [size, "x"]}}))
    t = time.time() - age_days * DAY
    os.utime(folder, (t, t))
    return folder


@pytest.fixture
def cache(tmp_path):
    """A cache with the build in use (this checkout's key, used 100 days ago), a stale build
    of the same version and Python (40 days), one of another Python, one of an older
    version, a legacy one without a record (of Python 2.7), unpacks of the build in use and
    of the old version's, an unpack of an unknown FMU (40 days) and a partial folder of a
    process that is gone."""
    from crane_cosim.build.cache import python_version
    from crane_cosim.build.sources import inputs_digest, version

    c = tmp_path / "cache"
    here = f"{version()}-{inputs_digest()}"
    b = {
        "in_use": _build(c, here, version(), python_version(), 100, 1000),
        "stale": _build(c, f"{version()}-0000000000000000", version(), python_version(), 40,
                        2000),
        "other_python": _build(c, f"{version()}-1111111111111111", version(), "3.7", 1, 3000),
        "old_version": _build(c, "0.0.1-2222222222222222", "0.0.1", python_version(), 2, 4000),
        "legacy": _build(c, "0.0.1-3333333333333333", "", None, 3, 5000, record=False,
                         python_cfg="2.7"),
    }
    u = {
        "in_use": _unpacked(c, b["in_use"] / "Wind.fmu", "Wind.fmu", 100, 700),
        "old_version": _unpacked(c, b["old_version"] / "Wind.fmu", "Wind.fmu", 2, 800),
        "unknown": _unpacked(c, None, "Other.fmu", 40, 900),
    }
    partial = c / f"{here}.tmp-4194305"               # above any Linux pid_max: gone
    partial.mkdir()
    (partial / "half").write_bytes(b"x" * 10)
    return c, b, u, partial


def _names(doc_entries, root):
    return {Path(e["path"]).relative_to(root).as_posix() for e in doc_entries}


def test_cache_list_shows_each_folder_with_size_version_python_and_last_use(cache):
    from crane_cosim.build.cache import python_version

    c, b, u, partial = cache
    env = {"CRANE_COSIM_CACHE": str(c)}
    r = run([*EXE, "cache", "list", "--json"], env)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["schema"] == "crane-cosim/cache-list/1" and d["root"] == str(c)
    assert d["in_use"] == str(b["in_use"])
    by = {Path(e["path"]).name: e for e in d["entries"]}
    assert set(by) == {p.name for p in [*b.values(), *u.values(), partial]}
    e = by[b["in_use"].name]
    assert e["kind"] == "build" and e["in_use"] and e["current"]
    crane = (b["in_use"] / "Crane.fmu").stat().st_size
    record = (b["in_use"] / ".crane-cosim-build.json").stat().st_size
    assert e["bytes"] == 4 * 1000 + crane + record
    assert e["last_use_s"] == pytest.approx(b["in_use"].stat().st_mtime, abs=1e-3)
    assert e["last_use_s"] == pytest.approx(time.time() - 100 * DAY, abs=120)
    assert (by[b["other_python"].name]["python"], by[b["other_python"].name]["current"]) == \
        ("3.7", False)
    assert by[b["old_version"].name]["version"] == "0.0.1"
    legacy = by[b["legacy"].name]                    # from its name and its Crane.fmu
    assert (legacy["version"], legacy["python"]) == ("0.0.1", "2.7")
    assert by[u["in_use"].name]["in_use"] and by[u["in_use"].name]["build"] == b["in_use"].name
    assert by[u["in_use"].name]["fmu"] == "Wind.fmu" and by[u["in_use"].name]["bytes"] > 700
    assert by[u["unknown"].name]["build"] is None and not by[u["unknown"].name]["in_use"]
    assert by[partial.name]["kind"] == "partial" and by[partial.name]["bytes"] == 10
    assert d["bytes"] == sum(x["bytes"] for x in d["entries"])
    # the text: one line per folder, the one in use marked
    r = run([*EXE, "cache", "list"], env)
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and lines[0].startswith(f"cache {c}:")
    assert len(lines) == 2 + len(by)
    mine = next(x for x in lines if x.rstrip().endswith(f"{b['in_use'].name}  (in use)"))
    assert mine.split()[0] == "build" and f" {python_version()} " in mine


def test_cache_prune_removes_other_versions_and_pythons_never_the_build_in_use(cache):
    c, b, u, partial = cache
    env = {"CRANE_COSIM_CACHE": str(c)}
    # (a build folder without a record gets one on its first listing: not a removal)
    files = lambda: sorted(str(p) for p in c.rglob("*")                    # noqa: E731
                           if p.name != ".crane-cosim-build.json")
    before = files()
    r = run([*EXE, "cache", "prune", "--dry-run", "--json"], env)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["schema"] == "crane-cosim/cache-prune/1" and d["dry_run"] is True
    expected = {b["other_python"], b["old_version"], b["legacy"], u["old_version"], partial}
    assert {Path(e["path"]) for e in d["removed"]} == expected
    assert d["bytes"] == sum(e["bytes"] for e in d["removed"])
    assert files() == before                                       # a dry run removes nothing
    r = run([*EXE, "cache", "prune"], env)
    assert r.returncode == 0 and r.stdout.startswith("removed 5 folders"), r.stdout + r.stderr
    assert not any(p.exists() for p in expected)
    assert all(p.exists() for p in (b["in_use"], b["stale"], u["in_use"], u["unknown"]))
    assert not list(c.glob("*.old-*")) and not list((c / "unpacked").glob("*.old-*"))


def test_cache_prune_older_than_and_keep(cache):
    c, b, u, partial = cache
    env = {"CRANE_COSIM_CACHE": str(c)}
    d = json.loads(run([*EXE, "cache", "prune", "--older-than", "30", "--dry-run", "--json"],
                       env).stdout)
    # unused for 30 days: the stale build and the unknown unpack; the build in use (100
    # days) and its unpack stay; the partial folder always goes
    assert {Path(e["path"]) for e in d["removed"]} == {b["stale"], u["unknown"], partial}
    d = json.loads(run([*EXE, "cache", "prune", "--keep", "2", "--dry-run", "--json"],
                       env).stdout)
    # every build folder but the two most recently used (other_python: 1 day, old_version:
    # 2 days, whose unpack therefore stays) and the one in use
    assert {Path(e["path"]) for e in d["removed"]} == {b["stale"], b["legacy"], partial}
    r = run([*EXE, "cache", "prune", "--older-than", "1.5", "--keep", "1"], env)
    assert r.returncode == 0, r.stderr
    # older than 1.5 days: stale, old_version, legacy, in_use (never), unknown; --keep 1
    # spares the newest (other_python, 1 day: not chosen anyway)
    gone = [b["stale"], b["old_version"], b["legacy"], u["unknown"], u["old_version"],
            partial]
    assert not any(p.exists() for p in gone)
    assert b["in_use"].exists() and u["in_use"].exists() and b["other_python"].exists()


@pytest.mark.parametrize("args, words", [
    (["--older-than", "-1"], ["--older-than", ">= 0"]),
    (["--older-than", "nan"], ["--older-than"]),
    (["--keep", "-2"], ["--keep", ">= 0"]),
    (["--kep", "2"], ["did you mean '--keep'"]),
])
def test_bad_prune_options_are_one_line(cache, args, words):
    c, *_ = cache
    r = run([*EXE, "cache", "prune", *args], {"CRANE_COSIM_CACHE": str(c)})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and all(w in lines[0] for w in words), r.stderr


def test_a_use_records_the_last_use(cache, fmus):
    """``cache --build`` finding the build in use, and ``list`` unpacking an SSP, set the
    folder's time: the last use ``cache list`` shows."""
    c, b, u, partial = cache
    env = {"CRANE_COSIM_CACHE": str(c)}
    before = time.time() - 1                          # file times: whole seconds on some fs
    r = run([*EXE, "cache", "--build"], env)          # complete already: nothing built
    assert r.returncode == 0 and r.stdout.strip() == str(b["in_use"] / "CraneWind.ssp")
    assert before <= b["in_use"].stat().st_mtime <= time.time() + 1   # set by this use
    assert b["stale"].stat().st_mtime < time.time() - 39 * DAY
    assert run([*EXE, "list", "parameter-sets", "--ssp", fmus["SSP1"]], env).returncode == 0
    (ssp_unpack,) = [p for p in (c / "unpacked").iterdir()
                     if p.is_dir() and p.name == _digest(fmus["SSP1"])]
    old = time.time() - 10 * DAY
    os.utime(ssp_unpack, (old, old))
    before = time.time() - 1
    assert run([*EXE, "list", "parameter-sets", "--ssp", fmus["SSP1"]], env).returncode == 0
    assert before <= ssp_unpack.stat().st_mtime <= time.time() + 1


def test_cache_json_keeps_its_keys_and_adds(tmp_path):
    from crane_cosim.build.cache import python_version
    from crane_cosim.build.sources import version

    r = run([*EXE, "cache", "--json"], {"CRANE_COSIM_CACHE": str(tmp_path)})
    d = json.loads(r.stdout)
    assert r.returncode == 0 and d["schema"] == "crane-cosim/cache/1"
    assert {"ssp", "built", "shipped"} <= set(d)                 # the keys it had
    assert d["root"] == str(tmp_path) and d["folder"] == str(Path(d["ssp"]).parent)
    assert (d["version"], d["python"]) == (version(), python_version())
    r = run([*EXE, "cache"], {"CRANE_COSIM_CACHE": str(tmp_path)})
    assert r.returncode == 0 and r.stdout.strip() == d["ssp"]   # as before
