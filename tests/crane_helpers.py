"""Shared set-ups for the crane-model tests (plain functions, imported by the tests)."""

import math

import numpy as np

from crane_fmu import PAPER, Held, derive, drive_inputs, evaluate, static_equilibrium

#: The paper preset with every dissipation and the air drag switched off.
UNDAMPED = PAPER.replace(boom_damping_ratio=0.0, rope_damping_ratio=0.0,
                         payload_swing_damping_ratio=0.0, payload_air_damping=0.0,
                         air_density=0.0)


def held_inputs(params, alpha=0.0, wind=(0.0, 0.0, 0.0, 0.0)):
    """Inputs with every drive at rest at the set's start values."""
    return drive_inputs(Held(alpha), Held(params.luff_angle_start),
                        Held(params.rope_length_start), wind)


def perturbed_start(params, seed=0):
    """The static equilibrium plus a seeded perturbation of every free coordinate."""
    rng = np.random.default_rng(seed)
    x = static_equilibrium(params)
    d = [0.02, 0.05, 0.1, 0.004, 0.05, 0.04, 0.01, 0.02, 0.03, 0.002, 0.01, 0.01]
    return [xi + di * rng.uniform(-1, 1) for xi, di in zip(x, d)]


def random_state(rng, params):
    """A random state and input vector well inside the model's validity."""
    x = [rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3), rng.uniform(-2, 0),
         rng.uniform(0.001, 0.08), rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)] + \
        list(rng.uniform(-0.3, 0.3, 6))
    u = [rng.uniform(-3, 3), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05),
         rng.uniform(0.5, 1.45), rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02),
         rng.uniform(20, 100), rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2)] + \
        list(rng.uniform(-12, 12, 4))
    return x, u


def accelerations(x, u, c):
    """The six free-coordinate accelerations of the closed-form model."""
    return np.array(evaluate(x, u, c)[0][6:])


def zero_crossings(t, y):
    """Times where y crosses zero upwards, by linear interpolation."""
    i = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


__all__ = ["UNDAMPED", "held_inputs", "perturbed_start", "random_state", "accelerations",
           "zero_crossings", "derive", "math"]
