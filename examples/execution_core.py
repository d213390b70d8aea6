"""The execution core (``crane_cosim.engine.Execution``) with a custom observer and a custom
manipulator.

    python examples/execution_core.py [CraneWind.ssp]  # default: build/CraneWind.ssp

* the observer is any object with ``start(columns)``, ``sample(t, row)`` and ``finish()``:
  here one that keeps the peak of each column;
* the manipulator is a *source* (``inputs()``, ``values(t, h)``: the crane's slew command, a
  trapezoid in rate) and an *input filter* (``input_filters()``, ``filter_inputs(t, h,
  values)``: a rate limit on that command, as a drive's limiter would apply).

The paper's 10 t set, 60 s at the SSP's 10 ms step; prints the peaks.
"""

import math
import sys
from pathlib import Path

from crane_cosim import Execution

ssp = Path(sys.argv[1] if len(sys.argv) > 1 else "build/CraneWind.ssp")


class Peaks:
    """An observer: the largest magnitude of each recorded column."""

    def start(self, columns):
        self.columns, self.peak = list(columns), [0.0] * len(columns)

    def sample(self, t, row):
        self.peak = [max(p, abs(v)) for p, v in zip(self.peak, row)]

    def finish(self):
        self.result = dict(zip(self.columns, self.peak))


class SlewTrapezoid:
    """A source and an input filter of ``crane.slew.rate.cmd``: ramp to ``rate`` over
    ``ramp`` s from ``t_on``, hold, ramp back to rest from ``t_off``; the filter clamps the
    command to ``limit`` rad/s."""

    def __init__(self, rate=0.05, t_on=5.0, t_off=35.0, ramp=2.0, limit=0.0314):
        self.rate, self.t_on, self.t_off, self.ramp, self.limit = rate, t_on, t_off, ramp, limit

    def inputs(self):
        return [("crane", "slew.rate.cmd")]

    def values(self, t, h):
        t = t + h                    # the crane's drive reaches its command at the step's end
        up = min(max((t - self.t_on) / self.ramp, 0.0), 1.0)
        down = min(max((t - self.t_off) / self.ramp, 0.0), 1.0)
        return [self.rate * (up - down)]

    def input_filters(self):
        return [("crane", "slew.rate.cmd")]

    def filter_inputs(self, t, h, values):
        return [min(max(v, -self.limit), self.limit) for v in values]


peaks = Peaks()
with Execution.from_ssp(ssp, parameter_set="paper-slew-10t") as ex:
    ex.add_observer(peaks, ["crane.slew.rate", "crane.payload.swing.x", "crane.payload.swing.y"])
    ex.add_manipulator(SlewTrapezoid())
    ex.simulate_until(60.0)
    t_end = ex.time
for name, value in peaks.result.items():
    print(f"{name:24s} peak {value:.5f}")
print(f"ran to t = {t_end:.2f} s")
assert abs(peaks.result["crane.slew.rate"] - 0.0314) < 1e-3     # the filter's limit, not 0.05
assert peaks.result["crane.payload.swing.y"] > math.radians(0.1)
