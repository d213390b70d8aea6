"""The bench's UDP command port against an attacker and a careless user (issue 22 items 2, 3,
5 and 20): sequence sessions that survive wraps and restarts, loopback-only unless asked
for, ``--send auto`` only to allowed peers, out-of-range commands dropped, a bounded OPC UA
rate. Real sockets on 127.0.0.1, the bench's real :class:`CommandSource`; the refusals
through the real command, before anything binds."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from crane_cosim.hil.bridge import CommandSource, Peers, Sessions, pack_command

EXE = [sys.executable, "-m", "crane_cosim.cli"]
NAMES = ["crane.slew.rate.cmd", "crane.luff.rate.cmd", "crane.hoist.rate.cmd"]


@pytest.fixture
def bench_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


@pytest.fixture
def controllers():
    """Two controller sockets on loopback (two senders)."""
    socks = []
    for _ in range(2):
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.bind(("127.0.0.1", 0))
        socks.append(c)
    yield socks
    for c in socks:
        c.close()


def _deliver(src, t, h=0.01):
    """Poll until the datagrams in flight on loopback have arrived (bounded)."""
    import time

    before = src.received
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        src.values(t, h)
        if src.received > before:
            # a few more polls for datagrams sent together
            for _ in range(20):
                time.sleep(0.002)
                src.values(t, h)
            return
        time.sleep(0.002)
    raise AssertionError("no datagram arrived within 5 s")


def _send(sock, dest, seq, values=(0.01, 0.0, 0.0)):
    sock.sendto(pack_command(seq, values), dest)


def test_one_datagram_at_2_64_minus_1_locks_nobody_out(bench_socket, controllers):
    """Before: one datagram numbered 2**64-1 made every later command stale for good."""
    dest = bench_socket.getsockname()
    src = CommandSource(bench_socket, NAMES, [0.0] * 3, session_timeout=0.2)
    a, b = controllers
    _send(b, dest, 2**64 - 1, (0.02, 0.0, 0.0))     # a stray or hostile sender
    _deliver(src, 0.0)
    assert src.current[0] == 0.02
    _send(a, dest, 1, (0.01, 0.0, 0.0))             # the real controller, numbering from 1
    _deliver(src, 0.01)
    assert src.current[0] == 0.01 and src.dropped["stale"] == 0
    _send(a, dest, 2, (0.03, 0.0, 0.0))
    _deliver(src, 0.02)
    assert src.current[0] == 0.03


def test_a_session_continues_across_the_64_bit_wrap(bench_socket, controllers):
    dest = bench_socket.getsockname()
    src = CommandSource(bench_socket, NAMES, [0.0] * 3, session_timeout=0.2)
    a = controllers[0]
    for i, seq in enumerate((2**64 - 2, 2**64 - 1, 0, 1)):
        _send(a, dest, seq, (0.001 * (i + 1), 0.0, 0.0))
        _deliver(src, 0.01 * i)
        assert src.current[0] == pytest.approx(0.001 * (i + 1)), seq
    assert src.dropped["stale"] == 0 and src.applied == 4


def test_an_old_datagram_never_wins_over_a_newer_one(bench_socket, controllers):
    """Overtaken or repeated datagrams of one sender stay stale, the wrap included."""
    dest = bench_socket.getsockname()
    src = CommandSource(bench_socket, NAMES, [0.0] * 3, session_timeout=0.2)
    a = controllers[0]
    _send(a, dest, 10, (0.05, 0.0, 0.0))
    _deliver(src, 0.0)
    for old in (10, 9, 1, 2**64 - 1, 10 + 2**63):    # duplicate, overtaken, far behind
        _send(a, dest, old, (0.5, 0.0, 0.0))
        _deliver(src, 0.01)
        assert src.current[0] == 0.05, old
    assert src.dropped["stale"] == 5


def test_a_controller_restarted_on_the_same_port_starts_a_new_session(bench_socket):
    """Numbering from 1 again after the sender was silent for the command timeout (the
    watchdog has stopped the drives by then); a restart on a new port is a new sender."""
    dest = bench_socket.getsockname()
    src = CommandSource(bench_socket, NAMES, [0.0] * 3, session_timeout=0.2)
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.bind(("127.0.0.1", 0))
    port = c.getsockname()[1]
    try:
        _send(c, dest, 5000, (0.05, 0.0, 0.0))
        _deliver(src, 1.0)
        _send(c, dest, 1, (0.02, 0.0, 0.0))         # within the timeout: an old datagram
        _deliver(src, 1.1)
        assert src.current[0] == 0.05 and src.dropped["stale"] == 1
        c.close()
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        c.bind(("127.0.0.1", port))                 # the restarted controller, same port
        _send(c, dest, 1, (0.03, 0.0, 0.0))
        _deliver(src, 1.3)                          # silent for 0.3 s > 0.2 s
        assert src.current[0] == 0.03
    finally:
        c.close()


def test_sessions_are_bounded_in_memory():
    s = Sessions(timeout=1.0)
    for port in range(2000):
        assert s.accept(("127.0.0.1", port), 1, 0.0)
    assert len(s.last) <= Sessions.LIMIT


def test_non_loopback_senders_are_dropped_unless_named_as_peers():
    p = Peers()
    assert p.allows(("127.0.0.1", 5)) and p.allows(("127.8.9.10", 5))
    assert not p.allows(("192.0.2.7", 5))
    q = Peers(["192.0.2.7", "198.51.100.1:4000"])
    assert q.allows(("192.0.2.7", 1)) and q.allows(("198.51.100.1", 4000))
    assert not q.allows(("198.51.100.1", 4001)) and not q.allows(("192.0.2.8", 1))


def test_out_of_range_commands_are_dropped_with_reason_range(bench_socket, controllers):
    dest = bench_socket.getsockname()
    src = CommandSource(bench_socket, NAMES, [0.0] * 3, session_timeout=0.2,
                        ranges=[(-0.1, 0.1), (-0.05, 0.05), (-1.0, 1.0)])
    a = controllers[0]
    _send(a, dest, 1, (0.05, 0.0, 0.0))
    _deliver(src, 0.0)
    _send(a, dest, 2, (1e300, 0.0, 0.0))
    _deliver(src, 0.01)
    assert src.current == [0.05, 0.0, 0.0] and src.dropped["range"] == 1


def _refused(*args):
    r = subprocess.run([*EXE, "hil", *args], capture_output=True, text=True, timeout=120)
    return r.returncode, r.stderr.strip().splitlines()


@pytest.mark.parametrize("args, words", [
    (["--listen", "0.0.0.0:0"], ["not loopback", "--insecure"]),
    (["--listen", "0.0.0.0:0", "--insecure"], ["--peer"]),
    (["--listen", "127.0.0.1:0", "--peer", "no-such-host.invalid"], ["--peer", "unknown"]),
    (["--listen", "127.0.0.1:0", "--opcua", "opc.tcp://127.0.0.1:4840/x", "--opcua-rate",
      "1e9"], ["--opcua-rate", "once per frame"]),
])
def test_refused_in_one_line_before_binding(args, words):
    """Exit 2, one line, before any socket is bound or any FMU loaded (the SSP named does
    not exist: a run that got as far as loading it would say so instead)."""
    rc, lines = _refused("--ssp", "/nonexistent/CraneWind.ssp", *args)
    assert rc == 2 and len(lines) == 1, lines
    assert all(w in lines[0] for w in words), lines[0]

