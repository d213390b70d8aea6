"""``crane-cosim run``, ``list`` and ``plot``: a scenario through the SSP, what the SSP holds, and
the plots of a results CSV."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import Interrupts, UsageError, faults_and_checkpoints, holds_scenario, value


def _cmd_run(a) -> int:
    from ..app.run import run
    from ..app.scenarios import get_scenario
    from ..app.summary import COLUMNS, format_summary, summarize
    from ..engine.observers import read_csv

    overrides = {}
    for item in a.set or []:
        name, eq, text = item.partition("=")
        if not eq or "." not in name:
            raise UsageError(f"--set {item!r}: expected component.variable=value")
        overrides[name.strip()] = value(text)
    drives = {k: v for k, v in (("slew.rate.cmd", a.slew), ("luff.rate.cmd", a.luff),
                                ("hoist.rate.cmd", a.hoist)) if v is not None}
    scenario = a.scenario
    if scenario is None:
        scenario = "paper-slew-50t" if not a.ssp or holds_scenario(a.ssp, "paper-slew-50t") \
            else None
    if scenario is None and drives:
        drives = {f"crane.{k}": v for k, v in drives.items()}
    out = Path(a.out)
    record = [c.strip() for c in a.record.split(",") if c.strip()] if a.record else None
    manipulators, extra, checkpoint, resume = faults_and_checkpoints(a)
    with Interrupts() as intr:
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


def _cmd_list(a) -> int:
    from ..app.run import default_ssp
    from ..app.scenarios import SCENARIOS
    from ..engine.system import load_system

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
                variables = list(system.variables().values())
                for comp in system.components.values():
                    print(f"variables of {comp.name} ({comp.fmu.name}):")
                    for v in (v for v in variables if v.component == comp.name):
                        unit = f" [{v.unit}]" if v.unit else ""
                        print(f"  {comp.name}.{v.name:28s} {v.causality:9s} {v.type:7s}{unit}"
                              f"  {v.description}")
        finally:
            system.close()
    return 0


def _cmd_plot(a) -> int:
    from ..app.plots import plot_results
    from ..engine.observers import read_csv

    csv = Path(a.csv)
    if not csv.exists():
        raise SystemExit(f"no such file: {csv}")
    for p in plot_results(read_csv(csv), Path(a.out) if a.out else csv.parent, csv.stem):
        print(p)
    return 0


def add_parsers(sub) -> None:
    from ..app.scenarios import SCENARIOS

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
    r.set_defaults(func=_cmd_run)
    li = sub.add_parser("list", help="list scenarios, parameter sets or variables")
    li.add_argument("what", nargs="?", choices=["scenarios", "parameter-sets", "variables"])
    li.add_argument("--ssp")
    li.set_defaults(func=_cmd_list)
    p = sub.add_parser("plot", help="plot a results CSV to PNG files")
    p.add_argument("csv")
    p.add_argument("--out", help="folder for the PNGs (default: beside the CSV)")
    p.set_defaults(func=_cmd_plot)
