"""pythonfmu slave of Wind.fmu: maps the variable table onto :class:`WindModel`.

The only module of ``wind_fmu`` that imports FMI code. At ``doStep(t, H)`` the model reads
the heights set at ``t`` and outputs the wind at ``t + H``; the outputs at the start time
are the wind there. A bad parameter is logged and ``exit_initialization_mode`` returns False
(fmi2Error through the project's native FMI layer); the refusal stays recorded, so every
``doStep`` gives fmi2Discard too (where pythonfmu's stock binary shows it). A non-finite
height gives fmi2Discard.
"""

import dataclasses

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

import crane_cosim_fmi
from crane_cosim_fmi import slave as fmi
from wind_fmu.interface import INPUTS, OUTPUTS, VARIABLES, VR, params_from_values
from wind_fmu.model import WindModel, WindState

_REQUIRED_SUPPORT = 1
_STATE_MAGIC = "crane-cosim Wind state 1"
_I0 = VR[INPUTS[0].name]
_O0, _O1 = VR[OUTPUTS[0].name], VR[OUTPUTS[-1].name] + 1


class Wind(Fmi2Slave):
    author = "crane-cosim"
    description = ("Mean wind with a power-law profile plus Gauss-Markov (Ornstein-Uhlenbeck) "
                   "turbulence at the boom head and the payload; seeded, step-independent")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)

    get_real = fmi.get_values
    set_real = fmi.set_values
    get_integer = fmi.get_integers
    set_integer = fmi.set_integers

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._v = fmi.initial_values(VARIABLES)
        fmi.register_table(self, VARIABLES)
        self._model = None
        self._refusal = None
        self._start_time = 0.0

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
        """Validate and evaluate the wind at the start time; ``quiet`` (initialization mode)
        computes the outputs without refusing."""
        self._refusal = None
        if crane_cosim_fmi.SUPPORT_VERSION != _REQUIRED_SUPPORT:
            self._refuse(f"this FMU needs crane_cosim_fmi version {_REQUIRED_SUPPORT}, but "
                         f"version {crane_cosim_fmi.SUPPORT_VERSION} is loaded in this process")
            return
        params = params_from_values(self._v)
        problems = params.problems()
        if problems and quiet:
            return
        if problems:
            self._refuse("invalid parameters, every step will be refused:\n  "
                         + "\n  ".join(problems))
            return
        v = self._v
        try:
            self._model = WindModel(params, v[_I0], v[_I0 + 1])
            v[_O0:_O1] = self._model.advance(self._start_time)
        except ValueError as exc:
            if not quiet:
                self._refuse(str(exc))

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
        try:
            self._model.set_heights(v[_I0], v[_I0 + 1])
            v[_O0:_O1] = self._model.advance(t + h)
        except ValueError as exc:
            fmi.log(self, f"step from t = {t} s by {h} s refused: {exc}")
            return False
        return True

    # -- FMU state -----------------------------------------------------------------------
    def _get_fmu_state(self):
        model = None if self._model is None else dataclasses.astuple(self._model.get_state())
        return (tuple(self._v), model, self._refusal, self._start_time)

    def _set_fmu_state(self, state):
        fmi.guarded(self, "set FMU state", self._restore, state)

    def _restore(self, state):
        if state is None:
            raise ValueError("the FMU state could not be read")
        values, model, refusal, start = state
        self._v = list(values)
        self._refusal, self._start_time = refusal, start
        self._model = None
        if model is not None and refusal is None:
            self._model = WindModel(params_from_values(self._v))
            self._model.set_state(WindState(*model))

    @staticmethod
    def _fmu_state_to_bytes(state):
        return fmi.pack_state(_STATE_MAGIC, state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return fmi.unpack_state_or_none(_STATE_MAGIC, data)
