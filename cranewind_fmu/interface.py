"""The variable table of CraneWind.fmu (plain data, no FMI import), derived from the
crane's and the wind's tables so that it carries whatever they carry (units, display
units, descriptions, ranges):

* every crane parameter as ``crane.<name>``, every wind parameter as ``wind.<name>``, and
  ``coupling.step``, the internal coupling step;
* the three drive commands as inputs ``crane.slew.rate.cmd``, ``crane.luff.rate.cmd``,
  ``crane.hoist.rate.cmd`` (the crane's wind inputs and the wind's height inputs are
  connected inside, as in ``ssp/SystemStructure.ssd``, and are not variables);
* every crane output as ``crane.<name>``, every wind output as ``wind.<name>``.

The value reference of a variable is its row index.
"""

from __future__ import annotations

from crane_cosim_fmi.table import Var, parameter
from crane_fmu import interface as crane
from wind_fmu import interface as wind

from .coupling import CRANE_WIND_INPUTS, WIND_INPUTS

__all__ = ["VARIABLES", "VR", "COUPLING_STEP_DEFAULT", "COMMANDS", "CRANE_OUTPUTS",
           "WIND_OUTPUTS", "COUPLING_STEP", "crane_values", "wind_values", "PREFIXES"]

#: default internal coupling step (s): the SSP's fixed step
COUPLING_STEP_DEFAULT = 0.01
#: the prefix of each component's variables
PREFIXES = ("crane", "wind")


def _prefixed(prefix: str, rows) -> list[Var]:
    return [v._replace(name=f"{prefix}.{v.name}") for v in rows]


_COMMANDS = [v for v in crane.INPUTS if v.name not in CRANE_WIND_INPUTS]
assert [v.name for v in wind.INPUTS] == list(WIND_INPUTS)

VARIABLES: list[Var] = (
    _prefixed("crane", crane.PARAMETERS) + _prefixed("wind", wind.PARAMETERS)
    + [parameter("coupling.step", COUPLING_STEP_DEFAULT, "s",
                 "internal fixed-step Jacobi coupling step; a communication step is a whole "
                 "multiple of it", min=0.0, max=1.0)]
    + _prefixed("crane", _COMMANDS)
    + _prefixed("crane", crane.OUTPUTS) + _prefixed("wind", wind.OUTPUTS))
VR: dict[str, int] = {v.name: i for i, v in enumerate(VARIABLES)}

COUPLING_STEP = VR["coupling.step"]
COMMANDS = slice(VR["crane.slew.rate.cmd"], VR["crane.hoist.rate.cmd"] + 1)
CRANE_OUTPUTS = slice(VR["crane." + crane.OUTPUTS[0].name],
                      VR["crane." + crane.OUTPUTS[-1].name] + 1)
WIND_OUTPUTS = slice(VR["wind." + wind.OUTPUTS[0].name], VR["wind." + wind.OUTPUTS[-1].name] + 1)
assert [v.name for v in VARIABLES[COMMANDS]] == [f"crane.{n}" for n in
                                                   ("slew.rate.cmd", "luff.rate.cmd",
                                                    "hoist.rate.cmd")]

#: for each row of a component's table, the row of this table holding it (or None)
_CRANE_ROWS = [VR.get(f"crane.{v.name}") for v in crane.VARIABLES]
_WIND_ROWS = [VR.get(f"wind.{v.name}") for v in wind.VARIABLES]


def _component_values(values, table, rows) -> list:
    return [v.start if r is None else values[r] for v, r in zip(table, rows)]


def crane_values(values) -> list:
    """The crane table's value list from this table's (start values where not mapped)."""
    return _component_values(values, crane.VARIABLES, _CRANE_ROWS)


def wind_values(values) -> list:
    """The wind table's value list from this table's (start values where not mapped)."""
    return _component_values(values, wind.VARIABLES, _WIND_ROWS)
