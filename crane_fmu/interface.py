"""The variable table of Crane.fmu (plain data, no FMI import).

One table registers the FMU's variables, patches their units into modelDescription.xml and
drives the tests. The value reference of a variable is its row index. The names are a
product contract. Parameters come from :class:`~crane_fmu.parameters.CraneParameters`
(name, unit, description, provenance) plus two solver settings; outputs follow
:data:`crane_fmu.simulator.OUTPUT_NAMES`.
"""

from __future__ import annotations

from crane_cosim_fmi.table import Var, input_, output, parameter, parameter_vars

from .parameters import CraneParameters, parameter_info
from .simulator import (
    MAX_STEP_DEFAULT,
    MAX_STEP_RANGE,
    MAX_SUBSTEPS,
    OUTPUT_NAMES,
    SLACK_TIME_LIMIT_DEFAULT,
    SLACK_TIME_LIMIT_RANGE,
    STEP_INPUT_NAMES,
)

__all__ = ["VARIABLES", "VR", "PARAMETERS", "INPUTS", "OUTPUTS", "SOLVER_DEFAULTS",
           "params_from_values", "COMMANDS", "WIND", "OUTPUT_VALUES"]

#: FMU-only settings (not physics): name -> (default, unit, description)
SOLVER_DEFAULTS = {
    "solver.max_step": (MAX_STEP_DEFAULT, "s",
                        "longest RK4 sub-step inside a communication step; the step is "
                        "divided into ceil(H / max_step) equal sub-steps"
                        f" [range [{MAX_STEP_RANGE[0]:g}, {MAX_STEP_RANGE[1]:g}] s: shorter "
                        "sub-steps add only round-off and work, longer ones cannot follow the "
                        "swing; also at most 2 / omega of the stiffest mode (RK4 stability), "
                        f"and a step may take at most {MAX_SUBSTEPS} sub-steps]"),
    "rope.slack.time_limit": (SLACK_TIME_LIMIT_DEFAULT, "s",
                              "longest time the rope may stay slack (payload falling or "
                              "bouncing) before a step is refused with fmi2Discard"
                              f" [range (0, {SLACK_TIME_LIMIT_RANGE[1]:g}] s: an hour of "
                              "slack rope is no lift any more]"),
}

PARAMETERS: list[Var] = parameter_vars(parameter_info()) + [
    parameter(name, d, u, desc) for name, (d, u, desc) in SOLVER_DEFAULTS.items()]

_INPUTS: list[Var] = [
    input_("slew.rate.cmd", 0.0, "rad/s", "commanded slew rate, about +z (counter-clockwise "
           "seen from above); the drive reaches it at the end of the step", display="deg/s"),
    input_("luff.rate.cmd", 0.0, "rad/s", "commanded luffing rate, positive raises the boom",
           display="deg/s"),
    input_("hoist.rate.cmd", 0.0, "m/s", "commanded hoist rate, positive pays rope out "
           "(lowers the payload)"),
    input_("wind.head.vel.x", 0.0, "m/s", "air velocity at the boom head, global x"),
    input_("wind.head.vel.y", 0.0, "m/s", "air velocity at the boom head, global y"),
    input_("wind.payload.vel.x", 0.0, "m/s", "air velocity at the payload, global x"),
    input_("wind.payload.vel.y", 0.0, "m/s", "air velocity at the payload, global y"),
]
#: the inputs in the order the simulator takes them (:data:`~.simulator.STEP_INPUT_NAMES`)
INPUTS: list[Var] = [next(v for v in _INPUTS if v.name == n) for n in STEP_INPUT_NAMES]

_OUT = {
    "slew.angle": ("rad", "deg", "slew angle alpha, from global +x about +z"),
    "slew.rate": ("rad/s", "deg/s", "slew rate alpha'"),
    "luff.angle": ("rad", "deg", "luffing angle beta, boom elevation above the horizontal"),
    "luff.rate": ("rad/s", "deg/s", "luffing rate beta'"),
    "rope.length": ("m", None, "hoist rope length l (unstretched, boom head to payload)"),
    "rope.rate": ("m/s", None, "hoist rope rate l', positive paying out"),
    "boom.head.deflection.x": ("m", "mm", "elastic boom-head displacement ux along the boom "
                               "(boom frame)"),
    "boom.head.deflection.y": ("m", "mm", "elastic boom-head displacement uy, lateral "
                               "(boom frame)"),
    "boom.head.deflection.z": ("m", "mm", "elastic boom-head displacement uz normal to the boom "
                               "in the luffing plane (boom frame; negative = sag)"),
    "boom.head.pos.x": ("m", None, "boom-head mass position, global x"),
    "boom.head.pos.y": ("m", None, "boom-head mass position, global y"),
    "boom.head.pos.z": ("m", None, "boom-head mass height above the luffing pivot, global z"),
    "rope.stretch": ("m", "mm", "elastic rope stretch delta"),
    "rope.tension": ("N", "kN", "rope force between boom head and payload, all falls "
                     "(hook load); 0 when slack"),
    "payload.pos.x": ("m", None, "payload position, global x"),
    "payload.pos.y": ("m", None, "payload position, global y"),
    "payload.pos.z": ("m", None, "payload height above the luffing pivot, global z"),
    "payload.swing.x": ("rad", "deg", "payload swing theta_x in the luffing plane (slewing "
                        "frame; positive away from the slewing axis)"),
    "payload.swing.y": ("rad", "deg", "payload swing theta_y out of the luffing plane, in the "
                        "slewing plane (positive toward +alpha)"),
    "payload.swing.rate.x": ("rad/s", "deg/s", "rate of payload.swing.x"),
    "payload.swing.rate.y": ("rad/s", "deg/s", "rate of payload.swing.y"),
    "payload.offset": ("m", "mm", "horizontal distance of the payload from the boom head's "
                       "plumb line"),
    "slew.torque": ("N.m", "kN.m", "torque the slew drive applies about +z (drive reaction)"),
    "luff.torque": ("N.m", "kN.m", "torque the luffing drive applies about the pivot, positive "
                    "raising the boom (drive reaction)"),
    "hoist.force": ("N", "kN", "pull of the hoist on the hook block, positive holding the load "
                    "(drive reaction; line pull at the drum = hoist.force / rope.falls); "
                    "drive power = -hoist.force * rope.rate"),
    "rope.slack": (None, None, "the rope is slack at this instant (tension 0)"),
}
OUTPUTS: list[Var] = [
    output(n, _OUT[n][0], _OUT[n][2], display=_OUT[n][1],
           type="Boolean" if n == "rope.slack" else "Real")
    for n in OUTPUT_NAMES
]

VARIABLES: list[Var] = PARAMETERS + INPUTS + OUTPUTS
VR: dict[str, int] = {v.name: i for i, v in enumerate(VARIABLES)}

#: named slices of the value list: the drive commands, the air velocities, the outputs
COMMANDS = slice(VR["slew.rate.cmd"], VR["hoist.rate.cmd"] + 1)
WIND = slice(VR["wind.head.vel.x"], VR["wind.payload.vel.y"] + 1)
OUTPUT_VALUES = slice(VR[OUTPUTS[0].name], VR[OUTPUTS[-1].name] + 1)
assert [v.name for v in VARIABLES[COMMANDS] + VARIABLES[WIND]] == list(STEP_INPUT_NAMES)

_FIELDS = {i.fmu_name: i.name for i in parameter_info()}


def params_from_values(values) -> tuple[CraneParameters, float, float]:
    """(physical parameters, solver.max_step, rope.slack.time_limit) from the flat value
    list of the table (values in VR order)."""
    kw = {field: values[VR[fmu]] for fmu, field in _FIELDS.items()}
    return (CraneParameters(**kw), values[VR["solver.max_step"]],
            values[VR["rope.slack.time_limit"]])
