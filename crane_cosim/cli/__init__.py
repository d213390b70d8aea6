# PYTHON_ARGCOMPLETE_OK (argcomplete's global completion: crane_cosim/cli/complete.py)
"""The ``crane-cosim`` command: one sub-command per job, one module per command group
(:mod:`.run`, :mod:`.build`, :mod:`.ssp`, :mod:`.hil`, :mod:`.ensemble`,
:mod:`.calibrate`, :mod:`.view`).

Conventions of every command: errors are one line on stderr with exit status 2 (a
component's refusal during a run: 1; Ctrl-C: 130; SIGTERM: 143); a mistyped sub-command,
option, scenario, parameter set or variable is answered with the nearest valid names; a
closed pipe (``crane-cosim list variables | head``) ends the command quietly; ``--json``
prints what a script reads, with a ``schema`` key naming its layout and version; the shell
completes sub-commands, options, scenarios, parameter sets and variables (:mod:`.complete`,
with argcomplete).
"""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ET
import zipfile

from ..build import HelpFormatter
from . import build, calibrate, ensemble, hil, run, ssp, view
from ._common import UsageError

__all__ = ["main", "entry", "parser", "UsageError"]

#: the command groups, in the order ``--help`` lists their commands
GROUPS = (run, view, build, ssp, hil, ensemble, calibrate)

DESCRIPTION = """\
Rigid-flexible boom-hoisting dynamics of a lattice-boom crawler crane and a turbulent
wind model, as FMI 2.0 and 3.0 co-simulation FMUs: run the paper's cases, sweep, calibrate, and
drive a real-time HIL bench."""
EPILOG = """\
The main job:   crane-cosim run            (paper-slew-50t; CSV, plots and the summary
                                            beside the paper's numbers in results/)
Help on one:    crane-cosim COMMAND --help
Documentation:  docs/ of the project (getting-started.md, master.md, hil.md, ...)

Exit status: 0 done, 1 a component refused during a run (the CSV keeps every row reached),
2 bad usage (one line on stderr), 130 Ctrl-C, 143 SIGTERM."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) that name the nearest valid choice."""

    #: the command line being parsed (set by :func:`main`): the options suggested for a
    #: mistyped one are those of the sub-commands it names
    argv: list[str] | None = None

    def _scope(self) -> list[argparse.ArgumentParser]:
        """This parser and the sub-commands the command line names (``cache prune``), or,
        without a command line, this parser and every sub-command below it."""
        def subs(p):
            return [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]

        chain, p = [self], self
        if self.argv is None:
            todo = [self]
            while todo:
                p = todo.pop()
                for a in subs(p):
                    todo += list(a.choices.values())
                    chain += list(a.choices.values())
            return chain
        for word in self.argv:
            nxt = next((a.choices[word] for a in subs(p) if word in a.choices), None)
            if nxt is not None:
                chain.append(nxt)
                p = nxt
        return chain

    def __init__(self, *args, **kw):
        kw.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kw)

    def error(self, message: str):
        from ..engine.hints import suggest

        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2)) or \
                [c.strip() for c in m.group(2).split(",")]
            message = f"invalid choice {m.group(1)!r}{suggest(m.group(1), choices)}"
        m = re.match(r"unrecognized arguments: (.*)", message)
        if m:
            options = [o for p in self._scope() for a in p._actions for o in a.option_strings]
            first = m.group(1).split()[0]
            message += suggest(first.split("=")[0], sorted(set(options)))
        self.exit(2, f"{self.prog}: {message}\n")


def parser() -> argparse.ArgumentParser:
    """The ``crane-cosim`` argument parser: one sub-command per command of each group."""
    from ..build.sources import version

    ap = Parser(prog="crane-cosim", description=DESCRIPTION, epilog=EPILOG)
    ap.add_argument("--version", action="version",
                    version=f"crane-cosim {version()} (Python "
                            f"{'.'.join(map(str, sys.version_info[:3]))})")
    sub = ap.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=Parser)
    for group in GROUPS:
        group.add_parsers(sub)
    return ap


def main(argv=None) -> int:
    ap = parser()
    if argv is None:
        from .complete import complete

        complete(ap)                      # a shell's completion request: answered, ended
    argv = sys.argv[1:] if argv is None else list(argv)
    ap.argv = argv
    if not argv:
        ap.print_usage(sys.stderr)
        print("crane-cosim: give a command (the main job: crane-cosim run; all: crane-cosim "
              "--help)", file=sys.stderr)
        return 2
    a = ap.parse_args(argv)
    try:
        return a.func(a)
    except KeyboardInterrupt:
        print("crane-cosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except (UsageError, KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile,
            ET.ParseError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"crane-cosim: {' '.join(str(msg).split())}", file=sys.stderr)
        return 2


def entry() -> None:
    """Console-script entry: :func:`main`, then leave without interpreter finalization.

    pythonfmu's stock binary finalizes Python from an exit handler of its library and can
    corrupt the heap while the interpreter shuts down ("corrupted double-linked list" was
    seen once after a successful run). Our native FMI layer removes the cause, but FMUs built
    without a C compiler keep the stock binary; every result is written and every FMU freed
    by then, so the command flushes its output and ends with ``os._exit`` to keep its exit
    status honest whatever binary the FMUs carry.
    """
    import os

    try:
        rc = main()
        sys.stdout.flush()
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        if not isinstance(e.code, int) and e.code is not None:
            print(e.code, file=sys.stderr)
    except BrokenPipeError:
        # the reader went away (``| head``): what it read was complete, nothing to say
        _quiet_stdout()
        rc = 0
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _quiet_stdout()
    sys.stderr.flush()
    os._exit(rc)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that no later flush raises on the closed pipe."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


if __name__ == "__main__":
    entry()
