"""pythonfmu slave of CraneWind.fmu: the crane and the wind in one instance, coupled by
:class:`cranewind_fmu.coupling.CraneWindCoupling` at the parameter ``coupling.step``.

The only module of ``cranewind_fmu`` that imports FMI code; the lifecycle, refusals and FMU
state are the project's shared ones (:class:`crane_cosim_fmi.slave.TableSlave`). A
communication step runs ``H / coupling.step`` coupling steps with the drive commands held;
a step that is not a whole multiple of ``coupling.step`` (or does not start on its grid) is
fmi2Error with a message naming both steps, the instance unchanged. A refusal of the crane
or the wind is fmi2Discard with the model named in the message (``crane: ...``), the
state at the last communication point.
"""

import math

from pythonfmu.default_experiment import DefaultExperiment

from crane_cosim_fmi import __version__
from crane_cosim_fmi.component import Refusal
from crane_cosim_fmi.slave import TableSlave, guarded, log
from crane_fmu.interface import params_from_values as crane_params
from crane_fmu.simulator import CraneSimulator
from cranewind_fmu.coupling import CraneWindCoupling, steps_in
from cranewind_fmu.interface import (
    COMMANDS,
    COUPLING_STEP,
    CRANE_OUTPUTS,
    VARIABLES,
    WIND_OUTPUTS,
    crane_values,
    wind_values,
)
from wind_fmu.interface import params_from_values as wind_params
from wind_fmu.model import WindModel


def _reraise():
    raise


class CraneWind(TableSlave):
    author = "crane-cosim"
    description = ("Lattice-boom crawler crane (9-DOF boom hoisting) and its turbulent wind, "
                   "coupled inside as in CraneWind.ssp")
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.01)
    VARIABLES = VARIABLES
    STATE_MAGIC = "crane-cosim CraneWind state 1"

    def _coupling(self):
        v = self._v
        params, max_step, slack_limit = crane_params(crane_values(v))
        wind = wind_params(wind_values(v))

        def make_crane():
            return CraneSimulator(params, max_step=max_step, slack_time_limit=slack_limit)

        def make_wind(head_height, payload_height):
            return WindModel(wind, head_height, payload_height)

        return CraneWindCoupling(make_crane, make_wind, v[COUPLING_STEP])

    def _problems(self):
        v = self._v
        params, max_step, slack_limit = crane_params(crane_values(v))
        probs = [f"crane: {p}" for p in
                 CraneSimulator(params, max_step=max_step,
                                slack_time_limit=slack_limit).problems()]
        probs += [f"wind: {p}" for p in wind_params(wind_values(v)).problems()]
        h = v[COUPLING_STEP]
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) \
                or not 0.0 < h <= 1.0:
            probs.append(f"coupling.step = {h!r} [s]: must be in (0, 1] s")
        return probs

    def _outputs(self):
        v, m = self._v, self._model
        v[CRANE_OUTPUTS] = m.crane.output_values()
        v[WIND_OUTPUTS] = m.wind_out

    def _start(self):
        self._model = self._coupling()
        self._model.start(self._start_time)
        self._outputs()

    def do_step(self, current_time, step_size):
        m = self._model
        if m is not None and self._refusal is None:
            # the fast path (no refusal recorded): checks, then the coupling steps
            n = steps_in(step_size, m.h)
            why = self._off_grid(current_time, step_size, n)
            if why:
                log(self, why)
                return None                        # fmi2Error, the instance unchanged
            try:
                m.advance(n, self._v[COMMANDS])
            except Refusal as exc:
                log(self, f"step from t = {current_time} s by {step_size} s refused: {exc}")
                return False
            except Exception:  # noqa: BLE001 - nothing may escape; logged with the traceback
                return guarded(self, "do_step", _reraise, failure=None)
            v = self._v
            v[CRANE_OUTPUTS] = m.crane.output_values()
            v[WIND_OUTPUTS] = m.wind_out
            return True
        return guarded(self, "do_step", self._step, current_time, step_size, failure=None)

    def _off_grid(self, t, h, n):
        m = self._model
        if n is None:
            return (f"communication step {h!r} s is not a whole multiple of the coupling step "
                    f"coupling.step = {m.h!r} s: use a multiple of {m.h!r} s, or set "
                    "coupling.step to a divisor of the communication step")
        k = round((t - m.t0) / m.h)
        if k != m.k or abs(m.t0 + k * m.h - t) > 1e-6 * m.h:
            return (f"fmi2DoStep at t = {t!r} s: this instance is at t = "
                    f"{m.t0 + m.k * m.h!r} s on its coupling grid (coupling.step = {m.h!r} s)")
        return None

    def _advance(self, t, h):               # the path with a recorded refusal never gets here
        self._model.advance(steps_in(h, self._model.h), self._v[COMMANDS])
        self._outputs()

    def _model_state(self):
        return self._model.get_state()

    def _restore_model(self, snapshot):
        m = self._coupling()
        m.set_state(snapshot)
        self._model = m
