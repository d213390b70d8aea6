"""The reference controller: a separate process speaking the bench's protocol
(``crane-cosim controller``). It stands in for the device under test and closes the loop.

Per state datagram received (the newest one; older ones still queued are skipped) it sends
one command datagram: the slew-rate command of a paper slew signal (default signal 1, the
50 t case), zero for every other command signal.

Open loop (default): ``w_cmd = w_ref(t + h)``, the signal's rate one frame ahead (the drive
reaches its command at the end of the step the command is used in; ``t`` is the state's
time, ``h`` the frame, from the state datagrams).

``--anti-sway`` adds feedback through the slew-rate command:

    e     = wrap(atan2(y_p, x_p) - alpha)            payload lead angle about the slew axis
    e_f  += h / (tau + h) (e - e_f)                  first-order low-pass, tau = 0.5 s
    w_cmd = w_ref(t + h) + K e_f + K_a (alpha_ref(t) - alpha)

``e`` (rad) is how far the payload is ahead of the boom's rigid position in the slewing
plane: the swing out of the luffing plane *and* the boom head's lateral deflection. Slewing
the suspension point toward where the payload is (``K`` = 4 rad/s per rad) is a velocity
command proportional to the swing angle, i.e. a damping force on the pendulum (``L th'' +
g th = -R alpha''`` with ``alpha' = w_ref + K th`` gives the damping term ``R K th'``).
Feeding back the swing angle alone (``payload.swing.y``) is not enough: the boom's lateral
mode (2.6 s, 2 % damping) sits in that loop and goes unstable at useful gains; ``e`` sees the
head's deflection too and damps both. The model's swing damping makes the payload trail the
boom by a constant ~1e-3 rad while slewing at a constant rate, which the feedback would turn
into a slower slew; the slew-angle term (``K_a`` = 0.3 1/s, ``alpha_ref`` the signal's angle)
brings the crane back onto the operator's angle. The low-pass cuts what is left of the boom
mode in ``e``. Measured in a plain co-simulation (10 ms, 50 t, paper signal 1 to 105 s): peak
slewing-plane swing 3.55 -> 0.86 deg, after the stop (75 s) 3.55 -> 0.49 deg, final slew
angle 112.5 -> 111.6 deg.

It prints the command-to-state latency: from a command's send to the receipt of the first
state datagram computed with it (the first state whose ``bench.command.seq`` shows it, if
the state list has that signal; else the first state whose frame started after the send).
"""

from __future__ import annotations

import collections
import json
import math
import socket
import sys
import time
from dataclasses import dataclass, field

from .bridge import BadDatagram, pack_command, parse_address, unpack_state_datagram
from .stats import Histogram

__all__ = ["ControllerOptions", "run_controller", "AntiSway"]

GAIN = 4.0             # rad/s of slew rate per rad of payload lead angle
ANGLE_GAIN = 0.3       # 1/s, slew-angle tracking
FILTER = 0.5           # s, low-pass of the lead angle


@dataclass
class ControllerOptions:
    bench: str = "127.0.0.1:50013"
    listen: str = "127.0.0.1:0"
    commands: list = field(default_factory=list)
    states: list = field(default_factory=list)
    signal: int = 1
    anti_sway: bool = False
    gain: float = GAIN
    angle_gain: float = ANGLE_GAIN
    filter: float = FILTER
    duration: float | None = None         # simulated seconds; None: while states come
    idle_timeout: float = 2.0             # s wall without a state: the bench is gone
    stats_json: str | None = None
    realtime: object = None               # a .realtime.RealtimeOptions (--cpu, ...)


class AntiSway:
    """The law of the module docstring; :meth:`command` per state."""

    def __init__(self, signal: int, feedback: bool, gain=GAIN, angle_gain=ANGLE_GAIN,
                 tau=FILTER):
        from crane_drives import SmoothRate

        from ..app.profiles import PAPER_SIGNALS

        if signal not in PAPER_SIGNALS:
            raise ValueError(f"--signal {signal}: valid {sorted(PAPER_SIGNALS)}")
        w, t1, d1, t2, d2 = PAPER_SIGNALS[signal]
        self.profile = SmoothRate(ramps=[(t1, d1, w), (t2, d2, -w)])
        self.feedback = feedback
        self.gain, self.angle_gain, self.tau = gain, angle_gain, tau
        self.e_f = 0.0

    def command(self, t, h, alpha, px, py) -> float:
        w_ref = self.profile(t + h)[1]
        if not self.feedback:
            return w_ref
        e = math.remainder(math.atan2(py, px) - alpha, 2 * math.pi)
        self.e_f += h / (self.tau + h) * (e - self.e_f)
        return w_ref + self.gain * self.e_f + self.angle_gain * (self.profile(t)[0] - alpha)


def run_controller(opts: ControllerOptions, out=None, err=None) -> int:
    out = out or sys.stdout
    err = err or sys.stderr
    from .bench import DEFAULT_COMMANDS, DEFAULT_STATES

    commands = opts.commands or list(DEFAULT_COMMANDS)
    states = opts.states or list(DEFAULT_STATES)
    need = ["crane.slew.angle", "crane.payload.pos.x", "crane.payload.pos.y"]
    missing = [n for n in need if n not in states]
    if missing:
        raise ValueError(f"--states must include {missing} (the controller's inputs)")
    if "crane.slew.rate.cmd" not in commands:
        raise ValueError("--commands must include crane.slew.rate.cmd")
    law = AntiSway(opts.signal, opts.anti_sway, opts.gain, opts.angle_gain, opts.filter)
    from .realtime import RealtimeOptions, apply, iso_now

    started = iso_now()
    realtime = apply(opts.realtime or RealtimeOptions())   # refused before anything binds
    i_alpha, i_px, i_py = (states.index(n) for n in need)
    i_seq = states.index("bench.command.seq") if "bench.command.seq" in states else None
    i_status = states.index("bench.status") if "bench.status" in states else None
    i_slew = commands.index("crane.slew.rate.cmd")
    bench = parse_address(opts.bench, "--bench")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        try:
            sock.bind(parse_address(opts.listen, "--listen"))
        except OSError as e:
            raise ValueError(f"--listen {opts.listen}: cannot bind ({e.strerror})") from None
        return _loop(opts, sock, bench, law, commands, states, i_alpha, i_px, i_py, i_seq,
                     i_status, i_slew, out, err, {"started": started, "realtime": realtime})
    finally:
        sock.close()


def _loop(opts, sock, bench, law, commands, states, i_alpha, i_px, i_py, i_seq, i_status,
          i_slew, out, err, info=None) -> int:
    m = len(states)
    values = [0.0] * len(commands)
    seq = 0
    sent = {}                                   # seq -> send ns (bounded below)
    pending = collections.deque(maxlen=1024)    # (send ns, seq) not yet seen in a state
    latency = Histogram()
    last_seq_seen = 0
    n_states = 0
    last_frame = -1
    last_t = None
    h = None
    rc = 0
    reason = "bench stopped sending"
    last_rx = time.monotonic()
    started = time.monotonic()
    sock.settimeout(0.05)

    def send():
        nonlocal seq
        seq += 1
        ns = time.time_ns()
        try:
            sock.sendto(pack_command(seq, values), bench)
        except OSError:
            return
        sent[seq] = ns
        if len(sent) > 2048:
            for k in sorted(sent)[:1024]:
                del sent[k]
        pending.append((ns, seq))

    send()                                       # the first command: drives still
    try:
        while True:
            try:
                data, _ = sock.recvfrom(65536)
            except socket.timeout:
                now = time.monotonic()
                if now - last_rx > opts.idle_timeout:
                    if n_states == 0:
                        reason, rc = "no state datagram from the bench", 1
                    break
                if n_states == 0 and now - started < opts.idle_timeout:
                    send()                       # knock until the bench answers
                continue
            except ConnectionRefusedError:
                time.sleep(0.05)
                if n_states == 0:
                    send()
                continue
            # take the newest state queued
            sock.setblocking(False)
            try:
                while True:
                    try:
                        data, _ = sock.recvfrom(65536)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
            finally:
                sock.settimeout(0.05)
            now_ns = time.time_ns()
            last_rx = time.monotonic()
            try:
                frame, wall_ns, t, st = unpack_state_datagram(data, m)
            except BadDatagram:
                continue
            if frame <= last_frame:
                continue
            n_states += 1
            if last_t is not None and frame > last_frame:
                h = (t - last_t) / (frame - last_frame)
            last_frame, last_t = frame, t
            if i_seq is not None:
                s = int(st[i_seq])
                if s > last_seq_seen and s in sent:
                    latency.add(now_ns - sent[s])
                last_seq_seen = max(last_seq_seen, s)
            else:
                newest = None
                while pending and pending[0][0] <= wall_ns:
                    newest = pending.popleft()
                if newest is not None:
                    latency.add(now_ns - newest[0])
            if i_status is not None and st[i_status] != 0.0:
                reason, rc = f"the bench stopped (bench.status = 1 at t = {t:g} s)", 1
                break
            if opts.duration is not None and t >= opts.duration:
                reason = f"t = {t:g} s reached"
                break
            values[i_slew] = law.command(t, h or 0.01, st[i_alpha], st[i_px], st[i_py])
            send()
    except KeyboardInterrupt:
        reason, rc = "interrupted", 130
    s = latency.summary()
    print(f"controller: {reason}; {n_states} states, {seq} commands sent "
          f"({'anti-sway' if law.feedback else 'open loop'}, paper signal {opts.signal})\n"
          f"controller: command-to-state latency p50/p99/p99.9/max {s['p50_us']:.0f}/"
          f"{s['p99_us']:.0f}/{s['p99.9_us']:.0f}/{s['max_us']:.0f} us over {s['count']} "
          f"commands", file=out, flush=True)
    if opts.stats_json:
        from .realtime import host, iso_now

        info = info or {}
        with open(opts.stats_json, "w") as f:
            json.dump({"schema": 2, "started": info.get("started"), "ended": iso_now(),
                       "host": host(), "realtime": info.get("realtime"),
                       "options": {"bench": opts.bench, "listen": opts.listen,
                                   "commands": commands, "states": states,
                                   "signal": opts.signal, "anti_sway": opts.anti_sway,
                                   "gain": opts.gain, "angle_gain": opts.angle_gain,
                                   "filter": opts.filter, "duration": opts.duration,
                                   "idle_timeout": opts.idle_timeout},
                       "states": n_states, "commands": seq, "latency": s, "reason": reason,
                       "exit": rc}, f, indent=1)
    return rc
