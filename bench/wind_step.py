"""Microseconds per wind-model step (issue target: <= 5 us per step).

Run: ``python bench/wind_step.py [--steps N] [--check]``.  Measures the paper
case (9.35 m/s toward 30 deg, I = 0.12, wind on from t = 0 so every step does
the full work) at 10 ms and 1 ms communication steps, ``t = k * h`` from an
integer step count, in two variants:

* ``advance``: heights constant (``advance(t)`` only);
* ``set_heights+advance``: new heights every step (boom-head vibration), as the
  FMU's doStep will do.

``--check`` exits with status 1 if any variant exceeds 5 us per step.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

# Run from a checkout without relying on the installed copy's import mapping.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wind_fmu import WindModel, WindParameters  # noqa: E402

TARGET_US = 5.0


def run(h: float, steps: int, moving: bool, repeats: int = 3) -> float:
    """Best of ``repeats`` runs, microseconds per step."""
    best = math.inf
    params = WindParameters.paper_case(onset_time=0.0)
    for _ in range(repeats):
        model = WindModel(params, 125.0, 65.0)
        advance, set_heights = model.advance, model.set_heights
        if moving:
            heads = [125.0 + 0.01 * math.sin(0.7 * k * h) for k in range(steps)]
            pays = [65.0 + 0.02 * math.sin(0.4 * k * h) for k in range(steps)]
            t0 = time.perf_counter()
            for k in range(steps):
                set_heights(heads[k], pays[k])
                advance(k * h)
            dt = time.perf_counter() - t0
        else:
            t0 = time.perf_counter()
            for k in range(steps):
                advance(k * h)
            dt = time.perf_counter() - t0
        best = min(best, dt / steps * 1e6)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--check", action="store_true", help="fail if above 5 us/step")
    args = ap.parse_args(argv)
    worst = 0.0
    for h in (0.01, 0.001):
        for moving in (False, True):
            us = run(h, args.steps, moving)
            worst = max(worst, us)
            label = "set_heights+advance" if moving else "advance"
            print(f"h = {h * 1e3:5.1f} ms  {label:20s} {us:6.2f} us/step "
                  f"({args.steps} steps, best of 3)")
    verdict = "PASS" if worst <= TARGET_US else "FAIL"
    print(f"worst {worst:.2f} us/step, target <= {TARGET_US} us: {verdict}")
    return 1 if (args.check and worst > TARGET_US) else 0


if __name__ == "__main__":
    sys.exit(main())
