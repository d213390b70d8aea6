"""The variable table of Wind.fmu (plain data, no FMI import).

The value reference of a variable is its row index; the names are a product contract.
Parameters come from :class:`~wind_fmu.parameters.WindParameters`; outputs follow
:data:`wind_fmu.model.OUTPUT_NAMES`.
"""

from __future__ import annotations

from crane_cosim_fmi.table import Var, input_, output, parameter_vars

from .model import DEFAULT_HEAD_HEIGHT, DEFAULT_PAYLOAD_HEIGHT, OUTPUT_NAMES
from .parameters import WindParameters, parameter_info

__all__ = ["VARIABLES", "VR", "PARAMETERS", "INPUTS", "OUTPUTS", "params_from_values",
           "HEIGHTS", "OUTPUT_VALUES", "HEIGHT_RANGE"]

PARAMETERS: list[Var] = parameter_vars(parameter_info())

#: declared range of the probe heights (FMI ``min``/``max``; a step from a value outside is
#: refused): +-10 km holds every crane (a 500 m boom over 2000 m of rope reaches -1500 m) and
#: catches heights given in mm (docs/fmus-metadata.md)
HEIGHT_RANGE = (-1.0e4, 1.0e4)

INPUTS: list[Var] = [
    input_("head.height", DEFAULT_HEAD_HEIGHT, "m", "height of the boom head above the "
           "ground datum (global z), for the profile and the turbulence time constant",
           min=HEIGHT_RANGE[0], max=HEIGHT_RANGE[1]),
    input_("payload.height", DEFAULT_PAYLOAD_HEIGHT, "m", "height of the payload (global z)",
           min=HEIGHT_RANGE[0], max=HEIGHT_RANGE[1]),
]

_OUT = {
    "head.vel.x": ("m/s", "air velocity at the boom head, global x"),
    "head.vel.y": ("m/s", "air velocity at the boom head, global y"),
    "payload.vel.x": ("m/s", "air velocity at the payload, global x"),
    "payload.vel.y": ("m/s", "air velocity at the payload, global y"),
    "head.speed": ("m/s", "wind speed at the boom head (mean + turbulence)"),
    "payload.speed": ("m/s", "wind speed at the payload (mean + turbulence)"),
}
OUTPUTS: list[Var] = [output(n, *_OUT[n]) for n in OUTPUT_NAMES]

VARIABLES: list[Var] = PARAMETERS + INPUTS + OUTPUTS
VR: dict[str, int] = {v.name: i for i, v in enumerate(VARIABLES)}

#: named slices of the value list: the probe heights, the outputs
HEIGHTS = slice(VR["head.height"], VR["payload.height"] + 1)
OUTPUT_VALUES = slice(VR[OUTPUTS[0].name], VR[OUTPUTS[-1].name] + 1)


def params_from_values(values) -> WindParameters:
    """The parameter set from the flat value list of the table (values in VR order)."""
    return WindParameters(**{i.name: values[VR[i.fmu_name]] for i in parameter_info()})
