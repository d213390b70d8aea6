"""``crane-cosim``: run, list, plot and build from the command line.

    crane-cosim run [SCENARIO] [--stop T] [--step H] [--out DIR] [--no-plots] [--seed N]
                    [--set crane.payload.mass=2e4 ...] [--slew PROFILE] [--luff PROFILE]
                    [--hoist PROFILE] [--parameter-set NAME] [--ssp PATH]
                    [--faults FILE [--fault-columns]]
                    [--checkpoint FILE [--checkpoint-every S]] [--resume FILE]
    crane-cosim list [scenarios|parameter-sets|variables]
    crane-cosim plot RESULTS.csv [--out DIR]
    crane-cosim build [--out DIR]
    crane-cosim hil [SCENARIO|PARAMETER-SET] [--frame H] [--factor F] [--duration T] ...
                    [--opcua URL [--opcua-rate HZ] [--opcua-users FILE [--opcua-cert DIR]]
                    [--insecure]] [--faults FILE] [--checkpoint FILE] [--resume FILE]
    crane-cosim controller [--bench HOST:PORT] [--anti-sway] ...
    crane-cosim sweep SPEC.toml [--workers N] [--scheduler ADDRESS] [--out DIR] [--timeseries]
    crane-cosim envelope [--masses KG,...] [--winds M/S,...] [--seeds N] [--out DIR] ...
    crane-cosim calibrate SPEC.toml [--workers N] [--scheduler ADDRESS] [--out DIR]
                    [--ssp PATH] [--ssp-out PATH]
    crane-cosim fmu-info FMU
    crane-cosim ssp --parameter-set NAME -o FILE.ssp [--ssp PATH]

``crane-cosim run`` alone builds what is missing, runs ``paper-slew-50t``, writes the CSV and
the PNG plots to ``results/`` and prints a summary beside the paper's numbers. PROFILE is a
number (constant rate), ``paper1``/``paper2`` or ``file.csv[:column]`` (a table with a
``time`` column, piecewise linear). Exit status: 0 done, 1 a component refused (the CSV
keeps every row reached), 2 bad usage.
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
import zipfile

from . import build, calibrate, ensemble, hil, run, ssp
from ._common import UsageError

__all__ = ["main", "entry", "UsageError"]

#: the command groups, in the order ``--help`` lists their commands
GROUPS = (run, build, ssp, hil, ensemble, calibrate)


def parser() -> argparse.ArgumentParser:
    """The ``crane-cosim`` argument parser: one sub-command per command of each group."""
    ap = argparse.ArgumentParser(prog="crane-cosim", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd")
    for group in GROUPS:
        group.add_parsers(sub)
    return ap


def main(argv=None) -> int:
    ap = parser()
    a = ap.parse_args(argv)
    if a.cmd is None:
        a = ap.parse_args(["run", *(argv or [])])
    try:
        return a.func(a)
    except KeyboardInterrupt:
        print("crane-cosim: interrupted", file=sys.stderr)
        return 130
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
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        if not isinstance(e.code, int) and e.code is not None:
            print(e.code, file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    entry()
