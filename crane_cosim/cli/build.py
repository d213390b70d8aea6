"""``crane-cosim build``, ``cache`` and ``fmu-info``: the FMUs and the SSP, where the cached build
is, and what an FMU carries."""

from __future__ import annotations

import subprocess
import sys

from ._common import UsageError


def _cmd_build(a) -> int:
    """Build into the cache (or take the shipped or cached build of the same inputs) and
    copy the FMUs and the SSP into ``--out``; ``--rebuild``, or any option that asks for
    another build than the default one, builds into ``--out`` afresh (``python -m
    crane_cosim.build`` with the same options: one implementation)."""
    import filecmp
    import shutil
    from pathlib import Path

    from ..build import KEY_FILE, build_argv, is_default_build
    from ..build.cache import ARTEFACTS, ensure_build
    from ..build.sources import FMUS
    from ..engine.files import writable_folder
    from ..engine.hints import suggest

    unknown = [n for n in a.names if n not in FMUS]
    if unknown:
        raise UsageError(f"build: unknown FMU {unknown[0]!r}{suggest(unknown[0], list(FMUS))}")
    writable_folder(a.out, "--out")
    if a.rebuild or not is_default_build(a):
        return subprocess.call([sys.executable, "-m", "crane_cosim.build", *build_argv(a)])
    try:
        ssp, built = ensure_build()
    except RuntimeError as e:
        print(e, file=sys.stderr)
        return 1
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in (*ARTEFACTS, KEY_FILE) if (ssp.parent / KEY_FILE).is_file() else ARTEFACTS:
        src, dst = ssp.parent / name, out / name
        if not (dst.is_file() and filecmp.cmp(src, dst, shallow=False)):
            tmp = dst.with_name(dst.name + ".tmp")
            shutil.copyfile(src, tmp)
            tmp.replace(dst)
    if built:
        print(f"built {', '.join(ARTEFACTS)} into {ssp.parent}; copied to {out}")
    else:
        print(f"reused the build in {ssp.parent} (every input unchanged): nothing built; "
              f"{', '.join(ARTEFACTS)} in {out}")
    return 0


def _cmd_cache(a) -> int:
    from ..build.cache import cache_root, cached_ssp, ensure_built, python_version, shipped_ssp
    from ..build.sources import version

    if a.cache_cmd == "list":
        return _cache_list(a)
    if a.cache_cmd == "prune":
        return _cache_prune(a)
    path = ensure_built() if a.build else (shipped_ssp() or cached_ssp())
    if a.json:
        _print_json({"schema": CACHE_SCHEMA, "ssp": str(path), "built": path.is_file(),
                     "shipped": shipped_ssp() is not None, "root": str(cache_root()),
                     "folder": str(path.parent), "version": version(),
                     "python": python_version()})
    else:
        print(path)
    return 0


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def _when(t: float) -> str:
    import time

    return time.strftime("%Y-%m-%d %H:%M", time.localtime(t))


def _cache_rows(entries, root) -> list[str]:
    rows = [f"  {'KIND':8} {'SIZE':>9}  {'VERSION':8} {'PYTHON':6} {'LAST USE':16}  FOLDER"]
    for e in entries:
        what = []
        if e.in_use:
            what.append("in use")
        if e.fmu:
            what.append(e.fmu + (f" of {e.build}" if e.build else ""))
        rows.append(f"  {e.kind:8} {_mb(e.size):>9}  {e.version or '-':8} {e.python or '-':6} "
                    f"{_when(e.last_use):16}  {e.path.relative_to(root).as_posix()}"
                    + (f"  ({'; '.join(what)})" if what else ""))
    return rows


def _cache_list(a) -> int:
    from ..build.cache import cache_entries, cache_root, cached_ssp, python_version
    from ..build.sources import version

    root = cache_root()
    entries = cache_entries(root)
    total = sum(e.size for e in entries)
    if a.json:
        _print_json({"schema": CACHE_LIST_SCHEMA, "root": str(root), "version": version(),
                     "python": python_version(), "in_use": str(cached_ssp().parent),
                     "bytes": total, "entries": [e.as_dict(root) for e in entries]})
        return 0
    print(f"cache {root}: {_mb(total)} in {len(entries)} folders (crane-cosim {version()}, "
          f"Python {python_version()})")
    if entries:
        print("\n".join(_cache_rows(entries, root)))
    return 0


def _cache_prune(a) -> int:
    from ..build.cache import cache_entries, cache_root, prune_plan, remove_entry

    if a.older_than is not None and not a.older_than >= 0:
        raise UsageError(f"--older-than {a.older_than:g}: must be a number of days >= 0")
    if a.keep is not None and a.keep < 0:
        raise UsageError(f"--keep {a.keep}: must be >= 0")
    root = cache_root()
    plan = prune_plan(cache_entries(root), older_than=a.older_than, keep=a.keep)
    removed, busy = [], []
    for e in plan:
        if a.dry_run or remove_entry(e):
            removed.append(e)
        else:
            busy.append(e)
    freed = sum(e.size for e in removed)
    if a.json:
        _print_json({"schema": CACHE_PRUNE_SCHEMA, "root": str(root), "dry_run": a.dry_run,
                     "older_than_days": a.older_than, "keep": a.keep, "bytes": freed,
                     "removed": [e.as_dict(root) for e in removed],
                     "busy": [e.as_dict(root) for e in busy]})
        return 0
    verb = "would remove" if a.dry_run else "removed"
    print(f"{verb} {len(removed)} folders, {_mb(freed)}, from {root}"
          + (f"; {len(busy)} busy (being built or unpacked) left" if busy else ""))
    if removed:
        print("\n".join(_cache_rows(removed, root)))
    return 0


def _cmd_fmu_info(a) -> int:
    import zipfile
    from pathlib import Path

    from ..build.runtime import fmu_info
    from ..engine.files import readable_file

    path = readable_file(Path(a.fmu), "fmu-info")
    try:
        info = fmu_info(path)
    except zipfile.BadZipFile:
        raise ValueError(f"fmu-info {path}: not an FMU (not a zip file)") from None
    except KeyError as e:
        raise ValueError(f"fmu-info {e.args[0] if e.args else path}") from None
    if a.json:
        _print_json({"schema": FMU_INFO_SCHEMA, "fmu": str(path), **info})
        return 0
    for k, v in info.items():
        print(f"{k + ':':9} {v}")
    return 0


#: the layouts of ``--json``
CACHE_SCHEMA = "crane-cosim/cache/1"
CACHE_LIST_SCHEMA = "crane-cosim/cache-list/1"
CACHE_PRUNE_SCHEMA = "crane-cosim/cache-prune/1"
FMU_INFO_SCHEMA = "crane-cosim/fmu-info/1"


def _print_json(doc: dict) -> None:
    import json

    print(json.dumps(doc, indent=1, default=str))


def add_parsers(sub) -> None:
    from ..build import DESCRIPTION, add_arguments

    b = sub.add_parser("build", help="build the FMUs and the SSP",
                       description=DESCRIPTION + "\nThe options are build_fmus.py's.")
    add_arguments(b)
    b.set_defaults(func=_cmd_build)
    import argparse

    c = sub.add_parser(
        "cache", help="where the cached SSP is (--build: build it); list or prune the cache",
        description="Without a subcommand: print where the SSP of the running installation "
                    "is\n(the wheel's, else the user cache's; --build builds it if missing).",
        epilog="The cache is $CRANE_COSIM_CACHE, else $XDG_CACHE_HOME/crane-cosim, else\n"
               "~/.cache/crane-cosim: one build folder per version and build inputs, and\n"
               "unpacked/ with the FMUs and SSPs unpacked for runs (docs/cli.md).")
    c.add_argument("--build", action="store_true", help="build it if it is missing")
    c.add_argument("--json", action="store_true", help=f"print as JSON ({CACHE_SCHEMA})")
    c.set_defaults(func=_cmd_cache, cache_cmd=None)
    cs = c.add_subparsers(dest="cache_cmd", metavar="[list|prune]",
                          help="optional: list or prune the cache (cache list --help, cache "
                               "prune --help)")
    cl = cs.add_parser("list", help="each cache folder: size, version, Python, last use",
                       description="List the cache's folders: kind (build, unpacked, "
                                   "partial), size, the crane-cosim\nversion and Python they "
                                   "belong to, last use; the folder in use is marked.")
    cl.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                    help=f"print as JSON ({CACHE_LIST_SCHEMA})")
    cp = cs.add_parser(
        "prune", help="remove the folders of other versions and Pythons (or unused ones)",
        description="Remove cache folders; never the build folder in use or its unpacks.\n"
                    "Default: the build folders of another crane-cosim version or Python than\n"
                    "the running one, the unpacks of their FMUs and SSPs, and partial folders\n"
                    "left by a killed build. --older-than DAYS: instead every build folder\n"
                    "and unpack not used for DAYS days. --keep N spares the N most recently\n"
                    "used build folders (alone: removes all the others).")
    cp.add_argument("--older-than", type=float, metavar="DAYS",
                    help="remove what was not used for DAYS days, whatever its version")
    cp.add_argument("--keep", type=int, metavar="N",
                    help="keep the N most recently used build folders")
    cp.add_argument("--dry-run", action="store_true",
                    help="print what would be removed, remove nothing")
    cp.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                    help=f"print as JSON ({CACHE_PRUNE_SCHEMA})")

    fi = sub.add_parser("fmu-info", help="what an FMU carries and needs: runtime, Python and "
                                         "numpy versions, sizes, minimum glibc, mode")
    fi.add_argument("fmu", help="an FMU file (e.g. build/Crane.fmu)")
    fi.add_argument("--json", action="store_true", help=f"print as JSON ({FMU_INFO_SCHEMA})")
    fi.set_defaults(func=_cmd_fmu_info)
