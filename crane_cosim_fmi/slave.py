"""Helpers for the pythonfmu slave classes of the project's FMUs.

A slave keeps every variable's value in one list ``self._v`` indexed by value reference
(= row of its table). pythonfmu's C wrapper calls ``get_real(vrs)`` / ``set_real(vrs,
values)`` with lists; the accessors here index the list directly (pythonfmu's default goes
through a getter closure per variable).

pythonfmu turns any exception escaping a callback into fmi2Fatal and corrupts the host's
memory, so every callback body of our slaves runs under :func:`guarded`, which logs the
traceback at error level and returns the callback's failure value instead.
"""

from __future__ import annotations

import json
import math
import traceback

from pythonfmu import Boolean, Fmi2Slave, Integer, Real
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from .component import Refusal
from .table import bounded_inputs

__all__ = ["register_table", "get_values", "set_values", "get_integers", "set_integers",
           "get_booleans", "set_booleans", "enter_initialization", "exit_initialization",
           "initial_values", "log", "guarded", "TableSlave", "pack_fmu_state",
           "unpack_fmu_state", "unpack_fmu_state_or_none", "Fmi2Status"]

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


def register_table(slave, table) -> None:
    """Register every row of ``table`` (a sequence of :class:`~.table.Var`) on ``slave``,
    whose ``_v`` list must already hold the start values."""
    for i, var in enumerate(table):
        cls = _TYPES[var.type]
        kw = dict(causality=Fmi2Causality[var.causality],
                  variability=Fmi2Variability[var.variability],
                  description=var.description,
                  getter=(lambda i=i: slave._v[i]))
        if var.initial is not None:
            kw["initial"] = Fmi2Initial[var.initial]
        if var.causality != "output":
            kw["setter"] = lambda value, i=i: slave._v.__setitem__(i, value)
        slave.register_variable(cls(var.name, **kw))


def get_values(self, vrs):
    v = self._v
    return [v[i] for i in vrs]


def set_values(self, vrs, values):
    v = self._v
    for i, x in zip(vrs, values):
        v[i] = x


def get_integers(self, vrs):
    v = self._v
    return [int(v[i]) for i in vrs]


def set_integers(self, vrs, values):
    v = self._v
    for i, x in zip(vrs, values):
        v[i] = int(x)


def get_booleans(self, vrs):
    v = self._v
    return [bool(v[i]) for i in vrs]


def set_booleans(self, vrs, values):
    v = self._v
    for i, x in zip(vrs, values):
        v[i] = bool(x)


def log(slave, msg: str, status=Fmi2Status.error) -> None:
    """Log ``msg``; the FMI logger treats a message as a printf format, so ``%`` is escaped."""
    slave.log(msg.replace("%", "%%"), status)


def enter_initialization(slave, recompute) -> None:
    """Make outputs read during initialization mode consistent with the parameters and
    inputs set so far (FMI 2.0: calculated outputs may be read in initialization mode, and
    masters such as libcosim propagate them to connected inputs before
    ``fmi2ExitInitializationMode``). Until :func:`exit_initialization`, a get after a set
    first calls ``recompute()``; afterwards the fast class-level accessors are back."""
    slave._dirty = True

    def getter(read):
        def get(vrs):
            if slave._dirty:
                slave._dirty = False
                guarded(slave, "computing the initial outputs", recompute)
            return read(slave, vrs)
        return get

    def setter(write):
        def set_(vrs, values):
            write(slave, vrs, values)
            slave._dirty = True
        return set_

    slave.get_real, slave.set_real = getter(get_values), setter(set_values)
    slave.get_integer, slave.set_integer = getter(get_integers), setter(set_integers)
    slave.get_boolean, slave.set_boolean = getter(get_booleans), setter(set_booleans)


def exit_initialization(slave) -> None:
    """Back to the fast accessors (see :func:`enter_initialization`)."""
    for name in ("get_real", "set_real", "get_integer", "set_integer", "get_boolean",
                 "set_boolean"):
        slave.__dict__.pop(name, None)


def initial_values(table) -> list:
    """The value list of a table: start values, and 0 / False for calculated outputs."""
    return [v.start if v.start is not None else (False if v.type == "Boolean" else
                                                   0 if v.type == "Integer" else 0.0)
            for v in table]


def guarded(slave, what: str, fn, *args, failure=False):
    """Call ``fn(*args)``; on any exception log it with its traceback and return
    ``failure``."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - nothing may escape a pythonfmu callback
        try:
            log(slave, f"{what} failed: {exc!r}\n{traceback.format_exc()}")
        except Exception:  # noqa: BLE001
            pass
        return failure


def pack_fmu_state(magic: str, state) -> bytes:
    """Bytes of a state made of (nested) tuples/lists of floats, ints, bools, strings and
    None. JSON writes floats with ``repr``, so they round-trip bit for bit (NaN and
    infinities included)."""
    return (magic + "\n" + json.dumps(state, allow_nan=True, separators=(",", ":"))).encode()


def unpack_fmu_state(magic: str, data: bytes):
    """The state packed by :func:`pack_fmu_state`, lists in place of tuples."""
    head, _, body = bytes(data).partition(b"\n")
    if head.decode() != magic:
        raise ValueError(f"not a {magic} FMU state (header {head[:32]!r})")
    return json.loads(body)


def unpack_fmu_state_or_none(magic: str, data: bytes):
    """:func:`unpack_fmu_state`, or None for bytes that are not such a state (called on the
    class by the C wrapper, where an exception would be fatal); restoring None is then
    refused with a logged error."""
    try:
        return unpack_fmu_state(magic, data)
    except Exception:  # noqa: BLE001
        return None


class TableSlave(Fmi2Slave):
    """The lifecycle every slave of the project shares: the base class of ``Crane`` and
    ``Wind`` (pythonfmu's builder and loaders take the most derived ``Fmi2Slave`` of the
    slave module).

    State kept: ``_v`` (all values by value reference), ``_model`` (the component object,
    None before a successful initialisation), ``_refusal`` (why every step is refused, or
    None), ``_start_time``. A slave supplies ``VARIABLES``, ``STATE_MAGIC`` and five hooks,
    on the component contract of :mod:`crane_cosim_fmi.component`:

    * ``_problems()`` -> list of messages (bad parameters), from the values set;
    * ``_start()``: build ``_model`` at ``_start_time`` and write the initial outputs into
      ``_v``; raise :class:`~.component.Refusal` to refuse;
    * ``_advance(t, h)``: one communication step, outputs into ``_v``; raise
      :class:`~.component.Refusal` to refuse (the model's state stays at ``t``);
    * ``_model_state()`` -> the component's state, a tuple of numbers (JSON-able);
    * ``_restore_model(snapshot)``: rebuild ``_model`` from the values and a snapshot.

    Refusals: a bad parameter, or an input that is not finite, is logged and
    ``exit_initialization_mode`` returns False (fmi2Error through the project's native FMI
    layer); it also stays recorded, so every ``doStep`` gives fmi2Discard (where pythonfmu's
    stock binary, which ignores that return value, shows it). ``do_step`` returns True, False
    for a refusal of the model (fmi2Discard), or None when the slave's code raised (logged
    with its traceback; fmi2Error through the native layer, fmi2Discard with the stock
    binary, which takes any false value as a refusal). Nothing raises out of a callback.
    """

    REQUIRED_SUPPORT = 2

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._table_init()

    get_real = get_values
    set_real = set_values
    get_integer = get_integers
    set_integer = set_integers
    get_boolean = get_booleans
    set_boolean = set_booleans

    def _table_init(self):
        self._v = initial_values(self.VARIABLES)
        register_table(self, self.VARIABLES)
        self._model = None
        self._refusal = None
        self._start_time = 0.0
        self._bounded = bounded_inputs(self.VARIABLES)

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)

    def enter_initialization_mode(self):
        enter_initialization(self, lambda: self._initialize(quiet=True))

    def exit_initialization_mode(self):
        exit_initialization(self)
        if guarded(self, "exit_initialization_mode", self._initialize, failure=False) is False:
            self._refusal = self._refusal or "the initialization failed (see the log)"
        return self._refusal is None

    def _initialize(self, quiet=False):
        """Validate and start; ``quiet`` (initialization mode, when the importer may still
        change values) computes what it can without refusing."""
        from crane_cosim_fmi import SUPPORT_VERSION

        self._refusal = None
        if SUPPORT_VERSION != self.REQUIRED_SUPPORT:
            self._refuse(f"this FMU needs crane_cosim_fmi version {self.REQUIRED_SUPPORT}, but "
                         f"version {SUPPORT_VERSION} is loaded in this process (another FMU "
                         "of a different crane-cosim release)")
            return
        problems = self._problems() + self._input_problems()
        if problems:
            if not quiet:
                self._refuse("invalid parameters, every step will be refused:\n  "
                             + "\n  ".join(problems))
            return
        try:
            self._start()
        except Refusal as exc:
            if not quiet:
                self._refuse(str(exc))

    def _input_problems(self):
        """Real inputs that are not finite (the model would start from NaN) or outside
        their declared range."""
        return [f"input {var.name} = {self._v[i]!r}: must be a finite number"
                for i, var in enumerate(self.VARIABLES)
                if var.causality == "input" and var.type == "Real"
                and not math.isfinite(self._v[i])] + self._out_of_range()

    def _out_of_range(self):
        """An input outside its declared ``min``/``max``, one line each naming it and the
        range (NaN passes here: the model refuses a non-finite input itself)."""
        v = self._v
        return [f"input {self.VARIABLES[i].name} = {v[i]!r}{msg}"
                for i, lo, hi, msg in self._bounded if v[i] < lo or v[i] > hi]

    def _refuse(self, msg):
        self._refusal = msg
        log(self, msg)

    def do_step(self, current_time, step_size):
        return guarded(self, "do_step", self._step, current_time, step_size, failure=None)

    def _step(self, t, h):
        if self._refusal is not None:
            log(self, f"step at t = {t} s refused: {self._refusal}")
            return False
        v = self._v
        for i, lo, hi, _ in self._bounded:
            if v[i] < lo or v[i] > hi:
                log(self, f"step from t = {t} s by {h} s refused: "
                          + "; ".join(self._out_of_range()))
                return False
        try:
            self._advance(t, h)
        except Refusal as exc:
            log(self, f"step from t = {t} s by {h} s refused: {exc}")
            return False
        return True

    def _get_fmu_state(self):
        model = None if self._model is None else self._model_state()
        return (tuple(self._v), model, self._refusal, self._start_time)

    def _set_fmu_state(self, state):
        """True when restored; False (fmi2Error through the native layer) when the state is
        unreadable or does not fit, the instance then being left exactly as it was."""
        return guarded(self, "set FMU state", self._restore, state, failure=False)

    def _restore(self, state):
        if state is None:
            raise ValueError("the serialized FMU state given to fmi2DeSerializeFMUstate was "
                             f"not a state of this FMU (no {self.STATE_MAGIC!r} header)")
        values, model, refusal, start = state
        if len(values) != len(self._v):
            raise ValueError(f"the FMU state has {len(values)} values, this FMU {len(self._v)}")
        saved = (self._v, self._refusal, self._start_time, self._model)
        try:
            self._v = list(values)
            self._refusal, self._start_time = refusal, start
            self._model = None
            if model is not None and refusal is None:
                self._restore_model(model)
            self._dirty = True          # initialization mode: outputs recomputed at a get
        except Exception:
            self._v, self._refusal, self._start_time, self._model = saved
            raise
        return True

    @classmethod
    def _fmu_state_to_bytes(cls, state):
        return pack_fmu_state(cls.STATE_MAGIC, state)

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        return unpack_fmu_state_or_none(cls.STATE_MAGIC, data)
