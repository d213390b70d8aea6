"""The crane and the wind coupled in one process: fixed-step Jacobi at a coupling step
(plain Python, no FMI import; the CraneWind.fmu slave wraps it).

This is the two-component system of ``ssp/SystemStructure.ssd`` (its connections are
:data:`CONNECTIONS`, checked against the SSD by the tests) run exactly as the master's
:class:`~crane_cosim.engine.algorithm.FixedStepJacobi` runs Crane.fmu and Wind.fmu, so that
the outputs are bitwise those of ``crane-cosim run`` on CraneWind.ssp at the same step:

* **Initialisation** (the master's fixed-point propagation of the connections in
  initialization mode): the connected values start at 0.0; up to ``init_iterations``
  times, both components start from the values connected so far (the crane at its static
  equilibrium under the wind, the wind at the start time with the probe heights), and
  their connected outputs are moved to the other's inputs, until no value changes; then
  both start for good from the last values moved, and their outputs are moved once more.
* **One coupling step** ``[t, t + h]`` (:meth:`CraneWindCoupling.step`): the crane steps
  with the drive commands and the wind velocities connected at ``t``, the wind with the
  heights connected at ``t`` (outputs at ``t + h``); then the connected outputs are moved.
  Order does not matter (Jacobi): each component reads only what was moved at ``t``.

Times come from an integer step count (``t = t0 + k h``), as in the master. A refusal of a
component raises :class:`~crane_cosim_fmi.component.Refusal` with the component's name in
front of its reason (``"crane: ..."``, ``"wind: ..."``), the coupled state unchanged.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from crane_cosim_fmi.component import Refusal
from crane_fmu.simulator import OUTPUT_NAMES as CRANE_OUTPUTS
from crane_fmu.simulator import STEP_INPUT_NAMES, CraneSimulator
from wind_fmu.model import OUTPUT_NAMES as WIND_OUTPUTS
from wind_fmu.model import WindModel

__all__ = ["CONNECTIONS", "WIND_INPUTS", "CraneWindCoupling", "steps_in", "INIT_ITERATIONS"]

#: (source component, output, target component, input): the connections of
#: ``ssp/SystemStructure.ssd``, in its order
CONNECTIONS = (
    ("crane", "boom.head.pos.z", "wind", "head.height"),
    ("crane", "payload.pos.z", "wind", "payload.height"),
    ("wind", "head.vel.x", "crane", "wind.head.vel.x"),
    ("wind", "head.vel.y", "crane", "wind.head.vel.y"),
    ("wind", "payload.vel.x", "crane", "wind.payload.vel.x"),
    ("wind", "payload.vel.y", "crane", "wind.payload.vel.y"),
)
#: the wind model's inputs in the order :meth:`WindModel.set_heights` takes them
WIND_INPUTS = ("head.height", "payload.height")
#: the crane's connected inputs: its step inputs after the three drive commands
CRANE_WIND_INPUTS = STEP_INPUT_NAMES[3:]
#: the master's default number of initialization sweeps (FixedStepJacobi.init_iterations)
INIT_ITERATIONS = 10


def _plan():
    """Index lists of the data flow: for the wind's inputs, the crane output feeding each;
    for the crane's wind inputs, the wind output feeding each."""
    src = {(tc, ti): (sc, so) for sc, so, tc, ti in CONNECTIONS}
    to_wind = [CRANE_OUTPUTS.index(src[("wind", i)][1]) for i in WIND_INPUTS]
    to_crane = [WIND_OUTPUTS.index(src[("crane", i)][1]) for i in CRANE_WIND_INPUTS]
    if len(src) != len(to_wind) + len(to_crane):
        raise RuntimeError("CONNECTIONS do not match the components' inputs")
    return to_wind, to_crane


_TO_WIND, _TO_CRANE = _plan()


def steps_in(h: float, step: float) -> int | None:
    """How many coupling steps ``step`` make the communication step ``h`` (None when ``h``
    is not a whole multiple of it, to 1e-9 relative)."""
    n = round(h / step)
    if n < 1 or abs(n * step - h) > 1e-9 * h:
        return None
    return n


def _named(who: str, fn, *args):
    try:
        return fn(*args)
    except Refusal as exc:
        raise Refusal(f"{who}: {exc}") from None


class CraneWindCoupling:
    """The coupled crane and wind at coupling step ``step`` (s).

    ``make_crane()`` -> a fresh :class:`CraneSimulator` (parameters set, not started);
    ``make_wind(head_height, payload_height)`` -> a fresh :class:`WindModel`. After
    :meth:`start`, :attr:`crane` and :attr:`wind` are the running models and
    :attr:`heights` / :attr:`air` the connected values the next step uses.
    """

    def __init__(self, make_crane: Callable[[], CraneSimulator],
                 make_wind: Callable[[float, float], WindModel], step: float,
                 init_iterations: int = INIT_ITERATIONS):
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ValueError(f"coupling step {step!r} s must be a finite number > 0")
        self.make_crane, self.make_wind = make_crane, make_wind
        self.h = float(step)
        self.init_iterations = init_iterations
        self.t0 = 0.0
        self.k = 0                               # coupling steps taken since t0
        self.crane: CraneSimulator | None = None
        self.wind: WindModel | None = None
        self.heights = [0.0, 0.0]                # connected to the wind: head, payload z
        self.air = [0.0, 0.0, 0.0, 0.0]          # connected to the crane: wind velocities
        self.wind_out = (0.0,) * len(WIND_OUTPUTS)

    # -- start ----------------------------------------------------------------------------
    def _start_both(self, t0):
        crane = self.make_crane()
        _named("crane", crane.initialize, self.air, t0)
        wind = _named("wind", self.make_wind, *self.heights)
        out = _named("wind", wind.advance, t0)
        return crane, wind, out

    def _move(self, crane_out, wind_out) -> bool:
        """Move the connected outputs to the inputs; True if a value changed."""
        heights = [crane_out[i] for i in _TO_WIND]
        air = [wind_out[i] for i in _TO_CRANE]
        changed = heights != self.heights or air != self.air
        self.heights, self.air = heights, air
        return changed

    def start(self, t0: float = 0.0) -> None:
        """Initialise both components at ``t0`` as the master does (module docstring)."""
        self.t0, self.k = float(t0), 0
        self.heights, self.air = [0.0, 0.0], [0.0, 0.0, 0.0, 0.0]
        for _ in range(self.init_iterations):
            crane, wind, out = self._start_both(self.t0)
            if not self._move(crane.output_values(), out):
                break
        self.crane, self.wind, self.wind_out = self._start_both(self.t0)
        self._move(self.crane.output_values(), self.wind_out)

    # -- stepping -------------------------------------------------------------------------
    def time_index(self, t: float) -> int | None:
        """The coupling-step count of time ``t`` (None when ``t`` is off the grid)."""
        k = round((t - self.t0) / self.h)
        if abs(self.t0 + k * self.h - t) > 1e-6 * self.h:
            return None
        return k

    def step(self, commands: Sequence[float]) -> None:
        """One coupling step from ``t0 + k h`` with the drive commands ``commands`` (slew,
        luff, hoist rates); the state is unchanged when a component refuses."""
        t = self.t0 + self.k * self.h
        h = self.h
        crane, wind = self.crane, self.wind
        saved = crane.get_state()
        try:
            crane.step(t, h, commands, self.air)
        except Refusal as exc:
            raise Refusal(f"crane: {exc}") from None
        try:
            wind.set_heights(*self.heights)
            wind_out = wind.advance(t + h)
        except Refusal as exc:
            crane.set_state(saved)
            raise Refusal(f"wind: {exc}") from None
        self.wind_out = wind_out
        co = crane.output_values()
        self.heights = [co[i] for i in _TO_WIND]
        self.air = [wind_out[i] for i in _TO_CRANE]
        self.k += 1

    def advance(self, n: int, commands: Sequence[float]) -> None:
        """``n`` coupling steps with the commands held; all or nothing: when a step is
        refused, both components are back where they were before the first."""
        if n == 1:
            self.step(commands)
            return
        snap = self.get_state()
        try:
            for _ in range(n):
                self.step(commands)
        except Refusal:
            self.set_state(snap)
            raise

    # -- state ----------------------------------------------------------------------------
    def get_state(self) -> tuple:
        """A JSON-able snapshot: the step count, both models' states, the connected
        values."""
        return (self.t0, self.k, self.crane.get_state(), tuple(self.wind.get_state()),
                tuple(self.heights), tuple(self.air), tuple(self.wind_out))

    def set_state(self, state: Sequence) -> None:
        """Restore a :meth:`get_state` snapshot (tuples, or lists after JSON)."""
        t0, k, crane_state, wind_state, heights, air, wind_out = state
        crane = self.crane
        if crane is None:
            crane = self.make_crane()
            crane.configure()
        crane.set_state(crane_state)
        wind = self.wind if self.wind is not None else self.make_wind(*heights)
        wind.set_state(wind_state)
        self.crane, self.wind = crane, wind
        self.t0, self.k = float(t0), int(k)
        self.heights, self.air = [float(v) for v in heights], [float(v) for v in air]
        self.wind_out = tuple(float(v) for v in wind_out)
