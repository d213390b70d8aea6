"""The HIL bench's dashboard (``crane-cosim hil --dashboard HOST:PORT``).

:class:`BenchDashboard` is what ``BenchOptions.dashboard`` holds; the bench (which knows
nothing of this package) calls :meth:`~BenchDashboard.check` before anything binds,
:meth:`~BenchDashboard.attach` while it wires its execution (an observer, every frame),
:meth:`~BenchDashboard.start` and :meth:`~BenchDashboard.stop` around the run, and
:meth:`~BenchDashboard.repeat` after a refusal. The observer writes one row per frame into
the shared ring -- the FMU signals of the page's panels, the frame number of the state
datagram of the same frame, the frame's start lateness and busy time from the pacer, the
overrun count, the watchdog and the status -- with no lock and nothing allocated for the
dashboard's sake; the server process (:mod:`.process`) reads the ring.
"""

from __future__ import annotations

import math
import time

__all__ = ["BenchDashboard", "WINDOW"]

#: simulation seconds the live plots follow
WINDOW = 30.0


class BenchDashboard:
    def __init__(self, cfg):
        self.cfg = cfg
        self.live = None
        self.feed = None

    def check(self) -> None:
        """Before anything binds: bokeh present, the address allowed (one-line ValueError)."""
        from .server import check_security, require_bokeh

        require_bokeh()
        check_security(self.cfg)

    def attach(self, system, pacer, sender, bench_value, target, frame, factor, out):
        """``(observer, columns, 1)`` for the bench's execution."""
        from ..app.names import system_name
        from .auth import secure_setup
        from .feed import FeedObserver, Ring
        from .page import LOCAL, PageSpec, columns_of, display_units
        from .process import LiveDashboard

        units = display_units(system, columns_of())
        for n in ("frame", "frame.lateness", "frame.busy", "frame.overruns"):
            units[n] = (LOCAL[n], 1.0, 0.0)
        fmu = [n for n in columns_of() if n in units and n not in LOCAL]
        rollover = max(100, min(20000, round(WINDOW / frame)))
        ring = Ring.create(["time", "frame", *fmu, "bench.watchdog", "bench.status",
                            "frame.lateness", "frame.busy", "frame.overruns"],
                           rollover + 1000)
        nan = math.nan
        mono = time.monotonic_ns

        def lateness():
            t0 = pacer.t0_ns
            if t0 is None or not pacer.frames:
                return nan
            return (pacer.last_start_ns - t0 - pacer.last_k * pacer.period_ns) * 1e-3

        def busy():
            return (mono() - pacer.last_start_ns) * 1e-3 if pacer.frames else nan

        local = [("frame", lambda: sender.frame),
                 ("bench.watchdog", lambda: bench_value("bench.watchdog")),
                 ("bench.status", lambda: bench_value("bench.status")),
                 ("frame.lateness", lateness), ("frame.busy", busy),
                 ("frame.overruns", lambda: pacer.overruns)]
        sampled = [system_name(n, system.components) for n in fmu]
        self.feed = FeedObserver(ring, fmu, sampled, local)
        spec = PageSpec(title="crane-cosim hil", units=units, frame=frame / factor,
                        window=WINDOW, rollover=rollover, period=1.0 / self.cfg.rate,
                        subtitle=f"{target}, frame {frame * 1e3:g} ms, factor {factor:g}")
        if self.cfg.secure and self.cfg.tls is None:
            secure_setup(self.cfg, out)
        self.live = LiveDashboard(self.cfg, ring, spec, out)
        return self.feed, sampled, 1

    @property
    def url(self) -> str:
        return self.live.url

    def start(self) -> None:
        self.live.start()

    def stop(self) -> None:
        if self.live is not None:
            self.live.stop()

    def repeat(self) -> None:
        if self.feed is not None:
            self.feed.repeat()
