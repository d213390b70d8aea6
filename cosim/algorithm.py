"""Fixed-step co-simulation algorithm (Jacobi), with manipulators and observers.

Initialisation. Every slave is set up at the start time and enters initialization mode; its
parameters are set; then the connections are propagated (outputs read in initialization
mode, written to the connected inputs) until no value changes (at most
``init_iterations`` sweeps, so a cycle like crane heights -> wind -> crane loads converges to
a consistent start); then every slave exits initialization mode and the connections are
propagated once more. Our FMUs compute their outputs in initialization mode from what was set,
which is what makes this meaningful.

Stepping: Jacobi. At ``t_k = t0 + k h`` (time from the integer step count ``k``) the
manipulators write the slaves' non-connected inputs (the drive commands), then every slave
steps ``[t_k, t_k + h]`` with the inputs it has (connected values from ``t_k``), then the
connected outputs at ``t_k + h`` are moved to the inputs. Why Jacobi: the coupling here is
weak and slow (heights move by millimetres; the wind changes over T_v ~ 100 s), so the
one-step lag costs nothing measurable (the tests compare against the monolithic solution),
every slave can step concurrently (room for the distributed and real-time engines ahead),
and it is libcosim's fixed-step algorithm too, so the two engines agree closely.

Per step and slave the algorithm makes one ``set_reals``, one ``step`` and, if the slave
feeds a connection, one ``get_reals``: the fewest FMI calls the data flow allows.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

from .slaves import Slave

__all__ = ["FixedStepJacobi", "Manipulator", "Observer", "InputProfiles"]


class Manipulator(Protocol):
    def inputs(self) -> list[tuple[str, str]]:
        """(slave, input) pairs this manipulator writes."""

    def values(self, t: float, h: float) -> Sequence[float]:
        """Values for the step ``[t, t + h]``, in :meth:`inputs` order."""


class Observer(Protocol):
    def start(self, columns: list[str]) -> None: ...
    def sample(self, t: float, row: Sequence[float]) -> None: ...
    def finish(self) -> None: ...


class InputProfiles:
    """Drive inputs from profiles ``{(slave, input): rate(t)}``.

    The crane's drive reaches a command at the end of the step, so for the step
    ``[t, t + h]`` a profile is sampled at ``t + h``: the drive then follows the profile's
    piecewise-linear interpolant (second-order in ``h``), with no lag. A live source (an
    operator, a test bench) has no look-ahead and gives the value it has at ``t``.
    """

    def __init__(self, profiles: dict[tuple[str, str], Callable[[float], float]],
                 look_ahead: bool = True):
        self._keys = list(profiles)
        self._fns = [profiles[k] for k in self._keys]
        self.look_ahead = look_ahead

    def inputs(self):
        return list(self._keys)

    def values(self, t, h):
        tt = t + h if self.look_ahead else t
        return [f(tt) for f in self._fns]


class FixedStepJacobi:
    """Step ``slaves`` (name -> Slave) coupled by ``connections`` at a fixed step ``h``."""

    def __init__(self, slaves: dict[str, Slave], connections, step: float,
                 start_time: float = 0.0, init_iterations: int = 10):
        if not step > 0:
            raise ValueError(f"communication step {step!r} must be > 0")
        self.slaves = slaves
        self.connections = list(connections)
        self.h = float(step)
        self.t0 = float(start_time)
        self.init_iterations = init_iterations
        self.manipulators: list[Manipulator] = []
        self.observers: list[tuple[Observer, int, list[tuple[str, str]]]] = []
        self._obs: list = []
        self.k = 0

    # -- set-up -------------------------------------------------------------------------
    def add_manipulator(self, m: Manipulator) -> None:
        self.manipulators.append(m)

    def add_observer(self, obs: Observer, columns: list[tuple[str, str]], every: int = 1):
        """Sample ``columns`` ((slave, variable) pairs) every ``every`` steps (and at t0)."""
        for s, v in columns:
            self._slave(s).refs([v])                      # fail early on unknown names
        self.observers.append((obs, max(1, int(every)), list(columns)))

    def _slave(self, name):
        try:
            return self.slaves[name]
        except KeyError:
            raise KeyError(f"unknown component {name!r}; valid: {sorted(self.slaves)}") from None

    def _plan(self):
        """Index the data flow: one input buffer per slave, where every source output and
        manipulator value lands."""
        self._in_names = {n: [] for n in self.slaves}
        for c in self.connections:
            if c.input in self._in_names[c.target]:
                raise ValueError(f"{c.target}.{c.input} is connected more than once")
            self._in_names[c.target].append(c.input)
        self._man_slots = []
        for m in self.manipulators:
            slots = []
            for s, v in m.inputs():
                self._slave(s)
                names = self._in_names[s]
                if v in names:
                    raise ValueError(f"{s}.{v} is both connected and manipulated")
                names.append(v)
                slots.append((s, len(names) - 1))
            self._man_slots.append(slots)
        self._in_refs = {n: self.slaves[n].refs(v) for n, v in self._in_names.items() if v}
        self._in_buf = {n: [0.0] * len(v) for n, v in self._in_names.items() if v}
        self._out = []                      # (slave, refs, [(target, slot)])
        by_source: dict[str, list] = {}
        for c in self.connections:
            slot = self._in_names[c.target].index(c.input)
            by_source.setdefault(c.source, []).append((c.output, c.target, slot))
        for src, items in by_source.items():
            refs = self.slaves[src].refs([o for o, _, _ in items])
            self._out.append((self.slaves[src], refs, [(t, s) for _, t, s in items]))
        self._obs = []
        plans = {}
        for obs, every, cols in self.observers:
            key = tuple(cols)
            if key not in plans:
                groups: dict[str, list] = {}
                for i, (s, v) in enumerate(cols):
                    groups.setdefault(s, []).append((i, v))
                plans[key] = [(self.slaves[s], self.slaves[s].refs([v for _, v in g]),
                               [i for i, _ in g]) for s, g in groups.items()]
            self._obs.append((obs, every, plans[key], [f"{s}.{v}" for s, v in cols]))

    def _transfer(self) -> bool:
        """Move every connected output to its input buffer; True if a value changed."""
        changed = False
        buf = self._in_buf
        for slave, refs, dests in self._out:
            vals = slave.get_reals(refs)
            for v, (tgt, slot) in zip(vals, dests):
                b = buf[tgt]
                if b[slot] != v:
                    b[slot] = v
                    changed = True
        return changed

    def _push_inputs(self):
        for name, refs in self._in_refs.items():
            self.slaves[name].set_reals(refs, self._in_buf[name])

    def _apply_manipulators(self, t):
        for m, slots in zip(self.manipulators, self._man_slots):
            for v, (s, slot) in zip(m.values(t, self.h), slots):
                self._in_buf[s][slot] = v

    def _observe(self, t):
        rows = {}                      # observers of the same columns share one read
        for obs, every, plan, cols in self._obs:
            if self.k % every:
                continue
            key = id(plan)
            row = rows.get(key)
            if row is None:
                row = [0.0] * len(cols)
                for slave, refs, idx in plan:
                    for i, v in zip(idx, slave.get_reals(refs)):
                        row[i] = v
                rows[key] = row
            obs.sample(t, row)

    def initialize(self, parameters: dict[str, dict] | None = None) -> None:
        """Set up, set ``parameters`` ({slave: {variable: value}}), propagate, initialise."""
        parameters = parameters or {}
        unknown = sorted(set(parameters) - set(self.slaves))
        if unknown:
            raise KeyError(f"parameters for unknown component(s) {unknown}; valid: "
                           f"{sorted(self.slaves)}")
        self._plan()
        for name, s in self.slaves.items():
            s.setup(self.t0)
            s.enter_initialization()
            s.set_parameters(parameters.get(name, {}))
        self._apply_manipulators(self.t0 - self.h)       # commands in force at t0
        self._push_inputs()
        for _ in range(self.init_iterations):
            if not self._transfer():
                break
            self._push_inputs()
        for s in self.slaves.values():
            s.exit_initialization()
        self._transfer()
        self.k = 0
        for obs, _, _, cols in self._obs:
            obs.start(cols)
        self._observe(self.t0)

    # -- stepping -----------------------------------------------------------------------
    def step(self) -> float:
        """One communication step; returns the new time."""
        t = self.t0 + self.k * self.h
        self._apply_manipulators(t)
        self._push_inputs()
        h = self.h
        for s in self.slaves.values():
            s.step(t, h)
        self._transfer()
        self.k += 1
        t1 = self.t0 + self.k * h
        self._observe(t1)
        return t1

    @property
    def time(self) -> float:
        return self.t0 + self.k * self.h

    def finish(self) -> None:
        """Finish every observer added (also when initialisation never completed)."""
        for obs, _, _ in self.observers:
            obs.finish()
