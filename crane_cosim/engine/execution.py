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

Clock: ``None`` runs as fast as possible; a clock is any object with ``start(t0, step)``
(called at initialisation) and ``wait(k)`` (called before step ``k`` is computed: a
real-time pacer sleeps until that frame's deadline there). Hooks: ``fn(execution)`` after
every step (after the observers); a hook returning ``False`` ends the current
:meth:`simulate_until` early.

Failures: a slave's refusal or error raises :class:`~.slaves.SlaveError` out of
:meth:`step`; the execution stays closable (and ``close()`` always terminates and frees
every FMU and finishes the observers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from .algorithm import FixedStepJacobi
from .hints import suggest
from .observers import Observer
from .slaves import FMUSlave, Slave
from .system import System, load_system

__all__ = ["Execution", "ExecutionState", "split_name"]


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

    ``parameters``: ``{slave: {variable: value}}`` set in initialization mode. Use
    :meth:`from_ssp` to build one from an SSP package.
    """

    def __init__(self, slaves: dict[str, Slave], connections=(), step: float = 0.01,
                 start_time: float = 0.0, *, parameters: dict | None = None,
                 clock=None, init_iterations: int = 10, system: System | None = None):
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ValueError(f"communication step {step!r} s must be a finite number > 0")
        if not math.isfinite(start_time):
            raise ValueError(f"start time {start_time!r} s must be finite")
        self.slaves = dict(slaves)
        self.system = system
        self.parameters = {c: dict(v) for c, v in (parameters or {}).items()}
        self.algorithm = FixedStepJacobi(self.slaves, connections, step, start_time,
                                         init_iterations)
        self.clock = clock
        self._hooks: list[Callable] = []
        self._initialized = False
        self._closed = False

    # -- construction from an SSP ------------------------------------------------------------
    @classmethod
    def from_ssp(cls, ssp: str | Path | System, *, step: float | None = None,
                 parameter_set: str | None = None, parameters: dict | None = None,
                 overrides: dict | None = None, start_time: float | None = None,
                 clock=None, logging: bool = True) -> "Execution":
        """Load ``ssp`` (a ``.ssp`` zip, a folder, or a loaded :class:`System`), instantiate
        every component as an FMU slave and take the parameter set ``parameter_set`` (None:
        the SSD's default binding, if any) plus ``overrides``
        (``{"component.variable": value}``). ``step`` defaults to the SSP's fixed step (the
        OSP annotation), else 10 ms; ``start_time`` to the SSD's default experiment."""
        system = ssp if isinstance(ssp, System) else load_system(ssp)
        slaves: dict[str, FMUSlave] = {}
        try:
            if parameters is None:
                parameters = ({c: dict(v) for c, v in system.parameters(parameter_set).items()}
                              if parameter_set is not None or system.default_parameter_set
                              else {})
            params = {c: dict(parameters.get(c, {})) for c in system.components}
            unknown = sorted(set(parameters) - set(system.components))
            if unknown:
                raise KeyError(f"parameters for unknown component(s) {unknown}; valid: "
                               f"{sorted(system.components)}")
            for name, value in (overrides or {}).items():
                comp, var = split_name(name)
                if comp not in params:
                    raise KeyError(f"{name!r}: unknown component {comp!r}; valid: "
                                   f"{sorted(params)}")
                params[comp][var] = value
            for name, comp in system.components.items():
                slaves[name] = FMUSlave(name, comp.fmu, logging=logging)
            for comp, values in params.items():
                known = slaves[comp].variables()
                for var in values:
                    if known.get(var, ("",))[0] != "parameter":
                        names = [n for n, (c, _) in known.items() if c == "parameter"]
                        raise KeyError(
                            f"{comp}.{var} is not a parameter of {comp}"
                            f"{suggest(var, names)} (crane-cosim list variables lists them)")
            h = step if step is not None else (system.base_step or 0.01)
            t0 = system.start_time if start_time is None else start_time
            return cls(slaves, system.connections, h, t0, parameters=params, clock=clock,
                       system=system)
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

    def add_observer(self, observer: Observer, columns: Sequence, every: int = 1) -> None:
        """Sample ``columns`` (``"component.variable"`` names or pairs) at the start and
        every ``every`` steps."""
        self._before_init("observers")
        self.algorithm.add_observer(observer, _pairs(columns), every)

    def add_manipulator(self, manipulator) -> None:
        """Add a source, filter or override (:mod:`.manipulators`)."""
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
    def initialize(self) -> None:
        """Initialise every slave with the parameters (done by the first step if not
        called)."""
        if self._closed:
            raise RuntimeError("the execution is closed")
        if self._initialized:
            return
        self._initialized = True
        self.algorithm.initialize(self.parameters)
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

    def steps_until(self, t_end: float) -> int:
        """How many steps from now reach ``t_end`` (the last step ends within 1e-9 steps of
        it; a time between grid points is rounded down)."""
        if not math.isfinite(t_end):
            raise ValueError(f"end time {t_end!r} must be finite")
        a = self.algorithm
        n = math.floor((t_end - a.t0) / a.h + 1e-9)
        return max(0, n - a.k)

    def simulate_until(self, t_end: float) -> float:
        """Step until the time reaches ``t_end`` (or a hook says stop); returns the time."""
        if self._closed:
            raise RuntimeError("the execution is closed")
        n = self.steps_until(t_end)
        if not self._initialized:
            self.initialize()
        self._stop_requested = False
        if self.clock is None and not self._hooks:      # the plain loop, one call a step
            step = self.algorithm.step
            for _ in range(n):
                step()
            return self.time
        for _ in range(n):
            self.step()
            if self._stop_requested:
                break
        return self.time

    # -- state --------------------------------------------------------------------------
    def save_state(self) -> ExecutionState:
        """The state of the whole system now (the slaves' FMU states are new objects: free
        them with :meth:`free_state` when no longer needed)."""
        if not self._initialized:
            raise RuntimeError("save_state needs an initialized execution")
        mans = [m.get_state() if hasattr(m, "get_state") else None
                for m in self.algorithm.manipulators]
        return ExecutionState(self.time, self.algorithm.get_state(),
                              {n: s.get_state() for n, s in self.slaves.items()}, mans)

    def restore_state(self, state: ExecutionState) -> None:
        """Go back to ``state`` (of this execution or of another one of the same system)."""
        if not self._initialized:
            self.initialize()
        if set(state.slaves) != set(self.slaves):
            raise ValueError(f"the saved state is of other components {sorted(state.slaves)}; "
                             f"this system has {sorted(self.slaves)}")
        if len(state.manipulators) != len(self.algorithm.manipulators):
            raise ValueError("the saved state has another number of manipulators")
        self.algorithm.set_state(state.algorithm)
        for n, s in self.slaves.items():
            s.set_state(state.slaves[n])
        for m, ms in zip(self.algorithm.manipulators, state.manipulators):
            if ms is not None and hasattr(m, "set_state"):
                m.set_state(ms)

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
        """Finish the observers, terminate and free every slave, remove unpacked files.
        Safe to call more than once, and after any failure."""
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
