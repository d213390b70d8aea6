"""Prescribed drive motions: position, rate and acceleration of slew, luffing and hoist.

Plain Python (no numpy), shared by the crane library (``crane_fmu.drives``) and the
co-simulation master.

A drive profile is any callable ``profile(t) -> (q, dq, ddq)``. Two kinds are provided:

* :class:`SmoothRate` -- a rate built from smooth ramps with sinusoidal ("cycloidal")
  acceleration, ``a(tau) = (dv / T) (1 - cos(2 pi tau / T))`` for ``0 <= tau <= T``: the
  acceleration starts and ends at zero and the rate changes by ``dv`` over ``T``. The paper's
  slew signals (trapezoidal rate, sinusoidal acceleration) are two such ramps. Position, rate
  and acceleration are exact closed forms, so the reference solution sees no interpolation.
* :class:`PiecewiseLinearRate` -- a rate interpolated linearly between knots (a profile read
  from a table), held before the first and after the last knot; the position is its exact
  integral.
* :class:`QuadraticSegment` -- constant acceleration from a start state: what a fixed-step
  co-simulation drive applies inside one communication step when it ramps the rate linearly
  from the previous command to the new one.

:func:`drive_inputs` combines three profiles (slew, luff, hoist) and a wind source into the
13-value input vector of :func:`crane_fmu.model.rhs`.
"""

from __future__ import annotations

import bisect
import math
from typing import Callable, Iterable, Sequence

__all__ = ["SmoothRate", "PiecewiseLinearRate", "QuadraticSegment", "Held", "drive_inputs",
           "Profile"]

Profile = Callable[[float], tuple]

_TWO_PI = 2.0 * math.pi


class SmoothRate:
    """Rate profile ``v0 + sum of ramps``; each ramp ``(t_start, duration, dv)`` changes the
    rate by ``dv`` with sinusoidal acceleration. Position starts at ``q0`` at ``t0``.

    >>> slew = SmoothRate(q0=0.0, ramps=[(10.0, 2.0, 0.0314), (70.0, 2.0, -0.0314)])
    >>> slew(40.0)[1]   # rate on the plateau, rad/s
    0.0314
    """

    def __init__(self, q0: float = 0.0, v0: float = 0.0, t0: float = 0.0,
                 ramps: Iterable[Sequence[float]] = ()):
        self.q0, self.v0, self.t0 = float(q0), float(v0), float(t0)
        self.ramps = tuple((float(ts), float(T), float(dv)) for ts, T, dv in ramps)
        for ts, T, dv in self.ramps:
            if not (T > 0.0 and math.isfinite(ts) and math.isfinite(dv)):
                raise ValueError(f"ramp (t_start={ts}, duration={T}, dv={dv}): duration must "
                                 "be > 0 and all values finite")

    def __call__(self, t: float) -> tuple[float, float, float]:
        q = self.q0 + self.v0 * (t - self.t0)
        v = self.v0
        a = 0.0
        for ts, T, dv in self.ramps:
            tau = t - ts
            if tau <= 0.0:
                continue
            if tau >= T:
                q += dv * (tau - 0.5 * T)
                v += dv
                continue
            ph = _TWO_PI * tau / T
            q += dv * (0.5 * tau * tau / T + T * (math.cos(ph) - 1.0) / (_TWO_PI * _TWO_PI))
            v += dv * (tau / T - math.sin(ph) / _TWO_PI)
            a += dv / T * (1.0 - math.cos(ph))
        return q, v, a

    def breakpoints(self) -> list[float]:
        """Times where the profile's jerk jumps (ramp starts and ends)."""
        return sorted({ts for ts, _, _ in self.ramps} | {ts + T for ts, T, _ in self.ramps})


class PiecewiseLinearRate:
    """Rate linear between knots ``(times[i], rates[i])``, constant outside them; position
    ``q0`` at ``times[0]`` (and extrapolated backwards at the first rate before it)."""

    def __init__(self, times: Sequence[float], rates: Sequence[float], q0: float = 0.0):
        t = [float(v) for v in times]
        r = [float(v) for v in rates]
        if len(t) != len(r) or not t:
            raise ValueError("times and rates must be non-empty and of equal length")
        if any(not math.isfinite(v) for v in t + r):
            raise ValueError("times and rates must be finite")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError("times must increase strictly")
        self.t, self.r = t, r
        q = [float(q0)]
        for i in range(len(t) - 1):
            q.append(q[-1] + 0.5 * (r[i] + r[i + 1]) * (t[i + 1] - t[i]))
        self.q = q

    def __call__(self, t: float) -> tuple[float, float, float]:
        ts, rs, qs = self.t, self.r, self.q
        if t <= ts[0]:
            return qs[0] + rs[0] * (t - ts[0]), rs[0], 0.0
        if t >= ts[-1]:
            return qs[-1] + rs[-1] * (t - ts[-1]), rs[-1], 0.0
        i = bisect.bisect_right(ts, t) - 1
        s = t - ts[i]
        a = (rs[i + 1] - rs[i]) / (ts[i + 1] - ts[i])
        return qs[i] + (rs[i] + 0.5 * a * s) * s, rs[i] + a * s, a

    def breakpoints(self) -> list[float]:
        return list(self.t)


class QuadraticSegment:
    """Constant acceleration ``acc`` from ``(q0, v0)`` at ``t0``."""

    __slots__ = ("t0", "q0", "v0", "acc")

    def __init__(self, t0: float, q0: float, v0: float, acc: float):
        self.t0, self.q0, self.v0, self.acc = t0, q0, v0, acc

    def __call__(self, t: float) -> tuple[float, float, float]:
        s = t - self.t0
        return self.q0 + (self.v0 + 0.5 * self.acc * s) * s, self.v0 + self.acc * s, self.acc


class Held:
    """A drive held at position ``q`` (rate and acceleration zero)."""

    __slots__ = ("q",)

    def __init__(self, q: float):
        self.q = float(q)

    def __call__(self, t: float) -> tuple[float, float, float]:
        return self.q, 0.0, 0.0


def drive_inputs(slew: Profile, luff: Profile, hoist: Profile,
                 wind: Callable[[float], Sequence[float]] | Sequence[float] = (0.0,) * 4
                 ) -> Callable[[float], list]:
    """``inputs(t)`` giving the 13-value input vector of the model from three drive profiles
    and a wind source (a callable of t or a constant ``(head_x, head_y, payload_x,
    payload_y)`` in m/s, global frame)."""
    if callable(wind):
        def inputs(t: float) -> list:
            return [*slew(t), *luff(t), *hoist(t), *wind(t)]
    else:
        w = [float(v) for v in wind]
        if len(w) != 4:
            raise ValueError("wind must give 4 values: head x, y and payload x, y (m/s)")

        def inputs(t: float) -> list:
            return [*slew(t), *luff(t), *hoist(t), *w]
    return inputs
