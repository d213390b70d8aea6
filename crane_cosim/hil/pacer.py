"""The real-time pacer: a clock for :class:`~crane_cosim.engine.Execution` (``start(t0, step)``,
``wait(k)``).

Frame ``k`` (the step from ``t0 + k h``) is due at ``T0 + k h / factor`` on
``time.monotonic_ns`` (absolute deadlines: no drift accumulates). ``T0`` is taken at the
first :meth:`wait`, so the time spent initialising is not counted as lateness. Waiting
sleeps until ``spin`` seconds before the deadline and then spins on the clock, so the start
jitter is the spin loop's (about a microsecond on an idle core), not the sleep's wake-up
latency (50 us to milliseconds). A frame whose wait begins past its deadline is an
**overrun**: it is computed at once (simulation time never jumps, no step is skipped) and
counted; ``max_overruns`` consecutive overruns raise :class:`OverrunLimit` (0 = never).

Garbage collection: the bench freezes everything allocated during set-up
(``gc.freeze()``) and disables the automatic collector for the run, so that no collection
can start in the middle of a frame. The pacer collects the youngest generations itself in
the idle part of a wait, when at least ``gc_slack`` seconds remain before the deadline (and
after a wait that had none left for a long while, after the frame anyway) -- so a collection
never makes a frame late and nothing accumulates. Per-frame lateness (start minus deadline)
and compute time (one frame's start to the next wait) go to fixed-size histograms and
time series (:mod:`.stats`).
"""

from __future__ import annotations

import gc
import time

from .stats import Histogram, Series

__all__ = ["RealTimePacer", "OverrunLimit"]


class OverrunLimit(RuntimeError):
    """Too many consecutive overruns."""


class RealTimePacer:
    def __init__(self, factor: float = 1.0, spin: float = 0.001, max_overruns: int = 0,
                 gc_slack: float = 0.002, gc_threshold: int = 700):
        if not factor > 0:
            raise ValueError(f"real-time factor {factor!r} must be > 0")
        if not spin >= 0:
            raise ValueError(f"spin {spin!r} s must be >= 0")
        self.factor = float(factor)
        self.spin_ns = int(spin * 1e9)
        self.max_overruns = int(max_overruns)
        self.gc_slack_ns = int(gc_slack * 1e9)
        self.gc_threshold = gc_threshold
        self.lateness = Histogram()
        self.compute = Histogram()
        self.window = Histogram()             # lateness since the last status line
        self.lateness_series = Series(512)    # over time, for the lateness figure
        self.compute_series = Series(512)
        self.overruns = 0
        self.consecutive = 0
        self.gc_runs = 0
        self.gc_in_overrun = 0                # collections in a frame that then overran
        self.frames = 0
        self.t0_ns: int | None = None
        self.first_start_ns = 0
        self.last_start_ns = 0
        self.last_start_wall_ns = time.time_ns()
        self.last_k = 0
        self._gc_this_frame = False
        self.period_ns = 0

    def start(self, t0: float, step: float) -> None:
        self.period_ns = round(step / self.factor * 1e9)
        self.t0_ns = None

    def wait(self, k: int) -> None:
        now = time.monotonic_ns()
        if self.t0_ns is None:                      # the first frame starts the clock
            self.t0_ns = now - k * self.period_ns
            self.first_start_ns = now
            self.first_k = k
        else:
            self.compute.add(now - self.last_start_ns)
            self.compute_series.add(now - self.last_start_ns)
        deadline = self.t0_ns + k * self.period_ns
        remaining = deadline - now
        if remaining < 0 and self.frames:
            self.overruns += 1
            self.consecutive += 1
            if self._gc_this_frame:
                self.gc_in_overrun += 1
            if self.max_overruns and self.consecutive >= self.max_overruns:
                raise OverrunLimit(f"{self.consecutive} consecutive overruns (frame {k} "
                                   f"began {remaining / -1e3:.0f} us late)")
        else:
            self.consecutive = 0
        self._gc_this_frame = False
        if remaining > self.gc_slack_ns and gc.get_count()[0] > self.gc_threshold:
            gc.collect(1)
            self.gc_runs += 1
            self._gc_this_frame = True
            remaining = deadline - time.monotonic_ns()
        elif gc.get_count()[0] > 50 * self.gc_threshold:    # never a moment to spare
            gc.collect(0)
            self.gc_runs += 1
            self._gc_this_frame = True
            remaining = deadline - time.monotonic_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while True:
            now = time.monotonic_ns()
            if now >= deadline:
                break
        late = now - deadline
        self.lateness.add(late)
        self.lateness_series.add(late)
        self.window.add(late)
        self.frames += 1
        self.last_start_ns = now
        self.last_start_wall_ns = time.time_ns()
        self.last_k = k

    def achieved_factor(self) -> float:
        """Simulated time over wall time between the first and the last frame start, over
        the frame (1.0 = the target of a factor 1 run is met)."""
        if self.frames < 2 or self.period_ns == 0:
            return float("nan")
        wall = self.last_start_ns - self.first_start_ns
        return (self.last_k - self.first_k) * self.period_ns * self.factor / wall
