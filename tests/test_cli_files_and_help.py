"""Issue 23: every file argument of every command, given a folder, an empty file, a binary
file, a missing file or an unreadable one, is refused in one line naming it (exit 2, no
traceback) before anything runs; every sub-command's every argument has a help text, in
plain text, with its default shown. Through the command in a fresh process."""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
from pathlib import Path

import pytest

from fmu_host import EXE

ROOT = Path(__file__).resolve().parents[1]


def _drop_file_capabilities():
    """In the child, as root: drop CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the
    bounding set, so that a mode-000 file is unreadable to the command as to any user."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):                                     # DAC_OVERRIDE, DAC_READ_SEARCH
        if libc.prctl(24, cap, 0, 0, 0) != 0:             # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def cli(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([*EXE, *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env,
                          preexec_fn=_drop_file_capabilities if os.geteuid() == 0 else None)


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    files = {"folder": d / "folder", "empty": d / "empty", "binary": d / "binary",
             "missing": d / "missing", "unreadable": d / "unreadable"}
    files["folder"].mkdir()
    files["empty"].write_bytes(b"")
    files["binary"].write_bytes(bytes(range(256)) * 16)
    files["unreadable"].write_text("[[fault]]\n")
    files["unreadable"].chmod(0)
    return files


#: every command's file arguments: (id, the command line with FILE where the file goes)
FILE_ARGUMENTS = [
    ("fmu-info", ["fmu-info", "FILE"]),
    ("plot", ["plot", "FILE"]),
    ("ssp --ssp", ["ssp", "--ssp", "FILE", "--parameter-set", "paper-slew-50t", "-o",
                   "OUT/x.ssp"]),
    ("run --ssp", ["run", "paper-slew-50t", "--ssp", "FILE", "--stop", "0.1", "--out", "OUT"]),
    ("list --ssp", ["list", "--ssp", "FILE"]),
    ("run --faults", ["run", "paper-slew-50t", "--ssp", "SSP", "--faults", "FILE", "--stop",
                      "0.1", "--out", "OUT"]),
    ("run --resume", ["run", "paper-slew-50t", "--ssp", "SSP", "--resume", "FILE", "--stop",
                      "0.1", "--out", "OUT"]),
    ("run --slew", ["run", "paper-slew-50t", "--ssp", "SSP", "--slew", "FILE", "--stop", "0.1",
                    "--out", "OUT"]),
    ("sweep", ["sweep", "FILE", "--workers", "0", "--out", "OUT"]),
    ("calibrate", ["calibrate", "FILE", "--workers", "0", "--out", "OUT"]),
    ("hil --ssp", ["hil", "--ssp", "FILE", "--duration", "0.1", "--out", "OUT"]),
    ("hil --faults", ["hil", "--ssp", "SSP", "--faults", "FILE", "--duration", "0.1",
                      "--out", "OUT"]),
    ("hil --resume", ["hil", "--ssp", "SSP", "--resume", "FILE", "--duration", "0.1",
                      "--out", "OUT"]),
    ("hil --opcua-users", ["hil", "--ssp", "SSP", "--opcua", "opc.tcp://127.0.0.1:0/x",
                           "--opcua-users", "FILE", "--duration", "0.1", "--out", "OUT"]),
]
KINDS = ["folder", "empty", "binary", "missing", "unreadable"]
#: what the line says, by kind (any of)
SAYS = {"folder": ["folder", "Is a directory", "SystemStructure.ssd"],
        "missing": ["no such", "No such", "no checkpoint", "nor an existing"],
        "unreadable": ["Permission denied"]}

#: runs ``crane_cosim.cli.main`` (what the command runs) on each command line of a JSON list
#: in this one process, each with its own stderr: the whole matrix in seconds
DRIVER = """
import contextlib, io, json, sys
from crane_cosim.cli import main
results = []
for argv in json.loads(sys.stdin.read()):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    results.append([rc, err.getvalue()])
print(json.dumps(results))
"""


def _line(args, f, out, ssp):
    return [str(f) if a == "FILE" else str(ssp) if a == "SSP" else a.replace("OUT", str(out))
            for a in args]


def _check(kind, f, rc, err, out):
    err = err.strip()
    assert rc == 2, (kind, rc, err[-600:])
    assert len(err.splitlines()) == 1 and "Traceback" not in err, (kind, err)
    assert f.name in err, (kind, err)
    assert kind not in SAYS or any(w in err for w in SAYS[kind]), (kind, err)
    assert not out.exists(), kind                                # nothing ran, nothing made


def test_every_file_argument_refuses_every_kind_of_bad_file(bad_files, fmus, tmp_path):
    """The whole matrix: every file argument of every command x folder, empty, binary,
    missing, unreadable."""
    cases = [(name, kind, _line(args, bad_files[kind], tmp_path / f"{i}-{kind}", fmus["SSP"]))
             for i, (name, args) in enumerate(FILE_ARGUMENTS) for kind in KINDS]
    import json

    r = subprocess.run([EXE[0], "-c", DRIVER], input=json.dumps([c[2] for c in cases]),
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(ROOT)},
                       preexec_fn=_drop_file_capabilities if os.geteuid() == 0 else None)
    assert r.returncode == 0, r.stderr[-2000:]
    results = json.loads(r.stdout.splitlines()[-1])
    for (name, kind, _), (rc, err) in zip(cases, results):
        i = [n for n, _ in FILE_ARGUMENTS].index(name)
        _check(f"{name}: {kind}", bad_files[kind], rc, err, tmp_path / f"{i}-{kind}")


@pytest.mark.parametrize("name, kind", [("fmu-info", "folder"), ("run --faults", "empty"),
                                        ("sweep", "binary"), ("hil --resume", "missing"),
                                        ("run --ssp", "unreadable")])
def test_through_the_installed_command(name, kind, bad_files, fmus, tmp_path):
    """One of each kind through the command itself (``python -m crane_cosim.cli``)."""
    args = dict(FILE_ARGUMENTS)[name]
    r = cli(*_line(args, bad_files[kind], tmp_path / "out", fmus["SSP"]))
    _check(kind, bad_files[kind], r.returncode, r.stderr, tmp_path / "out")


@pytest.mark.parametrize("args, words", [
    (["ssp", "--ssp", "SSP", "--parameter-set", "paper-slew-50t", "-o", "FOLDER"],
     ["-o", "is a folder"]),
    (["hil", "--ssp", "SSP", "--stats-json", "FOLDER", "--duration", "0.1", "--out", "OUT"],
     ["--stats-json", "is a folder"]),
    (["controller", "--stats-json", "FOLDER", "--duration", "0.1", "--idle-timeout", "0.5"],
     ["--stats-json", "is a folder"]),
    (["calibrate", "SPEC", "--ssp", "SSP", "--ssp-out", "FOLDER", "--workers", "0", "--out",
      "OUT"], ["--ssp-out", "is a folder"]),
    (["envelope", "--ssp", "SSP", "--png", "FOLDER", "--masses", "5000", "--winds", "0",
      "--seeds", "1", "--stop", "1", "--workers", "0", "--out", "OUT"],
     ["--png", "is a folder"]),
], ids=["ssp -o", "hil --stats-json", "controller --stats-json", "calibrate --ssp-out",
        "envelope --png"])
def test_an_output_file_that_is_a_folder_is_refused_before_the_work(args, words, fmus,
                                                                    tmp_path):
    """Before, the folder was found when the file was written, at the end of the work."""
    folder = tmp_path / "folder"
    folder.mkdir()
    spec = tmp_path / "spec.toml"
    spec.write_text("")
    subs = {"FOLDER": folder, "SPEC": spec, "SSP": fmus["SSP"], "OUT": tmp_path / "out"}
    r = cli(*[subs.get(a, a) for a in args])
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1, (r.returncode, err)
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists() and not list(folder.iterdir())


# --- help -------------------------------------------------------------------------------

def _commands():
    """Every sub-command path of the parser (``run``, ``cache prune``, ...) and its parser."""
    from crane_cosim.cli import parser

    found, todo = [], [((), parser())]
    while todo:
        path, p = todo.pop(0)
        if path:
            found.append((path, p))
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                seen = set()
                for name, sp in a.choices.items():
                    if id(sp) not in seen:
                        seen.add(id(sp))
                        todo.append((path + (name,), sp))
    return found


COMMANDS = _commands()


def test_every_command_is_audited():
    names = {" ".join(path) for path, _ in COMMANDS}
    assert {"run", "list", "plot", "build", "cache", "cache list", "cache prune", "fmu-info",
            "ssp", "hil", "controller", "sweep", "envelope", "calibrate"} <= names


@pytest.mark.parametrize("path, p", COMMANDS, ids=[" ".join(c) for c, _ in COMMANDS])
def test_every_argument_has_help_and_its_default_is_shown(path, p):
    undocumented = [a.option_strings or [a.dest] for a in p._actions
                    if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
                    and not (a.help and a.help.strip() and a.help is not argparse.SUPPRESS)]
    assert not undocumented, f"crane-cosim {' '.join(path)}: no help for {undocumented}"
    r = cli(*path, "--help")
    assert r.returncode == 0, r.stderr
    text = r.stdout
    for markup in ("``", ":mod:", ":func:", ":class:", ".. "):
        assert markup not in text, (markup, text)
    flat = " ".join(text.split())
    for a in p._actions:
        if a.default in (None, False, argparse.SUPPRESS) or isinstance(a, argparse._HelpAction):
            continue
        shown = a.default if not isinstance(a.default, list) else None
        assert "(default" in " ".join(a.help.split()) or (
            shown is not None and f"(default: {shown})" in flat), \
            f"crane-cosim {' '.join(path)} {a.option_strings or a.dest}: default not shown"
