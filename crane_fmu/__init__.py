"""crane_fmu: the 9-DOF rigid-flexible boom-hoisting model of a lattice-boom crawler crane.

Plain numpy/scipy physics (no FMI import; the FMU slave wraps it). See MODEL.md and the
module docstrings: :mod:`.parameters` (the parameter set and the ``paper`` preset),
:mod:`.model` (equations of motion, outputs, energy), :mod:`.equilibrium` (start at rest),
:mod:`.drives` (prescribed drive motions), :mod:`.integrate` (fixed-step RK4 and the
monolithic reference).
"""

from .parameters import CraneParameters, ParameterError, PAPER, PRESETS, parameter_info
from .model import (Constants, derive, rhs, evaluate, outputs, energy, Outputs,
                    state_problem, STATE_NAMES, INPUT_NAMES, SWING_LIMIT)
from .equilibrium import static_equilibrium
from .drives import SmoothRate, PiecewiseLinearRate, QuadraticSegment, Held, drive_inputs
from .integrate import FixedStepRK4, simulate_fixed, simulate_reference

__all__ = [
    "CraneParameters", "ParameterError", "PAPER", "PRESETS", "parameter_info",
    "Constants", "derive", "rhs", "evaluate", "outputs", "energy", "Outputs",
    "state_problem", "STATE_NAMES", "INPUT_NAMES", "SWING_LIMIT", "static_equilibrium",
    "SmoothRate", "PiecewiseLinearRate", "QuadraticSegment", "Held", "drive_inputs",
    "FixedStepRK4", "simulate_fixed", "simulate_reference",
]
