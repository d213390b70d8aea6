"""The HIL bench: the wiring behind ``crane-cosim hil``.

One :class:`~crane_cosim.engine.Execution` of the SSP at the frame as communication step, with

* the clock: :class:`~.pacer.RealTimePacer` (frame ``k`` due at ``T0 + k frame/factor``);
* manipulators: :class:`~.bridge.CommandSource` (the command inputs from UDP, sampled at
  each step start) and :class:`~.watchdog.Watchdog` (input filter: the safe stop);
* observers: :class:`~.bridge.StateSender` (every frame, one state datagram) and the CSV
  (:class:`~crane_cosim.engine.observers.CsvRecorder`, the scenario's columns as ``crane-cosim
  run`` records them, plus the commands, the bench signals and ``wall_clock``, the
  wall-clock time of the frame start in s since the Unix epoch);
* step hooks: the live status line (stderr, once a second of wall-clock time) and the stop
  request (Ctrl-C, ``--duration``).

Nothing here loops over steps: :meth:`Execution.simulate_until` runs the frames; nothing here
builds the execution either: :func:`crane_cosim.app.wiring.wire` does, from the parameter set
of the target, with the bench's parts as :class:`~crane_cosim.app.wiring.Attachments` and
the CSV's extra columns as a :class:`~crane_cosim.app.wiring.Recording`'s.
"""

from __future__ import annotations

import gc
import json
import math
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..app.names import system_name
from .bridge import (
    BENCH_SIGNALS,
    CommandSource,
    Peers,
    StateSender,
    describe,
    is_loopback_address,
    parse_address,
)
from .pacer import OverrunLimit, RealTimePacer
from .realtime import RealtimeOptions
from .watchdog import Watchdog

__all__ = ["BenchOptions", "run_bench", "describe_bench", "DEFAULT_COMMANDS",
           "DEFAULT_STATES", "DEFAULT_LISTEN", "signal_table", "check_lists"]

DEFAULT_LISTEN = "127.0.0.1:50013"
DEFAULT_COMMANDS = ["crane.slew.rate.cmd", "crane.luff.rate.cmd", "crane.hoist.rate.cmd"]
DEFAULT_STATES = [
    "crane.slew.angle", "crane.slew.rate", "crane.luff.angle", "crane.rope.length",
    "crane.payload.swing.x", "crane.payload.swing.y",
    "crane.payload.pos.x", "crane.payload.pos.y", "crane.payload.pos.z", "crane.payload.offset",
    "crane.boom.head.deflection.x", "crane.boom.head.deflection.y",
    "crane.boom.head.deflection.z", "crane.rope.tension",
    "wind.head.speed", "wind.payload.speed", "bench.watchdog", "bench.status"]


@dataclass
class BenchOptions:
    target: str = "paper-slew-50t"          # scenario or parameter set
    frame: float = 0.01
    factor: float = 1.0
    duration: float | None = None          # simulated seconds; None: until stopped
    listen: str = DEFAULT_LISTEN
    send: str = "auto"
    peers: list = field(default_factory=list)   # allowed command senders beyond loopback
    insecure: bool = False                 # serve off loopback without security (UDP, OPC UA)
    commands: list = field(default_factory=lambda: list(DEFAULT_COMMANDS))
    states: list = field(default_factory=lambda: list(DEFAULT_STATES))
    command_timeout: float = 0.2
    latch: bool = False
    max_overruns: int = 100
    stats_json: str | None = None
    out: str = "results"
    ssp: str | None = None
    spin: float = 0.001
    output_interval: float | None = None   # None: every frame
    status: bool = True                    # the live status line
    plot: bool = True
    opcua: object = None                   # an .opcua.OpcuaConfig (--opcua ...)
    faults: str | None = None              # fault schedule (TOML)
    checkpoint: str | None = None          # write a checkpoint here on Ctrl-C/SIGTERM/end
    resume: object = None                  # a crane_cosim.app.checkpoint.Resume
    realtime: object = None                # a .realtime.RealtimeOptions (--cpu, ...)
    dashboard: object = None               # a crane_cosim.dashboard.BenchDashboard

#: the version of the statistics JSON's layout (``--stats-json``; keys only ever added)
STATS_SCHEMA = 2


def signal_table(system) -> tuple[dict, set]:
    """``{"component.variable": (causality, unit, description)}`` of every Real variable
    of the system's FMUs (:meth:`System.variables
    <crane_cosim.engine.system.System.variables>`) plus the bench signals, and the set of
    connected inputs."""
    table = {}
    for name, v in system.variables().items():
        if v.type == "Real":
            try:
                start = float(v.start) if v.start is not None else 0.0
            except (TypeError, ValueError):
                start = 0.0
            table[name] = (v.causality, v.unit, v.description, start)
    for n, (unit, desc) in BENCH_SIGNALS.items():
        table[n] = ("bench", unit, desc, 0.0)
    return table, system.connected_inputs()


def bench_names(table, connected, components, names) -> dict:
    """``{name: the system's name}`` of the signal names of a command or state list, by
    :func:`crane_cosim.app.names.system_name` (the mapping ``crane-cosim run`` uses): in a
    one-component system (CraneWindOne.ssp) ``crane.slew.rate.cmd`` is
    ``cranewind.crane.slew.rate.cmd``. The bench's own signals and fault flags are the
    bench's. Each name mapped joins ``table`` (and ``connected``) under the name given, so
    the lists, the wire layout, OPC UA and the CSV keep the names asked by: a controller
    cannot tell the two systems apart."""
    comps = list(components)
    mapped = {}
    for n in names:
        full = n if n in table else system_name(n, comps)
        mapped[n] = full
        if full != n and full in table:
            table[n] = table[full]
            if full in connected:
                connected.add(n)
    return mapped


def coupling_at_frame(table, components, frame) -> dict:
    """``{"coupling.step": frame}`` for a system that couples its models inside one FMU
    (CraneWind.fmu's parameter ``coupling.step``), else ``{}``: one FMI step per frame, the
    models coupled at the frame -- as the two-FMU system's Jacobi couples them at the frame
    (so their state datagrams are the same bits at any frame)."""
    name = system_name("coupling.step", components)
    if name != "coupling.step" and table.get(name, ("",))[0] == "parameter":
        return {"coupling.step": frame}
    return {}


def command_ranges(system, commands) -> list[tuple[float, float]]:
    """``(min, max)`` of each command input as its FMU declares it (unbounded where it does
    not): a datagram or OPC UA write outside is dropped (reason ``range``)."""
    variables = system.variables()

    def bounds(name):
        v = variables.get(name)
        lo = v.min if v is not None and v.min is not None else -math.inf
        hi = v.max if v is not None and v.max is not None else math.inf
        return lo, hi

    return [bounds(n) for n in commands]


def check_lists(commands, states, table, connected) -> None:
    """ValueError (one line) for a bad signal list."""
    if not commands:
        raise ValueError("--commands: the list is empty")
    if not states:
        raise ValueError("--states: the list is empty")
    for what, names in (("--commands", commands), ("--states", states)):
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"{what}: {dup} named more than once")
        unknown = [n for n in names if n not in table]
        if unknown:
            raise ValueError(f"{what}: unknown signal(s) {unknown} (see `crane-cosim list "
                             "variables`; bench signals: "
                             f"{', '.join(BENCH_SIGNALS)})")
    for n in commands:
        if table[n][0] != "input":
            raise ValueError(f"--commands: {n} is not an input (it is a {table[n][0]})")
        if n in connected:
            raise ValueError(f"--commands: {n} is connected inside the system")
    for n in states:
        if table[n][0] == "input":
            raise ValueError(f"--states: {n} is an input (states are outputs or bench "
                             "signals; commands go in --commands)")
        if table[n][0] not in ("output", "bench"):
            raise ValueError(f"--states: {n} is a {table[n][0]}, not an output")


def _target(system, target):
    from ..app.scenarios import DEFAULT_RECORD, SCENARIOS

    if target in SCENARIOS:
        sc = SCENARIOS[target]
        return sc.parameter_set, list(sc.record)
    if target in system.parameter_sets:
        return target, [f"{c}.{v}" for c, v in DEFAULT_RECORD]
    raise ValueError(f"unknown scenario or parameter set {target!r}; scenarios: "
                     f"{sorted(SCENARIOS)}; parameter sets: {sorted(system.parameter_sets)}")


def _ssp(opts):
    if opts.ssp:
        return Path(opts.ssp)
    from ..app.run import default_ssp

    return default_ssp(quiet=True)


def describe_bench(opts: BenchOptions) -> dict:
    """The wire layout (:func:`~.bridge.describe`) of the bench ``opts`` would run, with the
    address, port and frame in force and the system's names of the signals."""
    from ..engine.system import load_system

    ssp = _ssp(opts)
    system = load_system(ssp)
    try:
        table, connected = signal_table(system)
        mapped = bench_names(table, connected, system.components,
                             [*opts.commands, *opts.states])
        check_lists(opts.commands, opts.states, table, connected)
        host, port = parse_address(opts.listen, "--listen")
        return describe(
            opts.commands, opts.states, table, listen=opts.listen, host=host, port=port,
            send=opts.send, frame_s=opts.frame, factor=opts.factor,
            frame_wall_s=opts.frame / opts.factor,
            state_datagrams_per_s=opts.factor / opts.frame, ssp=str(ssp),
            components=list(system.components),
            system_names={n: m for n, m in mapped.items() if m != n})
    finally:
        system.close()


def _valid_options(opts):
    for name, v in (("--frame", opts.frame), ("--factor", opts.factor),
                    ("--command-timeout", opts.command_timeout)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} {v!r} must be a finite number > 0")
    if opts.duration is not None and not (math.isfinite(opts.duration) and opts.duration > 0):
        raise ValueError(f"--duration {opts.duration!r} must be a finite number > 0")
    if opts.max_overruns < 0:
        raise ValueError(f"--max-overruns {opts.max_overruns} must be >= 0 (0: never stop)")
    if not (math.isfinite(opts.spin) and opts.spin >= 0):
        raise ValueError(f"--spin {opts.spin!r} must be >= 0")
    host, _ = parse_address(opts.listen, "--listen")
    if not is_loopback_address(host):
        # the command port has no authentication: off loopback only when asked for, and
        # only from the peers named (which --send auto then answers)
        if not opts.insecure:
            raise ValueError(f"--listen {opts.listen}: {host} is not loopback; the UDP command "
                             "port has no authentication: give --insecure (and --peer HOST "
                             "for each controller) to serve it there")
        if not opts.peers:
            raise ValueError(f"--listen {opts.listen}: off loopback, commands are taken only "
                             "from the controllers named by --peer HOST[:PORT]")
    Peers(opts.peers)                                  # a bad --peer: one line, exit 2
    rate = getattr(opts.opcua, "rate", None)
    if rate is not None and math.isfinite(rate) and rate > opts.factor / opts.frame:
        raise ValueError(f"--opcua-rate {rate:g} Hz: at most once per frame, "
                         f"{opts.factor / opts.frame:g} Hz at --frame {opts.frame:g} s and "
                         f"--factor {opts.factor:g}")


def _bind(addr_text, what):
    host, port = parse_address(addr_text, what)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise ValueError(f"{what} {addr_text}: cannot bind ({e.strerror})") from None
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return sock


@dataclass
class _Bench:
    """The parts of a running bench the loop and the report use."""
    opts: BenchOptions
    sock: socket.socket
    dest: tuple | None
    pacer: RealTimePacer
    source: CommandSource
    watchdog: Watchdog
    sender: StateSender
    status: dict
    faults: dict | None = None
    server: object = None
    dashboard: object = None         # the browser dashboard (opts.dashboard, attached)
    wiring: object = None
    stop: object = None              # stop(): True when the run should end
    out: object = None
    err: object = None
    started: str = ""                # ISO time run_bench began
    realtime: dict = field(default_factory=dict)   # .realtime.in_force() in the loop
    ssp: str = ""


def run_bench(opts: BenchOptions, stop=None, out=None, err=None) -> int:
    """Run the bench; returns the exit status (0 done or stopped, 1 refusal or overruns).
    ``stop()``: True when the run should end (Ctrl-C). ValueError/KeyError/OSError: bad
    usage (the CLI's exit 2)."""
    from ..engine.system import load_system
    from .realtime import iso_now, prepare

    out = out or sys.stdout
    err = err or sys.stderr
    started = iso_now()
    _valid_options(opts)
    if opts.opcua is not None:                # decided before anything binds
        from .opcua import check_security, require_asyncua

        require_asyncua()
        check_security(opts.opcua)
    if opts.dashboard is not None:            # the browser dashboard likewise
        opts.dashboard.check()
    schedule = None
    if opts.faults:
        from ..faults import load_schedule

        schedule = load_schedule(opts.faults)
    # affinity, SCHED_FIFO, mlockall: refused (one line) before anything binds or loads
    opts.realtime = opts.realtime or RealtimeOptions()
    prepare(opts.realtime)
    sock = _bind(opts.listen, "--listen")
    try:
        dest = None if opts.send == "auto" else parse_address(opts.send, "--send")
        ssp = _ssp(opts)
        system = load_system(ssp)
        try:
            b = _wire(opts, system, schedule, sock, dest, out)
        except BaseException:
            system.close()
            raise
        b.stop, b.out, b.err = stop, out, err
        b.started, b.ssp = started, str(ssp)
        with b.wiring:
            return _serve(b)
    finally:
        sock.close()


def _wire(opts, system, schedule, sock, dest, out) -> _Bench:
    """Check the signal lists and wire the bench's execution through
    :func:`crane_cosim.app.wiring.wire` (the system is taken over)."""
    from ..app.checkpoint import Checkpointer
    from ..app.wiring import Attachments, Recording, RunSpec, plan_run, wire

    table, connected = signal_table(system)
    faults = _faults(schedule, table, connected, system.units()) if schedule is not None \
        else None
    mapped = bench_names(table, connected, system.components, [*opts.commands, *opts.states])
    check_lists(opts.commands, opts.states, table, connected)
    pset, record = _target(system, opts.target)
    n_every = 1
    if opts.output_interval is not None:
        n_every = round(opts.output_interval / opts.frame)
        if n_every < 1 or abs(n_every * opts.frame - opts.output_interval) > 1e-9:
            raise ValueError(f"--output-interval {opts.output_interval:g} s must be a "
                             f"whole number of frames {opts.frame:g} s")
    pacer = RealTimePacer(opts.factor, opts.spin, opts.max_overruns)
    plan = plan_run(RunSpec(
        scenario=None, ssp=system, parameter_set=pset, step=opts.frame,
        stop_time=opts.duration if opts.duration is not None else 1e9 * opts.frame,
        output_interval=n_every * opts.frame, on_grid=False,
        overrides=coupling_at_frame(table, system.components, opts.frame)))
    try:
        source = CommandSource(sock, opts.commands, [table[n][3] for n in opts.commands],
                               session_timeout=opts.command_timeout, peers=Peers(opts.peers),
                               ranges=command_ranges(system, [mapped[n] for n in opts.commands]),
                               inputs=[mapped[n] for n in opts.commands])
        wd = Watchdog(source, opts.command_timeout, opts.latch)
        status = {"bench.status": 0.0}
        flags = faults["flags"] if faults else {}
        now = {"t": plan.start_time}

        def bench_value(name):
            if name == "bench.watchdog":
                return 1.0 if wd.engaged else 0.0
            if name == "bench.status":
                return status["bench.status"]
            if name == "bench.time":
                return now["t"]
            if name in flags:
                return flags[name](now["t"])
            return float(source.seq)

        sender = StateSender(sock, dest, opts.states, source, bench_value, pacer, local=flags,
                             system_names=mapped)
        if faults:
            source.drop = _dropper(faults["drops"]["commands"], opts.frame)
            sender.drop = _dropper(faults["drops"]["states"], opts.frame)
        b = _Bench(opts, sock, dest, pacer, source, wd, sender, status, faults)
        cols = list(record) + [c for c in opts.commands if c not in record]
        any_column = system_name(record[0], system.components)   # the system's name
        # the CSV: the recorded columns, the bench signals, the fault flags, the wall clock
        extra = [(n, (lambda t, n=n: bench_value(n))) for n in [*BENCH_SIGNALS, *flags]]
        extra.append(("wall_clock", lambda t: pacer.last_start_wall_ns * 1e-9))
        observers = []
        if opts.opcua is not None:
            b.server = _opcua_server(opts, table, bench_value, flags, out, system, pacer,
                                     mapped)
            b.server.publisher.columns = [mapped.get(n, n) for n in b.server.publisher.columns]
            # a write out of range: BadOutOfRange, as a datagram's drop
            b.server.ranges = dict(zip(opts.commands, source.ranges))
            observers.append((b.server.publisher, b.server.publisher.columns, 1))
        if opts.dashboard is not None:        # its observer: every frame, like OPC UA's
            b.dashboard = opts.dashboard
            observers.append(b.dashboard.attach(system, pacer, sender, bench_value,
                                                opts.target, opts.frame, opts.factor, out))
        b.wiring = wire(plan, Recording(out_dir=opts.out, name=f"hil-{opts.target}",
                                        record=cols, keep=None, memory=False,
                                        extra_columns=extra, progress=False),
                        Attachments(
            manipulators=[source, wd, *(faults["manipulators"] if faults else [])],
            first_observers=[(_Clock(now), [any_column], 1),
                             (sender, sender.columns or [any_column], 1)],  # (bench only)
            observers=observers, clock=pacer,
            checkpoint=Checkpointer(opts.checkpoint) if opts.checkpoint else None,
            resume=opts.resume,
            checkpoint_options={"bench": opts.target, "parameter_set": pset,
                                "frame": opts.frame, "commands": list(opts.commands),
                                "csv_columns": [*cols, *flags],
                                "output_interval": n_every * opts.frame}))
    except BaseException:
        plan.close()
        raise
    return b


def _opcua_server(opts, table, bench_value, flags, out, system, pacer, mapped=None):
    from .opcua import ALWAYS, OpcuaServer, data_type

    names = list(dict.fromkeys([*opts.commands, *opts.states, *ALWAYS]))
    units = {**{n: (u, d) for n, (c, u, d, *_r) in table.items()},
             "bench.time": ("s", "simulation time of the last frame")}
    variables = system.variables()          # the declared min/max: the nodes' EURange
    mapped = mapped or {}

    def bounds(n):
        v = variables.get(mapped.get(n, n))
        return (v.min, v.max) if v is not None else (None, None)

    signals = [(n, *units[n], n in opts.commands, *bounds(n), data_type(n, flags))
               for n in names]
    rate = opts.opcua.rate
    period = 1.0 / rate if rate else opts.frame / opts.factor
    server = OpcuaServer(opts.opcua, signals, period, out)
    server.publisher = _Publisher(server, names, bench_value, set(flags) | {"bench.time"},
                                  lambda: pacer.last_start_wall_ns)
    return server


def _faults(schedule, table, connected, units=None):
    """The fault schedule for the bench: its manipulators (``drop`` faults excluded: the
    bench applies them to its datagrams), the drop decisions per target and the flags;
    the flags ``fault.<name>`` join the signal table (a state list may name them)."""
    from ..faults import DropCommandsFault, DropDecision, build_manipulators

    variables = {n: (c, "Real") for n, (c, *_rest) in table.items() if c != "bench"}
    mans = build_manipulators(schedule, variables, connected, drop_states="skip",
                              units=units)
    drops = {"commands": [], "states": []}
    for f in schedule:
        if f.kind == "drop":
            drops[f.target].append((f, DropDecision(f.params["fraction"], f.params["seed"])))
    flags = dict(schedule.columns())
    for name in flags:
        table[name] = ("bench", "1", "1.0 while the fault is active, else 0.0", 0.0)
    return {"manipulators": [m for m in mans if not isinstance(m, DropCommandsFault)],
            "drops": drops, "flags": flags, "schedule": schedule}


def _dropper(entries, h):
    """``drop(t)``: True when a drop fault active at ``t`` loses frame ``round(t / h)``."""
    if not entries:
        return None

    def drop(t, _h=None):
        k = round(t / h)
        return any(f.active(t) and d.drops(k) for f, d in entries)
    return drop


def _serve(b: _Bench) -> int:
    """Start the OPC UA server (if any), run the loop, stop the server."""
    server, dash = b.server, b.dashboard
    if server is not None:
        server.start()
        b.source.feed = server.take_commands
    # the server thread shares the GIL: a switch interval well below --spin bounds how long
    # the frame's thread waits for it when its sleep ends (5 ms by default)
    switch = sys.getswitchinterval()
    if server is not None:
        sys.setswitchinterval(min(switch, 2e-4))
    try:
        if dash is not None:
            dash.start()
        return _loop(b)
    finally:
        sys.setswitchinterval(switch)
        if dash is not None:
            dash.stop()
        if server is not None:
            server.stop()


class _Clock:
    """Observer (first, every frame): the time of the frame the others are about to see."""

    def __init__(self, now):
        self.now = now

    def start(self, columns):
        pass

    def sample(self, t, row):
        self.now["t"] = t

    def restored(self, t):
        self.now["t"] = t

    def finish(self):
        pass


class _Publisher:
    """Observer (every frame): the OPC UA snapshot (commands, states, bench nodes) and the
    wall-clock time its frame started (the values' SourceTimestamp) into the server's
    single-slot mailbox."""

    def __init__(self, server, names, bench, local, wall_ns):
        from .bridge import BENCH_SIGNALS

        self.server, self.names, self.bench, self.wall_ns = server, names, bench, wall_ns
        local = set(local) | set(BENCH_SIGNALS)
        self.columns = [n for n in names if n not in local]
        self._fmu = [i for i, n in enumerate(names) if n not in local]
        self._local = [(i, n) for i, n in enumerate(names) if n in local]
        self.row = [0.0] * len(names)

    def start(self, columns):
        pass

    def sample(self, t, values):
        row = self.row
        for i, v in zip(self._fmu, values):
            row[i] = v
        self.refresh()

    def refresh(self):
        row, bench = self.row, self.bench
        for i, n in self._local:
            row[i] = bench(n)
        self.server.publish(tuple(row), self.wall_ns())

    def finish(self):
        pass


def _loop(b: _Bench) -> int:
    from ..engine.slaves import SlaveError
    from . import realtime

    ex, opts, sock, dest, pacer = b.wiring.execution, b.opts, b.sock, b.dest, b.pacer
    source, wd, status, sender, server = b.source, b.watchdog, b.status, b.sender, b.server
    stop, out, err, faults = b.stop, b.out, b.err, b.faults
    csv_rec, ckpt, resume = b.wiring.csv, b.wiring.attachments.checkpoint, opts.resume
    t_end = b.wiring.plan.end_time
    host, port = sock.getsockname()
    print(f"hil: listening on {host}:{port}, states to "
          f"{'auto' if dest is None else f'{dest[0]}:{dest[1]}'}; frame {opts.frame:g} s, "
          f"factor {opts.factor:g}; recording {csv_rec.path}", file=out, flush=True)
    if server is not None:
        trust = (f"{len(opts.opcua.trusted)} trusted client certificate(s) in "
                 f"{opts.opcua.trust_dir}" if opts.opcua.trust_dir else
                 "any client certificate")
        sec = (f"Basic256Sha256 SignAndEncrypt, user name/password, {trust}"
               if opts.opcua.secure else
               "no security, anonymous" + (" (--insecure)" if opts.opcua.insecure else ""))
        print(f"hil: OPC UA on {opts.opcua.url} (namespace {server.ns} = urn:crane-cosim; "
              f"{sec})", file=out, flush=True)
    if b.dashboard is not None:
        print(f"hil: dashboard on {b.dashboard.url}", file=out, flush=True)
    if faults:
        print(f"hil: faults {', '.join(faults['schedule'].names())} from {opts.faults}",
              file=out, flush=True)
    wall = {"next": 0}

    def status_line(ex_):
        now = time.monotonic_ns()
        if now >= wall["next"]:
            if wall["next"] and opts.status:
                c = source.counters()
                print(f"hil: t = {ex_.time:9.2f} s  RTF {pacer.achieved_factor():.4f}  "
                      f"late p99 {pacer.window.percentile(99):6.0f} us  overruns "
                      f"{pacer.overruns}  rx {c['received']} ok {c['applied']} drop "
                      f"{c['dropped_total']} tx {sender.sent}  watchdog "
                      f"{int(wd.engaged)}", file=err, flush=True)
                pacer.window.reset()
            wall["next"] = now + 1_000_000_000
        return not (stop is not None and stop())

    ex.add_step_hook(status_line)
    b.realtime = realtime.in_force(opts.realtime)
    rc = 0
    message = None
    gc_was = gc.isenabled()
    t_wall = time.perf_counter()
    try:
        # the start's samples (the CSV's first wall_clock, the OPC UA SourceTimestamp) are
        # taken now, not when the pacer was made (before the OPC UA server's start)
        pacer.last_start_wall_ns = time.time_ns()
        b.wiring.start()
        if resume is not None:
            print(f"hil: resumed from {resume.path} at t = {ex.time:g} s", file=out,
                  flush=True)
        gc.collect()
        gc.freeze()
        gc.disable()
        realtime.enter(opts.realtime)             # SCHED_FIFO from the first frame on
        b.realtime = realtime.in_force(opts.realtime)
        ex.simulate_until(t_end)
        if ckpt is not None:
            ckpt.final(ex)
            print(f"checkpoint: {ckpt.path} (t = {ckpt.time:g} s, {ckpt.size / 1024:.1f} "
                  f"KiB, {ckpt.seconds[-1] * 1e3:.0f} ms)", file=out, flush=True)
    except SlaveError as e:
        status["bench.status"] = 1.0
        sender.send()                        # the last state datagram says: stopped
        if server is not None:
            server.publisher.refresh()       # and so does bench.status on OPC UA
        if b.dashboard is not None:
            b.dashboard.repeat()             # and the dashboard
        message = (f"STOPPED at t = {e.time:.6g} s by {e.component}: {e.status}: "
                   f"{e.message}")
        rc = 1
    except OverrunLimit as e:
        message = f"STOPPED at t = {ex.time:.6g} s: {e} (--max-overruns {opts.max_overruns})"
        rc = 1
    finally:
        realtime.leave(opts.realtime)             # the report and the plot: normal class
        if gc_was:
            gc.enable()
        gc.unfreeze()
    wall_s = time.perf_counter() - t_wall
    ex.close()                               # the CSV moves into place
    from .realtime import host, iso_now

    stats = {
        "schema": STATS_SCHEMA, "started": b.started, "ended": iso_now(), "host": host(),
        "options": options_in_force(opts), "realtime": b.realtime,
        "system": {"ssp": b.ssp, "components": list(ex.slaves),
                   "parameters_set": dict(b.wiring.plan.spec.overrides or {})},
        "frame_s": opts.frame, "factor": opts.factor, "frames": pacer.frames,
        "sim_time_s": ex.time, "wall_time_s": wall_s,
        "achieved_factor": pacer.achieved_factor(),
        "overruns": pacer.overruns, "gc_collections": pacer.gc_runs,
        "gc_in_overrun": pacer.gc_in_overrun,
        "lateness": pacer.lateness.summary(), "compute": pacer.compute.summary(),
        "datagrams": {**source.counters(), "sent": sender.sent,
                      "send_errors": sender.send_errors,
                      "state_fault_dropped": sender.fault_dropped},
        "opcua": None if server is None else {"command_writes": server.writes,
                                              "refused_writes": server.refused,
                                              "updates": server.updates},
        "watchdog": {"engaged": wd.engaged, "trips": wd.trips, "latched": wd.latched},
        "status": int(status["bench.status"]), "csv": str(csv_rec.path) if csv_rec.rows
        else None, "exit": rc}
    lat, comp, d = stats["lateness"], stats["compute"], stats["datagrams"]
    print(f"hil: {pacer.frames} frames of {opts.frame:g} s to t = {ex.time:g} s in "
          f"{wall_s:.1f} s wall; RTF {stats['achieved_factor']:.5f} (target "
          f"{opts.factor:g}); overruns {pacer.overruns}\n"
          f"hil: lateness p50/p99/p99.9/max {lat['p50_us']:.0f}/{lat['p99_us']:.0f}/"
          f"{lat['p99.9_us']:.0f}/{lat['max_us']:.0f} us; compute p50/p99/max "
          f"{comp['p50_us']:.0f}/{comp['p99_us']:.0f}/{comp['max_us']:.0f} us\n"
          f"hil: datagrams received {d['received']} applied {d['applied']} dropped "
          f"{d['dropped_total']} {d['dropped']} sent {d['sent']}", file=out, flush=True)
    if csv_rec.rows:
        print(f"results: {csv_rec.path}", file=out)
        if opts.plot:
            try:
                png = _plot_lateness(pacer, csv_rec.path.with_name(
                    csv_rec.path.stem + "-lateness.png"), opts)
                print(f"plot:    {png}", file=out)
            except Exception as e:  # noqa: BLE001 - a plot never costs the run's result
                print(f"hil: no lateness plot ({e})", file=err)
    if opts.stats_json:
        Path(opts.stats_json).write_text(json.dumps(stats, indent=1, default=float))
    if message:
        print(message, file=err)
        if csv_rec.rows:
            print(f"{csv_rec.path} keeps every row recorded", file=err)
    out.flush()
    return rc


def _jsonable(v):
    """An option's value as JSON: primitives and lists as they are, a path as text, an
    object (OPC UA, real-time, resume) as its public primitive attributes (never a users
    table or a secret)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if hasattr(v, "as_dict"):
        return v.as_dict()
    out = {}
    for k in dir(v):
        if k.startswith("_") or k in ("users", "checkpoint", "password"):
            continue
        try:
            x = getattr(v, k)
        except Exception:  # noqa: BLE001 - a property that cannot answer is left out
            continue
        if x is None or isinstance(x, (bool, int, float, str, Path)):
            out[k] = _jsonable(x)
    return out


def options_in_force(opts: BenchOptions) -> dict:
    """Every :class:`BenchOptions` field of this run, as JSON."""
    import dataclasses

    return {f.name: _jsonable(getattr(opts, f.name)) for f in dataclasses.fields(opts)}


def _plot_lateness(pacer, path, opts):
    """The lateness figure: lateness (and compute time) over the run with the deadline,
    the histogram and the CDF of the frame starts' lateness."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = pacer.lateness
    s = h.summary()
    period_us = opts.frame / opts.factor * 1e6          # a frame of wall-clock time
    floor = 1.0                                          # us: log axes start here
    fig = plt.figure(figsize=(11, 7.5))
    grid = fig.add_gridspec(2, 2, height_ratios=(1.1, 1))
    ax_t = fig.add_subplot(grid[0, :])
    ax_h = fig.add_subplot(grid[1, 0])
    ax_c = fig.add_subplot(grid[1, 1])
    # over time: per bin the largest (and the mean) lateness, the largest compute time
    wall = opts.frame / opts.factor
    for series, what in ((pacer.lateness_series, "lateness"),
                         (pacer.compute_series, "compute time")):
        bins = series.bins()
        if not bins:
            continue
        x = [(first + n / 2) * wall for first, n, _m, _a in bins]
        w = bins[0][1]
        span = f"{w} frame{'s' if w > 1 else ''}" if w * wall < 1 else f"{w * wall:.3g} s"
        top_ = [max(m, floor) for _f, _n, m, _a in bins]
        mean = [max(a, floor) for _f, _n, _m, a in bins]
        if what == "lateness":
            ax_t.fill_between(x, floor, top_, step="mid", color="C0", alpha=0.45, lw=0,
                              label=f"lateness, max per {span}")
            ax_t.plot(x, mean, color="C0", lw=0.8, drawstyle="steps-mid",
                      label=f"lateness, mean per {span}")
        else:
            ax_t.plot(x, top_, color="0.35", lw=0.7, drawstyle="steps-mid",
                      label=f"compute time, max per {span}")
    ax_t.axhline(period_us, color="C3", ls="--", lw=1.2,
                 label=f"deadline: one frame, {period_us:.0f} us")
    ax_t.set_yscale("log")
    peak = max([period_us, s["max_us"], pacer.compute.max_ns * 1e-3])
    ax_t.set_ylim(floor * 0.8, peak * 40)                 # room for the legend above
    ax_t.set_xlabel("wall-clock time since the first frame [s]")
    ax_t.set_ylabel("[us]")
    ax_t.legend(fontsize=8, loc="upper right", ncol=2)
    ax_t.grid(True, which="major", alpha=0.3)
    # histogram (counts per bucket, the buckets' widths as they are: 1 us below 1 ms ...)
    top = max(i for i, c in enumerate(h.counts) if c) if h.n else 0
    edges = [0.0] + h.edges_us()[:top + 1]
    counts = h.counts[:top + 1]
    lo_edges = [max(e, floor) for e in edges]
    ax_h.stairs(counts, lo_edges, fill=True, color="C0", alpha=0.35, baseline=0.5)
    ax_h.stairs(counts, lo_edges, color="C0", lw=1.2, baseline=0.5)
    ax_h.axvline(period_us, color="C3", ls="--", lw=1.2, label="deadline")
    ax_h.set_xscale("log")
    if h.n:
        ax_h.set_yscale("log")
        ax_h.set_ylim(0.7, max(counts) * 2)
    ax_h.set_xlabel("lateness of the frame start [us]")
    ax_h.set_ylabel("frames per bucket (1 us wide below 1 ms, 10 us below 10 ms)",
                    fontsize=8)
    ax_h.legend(fontsize=8)
    ax_h.grid(True, alpha=0.3)
    # CDF: the fraction of frames that started no later than x (logit: the tail shows)
    acc, xs, fs = 0, [], []
    for i, c in enumerate(counts):
        acc += c
        if c:
            xs.append(max(edges[i + 1], floor))
            fs.append(acc / h.n)
    if xs:
        keep = [(x, f) for x, f in zip(xs, fs) if f < 1.0]
        n = h.n
        bottom = min(0.5 / n, 0.01) if n > 1 else 0.01
        if keep:
            ax_c.step([keep[0][0]] + [x for x, _ in keep], [bottom] + [f for _, f in keep],
                      where="post", color="C0", lw=1.4, label="fraction of frames <= x")
        ax_c.set_yscale("logit")
        ax_c.set_ylim(bottom, 1 - 0.5 / n if n > 1 else 0.99)
        for p, key in ((50, "p50_us"), (99, "p99_us"), (99.9, "p99.9_us")):
            if p / 100 < 1 - 0.5 / n:
                ax_c.plot([max(s[key], floor)], [p / 100], "o", color="C1", ms=4)
                ax_c.annotate(f" p{p:g} {s[key]:.0f} us", (max(s[key], floor), p / 100),
                              fontsize=8, va="center")
    ax_c.axvline(period_us, color="C3", ls="--", lw=1.2, label="deadline")
    ax_c.set_xscale("log")
    ax_c.set_xlabel("lateness of the frame start [us]")
    ax_c.set_ylabel("CDF")
    ax_c.legend(fontsize=8, loc="lower right")
    ax_c.grid(True, which="major", alpha=0.3)
    fig.suptitle(f"crane-cosim hil: {pacer.frames} frames of {opts.frame * 1e3:g} ms, factor "
                 f"{opts.factor:g}; lateness p50 {s['p50_us']:.0f}, p99 {s['p99_us']:.0f}, "
                 f"p99.9 {s['p99.9_us']:.0f}, max {s['max_us']:.0f} us; overruns "
                 f"{pacer.overruns}", fontsize=10)
    fig.tight_layout()
    import os

    part = path.with_name(f".{path.name}.part-{os.getpid()}")   # never a torn picture
    try:
        fig.savefig(part, dpi=100, format="png")
        os.replace(part, path)
    finally:
        plt.close(fig)
        part.unlink(missing_ok=True)
    return path
