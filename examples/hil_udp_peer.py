"""A UDP peer of the HIL bench: start ``crane-cosim hil`` on loopback, command the slew
drive, read the state datagrams.

    python examples/hil_udp_peer.py [CraneWind.ssp]    # default: build/CraneWind.ssp

The peer knows nothing of crane-cosim but the wire format (little-endian, version 1;
``crane-cosim hil --describe`` prints it as JSON):

* command = header ``<4sHHQ`` (``b"CCMD"``, 1, n, sequence) + n float64 in ``--commands``
  order (default: slew, luff, hoist rate commands);
* state, one per frame = header ``<4sHHQqd`` (``b"CSTA"``, 1, m, frame k, wall-clock ns of
  the frame's start, simulation time) + m float64 in ``--states`` order.

The bench runs 20 s of simulated time at ``--factor 5`` (10 ms frames, 4 s of wall clock
once it runs; ``--max-overruns 0``, so a busy machine makes it late, never stops it),
listening on 127.0.0.1 only, and sends its states to the sender of the last valid command
(``--send auto``); its watchdog holds the drives when no command came for
``--command-timeout`` (5 s of simulated time here). The peer commands 0.02 rad/s of slew
every few milliseconds, reads every state, checks that the slew rate follows, and leaves no
process behind.
"""

import json
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ssp = Path(sys.argv[1] if len(sys.argv) > 1 else "build/CraneWind.ssp")
CLI = [sys.executable, "-m", "crane_cosim.cli"]          # the same as the `crane-cosim` command
CMD, STATE = struct.Struct("<4sHHQ"), struct.Struct("<4sHHQqd")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# the layout of the default signal lists, from the bench itself
layout = json.loads(subprocess.run(CLI + ["hil", "--describe", "--ssp", str(ssp)],
                                   capture_output=True, text=True, check=True,
                                   timeout=120).stdout)
commands = [s["name"] for s in layout["command"]["signals"]]
states = [s["name"] for s in layout["state"]["signals"]]
slew_rate = states.index("crane.slew.rate")

port = free_port()
peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
peer.bind(("127.0.0.1", 0))
peer.settimeout(0.005)
out = tempfile.mkdtemp(prefix="hil-peer-")
bench = subprocess.Popen(CLI + ["hil", "paper-slew-50t", "--ssp", str(ssp),
                                "--listen", f"127.0.0.1:{port}", "--send", "auto",
                                "--duration", "20", "--factor", "5", "--max-overruns", "0",
                                "--command-timeout", "5", "--quiet", "--no-plots",
                                "--out", out], stdout=subprocess.DEVNULL,
                         stderr=open(Path(out) / "bench.err", "w"))
seq, rows, deadline = 0, [], time.monotonic() + 120
try:
    while bench.poll() is None and time.monotonic() < deadline:
        seq += 1                                       # a command every 5 ms of wall clock
        values = [0.02 if c == "crane.slew.rate.cmd" else 0.0 for c in commands]
        peer.sendto(CMD.pack(b"CCMD", 1, len(values), seq)
                    + struct.pack(f"<{len(values)}d", *values), ("127.0.0.1", port))
        until = time.monotonic() + 0.005               # read states for 5 ms, then command
        try:
            while time.monotonic() < until:
                data = peer.recv(65536)
                magic, version, m, k, wall_ns, t = STATE.unpack_from(data)
                assert (magic, version, m) == (b"CSTA", 1, len(states))
                rows.append((k, t, struct.unpack_from(f"<{m}d", data, STATE.size)))
        except socket.timeout:
            pass
    bench.wait(timeout=30)
finally:
    if bench.poll() is None:                           # never leave the bench running
        bench.kill()
        bench.wait()
    peer.close()

print(f"bench exit {bench.returncode}; {len(rows)} state datagrams, frames "
      f"{rows[0][0]}..{rows[-1][0]}, t = {rows[-1][1]:.2f} s")
print(f"slew rate at the end {rows[-1][2][slew_rate]:.4f} rad/s (commanded 0.02)")
assert bench.returncode == 0, (Path(out) / "bench.err").read_text()
assert len(rows) > 100 and abs(rows[-1][2][slew_rate] - 0.02) < 1e-3
