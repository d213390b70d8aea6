"""Shell completion of ``crane-cosim`` (argcomplete, issue 23), through argcomplete's real entry
in a fresh process: ``_ARGCOMPLETE=1``, ``COMP_LINE`` and ``COMP_POINT`` in the environment,
the completions read from the output file argcomplete writes (``_ARGCOMPLETE_STDOUT_FILENAME``,
as its own tests do), and once through bash with the hook ``register-python-argcomplete``
prints. The names come from what is there without building or unpacking anything: the
completion of variables runs with an empty cache and leaves it empty."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_host import EXE

ROOT = Path(__file__).resolve().parents[1]


def complete(line, tmp_path, env=None, point=None):
    """The completions of the command line ``line`` (cursor at its end, or at ``point``)."""
    out = tmp_path / "completions"
    out.unlink(missing_ok=True)
    env = {**os.environ, **(env or {}), "_ARGCOMPLETE": "1", "COMP_LINE": line,
           "COMP_POINT": str(len(line) if point is None else point),
           "_ARGCOMPLETE_STDOUT_FILENAME": str(out), "_ARGCOMPLETE_IFS": "\n",
           "PYTHONPATH": str(ROOT)}
    env.setdefault("CRANE_COSIM_CACHE", str(tmp_path / "empty-cache"))
    r = subprocess.run(EXE, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return [c.rstrip() for c in out.read_text().split("\n") if c]


def test_subcommands_and_options(tmp_path):
    assert complete("crane-cosim ca", tmp_path) == ["cache", "calibrate"]
    assert complete("crane-cosim cache p", tmp_path) == ["prune"]
    assert sorted(complete("crane-cosim run --st", tmp_path)) == ["--step", "--stop"]
    assert "--older-than" in complete("crane-cosim cache prune --", tmp_path)
    # the cursor in the middle of the line: what is before it counts
    assert complete("crane-cosim fmu-info x", tmp_path, point=len("crane-cosim fmu"))[0] == \
        "fmu-info"


def test_scenarios_and_parameter_sets_from_the_sources(tmp_path):
    from crane_cosim.app.scenarios import SCENARIOS
    from crane_cosim.build.sources import ssp_parameter_files

    assert complete("crane-cosim run ", tmp_path) == list(SCENARIOS)
    assert complete("crane-cosim run paper-w", tmp_path) == ["paper-wind-10t"]
    assert complete("crane-cosim envelope --scenario paper-slew-1", tmp_path) == \
        ["paper-slew-10t"]
    sets = {f.name.split(".")[0] for f in ssp_parameter_files()}
    assert set(complete("crane-cosim run --parameter-set ", tmp_path)) == sets
    assert "paper-fit-50t" in sets
    # hil's target: a scenario or a parameter set
    assert set(complete("crane-cosim hil paper-fit-5", tmp_path)) == {"paper-fit-50t"}
    assert not (tmp_path / "empty-cache").exists()          # nothing built or unpacked


def test_variables_of_a_named_ssp(fmus, tmp_path):
    """``--set`` offers the SSP's parameters with their ``=``, ``--record`` every variable in
    a comma-separated list, ``--parameter-set`` the SSP's own sets (the calibrated ones
    included); read from the zip, nothing unpacked."""
    ssp = fmus["SSP"]
    got = complete(f"crane-cosim run --ssp {ssp} --set crane.payload.m", tmp_path)
    assert got == ["crane.payload.mass="]
    got = complete(f"crane-cosim run --ssp {ssp} --set wind.", tmp_path)
    assert "wind.mean.speed=" in got and all(g.startswith("wind.") for g in got)
    assert "wind.head.speed=" not in got                    # an output, not a parameter
    assert "wind.head.height=" not in got                   # an input
    got = complete(f"crane-cosim run --ssp {ssp} --record crane.slew.angle,wind.head.",
                   tmp_path)
    assert set(got) == {"crane.slew.angle,wind.head.height", "crane.slew.angle,wind.head.vel.x",
                        "crane.slew.angle,wind.head.vel.y", "crane.slew.angle,wind.head.speed"}
    got = complete(f"crane-cosim hil --ssp {ssp} --commands crane.slew.r", tmp_path)
    assert got == ["crane.slew.rate.cmd"]
    import zipfile

    with zipfile.ZipFile(ssp) as z:
        sets = {n.split("/")[1].split(".")[0] for n in z.namelist() if n.endswith(".ssv")}
    assert set(complete(f"crane-cosim run --ssp {ssp} --parameter-set ", tmp_path)) == sets
    assert not (tmp_path / "empty-cache").exists()


def test_variables_of_the_installations_build(fmus, tmp_path):
    """Without --ssp: the FMU files of the running installation's build folder (the cache's,
    laid out here from the session's build), read from the zips as they are."""
    from crane_cosim.build.sources import inputs_digest, version

    cache = tmp_path / "cache"
    folder = cache / f"{version()}-{inputs_digest()}"
    folder.mkdir(parents=True)
    for key, name in (("SSP", "CraneWind.ssp"), ("Crane", "Crane.fmu"), ("Wind", "Wind.fmu")):
        (folder / name).symlink_to(fmus[key])
    env = {"CRANE_COSIM_CACHE": str(cache)}
    assert complete("crane-cosim run --set crane.rope.fa", tmp_path, env) == \
        ["crane.rope.falls="]
    assert complete("crane-cosim hil --states wind.payload.", tmp_path, env) == \
        ["wind.payload.vel.x", "wind.payload.vel.y", "wind.payload.speed"]
    assert sorted(p.name for p in cache.iterdir()) == [folder.name]    # nothing unpacked
    # before any build, no variable names (and no build started)
    assert complete("crane-cosim run --set crane.rope.fa", tmp_path) == []


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_bash_completes_through_the_registered_hook(tmp_path):
    """What a user enables: ``eval "$(register-python-argcomplete crane-cosim)"`` in bash,
    then TAB after ``crane-cosim run paper-s``."""
    register = Path(sys.executable).with_name("register-python-argcomplete")
    if not register.exists():
        register = shutil.which("register-python-argcomplete")
    assert register, "argcomplete's register-python-argcomplete is installed with it"
    hook = subprocess.run([str(register), "crane-cosim"], capture_output=True, text=True,
                          check=True).stdout
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "crane-cosim"                  # the installed command, this checkout's code
    exe.write_text(f"#!/bin/sh\nexec {sys.executable} -m crane_cosim.cli \"$@\"\n")
    exe.chmod(0o755)
    script = hook + '''
COMP_LINE="crane-cosim run paper-s"; COMP_POINT=${#COMP_LINE}
COMP_WORDS=(crane-cosim run paper-s); COMP_CWORD=2
_python_argcomplete crane-cosim paper-s run
printf '%s\\n' "${COMPREPLY[@]}"
'''
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "PYTHONPATH": str(ROOT),
           "CRANE_COSIM_CACHE": str(tmp_path / "cache")}
    r = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(r.stdout.split()) == ["paper-slew-10t", "paper-slew-50t"], r.stdout
