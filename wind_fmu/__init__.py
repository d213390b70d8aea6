"""Wind model library: mean wind plus Gauss-Markov turbulence (docs/model.md section 9).

Plain Python (``math``; numpy only inside the array helpers: ``wind_pressure`` of an
array, ``WindModel.sample``); no FMI import (the FMU slave, :mod:`wind_fmu.wind_slave`,
wraps it).  See
:mod:`wind_fmu.model` for frames, signs, units and the modelling rules, and
:mod:`wind_fmu.parameters` for the parameters with their units, ranges and
provenance.
"""

from .model import (
                    DEFAULT_HEAD_HEIGHT,
                    DEFAULT_PAYLOAD_HEIGHT,
                    GBT3811_AIR_DENSITY,
                    OUTPUT_NAMES,
                    TIME_CONSTANT_FACTOR,
                    WindModel,
                    WindState,
                    profile_speed,
                    ramp_factor,
                    time_constant,
                    wind_pressure,
)
from .parameters import (
                    PAPER_DIRECTION,
                    PAPER_MEAN_SPEED,
                    PAPER_ONSET_TIME,
                    ParameterInfo,
                    WindParameters,
                    parameter_info,
)

__all__ = [
    "WindModel", "WindState", "WindParameters", "ParameterInfo", "parameter_info",
    "OUTPUT_NAMES", "DEFAULT_HEAD_HEIGHT", "DEFAULT_PAYLOAD_HEIGHT",
    "GBT3811_AIR_DENSITY", "TIME_CONSTANT_FACTOR", "PAPER_MEAN_SPEED",
    "PAPER_DIRECTION", "PAPER_ONSET_TIME", "profile_speed", "ramp_factor",
    "time_constant", "wind_pressure",
]
