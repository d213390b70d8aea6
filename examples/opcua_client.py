"""An OPC UA client (asyncua) reading and writing the nodes of a HIL bench on loopback.

    python examples/opcua_client.py [CraneWind.ssp]    # default: build/CraneWind.ssp
    # needs the hil extra: pip install 'crane-cosim[hil]'

Starts ``crane-cosim hil --opcua opc.tcp://127.0.0.1:<port>/crane-cosim`` (loopback:
anonymous, no security) at ``--factor 2`` (watchdog: ``--command-timeout 5`` s), then:
looks up the namespace ``urn:crane-cosim`` (index 2), reads ``bench.time`` and the payload
swing with its ``EngineeringUnits``, writes the slew command ``ns=2;s=crane.slew.rate.cmd``
and reads the slew rate follow it, and checks that a state node refuses a write
(``BadNotWritable``). Ends the bench with Ctrl-C
(SIGINT: exit 130, its CSV complete); every wait is bounded, no process is left behind.
"""

import asyncio
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asyncua import Client, ua

ssp = Path(sys.argv[1] if len(sys.argv) > 1 else "build/CraneWind.ssp")
CLI = [sys.executable, "-m", "crane_cosim.cli"]          # the same as the `crane-cosim` command


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def connect(url: str, deadline: float) -> Client:
    while True:                                        # the bench loads its FMUs first
        client = Client(url, timeout=5)
        try:
            await client.connect()
            return client
        except (OSError, asyncio.TimeoutError, ua.UaError):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def session(url: str) -> None:
    client = await connect(url, time.monotonic() + 120)
    try:
        ns = await client.get_namespace_index("urn:crane-cosim")
        t = await client.get_node(f"ns={ns};s=bench.time").read_value()
        swing = client.get_node(f"ns={ns};s=crane.payload.swing.y")
        eu = await (await swing.get_child(["0:EngineeringUnits"])).read_value()
        print(f"namespace {ns}; bench.time {t:.2f} s; crane.payload.swing.y "
              f"{await swing.read_value():+.5f} {eu.DisplayName.Text} (UNECE {eu.UnitId})")
        cmd = client.get_node(f"ns={ns};s=crane.slew.rate.cmd")
        rate = client.get_node(f"ns={ns};s=crane.slew.rate")
        end = time.monotonic() + 60
        while time.monotonic() < end:                  # a write per 50 ms feeds the watchdog
            await cmd.write_value(ua.DataValue(ua.Variant(0.02, ua.VariantType.Double)))
            if abs(await rate.read_value() - 0.02) < 1e-4:
                break
            await asyncio.sleep(0.05)
        r = await rate.read_value()
        print(f"wrote crane.slew.rate.cmd = 0.02; crane.slew.rate reads {r:.5f} rad/s")
        assert abs(r - 0.02) < 1e-4
        try:
            await swing.write_value(ua.DataValue(ua.Variant(1.0, ua.VariantType.Double)))
            raise AssertionError("a state node accepted a write")
        except ua.UaStatusCodeError as e:
            print(f"a write of crane.payload.swing.y is refused: {type(e).__name__}")
            assert e.code == ua.StatusCodes.BadNotWritable
    finally:
        await client.disconnect()


url = f"opc.tcp://127.0.0.1:{free_port()}/crane-cosim"
out = tempfile.mkdtemp(prefix="opcua-client-")
bench = subprocess.Popen(CLI + ["hil", "paper-slew-50t", "--ssp", str(ssp), "--opcua", url,
                                "--listen", f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
                                "--factor", "2", "--duration", "600", "--max-overruns", "0",
                                "--command-timeout", "5",
                                "--quiet", "--no-plots", "--out", out],
                         stdout=subprocess.DEVNULL, stderr=open(Path(out) / "bench.err", "w"))
try:
    asyncio.run(asyncio.wait_for(session(url), timeout=240))
    bench.send_signal(signal.SIGINT)                   # Ctrl-C: the bench ends, exit 130
    bench.wait(timeout=60)
finally:
    if bench.poll() is None:
        bench.kill()
        bench.wait()
print(f"bench exit {bench.returncode}")
assert bench.returncode == 130, (Path(out) / "bench.err").read_text()
