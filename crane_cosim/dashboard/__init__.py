"""The browser dashboard (issue 24): live time plots of a running bench or run, and the
plots of a finished run, on Bokeh's server.

* :mod:`.feed` -- the ring of rows the real-time thread writes and the server reads (no
  lock, nothing allocated per frame) and the execution observer that fills it;
* :mod:`.page` -- the page: the one panel table, the FMUs' display units, the Bokeh
  document (live: streamed with rollover from a periodic callback; or a finished run's);
* :mod:`.server` -- Bokeh's server in its own thread, and the security decision made
  before anything binds (loopback only unless a users file with TLS, or ``--insecure``);
* :mod:`.process` -- a live dashboard's server in a process of its own (no interpreter
  lock shared with the frames);
* :mod:`.bench` -- the HIL bench's dashboard (``hil --dashboard``);
* :mod:`.auth` -- HTTPS and the log-in of a dashboard served off loopback.

Bokeh is an optional dependency (``pip install 'crane-cosim[dashboard]'``); nothing here
imports it before a dashboard is served. The HIL bench, ``crane-cosim run --dashboard``
and ``crane-cosim view`` stand on it. The layer sits above ``hil`` (it reads OPC UA's
users files; the bench is handed a :class:`~.bench.BenchDashboard` and never imports this
package) and beside ``calibrate``.
"""

from .auth import secure_setup
from .bench import BenchDashboard
from .feed import FeedObserver, Ring
from .page import LOCAL, PANELS, PageSpec, build_document, columns_of, display_units
from .process import LiveDashboard
from .server import (
    DashboardConfig,
    DashboardServer,
    check_security,
    parse_dashboard_address,
    require_bokeh,
)

__all__ = ["Ring", "FeedObserver", "PANELS", "LOCAL", "PageSpec", "build_document",
           "columns_of", "display_units", "DashboardConfig", "DashboardServer",
           "check_security", "parse_dashboard_address", "require_bokeh", "secure_setup",
           "run_feed", "view_document", "BenchDashboard", "LiveDashboard"]


def run_feed(system, step: float, every: int, rows: int, title: str, subtitle: str = "",
             rate: float = 10.0):
    """``(ring, spec, (observer, columns, every))`` for a run of ``system`` (no pacer: no
    timing panel, no watchdog): the page's FMU signals sampled every ``every`` steps of
    ``step`` s, ``rows`` kept (the whole run, up to 20000 rows)."""
    from ..app.names import system_name

    units = display_units(system, columns_of())
    units["frame"] = (LOCAL["frame"], 1.0, 0.0)
    fmu = [n for n in columns_of() if n in units and n not in LOCAL]
    rollover = max(2, min(20000, rows))
    ring = Ring.create(["time", "frame", *fmu], rollover + 1000)
    local = [("frame", lambda: ring.count * every)]
    sampled = [system_name(n, system.components) for n in fmu]
    spec = PageSpec(title=title, units=units, frame=None,
                    window=None if rows <= rollover else rollover * every * step,
                    rollover=rollover, subtitle=subtitle, period=1.0 / rate)
    return ring, spec, (FeedObserver(ring, fmu, sampled, local), sampled, every)


def view_document(data: dict, units: dict, title: str, subtitle: str = ""):
    """``make_doc(doc)`` for a finished run's ``data`` (``{column: array}`` of its CSV)."""
    units = {k: v for k, v in units.items() if k in data}
    for n in ("bench.watchdog", "bench.status"):
        if n in data:
            units[n] = (LOCAL[n], 1.0, 0.0)
    spec = PageSpec(title=title, units=units, frame=None, window=None,
                    rollover=len(data["time"]), subtitle=subtitle)
    return lambda doc: build_document(doc, spec, data=data)
