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
           "params_from_values", "COMMANDS", "WIND", "OUTPUT_VALUES", "INPUT_RANGES"]

#: FMU-only settings (not physics): name -> (default, unit, description, (min, max), why the
#: range); the model refuses the open lower end of ``rope.slack.time_limit`` (0) itself
SOLVER_DEFAULTS = {
    "solver.max_step": (MAX_STEP_DEFAULT, "s",
                        "longest RK4 sub-step inside a communication step; the step is "
                        "divided into ceil(H / max_step) equal sub-steps", MAX_STEP_RANGE,
                        "shorter sub-steps add only round-off and work, longer ones cannot "
                        "follow the swing; also at most 2 / omega of the stiffest mode (RK4 "
                        f"stability), and a step may take at most {MAX_SUBSTEPS} sub-steps"),
    "rope.slack.time_limit": (SLACK_TIME_LIMIT_DEFAULT, "s",
                              "longest time the rope may stay slack (payload falling or "
                              "bouncing) before a step is refused with fmi2Discard",
                              SLACK_TIME_LIMIT_RANGE,
                              "an hour of slack rope is no lift any more (0 itself is refused)"),
}

PARAMETERS: list[Var] = parameter_vars(parameter_info()) + [
    parameter(name, d, u, desc, min=r[0], max=r[1])
    for name, (d, u, desc, r, _) in SOLVER_DEFAULTS.items()]

#: declared ranges of the inputs (FMI ``min``/``max``; a step from a value outside is refused
#: with fmi2Discard). Not drive limits -- the model has none -- but the edge of what can be a
#: crane's command: the fastest crawler-crane slew drives turn ~1 rpm (0.1 rad/s), the paper
#: slews at 0.052 rad/s; a luff command of 1 rad/s sweeps the luffing range in 1.6 s; a hook
#: speed of 50 m/s is twice free fall after 2.5 s (tests drive 1.2 rad/s, 0.5 rad/s, 25 m/s
#: to push the model past its validity); 150 m/s is above the strongest gust ever measured
#: (113 m/s). docs/fmus-metadata.md.
INPUT_RANGES = {
    "slew.rate.cmd": (-3.0, 3.0),
    "luff.rate.cmd": (-1.0, 1.0),
    "hoist.rate.cmd": (-50.0, 50.0),
    "wind.head.vel.x": (-150.0, 150.0),
    "wind.head.vel.y": (-150.0, 150.0),
    "wind.payload.vel.x": (-150.0, 150.0),
    "wind.payload.vel.y": (-150.0, 150.0),
}


def _in(name, unit, description, **kw):
    lo, hi = INPUT_RANGES[name]
    return input_(name, 0.0, unit, description, min=lo, max=hi, **kw)


_INPUTS: list[Var] = [
    _in("slew.rate.cmd", "rad/s", "commanded slew rate, about +z (counter-clockwise seen from "
        "above); the drive reaches it at the end of the step", display="deg/s"),
    _in("luff.rate.cmd", "rad/s", "commanded luffing rate, positive raises the boom",
        display="deg/s"),
    _in("hoist.rate.cmd", "m/s", "commanded hoist rate, positive pays rope out (lowers the "
        "payload)"),
    _in("wind.head.vel.x", "m/s", "air velocity at the boom head, global x"),
    _in("wind.head.vel.y", "m/s", "air velocity at the boom head, global y"),
    _in("wind.payload.vel.x", "m/s", "air velocity at the payload, global x"),
    _in("wind.payload.vel.y", "m/s", "air velocity at the payload, global y"),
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
                    "(drive reaction; line pull = hoist.force / rope.falls)"),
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
