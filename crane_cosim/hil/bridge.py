"""The UDP signal bridge: the wire format (all of it in this module), the command source
and the state sender.

Wire format, little-endian, version 1 (``crane-cosim hil --describe`` prints it as JSON,
every header field with its name, type, byte offset and size, each datagram's length):

* **command** datagram (controller -> bench): header ``<4sHHQ`` = magic ``b"CCMD"``,
  version 1, ``n`` (number of values), sequence number; then ``n`` float64 in the order of
  the command signal list (``--commands``);
* **state** datagram (bench -> controller), one per frame: header ``<4sHHQqd`` = magic
  ``b"CSTA"``, version 1, ``m``, frame number ``k``, wall-clock time (ns since the Unix
  epoch) of the start of the frame that computed it, simulation time ``t_k = t0 + k h``
  (s); then ``m`` float64 in the order of the state signal list (``--states``). Frame 0 is
  the initial state (its wall-clock time is that of the end of initialisation).

"State" in this module is the bench's outgoing signals of a frame (the state datagram, the
``--states`` list), not an FMU state (``fmi2GetFMUstate``) nor the crane's coordinates.

Bench signals (not FMU variables) that a state list may name: ``bench.watchdog`` (1.0 while
the watchdog holds the drives, else 0.0), ``bench.status`` (0 running, 1 stopped by a
refusal) and ``bench.command.seq`` (the sequence number of the command in force for the
step that gave this state, 0 before any: a controller measures its exact command-to-state
latency with it).

Receiving: the newest valid command wins. A datagram is dropped, counted by reason and
never reaches an FMU when it is ``short`` (shorter than the header), of bad ``magic`` or
``version``, of a ``count`` other than the command list's, of a ``length`` other than the
header's count says, ``nonfinite`` (NaN or infinity in a value), ``range`` (a value outside
its input's declared min/max), ``peer`` (from an address that is not an allowed peer) or
``stale`` (not newer than the last one applied from the same sender, see below).

Sequence numbers and sessions (:class:`Sessions`): sequence numbers are per sender (an
address ``host:port``), start anywhere and count up by any step. Each sender has a session;
within it a datagram is newer than the last applied one when ``(seq - last) mod 2**64`` lies
in ``1 .. 2**63 - 1`` (serial-number arithmetic as RFC 1982, so a 64-bit wrap continues the
session), else it is ``stale`` (a duplicate or a datagram overtaken on the way). A sender's
session ends when it has been silent for the command timeout (``--command-timeout``: the
watchdog has stopped the drives by then); its next datagram starts a new session whatever
its number. A controller restarted with a new socket (a new port) is a new sender at once.
So one datagram with sequence 2**64 - 1 locks no one out: other senders are other sessions,
and the same sender continues past the wrap. Across senders the newest arrival wins.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from typing import Sequence

__all__ = ["CMD_FORMAT", "CMD_HEADER", "CMD_MAGIC", "STATE_FORMAT", "STATE_HEADER",
           "STATE_MAGIC", "VERSION", "BadDatagram",
           "pack_command", "unpack_command", "pack_state_datagram", "unpack_state_datagram",
           "describe",
           "BENCH_SIGNALS", "DROP_REASONS", "CommandSource", "StateSender", "parse_address",
           "Sessions", "Peers", "is_loopback_address"]

VERSION = 1
CMD_MAGIC = b"CCMD"
STATE_MAGIC = b"CSTA"
#: the headers' fields in order: (name, struct code, type, description); the formats, the
#: offsets and :func:`describe` are derived from these
CMD_HEADER = (
    ("magic", "4s", "char[4]", 'ASCII "CCMD"'),
    ("version", "H", "uint16", "wire format version, 1"),
    ("count", "H", "uint16", "number n of float64 values after the header"),
    ("seq", "Q", "uint64", "sequence number (per sender, counting up; RFC 1982 wrap)"))
STATE_HEADER = (
    ("magic", "4s", "char[4]", 'ASCII "CSTA"'),
    ("version", "H", "uint16", "wire format version, 1"),
    ("count", "H", "uint16", "number m of float64 values after the header"),
    ("frame", "Q", "uint64", "frame number k (0: the initial state)"),
    ("wall_ns", "q", "int64", "wall-clock time of the start of the frame that computed "
                              "it, ns since the Unix epoch"),
    ("time", "d", "float64", "simulation time t_k = t0 + k h [s]"))
CMD_FORMAT = "<" + "".join(f[1] for f in CMD_HEADER)        # "<4sHHQ"
STATE_FORMAT = "<" + "".join(f[1] for f in STATE_HEADER)    # "<4sHHQqd"
_CMD = struct.Struct(CMD_FORMAT)
_STATE = struct.Struct(STATE_FORMAT)
DROP_REASONS = ("short", "magic", "version", "count", "length", "nonfinite", "range",
                "peer", "stale")

#: name -> (unit, description) of the bench's own signals
BENCH_SIGNALS = {
    "bench.watchdog": ("1", "1.0 while the watchdog holds the drives (no valid command for "
                            "--command-timeout, or none yet), else 0.0"),
    "bench.status": ("1", "0 running, 1 stopped by a refusal (the last datagram)"),
    "bench.command.seq": ("1", "sequence number of the command in force for the step that "
                               "gave this state (0 before any)"),
}


class BadDatagram(ValueError):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def pack_command(seq: int, values: Sequence[float]) -> bytes:
    return _CMD.pack(CMD_MAGIC, VERSION, len(values), seq) + struct.pack(
        f"<{len(values)}d", *values)


def unpack_command(data: bytes, n: int) -> tuple[int, tuple[float, ...]]:
    """``(sequence, values)`` of a command datagram of ``n`` values, else
    :class:`BadDatagram` with the reason (one of :data:`DROP_REASONS` but ``range``,
    ``peer`` and ``stale``, which need the source's context)."""
    if len(data) < _CMD.size:
        raise BadDatagram("short")
    magic, version, count, seq = _CMD.unpack_from(data)
    if magic != CMD_MAGIC:
        raise BadDatagram("magic")
    if version != VERSION:
        raise BadDatagram("version")
    if count != n:
        raise BadDatagram("count")
    if len(data) != _CMD.size + 8 * n:
        raise BadDatagram("length")
    values = struct.unpack_from(f"<{n}d", data, _CMD.size)
    for v in values:
        if not math.isfinite(v):
            raise BadDatagram("nonfinite")
    return seq, values


def pack_state_datagram(frame: int, wall_ns: int, t: float,
                        values: Sequence[float]) -> bytes:
    return _STATE.pack(STATE_MAGIC, VERSION, len(values), frame, wall_ns, t) + struct.pack(
        f"<{len(values)}d", *values)


def unpack_state_datagram(data: bytes, m: int | None = None):
    """``(frame, wall_ns, t, values)`` of a state datagram (``m``: the expected count)."""
    if len(data) < _STATE.size:
        raise BadDatagram("short")
    magic, version, count, frame, wall_ns, t = _STATE.unpack_from(data)
    if magic != STATE_MAGIC:
        raise BadDatagram("magic")
    if version != VERSION:
        raise BadDatagram("version")
    if m is not None and count != m:
        raise BadDatagram("count")
    if len(data) != _STATE.size + 8 * count:
        raise BadDatagram("length")
    return frame, wall_ns, t, struct.unpack_from(f"<{count}d", data, _STATE.size)


def _fields(header) -> list[dict]:
    """The header's fields with their byte offsets and sizes (struct's, little-endian)."""
    out = []
    for i, (name, code, typ, desc) in enumerate(header):
        offset = struct.calcsize("<" + "".join(f[1] for f in header[:i]))
        out.append({"name": name, "type": typ, "offset": offset,
                    "size": struct.calcsize("<" + code), "description": desc})
    return out


def describe(commands: Sequence[str], states: Sequence[str], signals: dict,
             **in_force) -> dict:
    """The layout as a JSON-able dict; ``signals``: name -> (causality, unit, description).
    Per datagram: the struct format, magic and version; every header field with its name,
    type, byte offset and size (``header``); ``header_size``; the signals, each a float64
    with its byte offset; the total ``length`` in bytes. ``in_force`` (e.g. the port and
    the frame) is added at the top."""
    def datagram(header, magic, names):
        size = struct.calcsize("<" + "".join(f[1] for f in header))
        sig = [{"name": n, "unit": signals[n][1], "description": signals[n][2],
                "type": "float64", "offset": size + 8 * i, "size": 8}
               for i, n in enumerate(names)]
        return {"format": "<" + "".join(f[1] for f in header), "magic": magic.decode(),
                "version": VERSION, "signals": sig, "byte_order": "little",
                "header": _fields(header), "header_size": size,
                "length": size + 8 * len(names)}
    return {"command": datagram(CMD_HEADER, CMD_MAGIC, commands),
            "state": datagram(STATE_HEADER, STATE_MAGIC, states), **in_force}


def parse_address(text: str, what: str) -> tuple[str, int]:
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{what} {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{what} {text!r}: port {p} out of range")
    return host, p


def is_loopback_address(host: str) -> bool:
    """True for ``localhost`` and the loopback ranges (127.0.0.0/8, ::1)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:                   # a host name: not known to be loopback
        return False


class Peers:
    """Who may send commands (and so receive states with ``--send auto``): every loopback
    address, plus the ``--peer`` entries (``HOST`` or ``HOST:PORT``, IP addresses or names
    resolved once at start)."""

    def __init__(self, entries=()):
        import socket as _socket

        self.hosts: set[str] = set()
        self.exact: set[tuple[str, int]] = set()
        for entry in entries:
            text = str(entry).strip()
            host, sep, port = text.rpartition(":")
            if not sep or not port.isdigit():
                host, port = text, ""
            host = host.strip("[]")
            if not host:
                raise ValueError(f"--peer {entry!r}: expected HOST or HOST:PORT")
            try:
                addrs = {ai[4][0] for ai in _socket.getaddrinfo(host, None, _socket.AF_INET,
                                                                  _socket.SOCK_DGRAM)}
            except OSError:
                raise ValueError(f"--peer {entry!r}: unknown host {host!r}") from None
            for a in addrs:
                if port:
                    if not 0 < int(port) <= 65535:
                        raise ValueError(f"--peer {entry!r}: port {port} out of range")
                    self.exact.add((a, int(port)))
                else:
                    self.hosts.add(a)

    def allows(self, addr) -> bool:
        host, port = addr[0], addr[1]
        return (host in self.hosts or (host, port) in self.exact
                or is_loopback_address(host))


class Sessions:
    """Per-sender sequence sessions (module docstring): :meth:`accept` says whether a
    datagram numbered ``seq`` from ``addr`` at (bench) time ``t`` is newer than the last one
    applied from that sender, and records it if so."""

    HALF = 1 << 63
    MASK = (1 << 64) - 1
    LIMIT = 256                          # senders remembered at once (the silent ones go)

    def __init__(self, timeout: float):
        self.timeout = float(timeout)
        self.last: dict = {}             # addr -> (seq, t of the last applied)

    def newer(self, addr, seq: int, t: float) -> bool:
        """Whether ``seq`` from ``addr`` at ``t`` is newer than its session's last (True for
        a sender without a live session); records nothing."""
        got = self.last.get(addr)
        if got is not None and t - got[1] < self.timeout:
            return 0 < (seq - got[0]) & self.MASK < self.HALF
        return True

    def accept(self, addr, seq: int, t: float) -> bool:
        """:meth:`newer`, and if so ``seq`` recorded as the session's last."""
        if not self.newer(addr, seq, t):
            return False
        if addr not in self.last and len(self.last) >= self.LIMIT:
            self._forget(t)
        self.last[addr] = (seq, t)
        return True

    def _forget(self, t: float) -> None:
        for a, (_, ta) in list(self.last.items()):
            if t - ta >= self.timeout:
                del self.last[a]
        while len(self.last) >= self.LIMIT:   # all recent: the longest silent goes
            del self.last[min(self.last, key=lambda a: self.last[a][1])]


class CommandSource:
    """Manipulator (source): the command inputs from UDP, sampled at the step start (a live
    source: no look-ahead). Each :meth:`values` drains the socket (non-blocking) and keeps
    the newest valid command. Before the first command every input holds ``initial``."""

    def __init__(self, sock: socket.socket, names: Sequence[str], initial: Sequence[float],
                 session_timeout: float = math.inf, peers: Peers | None = None,
                 ranges: Sequence[tuple[float, float]] | None = None,
                 inputs: Sequence[str] | None = None):
        from ..engine.execution import split_name

        self.sock = sock
        sock.setblocking(False)
        self.names = list(names)
        #: the system's ``component.variable`` of each name (default: the names themselves)
        self._pairs = [split_name(n) for n in (self.names if inputs is None else inputs)]
        self.n = len(self.names)
        self.current = [float(v) for v in initial]
        self.seq = 0                      # last applied sequence number (0: none yet)
        self.sessions = Sessions(session_timeout)
        self.peers = peers if peers is not None else Peers()
        #: (min, max) of each command input, from the FMUs' declarations (None: unbounded)
        self.ranges = list(ranges) if ranges is not None else None
        self._t = 0.0                     # the step start time of the current poll
        self.have_command = False
        self.last_time = -math.inf        # step start time at which the last valid one came
        self.last_sender = None
        self.received = 0
        self.applied = 0
        self.dropped = dict.fromkeys(DROP_REASONS, 0)
        self.received_wall_ns = 0
        #: the bench's wiring (issue 14): ``drop(t, h)`` True loses this frame's datagrams
        #: (a ``drop`` fault on commands); ``feed()`` gives ``{name: value}`` of other
        #: command writes (OPC UA) or None -- they count for the watchdog like datagrams
        self.drop = None
        self.feed = None
        self.fault_dropped = 0
        self.fed = 0
        self._index = {n: i for i, n in enumerate(self.names)}

    def inputs(self):
        return list(self._pairs)

    def poll(self) -> bool:
        """Drain the socket; True if a new valid command arrived."""
        new = False
        recv = self.sock.recvfrom
        while True:
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:                   # e.g. ICMP port unreachable reported late
                continue
            self.received += 1
            try:
                if not self.peers.allows(addr):
                    raise BadDatagram("peer")
                seq, values = unpack_command(data, self.n)
                if not self.sessions.newer(addr, seq, self._t):
                    raise BadDatagram("stale")
                if self.ranges is not None:
                    for v, (lo, hi) in zip(values, self.ranges):
                        if not lo <= v <= hi:
                            raise BadDatagram("range")
                self.sessions.accept(addr, seq, self._t)
            except BadDatagram as e:
                self.dropped[e.reason] += 1
                continue
            self.seq = seq
            self.current[:] = values
            self.applied += 1
            self.last_sender = addr
            new = True
        if new:
            self.have_command = True
            self.received_wall_ns = time.time_ns()
        return new

    def discard(self) -> None:
        """Drain the socket, losing every datagram (counted in ``fault_dropped``)."""
        while True:
            try:
                self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            self.fault_dropped += 1

    def values(self, t, h):
        self._t = t
        if self.drop is not None and self.drop(t, h):
            self.discard()
        elif self.poll():
            self.last_time = t
        if self.feed is not None:
            got = self.feed()
            if got:
                for name, v in got.items():
                    self.current[self._index[name]] = v
                self.fed += len(got)
                self.have_command = True
                self.last_time = t
        return self.current

    def counters(self) -> dict:
        return {"received": self.received, "applied": self.applied,
                "dropped": dict(self.dropped), "dropped_total": sum(self.dropped.values()),
                "fault_dropped": self.fault_dropped, "opcua_writes": self.fed}


class StateSender:
    """Observer (every=1): one state datagram per frame to ``dest`` (a ``(host, port)``, or
    None for ``auto``: the sender of the last valid command, nothing before one).

    ``names`` is the user's state list; ``columns`` the FMU variables among them (what the
    execution samples: ``system_names`` maps a name to the system's, default itself);
    ``bench`` gives the bench signals' values (a callable of the name).
    """

    def __init__(self, sock: socket.socket, dest, names: Sequence[str], source: CommandSource,
                 bench, pacer, local=(), system_names=None):
        self.sock = sock
        self.dest = dest
        self.names = list(names)
        local = set(BENCH_SIGNALS) | set(local)   # names ``bench`` gives (e.g. fault flags)
        full = system_names or {}
        self.columns = [full.get(n, n) for n in self.names if n not in local]
        self._fmu_idx = [i for i, n in enumerate(self.names) if n not in local]
        self._bench_idx = [(i, n) for i, n in enumerate(self.names) if n in local]
        self.drop = None                      # drop(t) True: this frame's datagram is lost
        self.fault_dropped = 0
        self.row = [0.0] * len(self.names)
        self.source = source
        self.bench = bench
        self.pacer = pacer
        self.frame = -1
        self.t = 0.0
        self.sent = 0
        self.send_errors = 0
        self.wall_ns = 0

    def start(self, columns):
        self.frame = -1

    def sample(self, t, values):
        self.frame += 1
        self.t = t
        row = self.row
        for i, v in zip(self._fmu_idx, values):
            row[i] = v
        if self.drop is not None and self.drop(t):
            self.fault_dropped += 1
            return
        self.send()

    def send(self):
        row = self.row
        bench = self.bench
        for i, n in self._bench_idx:
            row[i] = bench(n)
        dest = self.dest if self.dest is not None else self.source.last_sender
        self.wall_ns = self.pacer.last_start_wall_ns if self.frame else time.time_ns()
        if dest is None:
            return
        try:
            self.sock.sendto(pack_state_datagram(self.frame, self.wall_ns, self.t, row), dest)
            self.sent += 1
        except OSError:                       # nobody listening (ECONNREFUSED), a full buffer
            self.send_errors += 1

    def finish(self):
        pass
