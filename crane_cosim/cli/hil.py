"""``crane-cosim hil`` and ``controller``: the real-time bench with its UDP bridge and OPC UA
server, and the reference controller that drives it."""

from __future__ import annotations

import sys

from ._common import Interrupts, UsageError, names
from .view import add_dashboard_options


def _cmd_hil(a) -> int:
    import json

    from ..hil.bench import (
        DEFAULT_COMMANDS,
        DEFAULT_STATES,
        BenchOptions,
        describe_bench,
        run_bench,
    )

    opts = BenchOptions(
        target=a.target, frame=a.frame, factor=a.factor, duration=a.duration, listen=a.listen,
        send=a.send, commands=names(a.commands) or list(DEFAULT_COMMANDS),
        states=names(a.states) or list(DEFAULT_STATES), command_timeout=a.command_timeout,
        latch=a.latch, max_overruns=a.max_overruns, stats_json=a.stats_json, out=a.out,
        ssp=a.ssp, spin=a.spin, output_interval=a.output_interval, status=not a.quiet,
        plot=not a.no_plots, faults=a.faults, checkpoint=a.checkpoint,
        peers=[p for item in a.peer or [] for p in names(item)], insecure=a.insecure,
        realtime=_realtime(a))
    if a.opcua is None and (a.opcua_rate is not None or a.opcua_users or a.opcua_cert
                            or a.opcua_trust):
        raise UsageError("--opcua-rate, --opcua-users, --opcua-cert and --opcua-trust need "
                         "--opcua URL")
    if a.opcua is not None:
        from ..hil.opcua import OpcuaConfig

        # with a users file the OPC UA endpoint is secure; --insecure then concerns UDP only
        opts.opcua = OpcuaConfig(a.opcua, a.opcua_rate, a.opcua_users, a.opcua_cert,
                                 a.insecure and not a.opcua_users, a.opcua_trust)
    if a.dashboard_users and not a.dashboard:
        raise UsageError("--dashboard-users needs --dashboard HOST:PORT")
    if a.dashboard and not a.describe:
        from ..dashboard import BenchDashboard, DashboardConfig

        # with a users file the dashboard is secure; --insecure then concerns the rest
        opts.dashboard = BenchDashboard(DashboardConfig(
            a.dashboard, a.dashboard_users, a.insecure and not a.dashboard_users,
            a.dashboard_rate))
    if not a.describe:
        from ..engine.files import writable_file, writable_folder

        writable_folder(a.out, "--out")
        if a.checkpoint:
            writable_file(a.checkpoint, "--checkpoint")
        if a.stats_json:
            writable_file(a.stats_json, "--stats-json")
    if a.resume and not a.describe:
        from ..app.checkpoint import Resume

        opts.resume = Resume(a.resume)          # read and verified before anything binds
    if a.describe:
        print(json.dumps(describe_bench(opts), indent=1))
        return 0
    with Interrupts() as intr:
        rc = run_bench(opts, stop=lambda: intr.signal is not None)
    if intr.signal is not None:
        print("hil: interrupted; the CSV keeps every row recorded", file=sys.stderr)
        return intr.exit_code
    return rc


def _cmd_controller(a) -> int:
    from ..engine.files import writable_file
    from ..hil.controller import ControllerOptions, run_controller

    if a.stats_json:
        writable_file(a.stats_json, "--stats-json")
    return run_controller(ControllerOptions(
        bench=a.bench, listen=a.listen, commands=names(a.commands) or [],
        states=names(a.states) or [], signal=a.signal, anti_sway=a.anti_sway, gain=a.gain,
        angle_gain=a.angle_gain, filter=a.filter, duration=a.duration,
        idle_timeout=a.idle_timeout, stats_json=a.stats_json, realtime=_realtime(a)))


def _realtime(a):
    """``--cpu``, ``--rt-priority``, ``--lock-memory`` (crane_cosim/hil/realtime.py)."""
    from ..hil.realtime import RealtimeOptions, parse_cpu_list

    return RealtimeOptions(parse_cpu_list(a.cpu) if a.cpu is not None else None,
                           a.rt_priority, a.lock_memory)


def _add_realtime(p, who) -> None:
    p.add_argument("--cpu", metavar="LIST",
                   help=f"run the {who} on these CPUs only (affinity), e.g. 1 or 0,2 or 2-3")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="SCHED_FIFO real-time priority N (1-99; needs CAP_SYS_NICE, e.g. root, "
                        "or ulimit -r >= N; refused otherwise)")
    p.add_argument("--lock-memory", action="store_true",
                   help="lock the process's memory in RAM (mlockall; needs CAP_IPC_LOCK or a "
                        "large enough ulimit -l; refused otherwise)")


def add_parsers(sub) -> None:
    from ..hil.bench import DEFAULT_LISTEN

    h = sub.add_parser("hil", help="HIL bench: real-time run with a UDP signal bridge")
    h.add_argument("target", nargs="?", default="paper-slew-50t", metavar="SCENARIO|PARAMETER-SET",
                   help="scenario or parameter set of the SSP (default paper-slew-50t; the "
                        "commands come from UDP, not from the scenario's drives)")
    h.add_argument("--frame", type=float, default=0.01, help="frame = communication step [s]")
    h.add_argument("--factor", type=float, default=1.0, help="real-time factor target")
    h.add_argument("--duration", type=float, help="simulated time [s] (default: until Ctrl-C)")
    h.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help=f"where commands come in (default {DEFAULT_LISTEN}; port 0: any)")
    h.add_argument("--peer", action="append", metavar="HOST[:PORT]",
                   help="a controller that may send commands from off loopback (repeatable "
                        "or comma-separated; loopback senders are always allowed); --send "
                        "auto answers only allowed senders")
    h.add_argument("--send", default="auto", metavar="HOST:PORT|auto",
                   help="where states go (auto: to the sender of the last valid command)")
    h.add_argument("--commands", metavar="COMP.VAR,...", help="command signal list")
    h.add_argument("--states", metavar="COMP.VAR,...", help="state signal list")
    h.add_argument("--command-timeout", type=float, default=0.2,
                   help="watchdog: no valid command for this long [s] stops the drives")
    h.add_argument("--latch", action="store_true", help="keep the safe stop until restart")
    h.add_argument("--max-overruns", type=int, default=100,
                   help="stop after this many consecutive overruns (0: never)")
    h.add_argument("--stats-json", metavar="FILE", help="write the statistics as JSON")
    h.add_argument("--out", default="results", help="output folder (default results/)")
    h.add_argument("--ssp", help="SSP package (default: the project's)")
    h.add_argument("--spin", type=float, default=0.001,
                   help="spin (busy-wait) the last part of each wait [s]")
    h.add_argument("--output-interval", type=float, help="CSV interval [s] (default: every "
                   "frame)")
    h.add_argument("--describe", action="store_true",
                   help="print the UDP layout as JSON (every header field's name, type, byte "
                        "offset and size, each datagram's length, the port and the frame)")
    h.add_argument("--quiet", action="store_true", help="no live status line")
    h.add_argument("--no-plots", action="store_true", help="no lateness histogram PNG")
    h.add_argument("--opcua", metavar="URL",
                   help="also serve the signals over OPC UA, e.g. "
                        "opc.tcp://127.0.0.1:4840/crane-cosim (needs crane-cosim[hil])")
    h.add_argument("--opcua-rate", type=float, metavar="HZ",
                   help="OPC UA value updates per second of wall-clock time (default: every "
                        "frame)")
    h.add_argument("--opcua-users", metavar="FILE",
                   help="users (name:scrypt$...) for a secure endpoint (Basic256Sha256 "
                        "SignAndEncrypt); required off loopback unless --insecure")
    h.add_argument("--opcua-cert", metavar="DIR",
                   help="where the server certificate is kept (generated on first use; "
                        "default: the users file's folder)")
    h.add_argument("--opcua-trust", metavar="DIR",
                   help="with --opcua-users: accept only client certificates found in DIR "
                        "(.der or .pem files); default: any client certificate")
    h.add_argument("--insecure", action="store_true",
                   help="serve off loopback without security: the UDP command port (with "
                        "--peer) and, without --opcua-users, OPC UA (anonymous)")
    h.add_argument("--faults", metavar="FILE",
                   help="fault schedule (TOML [[fault]] entries; drop acts on the datagrams)")
    add_dashboard_options(h)
    h.add_argument("--checkpoint", metavar="FILE",
                   help="write a checkpoint to FILE on Ctrl-C/SIGTERM and at the end")
    h.add_argument("--resume", metavar="FILE", help="continue from the checkpoint FILE (same "
                   "target, frame, commands, faults)")
    _add_realtime(h, "bench")
    h.set_defaults(func=_cmd_hil)
    c = sub.add_parser("controller", help="reference controller for the HIL bench")
    c.add_argument("--bench", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help="the bench's --listen address")
    c.add_argument("--listen", default="127.0.0.1:0", metavar="HOST:PORT",
                   help="where states come in (the bench's --send auto answers here)")
    c.add_argument("--commands", metavar="COMP.VAR,...", help="as the bench's")
    c.add_argument("--states", metavar="COMP.VAR,...", help="as the bench's")
    c.add_argument("--signal", type=int, default=1, help="paper slew signal (1 or 2)")
    c.add_argument("--anti-sway", action="store_true",
                   help="damp the slewing-plane swing by feedback "
                        "(see crane_cosim/hil/controller.py)")
    c.add_argument("--gain", type=float, default=4.0, help="lead-angle gain [1/s]")
    c.add_argument("--angle-gain", type=float, default=0.3, help="slew-angle gain [1/s]")
    c.add_argument("--filter", type=float, default=0.5, help="lead-angle low-pass [s]")
    c.add_argument("--duration", type=float, help="stop at this simulated time [s]")
    c.add_argument("--idle-timeout", type=float, default=2.0,
                   help="end after this long [s] without a state datagram")
    c.add_argument("--stats-json", metavar="FILE", help="write the latency as JSON")
    _add_realtime(c, "controller")
    c.set_defaults(func=_cmd_controller)

