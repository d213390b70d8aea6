"""HIL bench timing, printed (never asserted): `crane-cosim hil` paced at 10 ms and 1 ms
frames with the reference controller attached (lateness p50/p99/p99.9/max, overruns,
achieved real-time factor, command-to-state latency), and side by side libcosim's real-time
mode on the same FMUs and frame (`CosimExecution.real_time_simulation_enabled`,
`real_time_factor_target`; run by `start()` -- libcosim paces its own loop
`step(); timer.sleep()`, not a single `step()` call -- and each step time-stamped when its
clock is first seen to advance; its lateness is that time minus `T0 + k h`).

With ``--opcua`` it also runs the bench at a 10 ms frame with an OPC UA server twice (issue
14): without a client, and with an asyncua client (in another process) subscribed to every
state at 50 ms, and prints the lateness of both beside the run without a server.

With ``--bench-args`` / ``--controller-args`` the bench's and the controller's processes get
extra options (issue 27: ``--cpu``, ``--rt-priority``, ``--lock-memory``; what was in force
is printed from their statistics files); ``--ssp`` picks the system (CraneWindOne.ssp: the
one-FMU system); ``--no-libcosim`` skips libcosim's run.

    python bench/hil.py [--seconds 60] [--frames 0.01,0.001] [--opcua] [--only-opcua]
                        [--ssp SSP] [--bench-args "--cpu 1 --rt-priority 50"]
                        [--controller-args "--cpu 0 --rt-priority 40"] [--no-libcosim]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_common import EXE, free_port

STATES = ("crane.slew.angle,crane.slew.rate,crane.payload.pos.x,crane.payload.pos.y,"
          "crane.payload.swing.y,bench.watchdog,bench.status,bench.command.seq")


def ours(ssp, frame, seconds, out, bench_args=(), controller_args=()):
    port = free_port()
    cj, bj = out / f"ctl-{frame}.json", out / f"bench-{frame}.json"
    ctl = subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port}", "--anti-sway",
                            "--states", STATES, "--duration", str(seconds),
                            "--idle-timeout", "30", "--stats-json", str(cj),
                            *controller_args], stdout=subprocess.DEVNULL)
    try:
        r = subprocess.run([*EXE, "hil", "--ssp", str(ssp), "--listen", f"127.0.0.1:{port}",
                            "--frame", str(frame), "--duration", str(seconds), "--states",
                            STATES, "--max-overruns", "0", "--quiet", "--out", str(out),
                            "--output-interval", "0.01" if frame < 0.01 else str(frame),
                            "--stats-json", str(bj), *bench_args], capture_output=True,
                           text=True, timeout=seconds * 3 + 60)
        if r.returncode != 0:
            raise SystemExit(r.stderr)
        ctl.wait(timeout=60)
    finally:
        if ctl.poll() is None:
            ctl.kill()
            ctl.wait()
    return json.loads(bj.read_text()), json.loads(cj.read_text())


OPCUA_CLIENT = r"""
import asyncio, logging, sys
from asyncua import Client
logging.getLogger("asyncua").setLevel(logging.ERROR)
async def main(url, names, seconds):
    n = [0]
    class H:
        def datachange_notification(self, node, val, data):
            n[0] += 1
    for _ in range(100):
        try:
            async with Client(url, timeout=10) as c:
                sub = await c.create_subscription(50, H())
                await sub.subscribe_data_change([c.get_node(f"ns=2;s={x}") for x in names])
                await asyncio.sleep(seconds)
                print(n[0])
                return
        except (OSError, asyncio.TimeoutError):
            await asyncio.sleep(0.1)
asyncio.run(main(sys.argv[1], sys.argv[2].split(","), float(sys.argv[3])))
"""


def with_opcua(ssp, seconds, out, client):
    """The bench (10 ms frame, controller attached) with ``--opcua``; ``client``: an asyncua
    client subscribed to every state at 50 ms during the run."""
    import socket as so

    s = so.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    url = f"opc.tcp://127.0.0.1:{port}/crane-cosim"
    port_udp = free_port()
    bj = out / f"bench-opcua-{client}.json"
    ctl = subprocess.Popen([*EXE, "controller", "--bench", f"127.0.0.1:{port_udp}",
                            "--anti-sway", "--states", STATES, "--duration", str(seconds),
                            "--idle-timeout", "30"], stdout=subprocess.DEVNULL)
    cl = None
    try:
        bench = subprocess.Popen([*EXE, "hil", "--ssp", str(ssp), "--listen",
                                  f"127.0.0.1:{port_udp}", "--duration", str(seconds),
                                  "--states", STATES, "--max-overruns", "0", "--quiet",
                                  "--out", str(out), "--stats-json", str(bj), "--opcua", url],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if client:
            cl = subprocess.Popen([sys.executable, "-c", OPCUA_CLIENT, url,
                                   STATES.replace(",bench.command.seq", ""),
                                   str(seconds * 0.9)], stdout=subprocess.PIPE, text=True)
        _o, e = bench.communicate(timeout=seconds * 3 + 60)
        if bench.returncode != 0:
            raise SystemExit(e)
        notes = int(cl.communicate(timeout=60)[0].strip() or 0) if cl else 0
        ctl.wait(timeout=60)
    finally:
        for p in (ctl, cl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    return json.loads(bj.read_text()), notes


def print_lateness(title, b):
    lat = b["lateness"]
    print(f"{title}:\n  lateness p50/p99/p99.9/max  {lat['p50_us']:.0f}/{lat['p99_us']:.0f}/"
          f"{lat['p99.9_us']:.0f}/{lat['max_us']:.0f} us; overruns {b['overruns']} of "
          f"{b['frames']}; RTF {b['achieved_factor']:.5f}")


def libcosim(ssp, frame, seconds):
    from libcosimpy import CosimLogging

    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    from libcosimpy.CosimExecution import CosimExecution

    h_ns = round(frame * 1e9)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=h_ns)
    ex.real_time_simulation_enabled(True)
    ex.real_time_factor_target(1.0)
    n = round(seconds / frame)
    # libcosim paces only its own loop (start()/simulate_until: step(); timer.sleep()), not
    # a single step(): run it with start() and time-stamp each step from here by polling its
    # clock (status().current_time) -- the first time a step's time is seen is when it
    # returned, within the poll's few microseconds
    stamps = np.zeros(n + 1, dtype=np.int64)
    ex.start()
    seen = -1
    try:
        while seen < n:
            k = ex.status().current_time // h_ns
            if k > seen:
                now = time.monotonic_ns()
                stamps[seen + 1:min(k, n) + 1] = now
                seen = k
    finally:
        ex.stop()
    late = (stamps - stamps[0]) - np.arange(n + 1) * h_ns
    late = late[1:] - min(0, late[1:].min())     # relative to the earliest start seen
    rtf = (n * h_ns) / (stamps[-1] - stamps[0])
    return late / 1e3, rtf, int(np.sum(np.diff(stamps) > 2 * h_ns))


def pct(a):
    return "/".join(f"{np.percentile(a, p):.0f}" for p in (50, 99, 99.9)) + f"/{a.max():.0f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--frames", default="0.01,0.001")
    ap.add_argument("--ssp")
    ap.add_argument("--opcua", action="store_true", help="also the OPC UA runs (10 ms)")
    ap.add_argument("--only-opcua", action="store_true", help="only the OPC UA runs")
    ap.add_argument("--bench-args", default="", help="extra options of `crane-cosim hil`")
    ap.add_argument("--controller-args", default="",
                    help="extra options of `crane-cosim controller`")
    ap.add_argument("--no-libcosim", action="store_true", help="skip libcosim's run")
    a = ap.parse_args()
    ssp = a.ssp or subprocess.check_output([*EXE, "cache", "--build"], text=True).strip()
    out = Path(tempfile.mkdtemp(prefix="hil-bench-"))
    print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; {a.seconds:g} s per run; "
          f"{Path(ssp).name}; bench {a.bench_args or '-'}; controller "
          f"{a.controller_args or '-'}")
    if a.opcua or a.only_opcua:
        b, _c = ours(ssp, 0.01, a.seconds, out)
        print_lateness("hil, frame 10 ms, controller, no OPC UA server", b)
        b, _n = with_opcua(ssp, a.seconds, out, client=False)
        print_lateness("hil --opcua, frame 10 ms, controller, no OPC UA client", b)
        b, n = with_opcua(ssp, a.seconds, out, client=True)
        print_lateness(f"hil --opcua, frame 10 ms, controller, a client subscribed to all "
                       f"states at 50 ms ({n} notifications)", b)
        if a.only_opcua:
            return
    for frame in (float(f) for f in a.frames.split(",")):
        b, c = ours(ssp, frame, a.seconds, out, shlex.split(a.bench_args),
                    shlex.split(a.controller_args))
        lat, cmp_ = b["lateness"], b["compute"]
        lc = c["latency"]
        print(f"crane-cosim hil, frame {frame * 1e3:g} ms, factor 1, controller attached:")
        print(f"  lateness p50/p99/p99.9/max  {lat['p50_us']:.0f}/{lat['p99_us']:.0f}/"
              f"{lat['p99.9_us']:.0f}/{lat['max_us']:.0f} us")
        print(f"  compute  p50/p99/max        {cmp_['p50_us']:.0f}/{cmp_['p99_us']:.0f}/"
              f"{cmp_['max_us']:.0f} us")
        print(f"  overruns {b['overruns']} of {b['frames']} "
              f"({100 * b['overruns'] / max(b['frames'], 1):.3f} %), RTF "
              f"{b['achieved_factor']:.5f}, GC collections {b['gc_collections']} "
              f"(in an overrun frame: {b['gc_in_overrun']})")
        print(f"  command-to-state latency p50/p99/p99.9/max {lc['p50_us']:.0f}/"
              f"{lc['p99_us']:.0f}/{lc['p99.9_us']:.0f}/{lc['max_us']:.0f} us "
              f"(frame + 0.5 ms = {frame * 1e6 + 500:.0f} us)")
        for who, st in (("bench", b), ("controller", c)):
            rt = st.get("realtime") or {}
            print(f"  {who}: {rt.get('policy')} {rt.get('priority')}, CPUs "
                  f"{rt.get('affinity')}, memory locked {rt.get('memory_locked')}")
        print(f"  load average at the end {os.getloadavg()[0]:.1f}")
        if a.no_libcosim:
            continue
        try:
            late, rtf, slow = libcosim(ssp, frame, a.seconds)
        except Exception as e:  # noqa: BLE001
            print(f"  libcosim: failed ({e})")
            continue
        print(f"libcosim real-time mode, same FMUs, frame {frame * 1e3:g} ms:")
        print(f"  lateness p50/p99/p99.9/max  {pct(late)} us (step() returns vs T0 + k h)")
        print(f"  RTF {rtf:.5f}; steps taking > 2 frames: {slow}")
        print(f"  ratio of lateness p99, ours / libcosim: "
              f"{lat['p99_us'] / max(np.percentile(late, 99), 1e-9):.3f}")


if __name__ == "__main__":
    main()
