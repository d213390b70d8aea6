"""``crane-cosim view``: a finished run's CSV on the browser dashboard; and the
``--dashboard`` options that ``hil``, ``run`` and ``view`` share."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import Interrupts, UsageError

DEFAULT_VIEW = "127.0.0.1:5006"


def add_dashboard_options(p, default=None, insecure=False) -> None:
    """``--dashboard HOST:PORT``, ``--dashboard-users FILE`` (and ``--insecure`` where the
    command has none of its own)."""
    p.add_argument("--dashboard", metavar="HOST:PORT", default=default,
                   help="serve the browser dashboard (Bokeh) at http://HOST:PORT/ (port 0: "
                        "any free one, printed); loopback only unless --dashboard-users or "
                        "--insecure (needs crane-cosim[dashboard])"
                        + (f" (default {default})" if default else ""))
    p.add_argument("--dashboard-users", metavar="FILE",
                   help="users file (name:scrypt$..., the format of --opcua-users) for a "
                        "dashboard off loopback: HTTPS with a self-signed certificate and a "
                        "log-in")
    p.add_argument("--dashboard-rate", type=float, default=10.0, metavar="HZ",
                   help="updates of a live page per second (lower it for a slow display)")
    if insecure:
        p.add_argument("--insecure", action="store_true",
                       help="serve the dashboard off loopback without security")


def dashboard_config(a):
    """The checked :class:`~crane_cosim.dashboard.DashboardConfig` of ``a`` (None without
    ``--dashboard``): bokeh present, the address allowed -- before anything binds."""
    if a.dashboard_users and not a.dashboard:
        raise UsageError("--dashboard-users needs --dashboard HOST:PORT")
    if not a.dashboard:
        return None
    from ..dashboard import DashboardConfig, check_security, require_bokeh

    cfg = DashboardConfig(a.dashboard, a.dashboard_users,
                          getattr(a, "insecure", False) and not a.dashboard_users,
                          a.dashboard_rate)
    require_bokeh()
    return check_security(cfg)


def live_run_dashboard(cfg, ssp, scenario, step, output_interval, stop):
    """``(live, observer triple)`` of ``crane-cosim run --dashboard``: the page's signals
    every recorded row, through an observer on the run's execution."""
    from ..app.run import default_ssp
    from ..app.scenarios import get_scenario
    from ..dashboard import LiveDashboard, run_feed, secure_setup
    from ..engine.system import load_system

    system = load_system(Path(ssp) if ssp else default_ssp())
    try:
        if stop is None and scenario is not None:
            stop = get_scenario(scenario).stop_time
        if stop is None and system.stop_time:
            stop = system.stop_time - system.start_time
        every = max(1, round(output_interval / step))
        rows = round(stop / (every * step)) + 1 if stop else 20000
        ring, spec, obs = run_feed(system, step, every, rows, "crane-cosim run",
                                   scenario or system.name, rate=cfg.rate)
    finally:
        system.close()
    if cfg.secure:
        secure_setup(cfg, sys.stdout)
    return LiveDashboard(cfg, ring, spec), obs


def _cmd_view(a) -> int:
    from ..app.run import default_ssp
    from ..dashboard import (
        DashboardServer,
        columns_of,
        display_units,
        secure_setup,
        view_document,
    )
    from ..engine.observers import read_csv
    from ..engine.system import load_system

    csv = Path(a.csv)
    if not csv.is_file():
        raise UsageError(f"view {csv}: no such file")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        raise UsageError(f"--duration {a.duration!r} must be a finite number > 0")
    cfg = dashboard_config(a)
    data = read_csv(csv)
    if "time" not in data:
        raise UsageError(f"view {csv}: no 'time' column (a results CSV of crane-cosim run or "
                         "hil has one)")
    system = load_system(Path(a.ssp) if a.ssp else default_ssp(quiet=True))
    try:
        units = display_units(system, columns_of())
    finally:
        system.close()
    shown = [c for c in columns_of() if c in data]
    if not shown:
        raise UsageError(f"view {csv}: none of the dashboard's signals is a column of it")
    if cfg.secure:
        secure_setup(cfg, sys.stdout)
    server = DashboardServer(cfg, view_document(data, units, "crane-cosim view",
                                                f"{csv.name}: {len(data['time'])} rows"))
    with Interrupts() as intr:
        server.start()
        print(f"view: {csv} on {server.url} (Ctrl-C ends)", flush=True)
        import time

        end = time.monotonic() + (a.duration if a.duration is not None else math.inf)
        try:
            while intr.signal is None and time.monotonic() < end:
                time.sleep(0.2)
        finally:
            server.stop()
    return 0


def add_parsers(sub) -> None:
    v = sub.add_parser("view", help="show a results CSV on the browser dashboard",
                       description="Serve the browser dashboard's page of a finished run's CSV\n"
                                   "(the plots of a live bench or run) until Ctrl-C.")
    v.add_argument("csv", help="a results CSV of crane-cosim run or hil")
    v.add_argument("--ssp", help="SSP whose FMUs declare the units shown (default: the "
                                 "project's)")
    v.add_argument("--duration", type=float, metavar="S",
                   help="serve for S seconds of wall-clock time, then end (default: until "
                        "Ctrl-C)")
    add_dashboard_options(v, default=DEFAULT_VIEW, insecure=True)
    v.set_defaults(func=_cmd_view)
