"""pythonfmu slave of Crane.fmu: maps the variable table onto :class:`CraneSimulator`.

The only module of ``crane_fmu`` that imports FMI code. Every value lives in ``self._v``
(index = value reference, see :mod:`crane_fmu.interface`); the lifecycle, refusals and FMU
state handling are the project's shared ones (:class:`crane_cosim_fmi.slave.TableSlave`). A
bad parameter is refused at initialisation (and at every step); a non-finite input or a
state leaving the model's validity gives fmi2Discard with the reason in the log, the state
staying at the last good communication point.
"""

from pythonfmu.default_experiment import DefaultExperiment

from crane_cosim_fmi import __version__
from crane_cosim_fmi.slave import TableSlave
from crane_fmu.interface import COMMANDS, OUTPUT_VALUES, VARIABLES, WIND, params_from_values
from crane_fmu.simulator import CraneSimulator


class Crane(TableSlave):
    author = "crane-cosim"
    description = ("9-DOF boom-hoisting model of a lattice-boom crawler crane: slew, luff, boom "
                   "elasticity, rope, payload swing, wind loads")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)
    VARIABLES = VARIABLES
    STATE_MAGIC = "crane-cosim Crane state 1"

    def _simulator(self):
        params, max_step, slack_limit = params_from_values(self._v)
        return CraneSimulator(params, max_step=max_step, slack_time_limit=slack_limit)

    def _problems(self):
        return self._simulator().problems()

    def _start(self):
        """The static equilibrium of the parameters under the wind inputs set."""
        self._model = sim = self._simulator()
        sim.initialize(wind=self._v[WIND], time=self._start_time)
        self._v[OUTPUT_VALUES] = sim.output_values()

    def _advance(self, t, h):
        v = self._v
        self._model.step(t, h, v[COMMANDS], v[WIND])
        v[OUTPUT_VALUES] = self._model.output_values()

    def _model_state(self):
        return self._model.get_state()

    def _restore_model(self, snapshot):
        sim = self._simulator()
        sim.configure()
        sim.set_state(snapshot)
        self._model = sim
