"""The watchdog: an input-filter manipulator on the command inputs.

No valid command for ``timeout`` seconds of simulation time (the bench's clock: wall-clock
time times the real-time factor; counted from the step at which the last valid command was
taken, so it engages at the step ``timeout / frame`` frames later, and its state datagram is
the next) -> every commanded drive (an input whose name ends in ``rate.cmd``) is commanded
to rate zero, so it ramps down as the drives do; other command inputs keep their last value.
It clears at the first step with a valid command again, unless ``latch`` is set (then the
safe stop holds until the bench is restarted). Before the first command it holds the drives
too (``bench.watchdog`` = 1, rate zero).
"""

from __future__ import annotations

__all__ = ["Watchdog"]


class Watchdog:
    def __init__(self, source, timeout: float, latch: bool = False):
        if not timeout > 0:
            raise ValueError(f"command timeout {timeout!r} s must be > 0")
        self.source = source
        self.timeout = float(timeout)
        self.latch = bool(latch)
        self.engaged = True
        self.latched = False
        self.trips = 0                                 # engagements after a command
        self._drives = [i for i, n in enumerate(source.names) if n.endswith("rate.cmd")]

    def input_filters(self):
        return self.source.inputs()

    def filter_inputs(self, t, h, values):
        src = self.source
        stale = not src.have_command or t - src.last_time >= self.timeout - 1e-6 * h
        if stale and src.have_command and not self.engaged:
            self.trips += 1
            if self.latch:
                self.latched = True
        self.engaged = stale or self.latched
        if self.engaged:
            values = list(values)
            for i in self._drives:
                values[i] = 0.0
        return values
