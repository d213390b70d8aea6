"""Fuzz of the bench's datagram parser and the checkpoint reader (issue 22): random bytes,
bit flips and truncations of valid inputs. Each input either parses into something valid or
is refused with the module's own error (a counted drop reason, a one-line
:class:`CheckpointError`); no other exception, no hang. Bounded: a fixed number of
derandomized examples each, no deadline (a loaded machine must not fail it)."""

from __future__ import annotations

import math
import socket
import subprocess
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crane_cosim.engine.checkpoint import CheckpointError, read_checkpoint
from crane_cosim.hil.bridge import (
    DROP_REASONS,
    BadDatagram,
    CommandSource,
    pack_command,
    unpack_command,
)

from fmu_host import EXE

N = 3
FUZZ = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def _valid(seq, values):
    return pack_command(seq, values)


def _mutations():
    good = st.builds(_valid, st.integers(0, 2**64 - 1),
                     st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=N,
                              max_size=N))

    def flip(data, bits):
        b = bytearray(data)
        for i in bits:
            b[i % len(b)] ^= 1 << (i // len(b) % 8)
        return bytes(b)

    flipped = st.builds(flip, good, st.lists(st.integers(0, 10**6), min_size=1, max_size=8))
    cut = st.builds(lambda d, n: d[:n], good, st.integers(0, 60))
    longer = st.builds(lambda d, x: d + x, good, st.binary(min_size=1, max_size=16))
    return st.one_of(st.binary(max_size=80), flipped, cut, longer, good)


@FUZZ
@given(data=_mutations())
def test_the_datagram_parser_parses_or_names_a_reason(data):
    try:
        seq, values = unpack_command(data, N)
    except BadDatagram as e:
        assert e.reason in DROP_REASONS
        return
    assert 0 <= seq < 2**64 and len(values) == N
    assert all(math.isfinite(v) for v in values)


def test_the_bench_source_survives_a_stream_of_mutated_datagrams():
    """The real socket path: 2000 mutated datagrams then one valid one; every datagram is
    counted once (applied or dropped by reason), the valid one is in force."""
    import random

    rng = random.Random(22)
    bench = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bench.bind(("127.0.0.1", 0))
    bench.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        src = CommandSource(bench, ["a.x", "a.y", "a.z"], [0.0] * 3, session_timeout=1.0)
        base = pack_command(1, [0.1, 0.2, 0.3])
        sent = 0
        for k in range(2000):
            b = bytearray(base)
            for _ in range(rng.randint(1, 6)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            if rng.random() < 0.3:
                b = b[:rng.randrange(len(b) + 1)]
            ctl.sendto(bytes(b), bench.getsockname())
            sent += 1
            if k % 200 == 0:
                src.values(0.0, 0.01)
        ctl.sendto(pack_command(2**63, [0.01, 0.02, 0.03]), bench.getsockname())
        sent += 1
        deadline = time.monotonic() + 10
        while src.received < sent and time.monotonic() < deadline:
            src.values(0.5, 0.01)
            time.sleep(0.001)
        assert src.received == sent
        assert src.applied + sum(src.dropped.values()) == sent
        assert src.current == [0.01, 0.02, 0.03]
    finally:
        bench.close()
        ctl.close()


@pytest.fixture(scope="module")
def checkpoint_bytes(fmus, tmp_path_factory):
    """A real checkpoint of a short run."""
    d = tmp_path_factory.mktemp("ck")
    r = subprocess.run([*EXE, "run", "paper-wind-10t", "--ssp", str(fmus["SSP"]), "--stop", "2",
                        "--no-plots", "--no-progress", "--out", str(d), "--checkpoint",
                        str(d / "ck.zip")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = (d / "ck.zip").read_bytes()
    read_checkpoint(d / "ck.zip")                 # the unmutated one reads
    return data


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(flips=st.lists(st.integers(0, 2**31), min_size=0, max_size=6),
       cut=st.one_of(st.none(), st.integers(0, 10**6)))
def test_the_checkpoint_reader_reads_or_refuses_in_one_line(checkpoint_bytes, tmp_path,
                                                             flips, cut):
    b = bytearray(checkpoint_bytes)
    for i in flips:
        b[i % len(b)] ^= 1 << (i // len(b) % 8)
    if cut is not None:
        b = b[:cut % (len(b) + 1)]
    path = tmp_path / "m.zip"
    path.write_bytes(bytes(b))
    try:
        ck = read_checkpoint(path)
    except CheckpointError as e:
        assert "\n" not in str(e) and str(e)
        return
    # read: every FMU state passed its checksum; its time is a finite number
    assert math.isfinite(ck.time) and set(ck.slaves) == set(ck.header["slaves"])
