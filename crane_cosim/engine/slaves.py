"""Co-simulation slaves: one protocol, an FMU implementation (fmpy) and a Python one.

A slave is addressed by variable *names*; the algorithm resolves them once to handles
(:meth:`Slave.refs`) and then moves plain lists of floats. Any failure of a slave call
raises :class:`SlaveError` naming the component, the simulation time, the FMI status and the
messages the FMU logged.
"""

from __future__ import annotations

import itertools
import math
import weakref
import zipfile
import zlib
from collections import deque
from ctypes import byref, c_void_p
from typing import Callable, Protocol, Sequence

from .hints import suggest

__all__ = ["Slave", "SlaveError", "FMUSlave", "FMU3Slave", "PythonSlave", "engine_type",
           "fmi_version"]

_STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}

#: an FMI 3.0 type in the engine's vocabulary (FMI 2.0's: "Real", "Integer", "Boolean",
#: "String"), so that the layers above read FMI 2.0 and FMI 3.0 FMUs alike
_ENGINE_TYPES = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer",
                 "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
                 "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}


def engine_type(fmi_type: str) -> str:
    """``fmi_type`` (FMI 2.0 or 3.0) as the engine names it: FMI 2.0's type names."""
    return _ENGINE_TYPES.get(fmi_type, fmi_type)


def fmi_version(fmu_path) -> str:
    """The ``fmiVersion`` of the FMU file or unpacked folder ``fmu_path`` ("2.0" when it
    cannot be read: opening it then reports the problem)."""
    import re
    from pathlib import Path

    try:
        p = Path(fmu_path)
        if p.is_dir():
            head = (p / "modelDescription.xml").read_bytes()[:2000]
        else:
            with zipfile.ZipFile(p) as z:
                with z.open("modelDescription.xml") as f:
                    head = f.read(2000)
    except (OSError, KeyError, zipfile.BadZipFile, zlib.error, EOFError):
        return "2.0"
    m = re.search(rb'fmiVersion\s*=\s*["\']([^"\']+)', head)
    return m.group(1).decode() if m else "2.0"


class SlaveError(RuntimeError):
    """A slave refused or failed a call."""

    def __init__(self, component: str, time: float, status: str, message: str):
        self.component, self.time, self.status, self.message = component, time, status, message
        super().__init__(f"{component} at t = {time:.6g} s: {status}: {message}")

    def __reduce__(self):               # survives pickling (an ensemble gathers it)
        return (type(self), (self.component, self.time, self.status, self.message))


class Slave(Protocol):
    """What the algorithm needs from a component."""

    name: str

    def variables(self) -> dict[str, tuple[str, str]]:
        """name -> (causality, type)."""

    def refs(self, names: Sequence[str]):
        """An opaque handle for reading or writing these Real variables at once."""

    def setup(self, start_time: float) -> None: ...
    def enter_initialization(self) -> None: ...
    def exit_initialization(self) -> None: ...
    def set_parameters(self, values: dict) -> None: ...
    def set_reals(self, refs, values: Sequence[float]) -> None: ...
    def get_reals(self, refs) -> list[float]: ...
    def step(self, t: float, h: float) -> None: ...
    def get_state(self): ...
    def set_state(self, state) -> None: ...
    def free_state(self, state) -> None: ...
    def serialize_state(self, state) -> bytes: ...
    def deserialize_state(self, data: bytes): ...
    def close(self) -> None: ...


class _Refs:
    __slots__ = ("vrs", "n", "values")

    def __init__(self, vrs, n, values):
        self.vrs, self.n, self.values = vrs, n, values


#: componentEnvironment -> the FMUSlave whose FMU logs with it. fmpy's logger proxy (which
#: formats the variadic FMI message) keeps one Python logger per process, the last one
#: registered; every FMU is given its own environment value, and the one logger registered
#: routes each message by it to the slave that owns the FMU.
_BY_ENV: dict[int, "weakref.ref[FMUSlave]"] = {}
_ENV_COUNTER = itertools.count(1)
_LOGGER = None                       # the one ctypes logger callback, made on first use


def _make_logger():
    from fmpy.fmi2 import fmi2CallbackLoggerTYPE

    return fmi2CallbackLoggerTYPE(_route_message)


def _route_message(env, instance, status, category, message):
    ref = _BY_ENV.get(env or 0)
    slave = ref() if ref is not None else None
    if slave is not None:
        slave._log(status, message)


class FMUSlave:
    """An FMI 2.0 co-simulation FMU through fmpy's ``FMU2Slave``, with logging on and the
    last messages kept (they go into a :class:`SlaveError`). An FMI 3.0 FMU makes a
    :class:`FMU3Slave` (fmpy's ``FMU3Slave``) instead, the same to its user."""

    #: how many messages a slave keeps (a bounded ring: a long run logs without growing)
    KEEP_MESSAGES = 256

    def __new__(cls, name: str, fmu_path, logging: bool = True):
        if cls is FMUSlave and fmi_version(fmu_path).startswith("3."):
            cls = FMU3Slave
        return super().__new__(cls)

    def __init__(self, name: str, fmu_path, logging: bool = True):
        self.name = name
        self.messages: deque[tuple[int, str, str]] = deque(maxlen=self.KEEP_MESSAGES)
        self._n_messages = 0
        self._alive = False
        self._t = 0.0
        try:
            self._open(fmu_path, logging)
        except BaseException:
            self.close()                       # no half-built slave leaves files behind
            raise

    def _open(self, fmu_path, logging: bool) -> None:
        from fmpy import read_model_description

        try:
            self._dir = str(_unpacked(fmu_path))
            self.md = read_model_description(self._dir)
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as e:
            raise ValueError(f"{fmu_path}: cannot unpack the FMU ({e})") from None
        except Exception as e:  # noqa: BLE001 - fmpy's own errors for a bad description
            raise ValueError(f"{fmu_path}: not a valid FMI {self.FMI} FMU "
                             f"({' '.join(str(e).split())[:300]})") from None
        self._vars = {v.name: v for v in self.md.modelVariables
                      if v.causality != "independent"}
        self._instantiate(logging)

    #: the FMI version this class opens
    FMI = "2.0"

    def _instantiate(self, logging: bool) -> None:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
        )
        from fmpy.logging import addLoggerProxy

        cb = fmi2CallbackFunctions()
        global _LOGGER
        if _LOGGER is None:
            _LOGGER = _make_logger()
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._env = next(_ENV_COUNTER)
        cb.componentEnvironment = c_void_p(self._env)
        _BY_ENV[self._env] = weakref.ref(self)
        addLoggerProxy(byref(cb))
        self._keep = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self._logging = logging
        self._call("instantiate", lambda: self.fmu.instantiate(callbacks=cb,
                                                              loggingOn=logging))
        self._alive = True
        self._c = self.fmu.component
        fns = self.fmu._functions
        self._set_real, self._get_real = fns["fmi2SetReal"], fns["fmi2GetReal"]
        self._do_step = fns["fmi2DoStep"]

    # -- errors ------------------------------------------------------------------------
    def _log(self, status, message) -> None:
        self._n_messages += 1
        self.messages.append((self._n_messages, _STATUS.get(status, str(status)),
                              (message or b"").decode(errors="replace")))

    def _call(self, what: str, fn: Callable):
        n = self._n_messages
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - FMICallException, or fmpy's load errors
            if hasattr(e, "status"):
                self._fail(what, e.status, n)
            raise SlaveError(self.name, self._t, "error", f"{what}: {e}") from None

    def _explain(self, what: str, since: int) -> str:
        new = [m for k, s, m in self.messages if k > since and s != "ok"]
        return f"{what} failed" + (": " + " | ".join(new[-3:]) if new else
                                   " (the FMU logged no reason)")

    # -- variables ---------------------------------------------------------------------
    def variables(self) -> dict[str, tuple[str, str]]:
        return {n: (v.causality, engine_type(v.type)) for n, v in self._vars.items()}

    def _var(self, name: str):
        try:
            return self._vars[name]
        except KeyError:
            raise KeyError(f"{self.name} has no variable {name!r}"
                           f"{suggest(name, self._vars)} (crane-cosim list variables lists "
                           "them)") from None

    def refs(self, names: Sequence[str]):
        """A handle for these Real variables: value references and a value buffer as ctypes
        arrays, allocated once, so the hot path converts nothing."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        vrs = []
        for n in names:
            v = self._var(n)
            if engine_type(v.type) != "Real":
                raise TypeError(f"{self.name}.{n} is {v.type}, not Real")
            vrs.append(v.valueReference)
        return _Refs((fmi2ValueReference * len(vrs))(*vrs), len(vrs),
                     (fmi2Real * len(vrs))())

    # -- lifecycle ---------------------------------------------------------------------
    def setup(self, start_time: float) -> None:
        self._t = start_time
        self._call("setup experiment", lambda: self.fmu.setupExperiment(startTime=start_time))

    def enter_initialization(self) -> None:
        self._call("enter initialization", self.fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._call("exit initialization", self.fmu.exitInitializationMode)

    def set_parameters(self, values: dict) -> None:
        """Set parameters by name, each with the setter of its declared type; a value of
        another type is refused by name (no silent truncation of 8.9 to 8, no bool as 1)."""
        for name, value in values.items():
            v = self._var(name)
            self._call(f"set {name}", self._setter(v, name, value))

    def _setter(self, v, name: str, value):
        vr = [v.valueReference]
        if v.type == "Real":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"{self.name}.{name} is Real, got {value!r}")
            return lambda: self.fmu.setReal(vr, [float(value)])
        if v.type == "Integer":
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"{self.name}.{name} is Integer, got {value!r}")
            if not -2**31 <= value < 2**31:
                raise ValueError(f"{self.name}.{name} = {value} is outside the 32-bit range "
                                 "of an FMI Integer")
            return lambda: self.fmu.setInteger(vr, [value])
        if v.type == "Boolean":
            if not isinstance(value, bool):
                raise TypeError(f"{self.name}.{name} is Boolean, got {value!r}")
            return lambda: self.fmu.setBoolean(vr, [value])
        if not isinstance(value, str):
            raise TypeError(f"{self.name}.{name} is String, got {value!r}")
        return lambda: self.fmu.setString(vr, [value])

    # The hot path calls the FMU's C functions directly with the preallocated arrays of a
    # handle (fmpy's FMU2Slave.setReal/getReal allocate and convert at every call); a status
    # above warning becomes a SlaveError with the FMU's messages.
    def set_reals(self, refs, values: Sequence[float]) -> None:
        n = self._n_messages
        buf = refs.values
        buf[:] = values
        status = self._set_real(self._c, refs.vrs, refs.n, buf)
        if status > 1:
            self._fail("set inputs", status, n)

    def get_reals(self, refs) -> list[float]:
        n = self._n_messages
        buf = refs.values
        status = self._get_real(self._c, refs.vrs, refs.n, buf)
        if status > 1:
            self._fail("get outputs", status, n)
        return buf[:]

    def step(self, t: float, h: float) -> None:
        self._t = t
        n = self._n_messages
        status = self._do_step(self._c, t, h, 1)
        if status > 1:
            self._fail(f"step from t = {t:.6g} s by {h:g} s", status, n)

    # -- state (FMI 2.0 get/set/serialize FMU state) ------------------------------------------
    def get_state(self):
        """A new FMU state of the instance (free it with :meth:`free_state`)."""
        return self._call("get FMU state", self.fmu.getFMUstate)

    def set_state(self, state) -> None:
        self._call("set FMU state", lambda: self.fmu.setFMUstate(state))

    def free_state(self, state) -> None:
        self._call("free FMU state", lambda: self.fmu.freeFMUstate(state))

    def serialize_state(self, state) -> bytes:
        return bytes(self._call("serialize FMU state",
                                lambda: self.fmu.serializeFMUstate(state)))

    def deserialize_state(self, data: bytes):
        return self._call("deserialize FMU state",
                          lambda: self.fmu.deSerializeFMUstate(bytes(data)))

    def _fail(self, what: str, status: int, since: int):
        """Raise the SlaveError for FMI status ``status`` with the messages logged since
        message number ``since``."""
        raise SlaveError(self.name, self._t, _STATUS.get(status, "error"),
                         self._explain(what, since)) from None

    # -- reuse (crane_cosim.engine.instances) --------------------------------------------
    def renew(self, how: str = "reset") -> None:
        """Make this instance as a new one, for another run in the same process: ``"reset"``
        terminates it (where it can) and calls ``fmi2Reset`` (back to the Instantiated
        state: every value is its start value again); ``"reinstantiate"`` frees it and
        instantiates it anew from the same unpacked folder (the library stays loaded, the
        model description is not read again). The messages of the run before are dropped.
        A :class:`SlaveError` if the FMU refuses: the instance is then closed."""
        if how not in ("reset", "reinstantiate"):
            raise ValueError(f"renew {how!r}: 'reset' or 'reinstantiate'")
        if not self._alive:
            raise SlaveError(self.name, self._t, "error", "renew: the instance is closed")
        self.messages.clear()
        self._t = 0.0
        try:
            if how == "reset":
                try:
                    self.fmu.terminate()
                except Exception:  # noqa: BLE001 - a refused instance may not terminate
                    pass
                self._call("reset", self.fmu.reset)
            else:
                try:
                    self.fmu.terminate()
                except Exception:  # noqa: BLE001
                    pass
                self._alive = False
                self.fmu.fmi2FreeInstance(self.fmu.component)
                self._call("instantiate", lambda: self.fmu.instantiate(
                    callbacks=self._keep, loggingOn=self._logging))
                self._alive = True
                self._c = self.fmu.component
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Terminate (if possible) and free the instance, then delete its files."""
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            except Exception:  # noqa: BLE001 - a refused FMU may not terminate cleanly
                pass
            try:
                self.fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
        _BY_ENV.pop(getattr(self, "_env", 0), None)


class FMU3Slave(FMUSlave):
    """An FMI 3.0 co-simulation FMU through fmpy's ``FMU3Slave``: the same protocol as
    :class:`FMUSlave` (Float64 variables are the engine's Reals; Int32 and UInt64 its
    Integers). A step the FMU ends with ``terminateSimulation`` (a refusal of the model) is a
    :class:`SlaveError` with status ``discard``, as an FMI 2.0 fmi2Discard is."""

    FMI = "3.0"

    def _instantiate(self, logging: bool) -> None:
        from ctypes import CFUNCTYPE, addressof, c_bool, c_double, c_int, cast

        from fmpy.fmi3 import FMU3Slave as Fmpy3
        from fmpy.fmi3 import fmi3Boolean

        me = weakref.ref(self)

        def log(env, status, category, message):
            slave = me()
            if slave is not None:
                slave._log(status, message)

        self.fmu = Fmpy3(guid=self.md.guid, unzipDirectory=self._dir,
                         modelIdentifier=self.md.coSimulation.modelIdentifier,
                         instanceName=self.name)
        self._call("instantiate", lambda: self.fmu.instantiate(loggingOn=logging,
                                                              logMessage=log))
        self._alive = True
        self._c = self.fmu.component
        fns = self.fmu._functions
        self._set_real, self._get_real = fns["fmi3SetFloat64"], fns["fmi3GetFloat64"]
        # fmi3DoStep with its four result pointers passed as addresses of preallocated
        # values (ctypes checks no pointer type per call: the hot path converts nothing)
        proto = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, c_void_p, c_void_p,
                          c_void_p, c_void_p)
        self._do_step = proto(cast(fns["fmi3DoStep"], c_void_p).value)
        self._step_out = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), c_double())
        self._step_refs = tuple(addressof(x) for x in self._step_out)

    def setup(self, start_time: float) -> None:
        self._t = start_time           # FMI 3.0 takes it at fmi3EnterInitializationMode

    def enter_initialization(self) -> None:
        self._call("enter initialization",
                   lambda: self.fmu.enterInitializationMode(startTime=self._t))

    def _setter(self, v, name: str, value):
        vr = [v.valueReference]
        if v.type == "Float64":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"{self.name}.{name} is Float64, got {value!r}")
            return lambda: self.fmu.setFloat64(vr, [float(value)])
        if v.type in ("Int32", "UInt64"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"{self.name}.{name} is {v.type}, got {value!r}")
            lo, hi = (-2**31, 2**31) if v.type == "Int32" else (0, 2**64)
            if not lo <= value < hi:
                raise ValueError(f"{self.name}.{name} = {value} is outside the range of an "
                                 f"FMI {v.type}")
            setter = self.fmu.setInt32 if v.type == "Int32" else self.fmu.setUInt64
            return lambda: setter(vr, [value])
        if v.type == "Boolean":
            if not isinstance(value, bool):
                raise TypeError(f"{self.name}.{name} is Boolean, got {value!r}")
            return lambda: self.fmu.setBoolean(vr, [value])
        raise TypeError(f"{self.name}.{name} is {v.type}: not settable by the engine")

    def set_reals(self, refs, values: Sequence[float]) -> None:
        n = self._n_messages
        buf = refs.values
        buf[:] = values
        status = self._set_real(self._c, refs.vrs, refs.n, buf, refs.n)
        if status > 1:
            self._fail("set inputs", status, n)

    def get_reals(self, refs) -> list[float]:
        n = self._n_messages
        buf = refs.values
        status = self._get_real(self._c, refs.vrs, refs.n, buf, refs.n)
        if status > 1:
            self._fail("get outputs", status, n)
        return buf[:]

    def step(self, t: float, h: float) -> None:
        self._t = t
        n = self._n_messages
        status = self._do_step(self._c, t, h, True, *self._step_refs)
        if status > 1:
            self._fail(f"step from t = {t:.6g} s by {h:g} s", status, n)
        if self._step_out[1].value:          # terminateSimulation: the model refused
            self._fail(f"step from t = {t:.6g} s by {h:g} s (terminateSimulation at "
                       f"{self._step_out[3].value:.6g} s)", 2, n)

    def get_state(self):
        return self._call("get FMU state", self.fmu.getFMUState)

    def set_state(self, state) -> None:
        self._call("set FMU state", lambda: self.fmu.setFMUState(state))

    def free_state(self, state) -> None:
        self._call("free FMU state", lambda: self.fmu.freeFMUState(state))

    def serialize_state(self, state) -> bytes:
        return bytes(self._call("serialize FMU state",
                                lambda: self.fmu.serializeFMUState(state)))

    def deserialize_state(self, data: bytes):
        return self._call("deserialize FMU state",
                          lambda: self.fmu.deserializeFMUState(bytes(data)))


def _unpacked(fmu_path) -> str:
    """The folder the FMU ``fmu_path`` runs from: unpacked once per content into the user
    cache and reused, checked against its manifest on every use (:mod:`.unpack`)."""
    from .unpack import unpacked_fmu

    return str(unpacked_fmu(fmu_path))


class PythonSlave:
    """A slave made of Python callables, for tests and for components without an FMU.

    ``step(t, h, inputs: dict) -> outputs: dict`` advances it; ``outputs0(inputs, params)``
    gives the outputs at initialisation. Raise ``SlaveError`` or return None to refuse.
    """

    def __init__(self, name, inputs: dict, outputs: dict, step, outputs0=None, params=None):
        self.name = name
        self._in = dict(inputs)
        self._out = dict(outputs)
        self._params = dict(params or {})
        self._step = step
        self._outputs0 = outputs0
        self._init = False
        self.t = 0.0

    def variables(self):
        return {**{n: ("input", "Real") for n in self._in},
                **{n: ("output", "Real") for n in self._out},
                **{n: ("parameter", "Real") for n in self._params}}

    def refs(self, names):
        for n in names:
            if n not in self._in and n not in self._out:
                raise KeyError(f"{self.name} has no variable {n!r}"
                               f"{suggest(n, [*self._in, *self._out])}")
        return list(names)

    def setup(self, start_time):
        self.t = start_time

    def enter_initialization(self):
        self._init = True

    def exit_initialization(self):
        self._init = False
        self._initial_outputs()

    def _initial_outputs(self):
        if self._outputs0:
            self._out.update(self._outputs0(dict(self._in), dict(self._params)))

    def set_parameters(self, values):
        self._params.update(values)

    def set_reals(self, refs, values):
        for n, v in zip(refs, values):
            if n in self._in:
                self._in[n] = v
            else:
                self._out[n] = v

    def get_reals(self, refs):
        if self._init:                       # like our FMUs: outputs follow what was set
            self._initial_outputs()
        return [self._in[n] if n in self._in else self._out[n] for n in refs]

    def step(self, t, h):
        out = self._step(t, h, dict(self._in))
        if out is None or any(not math.isfinite(v) for v in out.values()):
            raise SlaveError(self.name, t, "discard", "the step was refused")
        self._out.update(out)
        self.t = t + h

    def get_state(self):
        import copy

        return copy.deepcopy((self._in, self._out, self._params, self._init, self.t))

    def set_state(self, state):
        import copy

        self._in, self._out, self._params, self._init, self.t = copy.deepcopy(state)

    def free_state(self, state):
        pass

    def serialize_state(self, state) -> bytes:
        import json

        return json.dumps(state).encode()

    def deserialize_state(self, data):
        import json

        i, o, p, init, t = json.loads(bytes(data))
        return (i, o, p, bool(init), float(t))

    def close(self):
        pass
