"""Time integration inside an FMU step: a fixed-step RK4 (plain Python, no numpy).

:class:`FixedStepRK4` advances the 12-value state over an interval ``H`` in ``n =
ceil(H / max_step)`` equal sub-steps, sub-step times ``t0 + i * (H / n)`` from the integer
index ``i`` (never accumulated). The drives and wind come from ``inputs(t)`` evaluated at
the RK4 stages, so a drive prescribed as a smooth function of time (within a communication
step, a :class:`~crane_fmu.drives.QuadraticSegment`) is integrated at the method's full
fourth order.

The library's whole-run drivers, :func:`~crane_fmu.reference.simulate_fixed` and the
monolithic :func:`~crane_fmu.reference.simulate_reference` (numpy, scipy), live in
:mod:`crane_fmu.reference`, which no FMU imports.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from .model import Constants, evaluate

__all__ = ["FixedStepRK4", "Inputs"]

Inputs = Callable[[float], Sequence[float]]


class FixedStepRK4:
    """Classical fourth-order Runge-Kutta with a maximum sub-step ``max_step`` (s)."""

    order = 4

    def __init__(self, consts: Constants, max_step: float = 0.01):
        if not (max_step > 0.0 and math.isfinite(max_step)):
            raise ValueError(f"max_step = {max_step!r} s must be > 0")
        self.c = consts
        self.max_step = float(max_step)

    def substeps(self, H: float) -> int:
        """Number of equal sub-steps used for an interval ``H``."""
        return max(1, math.ceil(H / self.max_step - 1e-9))

    def advance(self, x: Sequence[float], t0: float, H: float, inputs: Inputs) -> list[float]:
        """The state at ``t0 + H`` from ``x`` at ``t0``."""
        c = self.c
        n = self.substeps(H)
        h = H / n
        h2 = 0.5 * h
        h6 = h / 6.0
        x = list(x)
        for i in range(n):
            t = t0 + i * h
            k1 = evaluate(x, inputs(t), c, False)
            um = inputs(t + h2)
            k2 = evaluate([a + h2 * b for a, b in zip(x, k1)], um, c, False)
            k3 = evaluate([a + h2 * b for a, b in zip(x, k2)], um, c, False)
            k4 = evaluate([a + h * b for a, b in zip(x, k3)], inputs(t + h), c, False)
            x = [a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        return x
