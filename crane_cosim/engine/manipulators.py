"""Manipulators: what writes, filters or overrides the values of a running system.

A manipulator is any object with one or more of these capabilities (the algorithm looks for
them once, when it plans the data flow, so an unused one costs nothing per step):

* **source** -- ``inputs()`` -> ``[(slave, input), ...]`` and ``values(t, h)`` -> the values of
  those inputs for the step ``[t, t + h]`` (drive profiles, a test bench's commands). An
  input has at most one source, and a connected input none.
* **input filter** -- ``input_filters()`` -> ``[(slave, input), ...]`` and
  ``filter_inputs(t, h, values)`` -> the values actually written, given what the sources and
  connections would write (a stuck drive, a rate clamp, a watchdog's safe stop). Filters of
  the same input chain in the order they were added.
* **output filter** -- ``output_filters()`` -> ``[(slave, output), ...]`` and
  ``filter_outputs(t, values)`` -> what the rest of the system sees at ``t`` instead of what
  the slave computed: connected inputs, observers and the bridge all get the filtered value,
  the slave's own state is untouched (a frozen or noisy sensor, a delayed signal).
* **state** -- ``get_state()`` -> a picklable snapshot and ``set_state(snapshot)``, for
  :meth:`Execution.save_state <crane_cosim.engine.execution.Execution.save_state>` (checkpoint and
  resume must restore a manipulator's position, e.g. a noise generator's).
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

__all__ = ["Manipulator", "InputProfiles"]


class Manipulator(Protocol):
    """The source capability (see the module docstring for the optional others)."""

    def inputs(self) -> list[tuple[str, str]]:
        """(slave, input) pairs this manipulator writes."""

    def values(self, t: float, h: float) -> Sequence[float]:
        """Values for the step ``[t, t + h]``, in :meth:`inputs` order."""


class InputProfiles:
    """Inputs from time functions ``{(slave, input): f(t)}``.

    ``look_ahead`` chooses where a function is sampled for the step ``[t, t + h]``: at
    ``t + h`` (True) or at ``t`` (False, a live source that knows no future). Which is right
    depends on the component: a drive that reaches its command at the end of the step (as
    the crane's does) follows a profile sampled at ``t + h`` along the profile's
    piecewise-linear interpolant with no lag; an input held over the step is sampled at ``t``.
    The scenario that wires the profiles decides.
    """

    def __init__(self, profiles: dict[tuple[str, str], Callable[[float], float]],
                 look_ahead: bool = False):
        self._keys = list(profiles)
        self._fns = [profiles[k] for k in self._keys]
        self.look_ahead = look_ahead

    def inputs(self):
        return list(self._keys)

    def values(self, t, h):
        tt = t + h if self.look_ahead else t
        return [f(tt) for f in self._fns]
