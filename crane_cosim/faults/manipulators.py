"""Every fault kind as a manipulator of :class:`crane_cosim.engine.Execution`.

Capabilities used (see :mod:`crane_cosim.engine.manipulators`):

===========  =================  ==========================================================
kind         capability         what it does while active (``start <= t < end``)
===========  =================  ==========================================================
freeze       output filter      the target holds the value it had at the first active time
offset       output filter      ``value`` is added to the target
noise        output filter      ``sigma * N(0, 1)`` is added, one draw per time (a seeded
                                PCG64 generator, drawn only while active)
delay        output filter      the target reaches the outside ``frames`` frames (steps)
                                late (its history is kept from the start, so the first
                                delayed value is the one ``frames`` steps before ``start``)
gust         input filter       ``speed * ramp(t) * (cos d, sin d)`` is added to the crane's
                                wind inputs at head and payload (``crane.wind.*.vel.x/y``,
                                what the wind component delivers); ``ramp`` rises linearly
                                over ``rise`` s after ``start`` and falls over ``rise`` s
                                before ``end``; sampled at the step start
drive-stuck  input filter (+    the command becomes the drive's rate at fault start (read
             a pass-through     through a pass-through filter of the rate output): the
             output filter)     drive ignores its command and holds its rate
drive-limit  input filter       the command is clamped to ``[-max, max]``
drop         input filter       (``target = "commands"``) on a dropped frame every command
                                input keeps the value delivered at the previous frame;
                                ``target = "states"`` belongs to the HIL bench (its state
                                datagrams): ``run`` refuses it
===========  =================  ==========================================================

Output filters change what observers record and what connected components receive; the
component's own state is untouched. A frame is a communication step; the drop decision for
frame ``round(t / h)`` is :meth:`DropDecision.drops`, a pure function of seed and frame (the
bench uses the same object on its datagrams).

Every manipulator has ``get_state``/``set_state`` (JSON-able) for checkpoints and
``identity()`` (the fault's entry) for the checkpoint's check of options.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

from ..engine.execution import split_name
from .schedule import Fault, FaultError, FaultSchedule, check_converted

__all__ = ["FreezeFault", "OffsetFault", "NoiseFault", "DelayFault", "GustFault",
           "DriveStuckFault", "DriveLimitFault", "DropCommandsFault", "DropDecision",
           "build_manipulators", "system_interface", "GUST_INPUTS", "DRIVE_RATES"]

#: the crane's wind inputs (x, y) at the boom head and at the payload, which a gust adds to
GUST_INPUTS = (("crane.wind.head.vel.x", "crane.wind.head.vel.y"),
               ("crane.wind.payload.vel.x", "crane.wind.payload.vel.y"))
#: drive command -> the drive's rate output (a command ``x.cmd`` not listed: output ``x``)
DRIVE_RATES = {"crane.slew.rate.cmd": "crane.slew.rate",
               "crane.luff.rate.cmd": "crane.luff.rate",
               "crane.hoist.rate.cmd": "crane.rope.rate"}


class DropDecision:
    """Which frames are lost: ``drops(frame)`` is True for a ``fraction`` of the frames,
    decided by a hash of ``(seed, frame)`` (BLAKE2b): reproducible, independent of the order
    or number of calls, nothing to checkpoint."""

    def __init__(self, fraction: float, seed: int = 0):
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"drop fraction {fraction!r} must be in 0..1")
        self.fraction = float(fraction)
        self.seed = int(seed)
        self._limit = int(self.fraction * 2.0**64)

    def drops(self, frame: int) -> bool:
        if self.fraction >= 1.0:
            return True
        d = hashlib.blake2b(f"{self.seed}:{int(frame)}".encode(), digest_size=8).digest()
        return int.from_bytes(d, "big") < self._limit


class _Fault:
    """Common part: the entry, its identity and an empty state."""

    def __init__(self, fault: Fault):
        self.fault = fault
        self.name = fault.name

    def identity(self) -> dict:
        return {"manipulator": type(self).__name__, **self.fault.spec()}

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.fault.spec()})"


class _OutputFault(_Fault):
    def output_filters(self):
        return [split_name(self.fault.target)]


class FreezeFault(_OutputFault):
    def __init__(self, fault):
        super().__init__(fault)
        self._held = None          # the value held, from time self._since
        self._since = None

    def filter_outputs(self, t, values):
        if not self.fault.active(t):
            self._held = self._since = None
            return values
        if self._held is None or t == self._since:     # (initialization repeats t0)
            self._held, self._since = [float(v) for v in values], t
        return self._held

    def get_state(self):
        return {"held": self._held, "since": self._since}

    def set_state(self, state):
        self._held, self._since = state["held"], state["since"]


class OffsetFault(_OutputFault):
    def filter_outputs(self, t, values):
        if not self.fault.active(t):
            return values
        return [v + self.fault.params["value"] for v in values]


class NoiseFault(_OutputFault):
    def __init__(self, fault):
        import numpy as np

        super().__init__(fault)
        self._rng = np.random.Generator(np.random.PCG64(fault.params["seed"]))
        self._t = None
        self._n = 0.0

    def filter_outputs(self, t, values):
        if not self.fault.active(t):
            return values
        if t != self._t:                               # one draw per time
            self._n, self._t = float(self._rng.standard_normal()), t
        return [v + self.fault.params["sigma"] * self._n for v in values]

    def get_state(self):
        return {"rng": self._rng.bit_generator.state, "t": self._t, "n": self._n}

    def set_state(self, state):
        self._rng.bit_generator.state = state["rng"]
        self._t, self._n = state["t"], state["n"]


class DelayFault(_OutputFault):
    def __init__(self, fault):
        super().__init__(fault)
        self._hist: list = []      # [[t, value], ...], the last frames + 1 times

    def filter_outputs(self, t, values):
        h = self._hist
        v = float(values[0])
        if h and h[-1][0] == t:                        # the same time again (initialization)
            h[-1][1] = v
        else:
            h.append([t, v])
            if len(h) > self.fault.params["frames"] + 1:
                del h[0]
        return [h[0][1]] if self.fault.active(t) else values

    def get_state(self):
        return {"hist": [list(p) for p in self._hist]}

    def set_state(self, state):
        self._hist = [[float(t), float(v)] for t, v in state["hist"]]


class GustFault(_Fault):
    def __init__(self, fault, inputs=GUST_INPUTS):
        super().__init__(fault)
        self._inputs = [split_name(n) for pair in inputs for n in pair]
        d = fault.params["direction"]
        self._c, self._s = math.cos(d), math.sin(d)

    def speed(self, t: float) -> float:
        """The added speed at ``t`` (m/s)."""
        f = self.fault
        if not f.active(t):
            return 0.0
        r = f.params["rise"]
        ramp = 1.0 if r == 0 else min(1.0, (t - f.start) / r, (f.end - t) / r)
        return f.params["speed"] * max(0.0, ramp)

    def input_filters(self):
        return list(self._inputs)

    def filter_inputs(self, t, h, values):
        g = self.speed(t)
        if g == 0.0:
            return values
        gx, gy = g * self._c, g * self._s
        return [v + (gx if i % 2 == 0 else gy) for i, v in enumerate(values)]


class DriveStuckFault(_Fault):
    def __init__(self, fault, rate: str):
        super().__init__(fault)
        self._rate_name = rate
        self._rate = 0.0           # the drive's rate seen last (at the coming step's start)
        self._held = None

    def output_filters(self):      # pass-through: only to see the drive's rate
        return [split_name(self._rate_name)]

    def filter_outputs(self, t, values):
        self._rate = float(values[0])
        return values

    def input_filters(self):
        return [split_name(self.fault.target)]

    def filter_inputs(self, t, h, values):
        if not self.fault.active(t):
            self._held = None
            return values
        if self._held is None:
            self._held = self._rate
        return [self._held]

    def identity(self):
        return {**super().identity(), "rate": self._rate_name}

    def get_state(self):
        return {"rate": self._rate, "held": self._held}

    def set_state(self, state):
        self._rate, self._held = float(state["rate"]), state["held"]


class DriveLimitFault(_Fault):
    def input_filters(self):
        return [split_name(self.fault.target)]

    def filter_inputs(self, t, h, values):
        if not self.fault.active(t):
            return values
        m = self.fault.params["max"]
        return [min(m, max(-m, v)) for v in values]


class DropCommandsFault(_Fault):
    """Lost command datagrams in ``run``: on a dropped frame every command input keeps the
    value delivered at the frame before."""

    def __init__(self, fault, commands):
        super().__init__(fault)
        self.decision = DropDecision(fault.params["fraction"], fault.params["seed"])
        self._commands = [split_name(c) for c in commands]
        self._last = None

    def input_filters(self):
        return list(self._commands)

    def filter_inputs(self, t, h, values):
        if (self._last is not None and self.fault.active(t)
                and self.decision.drops(round(t / h))):
            return list(self._last)
        self._last = [float(v) for v in values]
        return values

    def identity(self):
        return {**super().identity(), "commands": [f"{c}.{v}" for c, v in self._commands]}

    def get_state(self):
        return {"last": self._last}

    def set_state(self, state):
        self._last = state["last"]


def system_interface(ssp: str | Path, units: bool = False):
    """``({"component.variable": (causality, type)}, {connected inputs})`` of an SSP
    (:meth:`System.variables <crane_cosim.engine.system.System.variables>` and
    :meth:`~crane_cosim.engine.system.System.connected_inputs`; nothing is instantiated);
    with ``units``, a third item: the system's :class:`~crane_cosim.engine.units.Units`
    (for :func:`build_manipulators`)."""
    from ..engine.system import load_system

    system = load_system(Path(ssp))
    try:
        variables = {n: (v.causality, v.type) for n, v in system.variables().items()}
        connected = system.connected_inputs()
        sys_units = system.units() if units else None
    finally:
        system.close()
    return (variables, connected, sys_units) if units else (variables, connected)


def _converted(f: Fault, units, source: str = "") -> Fault:
    """``f`` with its texts with a unit (``value``, ``sigma``, ``max``: the target's unit)
    converted by ``units`` (:class:`~crane_cosim.engine.units.Units`)."""
    texts = {k: v for k, v in f.params.items() if k in ("value", "sigma", "max")
             and isinstance(v, str)}
    if not texts:
        return f
    w = (f"{source}: " if source else "") + f"fault {f.index} ({f.kind})"
    if units is None:
        k, v = next(iter(texts.items()))
        raise FaultError(f"{w}: {k} {v!r} has a unit, and no system's units were given to "
                         "convert it")
    from dataclasses import replace

    from ..engine.units import UnitError

    params = dict(f.params)
    for k, v in texts.items():
        try:
            params[k] = float(units.convert(f.target, v,
                                            difference=f.kind in ("offset", "noise")))
        except UnitError as e:
            raise FaultError(f"{w}: {k} {v!r}: {e}") from None
    out = replace(f, params=params)
    try:
        check_converted(out)
    except FaultError as e:
        raise FaultError((f"{source}: " if source else "") + str(e)) from None
    return out


def _need(f: Fault, name: str, causality: str, variables, connected=()):
    w = f"fault {f.index} ({f.kind})"
    if name not in variables:
        raise FaultError(f"{w}: the system has no variable {name!r} (see `crane-cosim list "
                         "variables`)")
    c, typ = variables[name]
    if c != causality or typ != "Real":
        raise FaultError(f"{w}: {name} is {'an' if c[0] in 'aeiou' else 'a'} {c} {typ}; "
                         f"{f.kind} needs a Real {causality}")
    if causality == "input" and name in connected and f.kind != "gust":
        raise FaultError(f"{w}: {name} is a connected input, not a command")


def build_manipulators(schedule: FaultSchedule, variables: dict, connected=(), *,
                       drop_states: str = "refuse", units=None) -> list:
    """The manipulators of ``schedule`` for a system of ``variables``
    (``{"component.variable": (causality, type)}``) whose ``connected`` inputs are given;
    every target is checked (:class:`FaultError`, one line). The command inputs a ``drop``
    of commands acts on are the system's unconnected Real inputs. ``drop_states``:
    ``"refuse"`` (``run``: there are no state datagrams) or ``"skip"`` (a bench that applies
    them itself with :class:`DropDecision`). Stuck drives come first (their pass-through
    filter sees the drive's true rate, before any other filter of it). ``units``: the
    system's :class:`~crane_cosim.engine.units.Units`, which converts a ``value``,
    ``sigma`` or ``max`` given with a unit (``"0.5 deg"``) to its target's unit."""
    connected = set(connected)
    commands = [n for n, (c, typ) in variables.items()
                if c == "input" and typ == "Real" and n not in connected]
    first, rest = [], []
    for f in schedule:
        k = f.kind
        if k in ("freeze", "offset", "noise", "delay"):
            _need(f, f.target, "output", variables)
            f = _converted(f, units, schedule.source)
            rest.append({"freeze": FreezeFault, "offset": OffsetFault, "noise": NoiseFault,
                         "delay": DelayFault}[k](f))
        elif k == "gust":
            for pair in GUST_INPUTS:
                for n in pair:
                    _need(f, n, "input", variables, connected)
            rest.append(GustFault(f))
        elif k == "drive-stuck":
            _need(f, f.target, "input", variables, connected)
            rate = DRIVE_RATES.get(f.target, f.target[:-len(".cmd")])
            _need(f, rate, "output", variables)
            first.append(DriveStuckFault(f, rate))
        elif k == "drive-limit":
            _need(f, f.target, "input", variables, connected)
            rest.append(DriveLimitFault(_converted(f, units, schedule.source)))
        elif k == "drop":
            if f.target == "states":
                if drop_states == "skip":
                    continue
                raise FaultError(f"fault {f.index} (drop): target \"states\" loses the HIL "
                                 "bench's state datagrams; `run` sends none (use freeze or "
                                 "delay for a stale signal, or `hil`)")
            if not commands:
                raise FaultError(f"fault {f.index} (drop): the system has no command inputs")
            rest.append(DropCommandsFault(f, commands))
        else:                                           # pragma: no cover - schedule checks
            raise FaultError(f"fault {f.index}: unknown kind {k!r}")
    return first + rest
