"""The execution: one object that owns a running co-simulation.

After libcosim's ``execution``: the slaves of a system, the algorithm, observers,
manipulators, per-step hooks and a clock, with ``step()``, ``simulate_until(t)``, state
save/restore of the whole system and ``close()``. Everything that runs the coupled system
(the ``run`` entry point and CLI, the HIL bench, ensembles, calibration) drives one of these
rather than a loop of its own.

>>> with Execution.from_ssp("CraneWind.ssp", step=0.01) as ex:     # doctest: +SKIP
...     rec = MemoryRecorder()
...     ex.add_observer(rec, ["crane.payload.swing.y"], every=5)
...     ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"): lambda t: 0.03}))
...     ex.simulate_until(60.0)
...     snap = ex.save_state()
...     ex.simulate_until(120.0)
...     ex.restore_state(snap)                                   # back at t = 60 s

Clock: ``None`` runs as fast as possible; a clock is a :class:`Clock`: ``start(t0, step)``
(called at initialisation) and ``wait(k)`` (called before step ``k`` is computed: a
real-time pacer sleeps until that frame's deadline there). Hooks: ``fn(execution)`` after
every step (after the observers); a hook returning ``False`` ends the current
:meth:`simulate_until` early, as :meth:`Execution.stop` does (from a hook, another thread or a
signal handler). Algorithm: :class:`~.algorithm.FixedStepJacobi` unless another
:class:`~.algorithm.Algorithm` is given.

Failures: a slave's refusal or error raises :class:`~.slaves.SlaveError` out of
:meth:`step`; the execution stays closable (and ``close()`` always terminates and frees
every FMU and finishes the observers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Protocol, Sequence, runtime_checkable

from .algorithm import Algorithm, FixedStepJacobi
from .manipulators import Stateful
from .observers import Observer
from .slaves import FMUSlave, Slave
from .system import System, load_system

__all__ = ["Execution", "ExecutionState", "Clock", "split_name"]


@runtime_checkable
class Clock(Protocol):
    """Paces an execution (e.g. :class:`crane_cosim.hil.pacer.RealTimePacer`)."""

    def start(self, t0: float, step: float) -> None:
        """Called once, when the execution is initialised (``t0`` s, step ``step`` s)."""

    def wait(self, k: int) -> None:
        """Called before step ``k`` (``[t0 + k h, t0 + (k+1) h]``) is computed."""


def split_name(name: str) -> tuple[str, str]:
    """``"component.variable"`` -> ``("component", "variable")``."""
    comp, _, var = str(name).partition(".")
    if not comp or not var:
        raise ValueError(f"{name!r} must be 'component.variable'")
    return comp, var


def _pairs(columns: Iterable) -> list[tuple[str, str]]:
    return [split_name(c) if isinstance(c, str) else (str(c[0]), str(c[1])) for c in columns]


@dataclass
class ExecutionState:
    """A saved state of the whole system: every slave's state, the algorithm's (step count,
    connected values) and the manipulators' (those that have ``get_state``)."""
    time: float
    algorithm: dict
    slaves: dict[str, object]
    manipulators: list = field(default_factory=list)


class Execution:
    """A co-simulation of ``slaves`` coupled by ``connections`` at a fixed step.

    ``parameters``: ``{slave: {variable: value}}`` set in initialization mode; ``clock``: a
    :class:`Clock` (None: as fast as possible); ``algorithm``: the
    :class:`~.algorithm.Algorithm` that moves the data, given as a factory called
    ``algorithm(slaves, connections, step, start_time, init_iterations)`` (a class such as
    :class:`~.algorithm.FixedStepJacobi`, the default, or a subclass of it) or as an object
    already made for these slaves (its step and start time are then the execution's).
    Use :meth:`from_ssp` to build one from an SSP package.
    """

    def __init__(self, slaves: dict[str, Slave], connections=(), step: float = 0.01,
                 start_time: float = 0.0, *, parameters: dict | None = None,
                 clock: Clock | None = None, init_iterations: int = 10,
                 system: System | None = None, algorithm=None):
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ValueError(f"communication step {step!r} s must be a finite number > 0")
        if not math.isfinite(start_time):
            raise ValueError(f"start time {start_time!r} s must be finite")
        if clock is not None and not isinstance(clock, Clock):
            raise TypeError(f"clock {type(clock).__name__} is not a Clock (it needs "
                            "start(t0, step) and wait(k))")
        self.slaves = dict(slaves)
        self.system = system
        self.parameters = {c: dict(v) for c, v in (parameters or {}).items()}
        if algorithm is None or isinstance(algorithm, type) or not isinstance(algorithm,
                                                                              Algorithm):
            factory = FixedStepJacobi if algorithm is None else algorithm
            if not callable(factory):
                raise TypeError(f"algorithm {factory!r} is neither an Algorithm nor a "
                                "factory of one")
            algorithm = factory(self.slaves, connections, step, start_time, init_iterations)
        if not isinstance(algorithm, Algorithm):
            raise TypeError(f"algorithm {type(algorithm).__name__} is not an Algorithm "
                            "(crane_cosim.engine.algorithm.Algorithm)")
        self.algorithm = algorithm
        self.clock = clock
        self._hooks: list[Callable] = []
        self._initialized = False
        self._closed = False
        self._stop_requested = False
        #: where the slaves go back to at :meth:`close` (an InstancePool), or None
        self.instances = None

    # -- construction from an SSP ------------------------------------------------------------
    @classmethod
    def from_ssp(cls, ssp: str | Path | System, *, step: float | None = None,
                 parameter_set: str | None = None, parameters: dict | None = None,
                 overrides: dict | None = None, start_time: float | None = None,
                 clock: Clock | None = None, logging: bool = True,
                 algorithm=None, instances=None) -> "Execution":
        """Load ``ssp`` (a ``.ssp`` zip, a folder, or a loaded :class:`System`), instantiate
        every component as an FMU slave and take the parameter set ``parameter_set`` (None:
        the SSD's default binding, if any) plus ``overrides``
        (``{"component.variable": value}``). ``step`` defaults to the SSP's fixed step (the
        OSP annotation), else 10 ms; ``start_time`` to the SSD's default experiment.
        ``algorithm``: a factory as in :class:`Execution` (default
        :class:`~.algorithm.FixedStepJacobi`). ``instances``: an
        :class:`~.instances.InstancePool` the FMU instances are taken from (kept ones,
        renewed) and given back to by :meth:`close` (None: new ones, freed at the end)."""
        system = ssp if isinstance(ssp, System) else load_system(ssp)
        slaves: dict[str, FMUSlave] = {}
        try:
            params = system.resolve_parameters(parameter_set, parameters, overrides)
            for name, comp in system.components.items():
                slaves[name] = (FMUSlave(name, comp.fmu, logging=logging) if instances is None
                                else instances.take(name, comp.fmu, logging=logging))
            h = step if step is not None else (system.base_step or 0.01)
            t0 = system.start_time if start_time is None else start_time
            ex = cls(slaves, system.connections, h, t0, parameters=params, clock=clock,
                     system=system, algorithm=algorithm)
            ex.instances = instances
            return ex
        except BaseException:
            for s in slaves.values():
                s.close()
            if not isinstance(ssp, System):
                system.close()
            raise

    # -- what it runs -----------------------------------------------------------------------
    @property
    def step_size(self) -> float:
        return self.algorithm.h

    @property
    def start_time(self) -> float:
        return self.algorithm.t0

    @property
    def time(self) -> float:
        """Simulation time, from the integer step count."""
        return self.algorithm.time

    @property
    def step_count(self) -> int:
        return self.algorithm.k

    def variables(self) -> dict[str, tuple[str, str]]:
        """``"component.variable"`` -> (causality, type) of every slave."""
        return {f"{n}.{v}": ct for n, s in self.slaves.items()
                for v, ct in s.variables().items()}

    @property
    def connections(self) -> list:
        """The :class:`~.system.Connection` s the algorithm moves values along."""
        return list(self.algorithm.connections)

    @property
    def manipulators(self) -> list:
        """The manipulators added, in order (what :meth:`save_state` keeps states of)."""
        return list(self.algorithm.manipulators)

    def connected_inputs(self) -> set[str]:
        """``"component.input"`` of every input a connection writes."""
        return {f"{c.target}.{c.input}" for c in self.algorithm.connections}

    def add_observer(self, observer: Observer, columns: Sequence, every: int = 1) -> None:
        """Sample ``columns`` (``"component.variable"`` names or pairs) at the start and
        every ``every`` steps."""
        self._before_init("observers")
        self.algorithm.add_observer(observer, _pairs(columns), every)

    def add_manipulator(self, manipulator) -> None:
        """Add a source, filter or override (:mod:`.manipulators`); ``TypeError`` for an
        object that declares a capability wrongly or none."""
        self._before_init("manipulators")
        self.algorithm.add_manipulator(manipulator)

    def add_step_hook(self, hook: Callable[["Execution"], object]) -> None:
        """Call ``hook(execution)`` after every step; ``False`` ends :meth:`simulate_until`."""
        self._hooks.append(hook)

    def _before_init(self, what):
        if self._initialized:
            raise RuntimeError(f"{what} are added before the execution is initialized")
        if self._closed:
            raise RuntimeError("the execution is closed")

    # -- running ------------------------------------------------------------------------
    def initialize(self, observe: bool = True) -> None:
        """Initialise every slave with the parameters (done by the first step if not
        called). ``observe=False``: the observers do not start yet (no sample of the start
        time); they start at the :meth:`restore_state` that follows (a resumed run)."""
        if self._closed:
            raise RuntimeError("the execution is closed")
        if self._initialized:
            return
        self._initialized = True
        self.algorithm.initialize(self.parameters, observe=observe)
        if self.clock is not None:
            self.clock.start(self.algorithm.t0, self.algorithm.h)

    def step(self) -> float:
        """One communication step; returns the new time."""
        if not self._initialized:
            self.initialize()
        elif self._closed:
            raise RuntimeError("the execution is closed")
        if self.clock is not None:
            self.clock.wait(self.algorithm.k)
        t = self.algorithm.step()
        for hook in self._hooks:
            if hook(self) is False:
                self._stop_requested = True
        return t

    def stop(self) -> None:
        """End the running :meth:`simulate_until` at the next step boundary (the step under
        way completes, with its observers and hooks). Safe from a step hook, another thread
        or a signal handler (it only sets a flag). Asked while no :meth:`simulate_until`
        runs, it ends the next one before its first step."""
        self._stop_requested = True

    def steps_until(self, t_end: float) -> int:
        """How many steps from now reach ``t_end`` (the last step ends within 1e-9 steps of
        it; a time between grid points is rounded down)."""
        if not math.isfinite(t_end):
            raise ValueError(f"end time {t_end!r} must be finite")
        a = self.algorithm
        n = math.floor((t_end - a.t0) / a.h + 1e-9)
        return max(0, n - a.k)

    def simulate_until(self, t_end: float) -> float:
        """Step until the time reaches ``t_end`` (or a hook or :meth:`stop` says stop);
        returns the time."""
        if self._closed:
            raise RuntimeError("the execution is closed")
        n = self.steps_until(t_end)
        if not self._initialized:
            self.initialize()
        try:
            if self.clock is None and not self._hooks:      # the plain loop, one call a step
                step = self.algorithm.step
                for _ in range(n):
                    if self._stop_requested:
                        break
                    step()
                return self.time
            for _ in range(n):
                if self._stop_requested:
                    break
                self.step()
            return self.time
        finally:
            self._stop_requested = False

    # -- state --------------------------------------------------------------------------
    def save_state(self) -> ExecutionState:
        """The state of the whole system now (the slaves' FMU states are new objects: free
        them with :meth:`free_state` when no longer needed)."""
        if not self._initialized:
            raise RuntimeError("save_state needs an initialized execution")
        mans = [m.get_state() if isinstance(m, Stateful) else None
                for m in self.algorithm.manipulators]
        return ExecutionState(self.time, self.algorithm.get_state(),
                              {n: s.get_state() for n, s in self.slaves.items()}, mans)

    def restore_state(self, state: ExecutionState) -> None:
        """Go to ``state`` (of this execution or of another one of the same system); every
        observer that listens (:class:`~.observers.RestoreListener`) hears
        ``restored(state.time)``. On an execution not yet initialised (a resumed run) the
        slaves are initialised, the state set, and only then do the observers start: they
        see no sample of the start time nor of the restored time, the first is the next
        step's."""
        if self._closed:
            raise RuntimeError("the execution is closed")
        if set(state.slaves) != set(self.slaves):
            raise ValueError(f"the saved state is of other components {sorted(state.slaves)}; "
                             f"this system has {sorted(self.slaves)}")
        if len(state.manipulators) != len(self.algorithm.manipulators):
            raise ValueError("the saved state has another number of manipulators")
        if not self._initialized:
            self.initialize(observe=False)
        self.algorithm.set_state(state.algorithm)
        for n, s in self.slaves.items():
            s.set_state(state.slaves[n])
        for m, ms in zip(self.algorithm.manipulators, state.manipulators):
            if ms is not None and isinstance(m, Stateful):
                m.set_state(ms)
        self.algorithm.restored(self.time)

    def free_state(self, state: ExecutionState) -> None:
        for n, s in self.slaves.items():
            if n in state.slaves:
                s.free_state(state.slaves[n])
        state.slaves = {}

    def serialize_state(self, state: ExecutionState) -> dict[str, bytes]:
        """Each slave's state as bytes (FMI ``fmi2SerializeFMUstate``)."""
        return {n: s.serialize_state(state.slaves[n]) for n, s in self.slaves.items()}

    def deserialize_state(self, time: float, algorithm: dict, slaves: dict[str, bytes],
                          manipulators: list) -> ExecutionState:
        missing = sorted(set(self.slaves) - set(slaves))
        if missing:
            raise ValueError(f"the serialized state has no state of {missing}")
        return ExecutionState(time, algorithm,
                              {n: s.deserialize_state(slaves[n]) for n, s in self.slaves.items()},
                              manipulators)

    # -- the end --------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the observers, terminate and free every slave (or give it back to the
        :attr:`instances` pool), remove unpacked files. Safe to call more than once, and
        after any failure."""
        if self._closed:
            return
        self._closed = True
        errors = []
        try:
            self.algorithm.finish()
        except Exception as e:  # noqa: BLE001 - closing must go on; re-raised below
            errors.append(e)
        for s in self.slaves.values():
            try:
                if self.instances is not None:
                    self.instances.give(s)        # kept for the next run
                else:
                    s.close()
            except Exception as e:  # noqa: BLE001
                errors.append(e)
        if self.system is not None:
            self.system.close()
        if errors:
            raise errors[0]

    def __enter__(self) -> "Execution":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            try:
                self.close()
            except Exception:  # noqa: BLE001 - keep the original exception
                pass
