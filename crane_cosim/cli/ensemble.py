"""``crane-cosim sweep`` and ``envelope``: parameter sweeps on Dask and the operability envelope."""

from __future__ import annotations

import sys
from pathlib import Path

from ._common import Interrupts, UsageError


def _dashboard(a) -> str | None:
    """``--dashboard-address`` checked (exit 2 before anything starts)."""
    from ..ensemble.pool import dashboard_address

    if a.scheduler and a.dashboard_address is not None:
        raise UsageError("--dashboard-address is the embedded cluster's; with --scheduler the "
                         "scheduler serves its own dashboard (dask scheduler "
                         "--dashboard-address)")
    if a.insecure and a.scheduler:
        raise UsageError("--insecure concerns the embedded cluster's dashboard; not with "
                         "--scheduler")
    return dashboard_address(a.dashboard_address, a.insecure)


def _cmd_sweep(a) -> int:
    from ..ensemble.pool import MissingDependency, sweep
    from ..ensemble.spec import parse_spec

    dashboard = _dashboard(a)
    if a.scheduler:
        from ..ensemble.pool import check_scheduler

        check_scheduler(a.scheduler)      # a refused or bad address: at once
    spec = parse_spec(a.spec)
    from ..engine.files import writable_folder

    out = writable_folder(Path(a.out) if a.out else Path("results") / spec.name, "--out")
    if a.workers is not None and a.workers < 0:
        raise UsageError(f"--workers {a.workers}: must be >= 0 (0: serially, no Dask)")
    with Interrupts() as intr:
        try:
            rep = sweep(spec, out, ssp=a.ssp, workers=a.workers, scheduler=a.scheduler,
                        timeseries=a.timeseries, progress=False if a.no_progress else None,
                        stop=lambda: intr.signal is not None, dashboard=dashboard)
        except MissingDependency as e:
            raise UsageError(str(e)) from None
    if rep.interrupted:
        print(f"interrupted: {out} keeps every finished sample; run the same command again "
              "to run the rest", file=sys.stderr)
        return intr.exit_code or 130
    return 1 if rep.failed else 0


def _cmd_envelope(a) -> int:
    from ..ensemble.envelope import run_envelope
    from ..ensemble.pool import MissingDependency

    a.dashboard = _dashboard(a)
    if a.scheduler:
        from ..ensemble.pool import check_scheduler

        check_scheduler(a.scheduler)
    if a.png:
        from ..engine.files import writable_file

        writable_file(a.png, "--png")
    with Interrupts() as intr:
        try:
            res = run_envelope(a, stop=lambda: intr.signal is not None)
        except MissingDependency as e:
            raise UsageError(str(e)) from None
    if res is None:
        print("interrupted: run the same command again to run the rest", file=sys.stderr)
        return intr.exit_code or 130
    return 0


def _envelope_arguments(p) -> None:
    p.add_argument("--scenario", default="paper-wind-10t",
                   help="base case (parameter set, rope, boom; default paper-wind-10t)")
    p.add_argument("--masses", default="5000,10000,20000,40000",
                   help="payload masses [kg], comma-separated")
    p.add_argument("--winds", default="0,4,8,12,16,20",
                   help="mean wind speeds [m/s], comma-separated (the envelope's axis)")
    p.add_argument("--directions", help="mean wind directions [deg from +x], comma-separated "
                   "(default: the scenario's)")
    p.add_argument("--seeds", type=int, default=4, help="turbulence seeds per point (1..N)")
    p.add_argument("--stop", type=float, default=60.0, help="simulated time per run [s]")
    p.add_argument("--slew", default="0",
                   help="slew rate profile: a number [rad/s] or paper1/paper2 (default 0: the "
                        "payload held under the wind)")
    p.add_argument("--max-offset", type=float, default=0.5,
                   help="limit of the payload offset from the plumb line [m]")
    p.add_argument("--max-swing", type=float, default=3.0,
                   help="limit of the payload swing in either plane [deg]")
    p.add_argument("--allow-slack", action="store_true",
                   help="do not count a slack rope as exceeding the limits")
    p.add_argument("--percentile", type=float, default=95.0,
                   help="criterion over seeds: the P-th percentile must stay within the "
                        "limits (default 95)")
    p.add_argument("--workers", type=int,
                   help="embedded cluster size (default: one worker per core, or serially for "
                        "a sweep too small to pay for starting workers; 0: serially)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster")
    _dashboard_arguments(p)
    p.add_argument("--out", default="results/envelope", help="output folder")
    p.add_argument("--png", help="chart file (default OUT/envelope.png)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--ssp", help="SSP package (default: the project's)")


def _dashboard_arguments(p) -> None:
    from ..ensemble.pool import DEFAULT_DASHBOARD

    p.add_argument("--dashboard-address", metavar="HOST:PORT|off",
                   help=f"the embedded cluster's Dask dashboard (default {DEFAULT_DASHBOARD}; "
                        "port 0: any free one; off: none); loopback only unless --insecure")
    p.add_argument("--insecure", action="store_true",
                   help="serve the dashboard (no authentication) off loopback")


def add_parsers(sub) -> None:
    sw = sub.add_parser("sweep", help="run a parameter sweep (a TOML spec) on Dask")
    sw.add_argument("spec", help="the sweep spec (TOML; see docs/ensembles.md)")
    sw.add_argument("--workers", type=int,
                    help="embedded cluster size (default: one worker per core, or serially "
                         "for a sweep too small to pay for starting workers; 0: serially "
                         "in this process, without Dask)")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on an existing Dask cluster, e.g. tcp://host:8786")
    _dashboard_arguments(sw)
    sw.add_argument("--out", help="output folder (default results/<spec name>/)")
    sw.add_argument("--timeseries", action="store_true",
                    help="also keep each sample's signals (timeseries/<sample id>.csv)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--ssp", help="SSP package (default: the spec's ssp key, else the "
                                  "project's)")
    sw.set_defaults(func=_cmd_sweep)
    e = sub.add_parser(
        "envelope", help="operability envelope: highest allowable mean wind per payload")
    _envelope_arguments(e)
    e.set_defaults(func=_cmd_envelope)
