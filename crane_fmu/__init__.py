"""crane_fmu: the 9-DOF rigid-flexible boom-hoisting model of a lattice-boom crawler crane.

Plain-Python physics (no FMI import; the FMU slave wraps it; no numpy on the FMU's path:
numpy and scipy load only with :mod:`.reference`). See docs/model.md and the module
docstrings: :mod:`.parameters` (the parameter set and the ``paper`` preset), :mod:`.model`
(equations of motion, outputs, energy), :mod:`.equilibrium` (start at rest), :mod:`.drives`
(prescribed drive motions), :mod:`.integrate` (fixed-step RK4), :mod:`.reference` (whole
fixed-step runs and the monolithic reference).
"""

from .equilibrium import static_equilibrium
from .integrate import FixedStepRK4
from .model import (
    INPUT_NAMES,
    STATE_NAMES,
    SWING_LIMIT,
    Constants,
    Outputs,
    derive,
    energy,
    evaluate,
    outputs,
    rhs,
    state_problem,
)
from .parameters import PAPER, PRESETS, CraneParameters, ParameterError, parameter_info

# The drive profiles (crane_drives) load on first use: an FMU never needs them, and a master
# that has its own copy of crane_drives must not lend it to the FMUs it runs.
_DRIVES = ("SmoothRate", "PiecewiseLinearRate", "QuadraticSegment", "Held", "drive_inputs")
# The whole-run helpers need numpy (and scipy): they load on first use too, so that an FMU,
# which imports this package, imports no numpy.
_REFERENCE = ("simulate_fixed", "simulate_reference")


def __getattr__(name):
    if name in _DRIVES:
        from . import drives

        return getattr(drives, name)
    if name in _REFERENCE:
        from . import reference

        return getattr(reference, name)
    raise AttributeError(f"module 'crane_fmu' has no attribute {name!r}")

__all__ = [
    "CraneParameters", "ParameterError", "PAPER", "PRESETS", "parameter_info",
    "Constants", "derive", "rhs", "evaluate", "outputs", "energy", "Outputs",
    "state_problem", "STATE_NAMES", "INPUT_NAMES", "SWING_LIMIT", "static_equilibrium",
    "SmoothRate", "PiecewiseLinearRate", "QuadraticSegment", "Held", "drive_inputs",
    "FixedStepRK4", "simulate_fixed", "simulate_reference",
]
