"""``crane-cosim``: run, list, plot and build from the command line.

    crane-cosim run [SCENARIO] [--stop T] [--step H] [--out DIR] [--no-plots] [--seed N]
                    [--set crane.payload.mass=2e4 ...] [--slew PROFILE] [--luff PROFILE]
                    [--hoist PROFILE] [--parameter-set NAME] [--ssp PATH]
                    [--faults FILE [--fault-columns]]
                    [--checkpoint FILE [--checkpoint-every S]] [--resume FILE]
    crane-cosim list [scenarios|parameter-sets|variables]
    crane-cosim plot RESULTS.csv [--out DIR]
    crane-cosim build [--out DIR]
    crane-cosim hil [SCENARIO|PARAMETER-SET] [--frame H] [--factor F] [--duration T] ...
                    [--opcua URL [--opcua-rate HZ] [--opcua-users FILE [--opcua-cert DIR]]
                    [--insecure]] [--faults FILE] [--checkpoint FILE] [--resume FILE]
    crane-cosim controller [--bench HOST:PORT] [--anti-sway] ...
    crane-cosim sweep SPEC.toml [--workers N] [--scheduler ADDRESS] [--out DIR] [--timeseries]
    crane-cosim envelope [--masses KG,...] [--winds M/S,...] [--seeds N] [--out DIR] ...
    crane-cosim calibrate SPEC.toml [--workers N] [--scheduler ADDRESS] [--out DIR]
                    [--ssp PATH] [--ssp-out PATH]
    crane-cosim fmu-info FMU

``crane-cosim run`` alone builds what is missing, runs ``paper-slew-50t``, writes the CSV and
the PNG plots to ``results/`` and prints a summary beside the paper's numbers. PROFILE is a
number (constant rate), ``paper1``/``paper2`` or ``file.csv[:column]`` (a table with a
``time`` column, piecewise linear). Exit status: 0 done, 1 a component refused (the CSV
keeps every row reached), 2 bad usage.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

__all__ = ["main", "entry"]


class UsageError(Exception):
    """Bad user input: one line on stderr, exit status 2."""


def _value(text: str):
    """An override's value as written: an integer literal stays an int (the FMU refuses it
    for a Real if it must), a number a float, true/false a bool."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        pass
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    raise UsageError(f"--set value {text!r} is not a number or true/false")


class _Interrupts:
    """SIGINT and SIGTERM set a flag instead of raising inside whatever code runs (the FMUs'
    included); a step hook ends the run at the next step, so every row so far is kept, every
    FMU freed, every temporary folder removed. Exit 130 (Ctrl-C) or 143 (SIGTERM)."""

    def __init__(self):
        self.signal = None

    def __enter__(self):
        import signal

        self._old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:                    # not the main thread
                pass
        return self

    def _handle(self, signum, frame):
        if self.signal is not None:               # a second Ctrl-C: give up at once
            raise KeyboardInterrupt
        self.signal = signum

    def hook(self, execution) -> bool:
        return self.signal is None

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)

    @property
    def exit_code(self) -> int:

        return 128 + int(self.signal) if self.signal is not None else 0


def _holds_scenario(ssp: str, name: str) -> bool:
    """Whether the SSP ``ssp`` can run the scenario ``name`` (it has the scenario's parameter
    set and driven component, whose driven inputs are open): the project's own SSP, wherever
    it was copied."""
    from ..engine.system import load_system
    from .scenarios import get_scenario

    sc = get_scenario(name)
    system = load_system(Path(ssp))
    try:
        connected = {(c.target, c.input) for c in system.connections}
        return (sc.parameter_set in system.parameter_sets and sc.driven in system.components
                and not any((sc.driven, k) in connected for k in sc.drives))
    finally:
        system.close()


def _cmd_run(a) -> int:
    from ..engine.observers import read_csv
    from .run import run
    from .scenarios import get_scenario
    from .summary import COLUMNS, format_summary, summarize

    overrides = {}
    for item in a.set or []:
        name, eq, value = item.partition("=")
        if not eq or "." not in name:
            raise UsageError(f"--set {item!r}: expected component.variable=value")
        overrides[name.strip()] = _value(value)
    drives = {k: v for k, v in (("slew.rate.cmd", a.slew), ("luff.rate.cmd", a.luff),
                                ("hoist.rate.cmd", a.hoist)) if v is not None}
    scenario = a.scenario
    if scenario is None:
        scenario = "paper-slew-50t" if not a.ssp or _holds_scenario(a.ssp, "paper-slew-50t") \
            else None
    if scenario is None and drives:
        drives = {f"crane.{k}": v for k, v in drives.items()}
    out = Path(a.out)
    record = [c.strip() for c in a.record.split(",") if c.strip()] if a.record else None
    manipulators, extra, checkpoint, resume = _faults_and_checkpoints(a)
    with _Interrupts() as intr:
        res = run(scenario, ssp=a.ssp, parameter_set=a.parameter_set, stop_time=a.stop,
                  step=a.step, output_interval=a.output_interval, out_dir=out, name=a.name,
                  record=record, keep=COLUMNS, overrides=overrides, drives=drives,
                  seed=a.seed, plots=not a.no_plots,
                  progress=None if not a.no_progress else False, hooks=[intr.hook],
                  manipulators=manipulators, extra_columns=extra, checkpoint=checkpoint,
                  resume=resume)
    if resume is not None and resume.note:
        print(f"crane-cosim: resume: {resume.note}", file=sys.stderr)
    if checkpoint is not None and checkpoint.written:
        print(f"checkpoint: {checkpoint.path} (t = {checkpoint.time:g} s, "
              f"{checkpoint.size / 1024:.1f} KiB)")
    rate = (res.reached - res.start_time) / res.wall_time if res.wall_time > 0 else math.nan
    print(f"{res.scenario}: {res.steps} steps of {a.step:g} s to t = {res.reached:g} s in "
          f"{res.wall_time:.1f} s wall ({rate:.0f}x real time)")
    if res.csv:
        print(f"results: {res.csv}")
    for p in res.plots:
        print(f"plot:    {p}")
    if intr.signal is not None:
        print(f"interrupted at t = {res.reached:g} s; "
              + (f"{res.csv} keeps every row recorded" if res.csv else "nothing recorded"),
              file=sys.stderr)
        return intr.exit_code
    if res.error is not None:
        print(f"STOPPED at t = {res.error.time:.6g} s by {res.error.component}: "
              f"{res.error.status}: {res.error.message}\n"
              + (f"{res.csv} keeps the rows recorded up to t = {res.reached:g} s"
                 if res.csv else "no row was recorded"), file=sys.stderr)
        return 1
    if scenario is None:
        return 0
    sc = get_scenario(scenario)
    if not all(c in res.data for c in COLUMNS):
        return 0                                  # --record without what the summary needs
    if resume is not None:                        # the summary needs the whole run
        data = read_csv(res.csv) if res.csv else None
        if data is None or not len(data["time"]) or data["time"][0] != res.start_time:
            return 0
        res.data = data
    baseline = None
    note = ""
    if sc.baseline:
        bl = out / f"{sc.baseline}.csv"
        if bl.exists():
            baseline = read_csv(bl)
        else:
            note = (f"(run `crane-cosim run {sc.baseline} --out {out}` first for the "
                    "increments over the windless case)")
    print(format_summary(sc, summarize(sc, res.data, baseline, res.parameters, res.ssp), note,
                         parameter_set=a.parameter_set))
    return 0


def _faults_and_checkpoints(a):
    """The manipulators and flag columns of ``--faults``, the ``--checkpoint`` writer and the
    ``--resume`` reader (the checkpoint is read and verified here, before anything runs)."""
    manipulators, extra, checkpoint, resume = [], [], None, None
    if a.fault_columns and not a.faults:
        raise UsageError("--fault-columns needs --faults FILE")
    if a.checkpoint_every is not None and not a.checkpoint:
        raise UsageError("--checkpoint-every needs --checkpoint FILE")
    if a.faults:
        from ..faults import build_manipulators, load_schedule, system_interface
        from .run import default_ssp

        schedule = load_schedule(a.faults)
        variables, connected = system_interface(a.ssp or default_ssp())
        manipulators = build_manipulators(schedule, variables, connected)
        if a.fault_columns:
            extra = schedule.columns()
    if a.resume:
        from .checkpoint import Resume

        resume = Resume(a.resume)
    if a.checkpoint:
        from .checkpoint import Checkpointer

        checkpoint = Checkpointer(a.checkpoint, a.checkpoint_every)
    return manipulators, extra, checkpoint, resume


def _cmd_list(a) -> int:
    from ..engine.system import load_system
    from .run import default_ssp
    from .scenarios import SCENARIOS

    what = a.what
    if what in ("scenarios", None) and not a.ssp:
        print("scenarios:")
        for s in SCENARIOS.values():
            drives = ", ".join(f"{k}={v}" for k, v in s.drives.items())
            print(f"  {s.name:16s} {s.description}; {drives}; stop {s.stop_time:g} s")
    if what in ("parameter-sets", "variables", None):
        system = load_system(Path(a.ssp) if a.ssp else default_ssp())
        try:
            if what in ("parameter-sets", None):
                print("parameter sets (in the SSP):")
                for name, per in system.parameter_sets.items():
                    vals = ", ".join(f"{c}.{k}={v:g}" if isinstance(v, float) else f"{c}.{k}={v}"
                                     for c, d in per.items() for k, v in d.items())
                    default = " (default)" if name == system.default_parameter_set else ""
                    print(f"  {name}{default}: {vals}")
            if what in ("variables", None):
                from fmpy import read_model_description

                for comp in system.components.values():
                    md = read_model_description(str(comp.fmu))
                    print(f"variables of {comp.name} ({comp.fmu.name}):")
                    for v in md.modelVariables:
                        unit = f" [{v.unit}]" if getattr(v, "unit", None) else ""
                        print(f"  {comp.name}.{v.name:28s} {v.causality:9s} {v.type:7s}{unit}"
                              f"  {v.description or ''}")
        finally:
            system.close()
    return 0


def _cmd_plot(a) -> int:
    from ..engine.observers import read_csv
    from .plots import plot_results

    csv = Path(a.csv)
    if not csv.exists():
        raise SystemExit(f"no such file: {csv}")
    for p in plot_results(read_csv(csv), Path(a.out) if a.out else csv.parent, csv.stem):
        print(p)
    return 0


def _cmd_build(a) -> int:
    return subprocess.call([sys.executable, "-m", "cosim.build", "--out", a.out])


def _cmd_cache(a) -> int:
    from ..build.cache import cached_ssp, ensure_built

    print(ensure_built() if a.build else cached_ssp())
    return 0


def _names(text):
    return [n.strip() for n in text.split(",") if n.strip()] if text is not None else None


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
        send=a.send, commands=_names(a.commands) or list(DEFAULT_COMMANDS),
        states=_names(a.states) or list(DEFAULT_STATES), command_timeout=a.command_timeout,
        latch=a.latch, max_overruns=a.max_overruns, stats_json=a.stats_json, out=a.out,
        ssp=a.ssp, spin=a.spin, output_interval=a.output_interval, status=not a.quiet,
        plot=not a.no_plots, faults=a.faults, checkpoint=a.checkpoint)
    if a.opcua is None and (a.opcua_rate is not None or a.opcua_users or a.opcua_cert
                            or a.insecure):
        raise UsageError("--opcua-rate, --opcua-users, --opcua-cert and --insecure need "
                         "--opcua URL")
    if a.opcua is not None:
        from ..hil.opcua import OpcuaConfig

        opts.opcua = OpcuaConfig(a.opcua, a.opcua_rate, a.opcua_users, a.opcua_cert,
                                 a.insecure)
    if a.checkpoint and Path(a.checkpoint).is_dir():
        raise UsageError(f"--checkpoint {a.checkpoint} is a folder; give a file name")
    if a.resume and not a.describe:
        from .checkpoint import Resume

        opts.resume = Resume(a.resume)          # read and verified before anything binds
    if a.describe:
        print(json.dumps(describe_bench(opts), indent=1))
        return 0
    with _Interrupts() as intr:
        rc = run_bench(opts, stop=lambda: intr.signal is not None)
    if intr.signal is not None:
        print("hil: interrupted; the CSV keeps every row recorded", file=sys.stderr)
        return intr.exit_code
    return rc


def _cmd_controller(a) -> int:
    from ..hil.controller import ControllerOptions, run_controller

    return run_controller(ControllerOptions(
        bench=a.bench, listen=a.listen, commands=_names(a.commands) or [],
        states=_names(a.states) or [], signal=a.signal, anti_sway=a.anti_sway, gain=a.gain,
        angle_gain=a.angle_gain, filter=a.filter, duration=a.duration,
        idle_timeout=a.idle_timeout, stats_json=a.stats_json))


def _add_hil_parsers(sub) -> None:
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
    h.add_argument("--describe", action="store_true", help="print the UDP layout as JSON")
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
    h.add_argument("--insecure", action="store_true",
                   help="serve OPC UA off loopback without security (anonymous)")
    h.add_argument("--faults", metavar="FILE",
                   help="fault schedule (TOML [[fault]] entries; drop acts on the datagrams)")
    h.add_argument("--checkpoint", metavar="FILE",
                   help="write a checkpoint to FILE on Ctrl-C/SIGTERM and at the end")
    h.add_argument("--resume", metavar="FILE", help="continue from the checkpoint FILE (same "
                   "target, frame, commands, faults)")
    c = sub.add_parser("controller", help="reference controller for the HIL bench")
    c.add_argument("--bench", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help="the bench's --listen address")
    c.add_argument("--listen", default="127.0.0.1:0", metavar="HOST:PORT",
                   help="where states come in (the bench's --send auto answers here)")
    c.add_argument("--commands", metavar="COMP.VAR,...", help="as the bench's")
    c.add_argument("--states", metavar="COMP.VAR,...", help="as the bench's")
    c.add_argument("--signal", type=int, default=1, help="paper slew signal (1 or 2)")
    c.add_argument("--anti-sway", action="store_true",
                   help="damp the slewing-plane swing by feedback (see cosim/hil/controller.py)")
    c.add_argument("--gain", type=float, default=4.0, help="lead-angle gain [1/s]")
    c.add_argument("--angle-gain", type=float, default=0.3, help="slew-angle gain [1/s]")
    c.add_argument("--filter", type=float, default=0.5, help="lead-angle low-pass [s]")
    c.add_argument("--duration", type=float, help="stop at this simulated time [s]")
    c.add_argument("--idle-timeout", type=float, default=2.0,
                   help="end after this long [s] without a state datagram")
    c.add_argument("--stats-json", metavar="FILE", help="write the latency as JSON")
def _cmd_sweep(a) -> int:
    from ..ensemble.engine import MissingDependency, sweep
    from ..ensemble.spec import parse_spec

    spec = parse_spec(a.spec)
    out = Path(a.out) if a.out else Path("results") / spec.name
    if a.workers is not None and a.workers < 0:
        raise UsageError(f"--workers {a.workers}: must be >= 0 (0: serially, no Dask)")
    with _Interrupts() as intr:
        try:
            rep = sweep(spec, out, ssp=a.ssp, workers=a.workers, scheduler=a.scheduler,
                        timeseries=a.timeseries, progress=False if a.no_progress else None,
                        stop=lambda: intr.signal is not None)
        except MissingDependency as e:
            raise UsageError(str(e)) from None
    if rep.interrupted:
        print(f"interrupted: {out} keeps every finished sample; run the same command again "
              "to run the rest", file=sys.stderr)
        return intr.exit_code or 130
    return 1 if rep.failed else 0


def _cmd_envelope(a) -> int:
    from ..ensemble.engine import MissingDependency
    from ..ensemble.envelope import run_envelope

    with _Interrupts() as intr:
        try:
            res = run_envelope(a, stop=lambda: intr.signal is not None)
        except MissingDependency as e:
            raise UsageError(str(e)) from None
    if res is None:
        print("interrupted: run the same command again to run the rest", file=sys.stderr)
        return intr.exit_code or 130
    return 0


def _cmd_calibrate(a) -> int:
    from ..calibrate.command import run_calibration
    from ..calibrate.report import console
    from ..ensemble.engine import EvaluationFailed, Interrupted, MissingDependency

    if a.workers is not None and a.workers < 0:
        raise UsageError(f"--workers {a.workers}: must be >= 0 (0: serially, no Dask)")
    with _Interrupts() as intr:
        try:
            fr, written = run_calibration(a.spec, out=a.out, ssp=a.ssp, ssp_out=a.ssp_out,
                                          workers=a.workers, scheduler=a.scheduler,
                                          plots=not a.no_plots,
                                          stop=lambda: intr.signal is not None,
                                          log=None if not a.quiet else (lambda m: None))
        except MissingDependency as e:
            raise UsageError(str(e)) from None
        except Interrupted:
            print("calibrate: interrupted; nothing written", file=sys.stderr)
            return intr.exit_code or 130
        except EvaluationFailed as e:
            print(f"calibrate: {' '.join(str(e).split())}", file=sys.stderr)
            return 1
    print(console(fr))
    for p in written:
        print(f"wrote:   {p}")
    return 0


def _cmd_fmu_info(a) -> int:
    from ..build.runtime import fmu_info

    for k, v in fmu_info(a.fmu).items():
        print(f"{k + ':':9} {v}")
    return 0


def main(argv=None) -> int:
    from .scenarios import SCENARIOS

    ap = argparse.ArgumentParser(prog="crane-cosim", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd")
    r = sub.add_parser("run", help="run a scenario through the SSP")
    r.add_argument("scenario", nargs="?", default=None,
                   help=f"one of {sorted(SCENARIOS)} (default paper-slew-50t; with another "
                        "--ssp than the project's and no scenario: that SSP as it is, with its "
                        "default parameter binding and no drives)")
    r.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    r.add_argument("--step", type=float, default=0.01, help="communication step [s]")
    r.add_argument("--output-interval", type=float, default=0.05, help="recording interval [s]")
    r.add_argument("--out", default="results", help="output folder (default results/)")
    r.add_argument("--name", help="result file stem (default: the scenario's name)")
    r.add_argument("--record", metavar="COMP.VAR,...",
                   help="variables to record (default: the scenario's list, or every output "
                        "of another SSP)")
    r.add_argument("--no-plots", action="store_true", help="write the CSV only")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--seed", type=int, help="seed of the wind turbulence")
    r.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                   help="override a parameter (repeatable)")
    r.add_argument("--slew", metavar="PROFILE", help="slew rate command profile [rad/s]")
    r.add_argument("--luff", metavar="PROFILE", help="luffing rate command profile [rad/s]")
    r.add_argument("--hoist", metavar="PROFILE", help="hoist rate command profile [m/s]")
    r.add_argument("--parameter-set", help="parameter set of the SSP (default: the scenario's)")
    r.add_argument("--ssp", help="SSP package (default: the project's, built into the user "
                                 "cache on first use; `crane-cosim cache` prints where)")
    r.add_argument("--faults", metavar="FILE",
                   help="fault schedule (TOML [[fault]] entries; README 'Fault injection')")
    r.add_argument("--fault-columns", action="store_true",
                   help="record fault.<name> columns: 1 while a fault is active, else 0")
    r.add_argument("--checkpoint", metavar="FILE",
                   help="write a checkpoint to FILE at the end of the run (and on Ctrl-C); it "
                        "always holds the latest")
    r.add_argument("--checkpoint-every", type=float, metavar="S",
                   help="also every S seconds of simulation time")
    r.add_argument("--resume", metavar="FILE",
                   help="continue from the checkpoint FILE (same scenario and options) to "
                        "--stop")
    li = sub.add_parser("list", help="list scenarios, parameter sets or variables")
    li.add_argument("what", nargs="?", choices=["scenarios", "parameter-sets", "variables"])
    li.add_argument("--ssp")
    p = sub.add_parser("plot", help="plot a results CSV to PNG files")
    p.add_argument("csv")
    p.add_argument("--out", help="folder for the PNGs (default: beside the CSV)")
    b = sub.add_parser("build", help="build the FMUs and the SSP")
    b.add_argument("--out", default="build")
    c = sub.add_parser("cache", help="print where the cached SSP is (--build: build it)")
    c.add_argument("--build", action="store_true")
    _add_hil_parsers(sub)
    sw = sub.add_parser("sweep", help="run a parameter sweep (a TOML spec) on Dask")
    sw.add_argument("spec", help="the sweep spec (TOML; see the README)")
    sw.add_argument("--workers", type=int,
                    help="embedded cluster size (default: one worker per core; 0: serially "
                         "in this process, without Dask)")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on an existing Dask cluster, e.g. tcp://host:8786")
    sw.add_argument("--out", help="output folder (default results/<spec name>/)")
    sw.add_argument("--timeseries", action="store_true",
                    help="also keep each sample's signals (timeseries/<sample id>.csv)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--ssp", help="SSP package (default: the spec's ssp key, else the "
                                  "project's)")
    ca = sub.add_parser("calibrate", help="fit free parameters to measured or reference "
                        "responses (a TOML spec)")
    ca.add_argument("spec", help="the calibration spec (TOML; see the README)")
    ca.add_argument("--workers", type=int,
                    help="evaluations in parallel on an embedded cluster of N worker "
                         "processes (default: one per core; 0: serially in this process)")
    ca.add_argument("--scheduler", metavar="ADDRESS",
                    help="evaluate on an existing Dask cluster, e.g. tcp://host:8786")
    ca.add_argument("--out", help="output folder (default results/<spec name>/)")
    ca.add_argument("--ssp", help="SSP package (default: the spec's ssp key, else the "
                                  "project's)")
    ca.add_argument("--ssp-out", metavar="PATH",
                    help="also write a copy of the SSP with the fitted parameter sets added")
    ca.add_argument("--no-plots", action="store_true", help="no report.png")
    ca.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    from ..ensemble.envelope import add_arguments

    add_arguments(sub.add_parser(
        "envelope", help="operability envelope: highest allowable mean wind per payload"))
    fi = sub.add_parser("fmu-info", help="what an FMU carries and needs: runtime, Python and "
                                         "numpy versions, sizes, minimum glibc, mode")
    fi.add_argument("fmu")
    a = ap.parse_args(argv)
    if a.cmd is None:
        a = ap.parse_args(["run", *(argv or [])])
    try:
        return {"run": _cmd_run, "list": _cmd_list, "plot": _cmd_plot,
                "build": _cmd_build, "cache": _cmd_cache, "hil": _cmd_hil,
                "controller": _cmd_controller, "sweep": _cmd_sweep,
                "envelope": _cmd_envelope, "calibrate": _cmd_calibrate,
                "fmu-info": _cmd_fmu_info}[a.cmd](a)
    except KeyboardInterrupt:
        print("crane-cosim: interrupted", file=sys.stderr)
        return 130
    except (UsageError, KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile,
            ET.ParseError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"crane-cosim: {' '.join(str(msg).split())}", file=sys.stderr)
        return 2


def entry() -> None:
    """Console-script entry: :func:`main`, then leave without interpreter finalization.

    pythonfmu's stock binary finalizes Python from an exit handler of its library and can
    corrupt the heap while the interpreter shuts down ("corrupted double-linked list" was
    seen once after a successful run). Our native FMI layer removes the cause, but FMUs built
    without a C compiler keep the stock binary; every result is written and every FMU freed
    by then, so the command flushes its output and ends with ``os._exit`` to keep its exit
    status honest whatever binary the FMUs carry.
    """
    import os

    try:
        rc = main()
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        if not isinstance(e.code, int) and e.code is not None:
            print(e.code, file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    entry()
