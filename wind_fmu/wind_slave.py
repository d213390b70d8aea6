"""pythonfmu slave of Wind.fmu: maps the variable table onto :class:`WindModel`.

The only module of ``wind_fmu`` that imports FMI code. At ``doStep(t, H)`` the model reads
the heights set at ``t`` and outputs the wind at ``t + H``; the outputs at the start time
are the wind there. Lifecycle, refusals and FMU state are the project's shared ones
(:class:`crane_cosim_fmi.slave.TableSlave`): a bad parameter is refused at initialisation
(and at every step); a non-finite height gives fmi2Discard.
"""

from pythonfmu.default_experiment import DefaultExperiment

from crane_cosim_fmi import __version__
from crane_cosim_fmi.slave import TableSlave
from wind_fmu.interface import HEIGHTS, OUTPUT_VALUES, VARIABLES, params_from_values
from wind_fmu.model import WindModel


class Wind(TableSlave):
    author = "crane-cosim"
    description = ("Mean wind (power-law profile) plus Ornstein-Uhlenbeck turbulence at the boom "
                   "head and the payload; seeded")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)
    VARIABLES = VARIABLES
    STATE_MAGIC = "crane-cosim Wind state 1"

    def _problems(self):
        return params_from_values(self._v).problems()

    def _start(self):
        v = self._v
        self._model = WindModel(params_from_values(v), *v[HEIGHTS])
        v[OUTPUT_VALUES] = self._model.advance(self._start_time)

    def _advance(self, t, h):
        v = self._v
        self._model.set_heights(*v[HEIGHTS])
        v[OUTPUT_VALUES] = self._model.advance(t + h)

    def _model_state(self):
        return tuple(self._model.get_state())

    def _restore_model(self, snapshot):
        model = WindModel(params_from_values(self._v))
        model.set_state(snapshot)
        self._model = model
