"""Manipulators: what writes, filters or overrides the values of a running system.

A manipulator is any object with one or more of these capabilities, each a declared
protocol (:class:`typing.Protocol`, runtime-checkable: the algorithm dispatches on them
once, when it plans the data flow, so an unused one costs nothing per step):

* :class:`Source` -- ``inputs()`` -> ``[(slave, input), ...]`` and ``values(t, h)`` -> the
  values of those inputs for the step ``[t, t + h]`` (drive profiles, a test bench's
  commands). An input has at most one source, and a connected input none.
* :class:`InputFilter` -- ``input_filters()`` -> ``[(slave, input), ...]`` and
  ``filter_inputs(t, h, values)`` -> the values actually written, given what the sources and
  connections would write (a stuck drive, a rate clamp, a watchdog's safe stop). Filters of
  the same input chain in the order they were added.
* :class:`OutputFilter` -- ``output_filters()`` -> ``[(slave, output), ...]`` and
  ``filter_outputs(t, values)`` -> what the rest of the system sees at ``t`` instead of what
  the slave computed: connected inputs, observers and the bridge all get the filtered value,
  the slave's own state is untouched (a frozen or noisy sensor, a delayed signal).
* :class:`Stateful` -- ``get_state()`` -> a picklable snapshot and ``set_state(snapshot)``,
  for :meth:`Execution.save_state <crane_cosim.engine.execution.Execution.save_state>`
  (checkpoint and resume must restore a manipulator's position, e.g. a noise generator's).
* :class:`Identified` -- ``identity()`` -> a JSON value a checkpoint compares on resume
  (default: the class name).

A capability is declared whole or not at all: an object with one of a capability's methods
but not the other (``inputs`` without ``values``), or with a method that is not callable, is
refused by :func:`capabilities` (``TypeError`` naming what is missing) when it is added, as
is an object with no capability.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence, runtime_checkable

__all__ = ["Manipulator", "Source", "InputFilter", "OutputFilter", "Stateful", "Identified",
           "capabilities", "InputProfiles"]


@runtime_checkable
class Source(Protocol):
    """Writes inputs: the source capability."""

    def inputs(self) -> list[tuple[str, str]]:
        """(slave, input) pairs this manipulator writes."""

    def values(self, t: float, h: float) -> Sequence[float]:
        """Values for the step ``[t, t + h]``, in :meth:`inputs` order."""


#: the name the engine used before the capabilities were split (a source)
Manipulator = Source


@runtime_checkable
class InputFilter(Protocol):
    """Changes what is written to inputs."""

    def input_filters(self) -> list[tuple[str, str]]:
        """(slave, input) pairs this manipulator filters."""

    def filter_inputs(self, t: float, h: float, values: Sequence[float]) -> Sequence[float]:
        """The values written for the step ``[t, t + h]``, given ``values`` (in
        :meth:`input_filters` order) that sources and connections would write."""


@runtime_checkable
class OutputFilter(Protocol):
    """Changes what the system sees of outputs."""

    def output_filters(self) -> list[tuple[str, str]]:
        """(slave, output) pairs this manipulator filters."""

    def filter_outputs(self, t: float, values: Sequence[float]) -> Sequence[float]:
        """What the system sees at ``t`` of the outputs computed (``values``)."""


@runtime_checkable
class Stateful(Protocol):
    """Has a position that save/restore of the execution must keep."""

    def get_state(self) -> object:
        """A picklable (for checkpoints: JSON-able) snapshot."""

    def set_state(self, state: object) -> None:
        """Go back to a snapshot of :meth:`get_state`."""


@runtime_checkable
class Identified(Protocol):
    """Says what a checkpoint must find again on resume."""

    def identity(self) -> object:
        """A JSON value (compared on resume)."""


#: capability name -> (protocol, its methods)
_CAPABILITIES = {"source": (Source, ("inputs", "values")),
                 "input_filter": (InputFilter, ("input_filters", "filter_inputs")),
                 "output_filter": (OutputFilter, ("output_filters", "filter_outputs")),
                 "state": (Stateful, ("get_state", "set_state")),
                 "identity": (Identified, ("identity",))}
_ACTING = ("source", "input_filter", "output_filter")


def capabilities(m) -> frozenset[str]:
    """The capabilities ``m`` declares (``"source"``, ``"input_filter"``,
    ``"output_filter"``, ``"state"``, ``"identity"``); ``TypeError`` for one declared in part
    or with a method that is not callable, or for an object that neither writes, filters
    inputs nor filters outputs."""
    found = set()
    for cap, (_proto, methods) in _CAPABILITIES.items():
        present = [n for n in methods if hasattr(m, n)]
        if not present:
            continue
        bad = [n for n in present if not callable(getattr(m, n))]
        missing = [n for n in methods if n not in present]
        if bad or missing:
            why = (f"{', '.join(bad)} not callable" if bad else
                   f"has {', '.join(present)} but no {', '.join(missing)}")
            raise TypeError(f"manipulator {type(m).__name__} declares the {cap.replace('_', ' ')} "
                            f"capability wrongly ({why}); see crane_cosim.engine.manipulators")
        found.add(cap)
    if not found & set(_ACTING):
        raise TypeError(f"{type(m).__name__} is not a manipulator: it has none of "
                        "inputs/values, input_filters/filter_inputs, "
                        "output_filters/filter_outputs")
    return frozenset(found)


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
