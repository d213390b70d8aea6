"""pythonfmu slave of Crane.fmu: maps the variable table onto :class:`CraneSimulator`.

The only module of ``crane_fmu`` that imports FMI code. Every value lives in ``self._v``
(index = value reference, see :mod:`crane_fmu.interface`). Refusals: a bad parameter is
logged at error level and ``exit_initialization_mode`` returns False (fmi2Error through the
project's native FMI layer); the refusal also stays recorded, so every ``doStep`` gives
fmi2Discard (where pythonfmu's stock binary, which ignores that return value, shows it). A
non-finite input or a state leaving the model's validity gives fmi2Discard with the reason in
the log, the state staying at the last good communication point.
"""

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

import crane_cosim_fmi
from crane_cosim_fmi import slave as fmi
from crane_fmu.interface import INPUTS, OUTPUTS, VARIABLES, VR, params_from_values
from crane_fmu.simulator import CraneSimulator

_REQUIRED_SUPPORT = 1
_STATE_MAGIC = "crane-cosim Crane state 1"
_I0 = VR[INPUTS[0].name]
_O0, _O1 = VR[OUTPUTS[0].name], VR[OUTPUTS[-1].name] + 1


class Crane(Fmi2Slave):
    author = "crane-cosim"
    description = ("9-DOF rigid-flexible boom-hoisting model of a lattice-boom crawler crane "
                   "(slew, luff, boom-head elasticity, hoist rope, payload swing) with GB/T 3811 "
                   "wind loads")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)

    get_real = fmi.get_values
    set_real = fmi.set_values
    get_integer = fmi.get_integers
    set_integer = fmi.set_integers
    get_boolean = fmi.get_booleans
    set_boolean = fmi.set_booleans

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._v = fmi.initial_values(VARIABLES)
        fmi.register_table(self, VARIABLES)
        self._sim = None
        self._refusal = None
        self._start_time = 0.0

    # -- lifecycle -----------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)

    def enter_initialization_mode(self):
        fmi.enter_initialization(self, lambda: self._initialize(quiet=True))

    def exit_initialization_mode(self):
        """False when the slave refuses (bad parameters): the project's native FMI layer
        returns fmi2Error then. pythonfmu's stock binary ignores the value, so the refusal
        also stays recorded and every step is refused with fmi2Discard."""
        fmi.exit_initialization(self)
        if fmi.guarded(self, "exit_initialization_mode", self._initialize, failure=False) \
                is False:
            self._refusal = self._refusal or "the initialization failed (see the log)"
        return self._refusal is None

    def _initialize(self, quiet=False):
        """Validate and start at the static equilibrium; ``quiet`` (initialization mode, when
        the importer may still change parameters) computes the outputs without refusing."""
        self._refusal = None
        if crane_cosim_fmi.SUPPORT_VERSION != _REQUIRED_SUPPORT:
            self._refuse(f"this FMU needs crane_cosim_fmi version {_REQUIRED_SUPPORT}, but "
                         f"version {crane_cosim_fmi.SUPPORT_VERSION} is loaded in this process "
                         "(another FMU of a different crane-cosim release)")
            return
        self._sim = self._make_simulator()
        problems = self._sim.problems()
        if problems and quiet:
            return
        if problems:
            self._refuse("invalid parameters, every step will be refused:\n  "
                         + "\n  ".join(problems))
            return
        self._sim.initialize(wind=self._v[_I0 + 3:_I0 + 7], time=self._start_time)
        self._v[_O0:_O1] = self._sim.output_values()

    def _make_simulator(self):
        params, max_step, slack_limit = params_from_values(self._v)
        return CraneSimulator(params, max_step=max_step, slack_time_limit=slack_limit)

    def _refuse(self, msg):
        self._refusal = msg
        fmi.log(self, msg)

    def do_step(self, current_time, step_size):
        return fmi.guarded(self, "do_step", self._step, current_time, step_size)

    def _step(self, t, h):
        if self._refusal is not None:
            fmi.log(self, f"step at t = {t} s refused: {self._refusal}")
            return False
        v = self._v
        msg = self._sim.step(t, h, v[_I0:_I0 + 3], v[_I0 + 3:_I0 + 7])
        if msg is not None:
            fmi.log(self, f"step from t = {t} s by {h} s refused: {msg}")
            return False
        v[_O0:_O1] = self._sim.output_values()
        return True

    # -- FMU state -----------------------------------------------------------------------
    def _get_fmu_state(self):
        sim = None if self._sim is None else self._sim.get_state()
        return (tuple(self._v), sim, self._refusal, self._start_time)

    def _set_fmu_state(self, state):
        fmi.guarded(self, "set FMU state", self._restore, state)

    def _restore(self, state):
        if state is None:
            raise ValueError("the FMU state could not be read (see the previous message)")
        values, sim, refusal, start = state
        self._v = list(values)
        self._refusal, self._start_time = refusal, start
        self._sim = None
        if sim is not None and refusal is None:
            self._sim = self._make_simulator()
            self._sim.configure()
            self._sim.set_state(sim)

    @staticmethod
    def _fmu_state_to_bytes(state):
        return fmi.pack_state(_STATE_MAGIC, state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return fmi.unpack_state_or_none(_STATE_MAGIC, data)
