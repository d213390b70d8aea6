"""Benchmark: cost of one evaluation of the crane model's reduced right-hand side.

Prints the median over repeats of microseconds per call of
* ``rhs(t, x, u, c)`` -- the six free coordinates' accelerations, forces included;
* ``outputs(x, u, c)`` -- drive reactions, tension, positions;
* one RK4 step (four right-hand sides) through ``FixedStepRK4.advance``.

Run: ``python bench/crane_rhs.py``. A benchmark, not a test: it prints numbers.
"""

import statistics
import sys
import timeit

from crane_fmu import (
    PAPER,
    FixedStepRK4,
    QuadraticSegment,
    derive,
    drive_inputs,
    outputs,
    rhs,
    static_equilibrium,
)


def median_us(fn, number, repeat=7):
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main():
    c = derive(PAPER)
    x = static_equilibrium(PAPER)
    x = [x[0] + 0.01, 0.02, x[2] - 0.05, x[3] + 0.001, 0.03, 0.02,
         0.01, -0.02, 0.03, 0.001, 0.01, -0.02]
    u = [0.2, 0.0314, 0.001, PAPER.luff_angle_start, 0.001, 0.0, 60.0, 0.1, 0.0,
         8.1, 4.7, 8.1, 4.7]
    n = 20000
    t_rhs = median_us(lambda: rhs(0.0, x, u, c), n)
    t_out = median_us(lambda: outputs(x, u, c), n)
    rk = FixedStepRK4(c, max_step=0.01)
    inputs = drive_inputs(QuadraticSegment(0.0, 0.2, 0.0314, 0.001),
                          QuadraticSegment(0.0, PAPER.luff_angle_start, 0.0, 0.0),
                          QuadraticSegment(0.0, 60.0, 0.0, 0.0), (8.1, 4.7, 8.1, 4.7))
    t_step = median_us(lambda: rk.advance(x, 0.0, 0.01, inputs), n // 4)
    print(f"python {sys.version.split()[0]}")
    print(f"rhs (6 free coordinates, forces included): {t_rhs:6.2f} us per call")
    print(f"outputs (reactions, tension, positions):    {t_out:6.2f} us per call")
    print(f"RK4 step, 10 ms, 1 sub-step (4 rhs):        {t_step:6.2f} us per step")


if __name__ == "__main__":
    main()
