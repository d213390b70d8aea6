"""Fixed-step co-simulation algorithm (Jacobi): the data flow between slaves, manipulators and
observers. It knows no component by name: what it moves is given by the connections, the
manipulators (:mod:`.manipulators`) and the observers (:mod:`.observers`).

Initialisation. Every slave is set up at the start time and enters initialization mode; its
parameters are set; then the connections are propagated (outputs read in initialization
mode, written to the connected inputs) until no value changes (at most
``init_iterations`` sweeps, so a cycle like crane heights -> wind -> crane loads converges to
a consistent start); then every slave exits initialization mode and the connections are
propagated once more. FMUs that compute their outputs in initialization mode from what was
set (ours do) make this meaningful.

Stepping: Jacobi. At ``t_k = t0 + k h`` (time from the integer step count ``k``) the
manipulators' sources write the slaves' non-connected inputs, input filters see what is
about to be written, then every slave steps ``[t_k, t_k + h]`` with the inputs it has
(connected values from ``t_k``), then the connected outputs at ``t_k + h`` (through the
output filters) are moved to the inputs and the observers sample. Why Jacobi: it lets every
slave step concurrently (distributed and real-time engines), its result does not depend on
the order of the slaves, and it is libcosim's fixed-step algorithm too, so the two engines
agree closely; for weakly coupled systems such as the crane and its wind the one-step lag
costs nothing measurable (the tests compare against the monolithic solution).

Per step and slave the algorithm makes one ``set_reals``, one ``step`` and, if the slave
feeds a connection, one ``get_reals``: the fewest FMI calls the data flow allows.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

from .manipulators import capabilities
from .observers import Observer, RestoreListener
from .slaves import Slave

__all__ = ["Algorithm", "FixedStepJacobi"]


@runtime_checkable
class Algorithm(Protocol):
    """What :class:`~.execution.Execution` drives (after libcosim's ``algorithm``): made for
    the execution's slaves and connections, it owns the data flow and the step count.
    :class:`FixedStepJacobi` is the one the engine has; an execution takes any object of
    this shape (``Execution(..., algorithm=...)``).

    Attributes: ``h`` (communication step, s), ``t0`` (start time, s), ``k`` (steps taken),
    ``time`` (``t0 + k h``), ``connections`` and ``manipulators`` (as added)."""

    h: float
    t0: float
    k: int
    connections: list
    manipulators: list

    @property
    def time(self) -> float: ...
    def add_manipulator(self, m) -> None: ...
    def add_observer(self, obs: Observer, columns: Sequence[tuple[str, str]],
                     every: int = 1) -> None: ...
    def initialize(self, parameters: dict | None = None, observe: bool = True) -> None:
        """Set up and initialise the slaves; ``observe``: start the observers and give them
        the first sample (False: they start at :meth:`restored`)."""
    def step(self) -> float: ...
    def get_state(self) -> dict: ...
    def set_state(self, state: dict) -> None: ...
    def restored(self, t: float) -> None:
        """The state was set to time ``t``: start observers not yet started; tell those that
        listen (:class:`~.observers.RestoreListener`)."""
    def finish(self) -> None: ...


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
        self.manipulators: list = []
        self._caps: list[frozenset] = []
        self._started = False
        self.observers: list[tuple[Observer, int, list[tuple[str, str]]]] = []
        self._obs: list = []
        self._moves = None
        self._fast = None
        self._planned = False
        self.k = 0

    # -- set-up -------------------------------------------------------------------------
    def add_manipulator(self, m) -> None:
        """Add a manipulator (its capabilities are checked now: ``TypeError``)."""
        if self._planned:
            raise RuntimeError("manipulators are added before initialization")
        self._caps.append(capabilities(m))
        self.manipulators.append(m)

    def add_observer(self, obs: Observer, columns: list[tuple[str, str]], every: int = 1):
        """Sample ``columns`` ((slave, variable) pairs) every ``every`` steps (and at t0)."""
        if self._planned:
            raise RuntimeError("observers are added before initialization")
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
        manipulator value lands; the filters' slots; the observers' reads."""
        self._in_names = {n: [] for n in self.slaves}
        for c in self.connections:
            self._slave(c.source)
            self._slave(c.target)
            if c.input in self._in_names[c.target]:
                raise ValueError(f"{c.target}.{c.input} is connected more than once")
            self._in_names[c.target].append(c.input)
        self._man_slots = []
        for m, caps in zip(self.manipulators, self._caps):
            if "source" not in caps:
                continue
            slots = []
            for s, v in m.inputs():
                self._slave(s)
                names = self._in_names[s]
                if v in names:
                    raise ValueError(f"{s}.{v} is both connected and manipulated"
                                     if any(c.target == s and c.input == v
                                            for c in self.connections)
                                     else f"{s}.{v} has more than one source manipulator")
                names.append(v)
                slots.append((s, len(names) - 1))
            self._man_slots.append((m, slots))
        # input filters: on inputs that have a source (connection or manipulator) or on
        # inputs of their own (written only by the filter, starting from 0.0)
        self._in_filters = []
        for m, caps in zip(self.manipulators, self._caps):
            if "input_filter" not in caps:
                continue
            slots = []
            for s, v in m.input_filters():
                self._slave(s)
                names = self._in_names[s]
                if v not in names:
                    names.append(v)
                slots.append((s, names.index(v)))
            self._in_filters.append((m, slots))
        self._in_refs = {n: self.slaves[n].refs(v) for n, v in self._in_names.items() if v}
        self._in_buf = {n: [0.0] * len(v) for n, v in self._in_names.items() if v}
        # output filters: (slave, output) -> slot in self._ovals (what the system sees)
        self._out_filters = []
        self._ofilt_index: dict[tuple[str, str], int] = {}
        by_slave: dict[str, list[str]] = {}
        for m, caps in zip(self.manipulators, self._caps):
            if "output_filter" not in caps:
                continue
            idx = []
            for s, v in m.output_filters():
                self._slave(s).refs([v])
                key = (s, v)
                if key not in self._ofilt_index:
                    self._ofilt_index[key] = len(self._ofilt_index)
                    by_slave.setdefault(s, []).append(v)
                idx.append(self._ofilt_index[key])
            self._out_filters.append((m, idx))
        self._ovals = [0.0] * len(self._ofilt_index)
        self._ofilt_reads = [(self.slaves[s], self.slaves[s].refs(vs),
                              [self._ofilt_index[(s, v)] for v in vs])
                             for s, vs in by_slave.items()]
        self._out = []                      # (slave, refs, [(target, slot, filter slot)])
        by_source: dict[str, list] = {}
        for c in self.connections:
            slot = self._in_names[c.target].index(c.input)
            by_source.setdefault(c.source, []).append((c.output, c.target, slot))
        self._out_names = {}
        for src, items in by_source.items():
            refs = self.slaves[src].refs([o for o, _, _ in items])
            self._out_names[id(self.slaves[src])] = [o for o, _, _ in items]
            self._out.append((self.slaves[src], refs,
                              [(t, s, self._ofilt_index.get((src, o))) for o, t, s in items]))
        self._obs = []
        plans = {}
        for obs, every, cols in self.observers:
            key = tuple(cols)
            if key not in plans:
                groups: dict[str, list] = {}
                for i, (s, v) in enumerate(cols):
                    groups.setdefault(s, []).append((i, v))
                plans[key] = ([(self.slaves[s], self.slaves[s].refs([v for _, v in g]),
                                [i for i, _ in g], [v for _, v in g], [None])
                               for s, g in groups.items()],
                              [(i, self._ofilt_index[c]) for i, c in enumerate(cols)
                               if c in self._ofilt_index])
            self._obs.append((obs, every, plans[key], [f"{s}.{v}" for s, v in cols]))
        self._plan_moves()
        self._planned = True

    def _plan_moves(self):
        """The stepping path's data movement (no change detection there: the values are
        those :meth:`_transfer` moves; without input filters the manipulators' writes, the
        pushes and the steps of :meth:`step` come from lists made here): per source one
        read, its values going to runs of consecutive slots of one target by slice
        assignment; the columns of an observer
        that samples every step, from the same slave, ride on that read (one FMI call
        instead of two; the observer then takes them instead of reading). With output
        filters: None (the general path)."""
        self._moves = None
        self._fast = None
        if not self._in_filters:
            self._fast = ([(m.values, [(self._in_buf[s], slot) for s, slot in slots])
                           for m, slots in self._man_slots],
                          [(self.slaves[n].set_reals, refs, self._in_buf[n])
                           for n, refs in self._in_refs.items()],
                          [s.step for s in self.slaves.values()])
        if self._out_filters:
            return
        every_step = {}                          # slave -> the first every-step read group
        for _o, every, (reads, _), _ in self._obs:
            if every == 1:
                for group in reads:
                    every_step.setdefault(id(group[0]), group)
        moves = []
        for slave, refs, dests in self._out:
            runs = []
            for i, (tgt, slot, _) in enumerate(dests):
                last = runs[-1] if runs else None
                if last and last[0] is self._in_buf[tgt] and i == last[1] + last[3] \
                        and slot == last[2] + last[3]:
                    last[3] += 1
                else:
                    runs.append([self._in_buf[tgt], i, slot, 1])
            group = every_step.pop(id(slave), None)
            ride = None
            if group is not None:
                names = [self._out_names[id(slave)][i] for i in range(len(dests))]
                refs = slave.refs(names + group[3])
                ride = (len(dests), group[4])
            moves.append((slave.get_reals, refs,
                          [(b, i, i + n, slot, slot + n) for b, i, slot, n in runs], ride))
        self._moves = moves

    def _filter_outputs(self, t):
        """What the system sees of the filtered outputs at ``t``."""
        if not self._out_filters:
            return
        ov = self._ovals
        for slave, refs, idx in self._ofilt_reads:
            for i, v in zip(idx, slave.get_reals(refs)):
                ov[i] = v
        for m, idx in self._out_filters:
            for i, v in zip(idx, m.filter_outputs(t, [ov[i] for i in idx])):
                ov[i] = float(v)

    def _transfer(self) -> bool:
        """Move every connected output to its input buffer; True if a value changed."""
        changed = False
        buf = self._in_buf
        ov = self._ovals
        for slave, refs, dests in self._out:
            vals = slave.get_reals(refs)
            for v, (tgt, slot, f) in zip(vals, dests):
                if f is not None:
                    v = ov[f]
                b = buf[tgt]
                if b[slot] != v:
                    b[slot] = v
                    changed = True
        return changed

    def _push_inputs(self, t):
        buf = self._in_buf
        if self._in_filters:
            # filters see (and change) a copy: the buffers keep what sources and connections
            # gave, so a filter that ends restores the true values at once
            buf = {n: list(b) for n, b in buf.items()}
            for m, slots in self._in_filters:
                vals = m.filter_inputs(t, self.h, [buf[s][i] for s, i in slots])
                for v, (s, i) in zip(vals, slots):
                    buf[s][i] = float(v)
        for name, refs in self._in_refs.items():
            self.slaves[name].set_reals(refs, buf[name])

    def _apply_manipulators(self, t):
        for m, slots in self._man_slots:
            for v, (s, slot) in zip(m.values(t, self.h), slots):
                self._in_buf[s][slot] = v

    def _observe(self, t):
        rows = {}                      # observers of the same columns share one read
        ov = self._ovals
        for obs, every, plan, cols in self._obs:
            if self.k % every:
                continue
            key = id(plan)
            row = rows.get(key)
            if row is None:
                reads, filtered = plan
                if len(reads) == 1 and not filtered and reads[0][4][0] is not None \
                        and len(reads[0][2]) == len(cols):
                    # one slave's columns, in order, read with the step's transfer
                    row = reads[0][4][0]
                    reads[0][4][0] = None
                    rows[key] = row
                    obs.sample(t, row)
                    continue
                row = [0.0] * len(cols)
                for slave, refs, idx, _, held in reads:
                    vals = held[0]
                    if vals is None:
                        vals = slave.get_reals(refs)
                    else:
                        held[0] = None                # read with the step's transfer
                    for i, v in zip(idx, vals):
                        row[i] = v
                for i, f in filtered:
                    row[i] = ov[f]
                rows[key] = row
            obs.sample(t, row)

    def initialize(self, parameters: dict[str, dict] | None = None,
                   observe: bool = True) -> None:
        """Set up, set ``parameters`` ({slave: {variable: value}}), propagate, initialise;
        ``observe``: start the observers and give them the start time's sample (False:
        they start at :meth:`restored`, a run resumed from a saved state)."""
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
        self._push_inputs(self.t0 - self.h)
        for _ in range(self.init_iterations):
            self._filter_outputs(self.t0)
            if not self._transfer():
                break
            self._push_inputs(self.t0 - self.h)
        for s in self.slaves.values():
            s.exit_initialization()
        self._filter_outputs(self.t0)
        self._transfer()
        self.k = 0
        if observe:
            self._start_observers()
            self._observe(self.t0)

    def _start_observers(self):
        self._started = True
        for obs, _, _, cols in self._obs:
            obs.start(cols)

    def restored(self, t: float) -> None:
        """The state was set to time ``t`` (:meth:`set_state`): observers not yet started
        start (no sample: the next is the next step's), every
        :class:`~.observers.RestoreListener` hears ``restored(t)``."""
        if not self._started:
            self._start_observers()
        for obs, _, _, _ in self._obs:
            if isinstance(obs, RestoreListener):
                obs.restored(t)

    # -- stepping -----------------------------------------------------------------------
    def step(self) -> float:
        """One communication step; returns the new time."""
        h = self.h
        t = self.t0 + self.k * h
        fast = self._fast
        if fast is not None:                  # no input filter: the same writes, unrolled
            sources, pushes, steppers = fast
            for values, slots in sources:
                for v, (b, slot) in zip(values(t, h), slots):
                    b[slot] = v
            for set_reals, refs, b in pushes:
                set_reals(refs, b)
            for step in steppers:
                step(t, h)
        else:
            self._apply_manipulators(t)
            self._push_inputs(t)
            for s in self.slaves.values():
                s.step(t, h)
        t1 = self.t0 + (self.k + 1) * h
        if self._moves is not None:
            for get, refs, runs, ride in self._moves:
                vals = get(refs)
                for b, i0, i1, s0, s1 in runs:
                    b[s0:s1] = vals[i0:i1]
                if ride is not None:
                    ride[1][0] = vals[ride[0]:]       # what the observer reads next
        else:
            if self._out_filters:
                self._filter_outputs(t1)
            self._transfer()
        self.k += 1
        if not self._started:                 # initialised with observe=False, not restored
            self._start_observers()
        self._observe(t1)
        return t1

    @property
    def time(self) -> float:
        return self.t0 + self.k * self.h

    # -- state ---------------------------------------------------------------------------
    def get_state(self) -> dict:
        """The algorithm's own state: the step count, the input buffers (the connected values
        the next step uses) and the filtered outputs."""
        return {"k": self.k, "inputs": {n: list(b) for n, b in self._in_buf.items()},
                "filtered": list(self._ovals)}

    def set_state(self, state: dict) -> None:
        if set(state["inputs"]) != set(self._in_buf) or any(
                len(state["inputs"][n]) != len(b) for n, b in self._in_buf.items()):
            raise ValueError("the saved state is of another system (its inputs differ)")
        self.k = int(state["k"])
        for n, b in state["inputs"].items():
            self._in_buf[n][:] = [float(v) for v in b]
        self._ovals[:] = [float(v) for v in state["filtered"]]

    def finish(self) -> None:
        """Finish every observer added (also when initialisation never completed)."""
        for obs, _, _ in self.observers:
            obs.finish()
