"""Shell completion of ``crane-cosim`` with argcomplete (docs/cli.md): sub-commands and
options from the parser itself, and the names the command takes, read cheaply from what is
already there -- nothing is built, unpacked or loaded at completion time:

* scenarios: :data:`..app.scenarios.SCENARIOS`;
* parameter sets: the names of the SSP's ``resources/<set>.<component>.ssv`` members (of the
  ``--ssp`` on the line), else of the SSP sources the build packs (:mod:`..build.sources`);
* variables (``--set``, ``--record``, ``--commands``, ``--states``): the components of the
  SSP's ``SystemStructure.ssd`` and the ``ScalarVariable`` names of their FMUs'
  ``modelDescription.xml``: for the project's SSP from the FMU files of its build folder
  (one zip member each), for another ``--ssp`` from the FMUs inside it. Before the first
  build (no SSP of the running installation yet) no variable names are offered.

:func:`attach` gives the parser's arguments their completers (by destination, so a new
command's ``--parameter-set`` or ``--ssp`` completes without more code); :func:`complete`
answers a completion request (environment ``_ARGCOMPLETE``) and ends the process.
"""

from __future__ import annotations

import io
import os
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

__all__ = ["attach", "complete", "scenario_names", "parameter_set_names", "variable_names"]

_SSV = re.compile(r"^resources/(.+)\.([^./]+)\.ssv$")


def scenario_names() -> list[str]:
    from ..app.scenarios import SCENARIOS

    return list(SCENARIOS)


def _named_ssp(parsed_args) -> Path | None:
    ssp = getattr(parsed_args, "ssp", None)
    return Path(ssp).expanduser() if ssp else None


def parameter_set_names(ssp: Path | None = None) -> list[str]:
    """The parameter sets of the SSP zip ``ssp`` (its ``.ssv`` members' names), else of the
    SSP sources of this installation."""
    if ssp is not None:
        try:
            with zipfile.ZipFile(ssp) as z:
                names = z.namelist()
        except (OSError, zipfile.BadZipFile):
            return []
        found = [m.group(1) for m in map(_SSV.match, names) if m]
    else:
        from ..build.sources import ssp_parameter_files

        found = [f.name.rsplit(".", 2)[0] for f in ssp_parameter_files()]
    return list(dict.fromkeys(found))


def _default_build() -> Path | None:
    """The SSP of the running installation if it exists (shipped, else cached)."""
    from ..build.cache import cached_ssp, shipped_ssp

    ssp = shipped_ssp() or cached_ssp()
    return ssp if ssp.is_file() else None


def _variables_of(md: bytes, component: str) -> list[tuple[str, str]]:
    root = ET.fromstring(md)
    return [(f"{component}.{v.get('name')}", v.get("causality", "local"))
            for v in root.iter("ScalarVariable")]


def variable_names(ssp: Path | None = None) -> list[tuple[str, str]]:
    """``(component.variable, causality)`` of every variable of the SSP ``ssp`` (default:
    the running installation's, read from the FMU files of its build folder)."""
    default = ssp is None
    ssp = _default_build() if default else ssp
    if ssp is None:
        return []
    try:
        with zipfile.ZipFile(ssp) as z:
            ssd = ET.fromstring(z.read("SystemStructure.ssd"))
            out = []
            for comp in ssd.iter():
                if not comp.tag.endswith("}Component") or not comp.get("source"):
                    continue
                name, source = comp.get("name"), comp.get("source")
                beside = ssp.parent / Path(source).name
                if default and beside.is_file():      # the build folder's own FMU file
                    fmu = zipfile.ZipFile(beside)
                else:
                    fmu = zipfile.ZipFile(io.BytesIO(z.read(source)))
                with fmu:
                    out += _variables_of(fmu.read("modelDescription.xml"), name)
            return out
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return []


def _last_item(prefix: str) -> tuple[str, str]:
    """A comma-separated list being typed: (the items before, the item being typed)."""
    head, _, last = prefix.rpartition(",")
    return (head + "," if head else ""), last


def _scenarios(prefix, **kw):
    return [s for s in scenario_names() if s.startswith(prefix)]


def _parameter_sets(prefix, parsed_args=None, **kw):
    return [s for s in parameter_set_names(_named_ssp(parsed_args)) if s.startswith(prefix)]


def _targets(prefix, parsed_args=None, **kw):
    """``hil``'s SCENARIO|PARAMETER-SET."""
    names = dict.fromkeys(scenario_names() + parameter_set_names(_named_ssp(parsed_args)))
    return [s for s in names if s.startswith(prefix)]


def _assignments(prefix, parsed_args=None, **kw):
    """``--set COMP.VAR=VALUE``: the parameters, each with its ``=``."""
    if "=" in prefix:
        return []
    return [f"{n}=" for n, causality in variable_names(_named_ssp(parsed_args))
            if causality == "parameter" and n.startswith(prefix)]


def _variable_list(causalities):
    def completer(prefix, parsed_args=None, **kw):
        head, last = _last_item(prefix)
        return [head + n for n, c in variable_names(_named_ssp(parsed_args))
                if (causalities is None or c in causalities) and n.startswith(last)]
    return completer


def _files(*extensions):
    from argcomplete.completers import FilesCompleter

    return FilesCompleter(extensions)


def _completers() -> dict[str, object]:
    """Destination of an argument -> its completer."""
    return {
        "scenario": _scenarios, "parameter_set": _parameter_sets, "target": _targets,
        "set": _assignments, "record": _variable_list(None),
        "commands": _variable_list({"input"}), "states": _variable_list({"output"}),
        "ssp": _files("ssp"), "ssp_out": _files("ssp"), "output": _files("ssp"),
        "fmu": _files("fmu"), "csv": _files("csv"), "spec": _files("toml"),
        "faults": _files("toml"), "checkpoint": _files("zip"), "resume": _files("zip"),
    }


def attach(ap) -> None:
    """Give every argument of ``ap`` and its sub-commands with a known destination its
    completer (argcomplete reads ``action.completer``)."""
    import argparse

    try:
        table = _completers()
    except ImportError:                       # argcomplete missing: nothing to attach
        return
    todo = [ap]
    while todo:
        p = todo.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo += list(dict.fromkeys(action.choices.values()))
            elif action.dest in table and not action.choices:
                action.completer = table[action.dest]


def complete(ap) -> None:
    """Answer a shell's completion request (``_ARGCOMPLETE`` set) and end the process; a
    no-op otherwise (or without argcomplete)."""
    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ImportError:
        return
    attach(ap)
    argcomplete.autocomplete(ap, always_complete_options=False)  # options after a "-"
