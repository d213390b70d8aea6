"""pythonfmu slave of Wind.fmu: maps the variable table onto :class:`WindModel`.

The only module of ``wind_fmu`` that imports FMI code. At ``doStep(t, H)`` the model reads
the heights set at ``t`` and outputs the wind at ``t + H``; the outputs at the start time
are the wind there. Lifecycle, refusals and FMU state are the project's shared ones
(:class:`crane_cosim_fmi.slave.TableSlave`): a bad parameter is refused at initialisation
(and at every step); a non-finite height gives fmi2Discard.
"""

import dataclasses

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from crane_cosim_fmi import __version__
from crane_cosim_fmi import slave as fmi
from wind_fmu.interface import INPUTS, OUTPUTS, VARIABLES, VR, params_from_values
from wind_fmu.model import WindModel, WindState

_I0 = VR[INPUTS[0].name]
_O0, _O1 = VR[OUTPUTS[0].name], VR[OUTPUTS[-1].name] + 1


@fmi.table_slave
class Wind(Fmi2Slave):
    author = "crane-cosim"
    description = ("Mean wind with a power-law profile plus Gauss-Markov (Ornstein-Uhlenbeck) "
                   "turbulence at the boom head and the payload; seeded, step-independent")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)
    VARIABLES = VARIABLES
    STATE_MAGIC = "crane-cosim Wind state 1"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._table_init()

    def _problems(self):
        return params_from_values(self._v).problems()

    def _start(self):
        v = self._v
        try:
            self._model = WindModel(params_from_values(v), v[_I0], v[_I0 + 1])
            v[_O0:_O1] = self._model.advance(self._start_time)
        except ValueError as exc:
            return str(exc)
        return None

    def _advance(self, t, h):
        v = self._v
        try:
            self._model.set_heights(v[_I0], v[_I0 + 1])
            v[_O0:_O1] = self._model.advance(t + h)
        except ValueError as exc:
            return str(exc)
        return None

    def _model_state(self):
        return dataclasses.astuple(self._model.get_state())

    def _restore_model(self, snapshot):
        model = WindModel(params_from_values(self._v))
        model.set_state(WindState(*snapshot))
        self._model = model
