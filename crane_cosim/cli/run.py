"""``crane-cosim run``, ``list`` and ``plot``: a scenario through the SSP, what the SSP holds, and
the plots of a results CSV."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._common import (
    Interrupts,
    UsageError,
    faults_and_checkpoints,
    holds_scenario,
    parse_value,
)
from .view import add_dashboard_options, dashboard_config, live_run_dashboard


def _cmd_run(a) -> int:
    from ..app.run import run
    from ..app.summary import COLUMNS, HOOK, PEAKS
    from ..app.wiring import RunSpec
    from ..engine.files import check_stem, writable_file, writable_folder

    # everything that names a file is checked before anything loads or runs
    if a.name is not None:
        check_stem(a.name, "--name")
    record = [c.strip() for c in a.record.split(",") if c.strip()] if a.record else None
    if record is not None:
        dup = sorted({c for c in record if record.count(c) > 1})
        if dup:
            raise UsageError(f"--record: {', '.join(dup)} named more than once")
    out = writable_folder(a.out, "--out")
    if a.checkpoint and not (Path(a.checkpoint).parent.resolve() == out.resolve()
                             and not out.exists()):   # inside --out, made by the run
        writable_file(a.checkpoint, "--checkpoint")
    overrides = {}
    for item in a.set or []:
        name, eq, text = item.partition("=")
        if not eq or "." not in name:
            raise UsageError(f"--set {item!r}: expected component.variable=value")
        overrides[name.strip()] = parse_value(text, name.strip())
    drives = {k: v for k, v in (("slew.rate.cmd", a.slew), ("luff.rate.cmd", a.luff),
                                ("hoist.rate.cmd", a.hoist)) if v is not None}
    scenario = a.scenario
    if scenario is None:
        scenario = "paper-slew-50t" if not a.ssp or holds_scenario(a.ssp, "paper-slew-50t") \
            else None
    if scenario is None and drives:
        drives = {f"crane.{k}": v for k, v in drives.items()}
    manipulators, extra, checkpoint, resume = faults_and_checkpoints(a)
    plots = "none" if a.no_plots else a.plots
    # what the run is: the summary's windless baseline repeats it (app.summary.run_baseline)
    spec = RunSpec(scenario=scenario, ssp=a.ssp, parameter_set=a.parameter_set,
                   stop_time=a.stop, step=a.step, output_interval=a.output_interval,
                   overrides=dict(overrides), drives=dict(drives), seed=a.seed)
    live, observers = None, []
    cfg = dashboard_config(a)                     # decided before anything binds
    if cfg is not None:
        live, feed = live_run_dashboard(cfg, a.ssp, scenario, a.step, a.output_interval,
                                        a.stop)
        observers.append(feed)
    with Interrupts() as intr, _set_errors(overrides):
        if live is not None:
            live.start()
            print(f"crane-cosim: dashboard on {live.url}", file=sys.stderr, flush=True)
        try:
            res = run(scenario, ssp=a.ssp, parameter_set=a.parameter_set, stop_time=a.stop,
                      step=a.step, output_interval=a.output_interval, out_dir=out,
                      name=a.name, record=record, keep=COLUMNS + [HOOK],
                      overrides=overrides, drives=drives, seed=a.seed, plots=plots,
                      progress=None if not a.no_progress else False, hooks=[intr.hook],
                      manipulators=manipulators, extra_columns=extra,
                      checkpoint=checkpoint, resume=resume,
                      peaks=PEAKS if scenario is not None else (), observers=observers)
        finally:
            if live is not None:
                live.stop()
        return _report(a, res, intr, out, scenario, resume, checkpoint, spec)


def _report(a, res, intr, out, scenario, resume, checkpoint, spec) -> int:
    """What ``run`` prints (text, or ``--json``) and its exit status."""
    if resume is not None and resume.note:
        print(f"crane-cosim: resume: {resume.note}", file=sys.stderr)
    end = res.end_time if res.end_time is not None else res.reached
    rate = (end - res.start_time) / res.wall_time if res.wall_time > 0 else math.nan
    report = {"schema": RUN_SCHEMA, "scenario": res.scenario, "steps": res.steps,
              "step_s": a.step, "start_time_s": res.start_time, "reached_s": end,
              "wall_s": res.wall_time, "csv": str(res.csv) if res.csv else None,
              "plots": [str(p) for p in res.plots], "checkpoint": None, "status": "done",
              "refusal": None, "summary": None, "hook_load": None, "baseline": None,
              "tolerance": None}
    text = print if not a.json else (lambda *args, **kw: None)
    if checkpoint is not None and checkpoint.written:
        report["checkpoint"] = {"path": str(checkpoint.path), "time_s": checkpoint.time,
                                "bytes": checkpoint.size}
        text(f"checkpoint: {checkpoint.path} (t = {checkpoint.time:g} s, "
             f"{checkpoint.size / 1024:.1f} KiB)")
    text(f"{res.scenario}: {res.steps} steps of {a.step:g} s to t = {end:g} s in "
         f"{res.wall_time:.1f} s wall ({rate:.0f}x real time)")
    if res.csv:
        text(f"results: {res.csv}")
    for p in res.plots:
        text(f"plot:    {p}")
    rc = _run_outcome(a, res, intr, report, out, scenario, resume, text, spec)
    if a.json:
        _print_json(report)
    return rc


class _set_errors:
    """A unit of a ``--set`` value that does not fit its variable, named as the option."""

    def __init__(self, overrides):
        self.overrides = overrides

    def __enter__(self):
        return self

    def __exit__(self, kind, e, tb):
        from ..engine.units import UnitError

        if not isinstance(e, UnitError):
            return False
        text = str(e)
        if text.startswith("drive "):
            for drive in ("slew", "luff", "hoist"):
                if text.split()[1].endswith(f"{drive}.rate.cmd"):
                    raise UsageError(f"--{drive} {text.split(':', 1)[0].split(' ', 2)[2]}:"
                                     f"{text.split(':', 1)[1]}") from None
        elif self.overrides:
            raise UsageError(f"--set {e}") from None
        return False


def _run_outcome(a, res, intr, report, out, scenario, resume, text, spec) -> int:
    """The exit status of a finished run; the summary beside the paper into ``report`` and,
    unless ``--json``, printed. A scenario with a windless baseline (``paper-wind-10t``) runs
    it here, through the execution core (:func:`~crane_cosim.app.summary.run_baseline`)."""
    from ..app.scenarios import get_scenario
    from ..app.summary import (
        BASELINE_OVERRIDES,
        COLUMNS,
        TOLERANCE,
        format_summary,
        hook_load,
        run_baseline,
        summarize,
    )
    from ..engine.observers import read_csv

    if intr.signal is not None:
        report["status"] = "interrupted"
        print(f"interrupted at t = {res.reached:g} s; "
              + (f"{res.csv} keeps every row recorded" if res.csv else "nothing recorded"),
              file=sys.stderr)
        return intr.exit_code
    if res.error is not None:
        report["status"] = "refused"
        report["refusal"] = {"time_s": res.error.time, "component": res.error.component,
                             "status": res.error.status, "message": res.error.message}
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
    baseline = base = None
    note = ""
    if sc.baseline and a.no_baseline:
        note = "(--no-baseline: the increments over the windless case are not computed)"
    elif sc.baseline:
        try:
            base = run_baseline(spec, hooks=[intr.hook],
                                progress=None if not a.no_progress else False)
        except (KeyError, ValueError) as e:       # a system without the wind's mean speed
            base = None
            note = f"(no windless baseline: {e.args[0] if e.args else e})"
    if base is not None:
        if intr.signal is not None:
            report["status"] = "interrupted"
            kept = f"; {res.csv} keeps every row of the run" if res.csv else ""
            print(f"interrupted in the windless baseline at t = {base.reached:g} s{kept}",
                  file=sys.stderr)
            return intr.exit_code
        over = ", ".join(f"{k} = {v:g}" for k, v in BASELINE_OVERRIDES.items())
        report["baseline"] = {"scenario": sc.baseline, "overrides": dict(BASELINE_OVERRIDES),
                              "steps": base.steps, "wall_s": base.wall_time,
                              "status": "done" if base.ok else "refused"}
        if base.ok:
            baseline = base.data
            text(f"baseline: the same run without wind ({over}; {sc.baseline}'s case): "
                 f"{base.steps} steps in {base.wall_time:.1f} s wall")
        else:
            note = (f"(the windless baseline was refused at t = {base.error.time:.6g} s by "
                    f"{base.error.component}: {base.error.message})")
    rows = summarize(sc, res.data, baseline, res.parameters, res.ssp,
                     res.peaks if resume is None else None)
    hook = hook_load(res.data, res.peaks if resume is None else None)

    def num(v):
        return None if v is None or v != v else v

    report["summary"] = [{"quantity": r.quantity, "crane_cosim": num(r.ours),
                          "paper": r.paper, "adams": r.adams, "difference": r.difference,
                          "relative_difference": r.relative, "tolerance": r.tolerance,
                          "verdict": r.verdict} for r in rows]
    report["tolerance"] = TOLERANCE
    report["hook_load"] = None if hook is None else {k: num(v) for k, v in hook.items()}
    report["note"] = note or None
    text(format_summary(sc, rows, note, parameter_set=a.parameter_set, hook=hook))
    return 0


PROFILE_HELP = """\
PROFILE (--slew, --luff, --hoist): the rate command over time, one of
  a number            a constant rate in the input's unit (rad/s; m/s for --hoist)
  a number with unit  a constant rate converted to the input's unit: 1.8deg/s, 0.3rpm,
                      "0.2 m/s", 12m/min
  paper1, paper2      the paper's slew signals 1 (1.8 deg/s, 10-75 s) and 2 (3 deg/s,
                      110-180 s), sinusoidal ramps
  paper1:accel=S,decel=S  a paper signal with chosen ramp durations [s], placed against
                      the figure's plateau: the acceleration ends at 10 s (110 s), the
                      deceleration starts at 75 s (180 s); a key left out keeps 2 s / 5 s
  FILE.csv[:COLUMN]   a table with a 'time' column [s] and the rate column (default: the
                      first column that is not 'time'), linear between rows; a header
                      cell may name its unit: 'time [min]', 'rate [deg/s]'
Values of --set are a bare number in the FMU's unit (SI: rad, m, kg, m/s, ...; `crane-cosim
list variables` shows each unit) or a number with a unit, converted by the FMU's unit
definitions: 75deg, 50t (tonnes), 12km/h, "0.5 m" (docs/master.md, Units)."""

#: the layouts of ``--json`` (a script checks ``schema`` before it reads the keys)
# run/2 = run/1 plus keys (summary rows: difference, relative_difference, tolerance,
# verdict; hook_load, baseline, tolerance): nothing of run/1 removed or renamed
RUN_SCHEMA = "crane-cosim/run/2"
LIST_SCHEMA = "crane-cosim/list/1"


def _print_json(doc: dict) -> None:
    import json

    print(json.dumps(doc, indent=1, allow_nan=False, default=str))


def _cmd_list(a) -> int:
    from ..app.run import default_ssp
    from ..app.scenarios import SCENARIOS
    from ..engine.system import load_system

    what = a.what
    doc: dict = {"schema": LIST_SCHEMA}
    text = print if not a.json else (lambda *args, **kw: None)
    if what in ("scenarios", None) and not a.ssp:
        text("scenarios:")
        doc["scenarios"] = []
        for s in SCENARIOS.values():
            drives = ", ".join(f"{k}={v}" for k, v in s.drives.items())
            text(f"  {s.name:16s} {s.description}; {drives}; stop {s.stop_time:g} s")
            doc["scenarios"].append({"name": s.name, "description": s.description,
                                     "parameter_set": s.parameter_set,
                                     "drives": dict(s.drives), "stop_time_s": s.stop_time})
    if what in ("parameter-sets", "variables", None):
        system = load_system(Path(a.ssp) if a.ssp else default_ssp())
        try:
            if what in ("parameter-sets", None):
                text("parameter sets (in the SSP):")
                doc["parameter_sets"] = {}
                known = system.variables()

                def with_unit(c, k, v):
                    var = known.get(f"{c}.{k}")
                    unit = f" {var.unit}" if var is not None and var.unit not in ("", "1") \
                        else ""
                    return f"{c}.{k}={v:g}{unit}" if isinstance(v, float) else f"{c}.{k}={v}"

                for name, per in system.parameter_sets.items():
                    vals = ", ".join(with_unit(c, k, v) for c, d in per.items()
                                     for k, v in d.items())
                    default = " (default)" if name == system.default_parameter_set else ""
                    text(f"  {name}{default}: {vals}")
                    doc["parameter_sets"][name] = {
                        "default": name == system.default_parameter_set,
                        "values": {f"{c}.{k}": v for c, d in per.items() for k, v in d.items()}}
            if what in ("variables", None):
                doc["variables"] = []
                variables = list(system.variables().values())
                for comp in system.components.values():
                    text(f"variables of {comp.name} ({comp.fmu.name}):")
                    for v in (v for v in variables if v.component == comp.name):
                        shown = f" [{v.unit}]" if v.unit else ""
                        text(f"  {comp.name}.{v.name:28s} {v.causality:9s} {v.type:7s}{shown}"
                             f"  {v.description}")
                        doc["variables"].append({
                            "name": v.qualified, "causality": v.causality, "type": v.type,
                            "unit": v.unit or None, "start": v.start, "min": v.min,
                            "max": v.max, "description": v.description})
        finally:
            system.close()
    if a.json:
        _print_json(doc)
    return 0


def _cmd_plot(a) -> int:
    from ..app.plots import plot_results
    from ..app.scenarios import SCENARIOS, get_scenario
    from ..engine.files import readable_file, writable_folder
    from ..engine.observers import read_csv

    csv = readable_file(a.csv, "plot")
    data = read_csv(csv)
    if "time" not in data:
        cols = ", ".join(list(data)[:8]) + (", ..." if len(data) > 8 else "")
        raise UsageError(f"plot {csv}: no 'time' column (a results CSV of crane-cosim run or "
                         f"hil has one); its columns: {cols}")
    out = writable_folder(a.out, "--out") if a.out else csv.parent
    scenario = a.scenario if a.scenario is not None else (
        csv.stem if csv.stem in SCENARIOS else None)
    if scenario == "none":
        scenario = None
    for p in plot_results(data, out, csv.stem, scenario and get_scenario(scenario),
                          which=a.plots):
        print(p)
    return 0


def add_parsers(sub) -> None:
    from ..app.plots import PLOTS
    from ..app.scenarios import SCENARIOS

    r = sub.add_parser(
        "run", help="run a scenario through the SSP",
        description="Run a scenario (or another SSP as it is) through the co-simulation\n"
                    "master: the CSV and the plots go to --out, the summary beside the\n"
                    "paper's numbers to stdout.",
        epilog=PROFILE_HELP)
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
    r.add_argument("--plots", choices=PLOTS, default="overview",
                   help="PNGs beside the CSV: the one overview <name>.png, 'all' adds each "
                        "panel as <name>-<panel>.png, 'none' (default: overview)")
    r.add_argument("--no-plots", action="store_true", help="write the CSV only (= --plots none)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-baseline", action="store_true",
                   help="a scenario compared with its windless case (paper-wind-10t): do not "
                        "run that baseline after the run (its summary rows stay n/a)")
    r.add_argument("--json", action="store_true",
                   help=f"print the run's report and summary as JSON ({RUN_SCHEMA})")
    r.add_argument("--seed", type=int, help="seed of the wind turbulence")
    r.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                   help="override a parameter (repeatable); VALUE in the variable's unit or "
                        "with a unit: 75deg, 50t, 12km/h")
    r.add_argument("--slew", metavar="PROFILE", help="slew rate command profile [rad/s]")
    r.add_argument("--luff", metavar="PROFILE", help="luffing rate command profile [rad/s]")
    r.add_argument("--hoist", metavar="PROFILE", help="hoist rate command profile [m/s]")
    r.add_argument("--parameter-set", help="parameter set of the SSP (default: the scenario's)")
    r.add_argument("--ssp", help="SSP package (default: the project's, built into the user "
                                 "cache on first use; `crane-cosim cache` prints where)")
    r.add_argument("--faults", metavar="FILE",
                   help="fault schedule (TOML [[fault]] entries; docs/faults.md)")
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
    add_dashboard_options(r, insecure=True)
    r.set_defaults(func=_cmd_run)
    li = sub.add_parser("list", help="list scenarios, parameter sets or variables")
    li.add_argument("what", nargs="?", choices=["scenarios", "parameter-sets", "variables"],
                    help="what to list (default: all three)")
    li.add_argument("--ssp", help="SSP package (default: the project's)")
    li.add_argument("--json", action="store_true",
                    help=f"print the lists as JSON ({LIST_SCHEMA})")
    li.set_defaults(func=_cmd_list)
    p = sub.add_parser("plot", help="plot a results CSV to PNG files")
    p.add_argument("csv", help="a results CSV of crane-cosim run or hil (with a time column)")
    p.add_argument("--out", help="folder for the PNGs (default: beside the CSV)")
    p.add_argument("--plots", choices=[w for w in PLOTS if w != "none"], default="overview",
                   help="the overview <stem>.png, or 'all': each panel as <stem>-<panel>.png "
                        "too (default: overview)")
    p.add_argument("--scenario", help="the scenario whose paper numbers are drawn as "
                                      "reference lines (default: the CSV's stem when it names "
                                      "one; 'none': no reference lines)")
    p.set_defaults(func=_cmd_plot)
