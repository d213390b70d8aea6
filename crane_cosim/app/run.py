"""Run the coupled system: the application's Python entry point, a thin user of
:class:`~crane_cosim.engine.Execution`.

>>> from crane_cosim import run
>>> res = run("paper-slew-50t", out_dir="results")        # doctest: +SKIP
>>> res.data["crane.payload.swing.y"].max()                # doctest: +SKIP

:func:`run` builds an :class:`~crane_cosim.engine.Execution` from the SSP (the project's own,
built into the user cache on first use, or any other SSP), applies the scenario's parameter
set plus overrides, drives the scenario's inputs with its profiles, records to a CSV
streamed to disk (whole rows only, moved into place when the run ends) and to memory, and
runs to the stop time. When a component refuses a step the run stops there: the CSV keeps
every row reached, every FMU is freed, and the result says which component, when and why.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..engine.execution import Execution, split_name
from ..engine.hints import suggest
from ..engine.manipulators import InputProfiles
from ..engine.observers import CsvRecorder, ExtraColumns, MemoryRecorder, Progress
from ..engine.ranges import check_ranges
from ..engine.slaves import SlaveError
from ..engine.system import load_system
from .names import Relabel, system_name
from .profiles import parse_profile
from .scenarios import Scenario, get_scenario

__all__ = ["run", "RunResult", "default_ssp", "check_grid"]


def default_ssp(quiet: bool = False) -> Path:
    """The project's ``CraneWind.ssp`` from the user build cache, built on first use."""
    from ..build.cache import ensure_built

    return ensure_built(quiet=quiet)


@dataclass
class RunResult:
    scenario: str
    data: dict[str, np.ndarray]            # "time" and "component.variable" columns kept
    csv: Path | None
    stop_time: float                        # requested (duration from the start time)
    reached: float                          # last time recorded
    error: SlaveError | None = None
    wall_time: float = 0.0
    steps: int = 0
    plots: list[Path] = field(default_factory=list)
    parameters: dict = field(default_factory=dict)     # applied {component: {var: value}}
    columns: list[str] = field(default_factory=list)   # what was recorded
    start_time: float = 0.0
    ssp: Path | None = None                            # the system run

    @property
    def ok(self) -> bool:
        return self.error is None

    def raise_for_error(self) -> "RunResult":
        if self.error is not None:
            raise self.error
        return self


def check_grid(stop: float, step: float, output_interval: float) -> tuple[int, int]:
    """``(steps, steps per recorded row)`` of a run; ``ValueError`` naming the option."""
    for name, v in (("communication step", step), ("stop time", stop),
                    ("output interval", output_interval)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} {v!r} s must be a finite number > 0")
    ratio = stop / step
    if not math.isfinite(ratio) or ratio > 10**9:
        raise ValueError(f"stop time {stop:g} s is {ratio:.3g} steps of {step:g} s; at most "
                         "1e9 steps per run")
    n_steps = round(ratio)
    if n_steps > 10**9:
        raise ValueError(f"stop time {stop:g} s is {n_steps:.3g} steps of {step:g} s; at most "
                         "1e9 steps per run")
    if n_steps < 1 or abs(n_steps * step - stop) > 1e-9 * stop:
        raise ValueError(f"stop time {stop:g} s must be a whole number of steps {step:g} s")
    if not math.isfinite(output_interval / step):
        raise ValueError(f"output interval {output_interval:g} s is not a whole number of "
                         f"steps {step:g} s")
    every = round(output_interval / step)
    if every < 1 or abs(every * step - output_interval) > 1e-9 * output_interval:
        raise ValueError(f"output interval {output_interval:g} s must be a whole number of "
                         f"steps {step:g} s")
    if every > n_steps:
        raise ValueError(f"output interval {output_interval:g} s is longer than the run "
                         f"({stop:g} s): no row but the first would be recorded")
    return n_steps, every


def _default_record(ex: Execution) -> list[str]:
    """Every output of every component, then every input driven from outside the system
    (what a user of any SSP wants to see when they named nothing)."""
    connected = {(c.target, c.input) for c in ex.algorithm.connections}
    outs, ins = [], []
    for name, slave in ex.slaves.items():
        for var, (causality, typ) in slave.variables().items():
            if typ != "Real":
                continue
            if causality == "output":
                outs.append(f"{name}.{var}")
            elif causality == "input" and (name, var) not in connected:
                ins.append(f"{name}.{var}")
    return outs + ins


def run(scenario: str | Scenario | None = "paper-slew-50t", *, ssp: str | Path | None = None,
        parameter_set: str | None = None, stop_time: float | None = None,
        step: float = 0.01, output_interval: float = 0.05,
        out_dir: str | Path | None = "results", name: str | None = None, record=None,
        keep: Sequence[str] | str | None = "all", overrides: dict | None = None,
        drives: dict | None = None, seed: int | None = None, progress: bool | None = None,
        plots: bool = False, observers: Sequence = (), manipulators: Sequence = (),
        hooks: Sequence[Callable] = (), clock=None, extra_columns: Sequence = (),
        checkpoint=None, resume=None) -> RunResult:
    """Run ``scenario`` (a name of :data:`~.scenarios.SCENARIOS`, a :class:`Scenario`, or
    None for a bare SSP run with its default parameter set and no drives).

    ``overrides``: ``{"crane.payload.mass": 2e4, ...}`` on top of the parameter set;
    ``drives``: ``{"component.input": profile}`` (a callable of t or a profile word; a bare
    input name means the scenario's driven component) replacing the scenario's; ``seed``:
    the wind's seed; ``record``: ``"component.variable"`` names (default: the scenario's
    list, or every output of any other SSP); ``keep``: which recorded columns to keep in
    memory (``"all"``, a list, or None); ``out_dir=None`` writes no CSV; ``name``: the CSV's
    stem (default the scenario's name; a second run writing the same name at the same time
    gets a unique one). ``observers``: ``(observer, columns, every)`` triples;
    ``manipulators`` and ``hooks`` are added to the execution; ``clock`` paces it.
    ``extra_columns``: ``[(name, f(t))]`` appended to the recorded rows (e.g. the fault
    flags). ``checkpoint``: a :class:`~.checkpoint.Checkpointer`; ``resume``: a
    :class:`~.checkpoint.Resume` (the run continues from its state to the stop time; the
    CSV continues the earlier run's when found, ``data`` holds the rows after the resume).
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    label = name or (sc.name if sc else "run")
    stop = (sc.stop_time if sc else None) if stop_time is None else stop_time
    ssp_path = Path(ssp) if ssp else default_ssp()
    system = load_system(ssp_path)
    if stop is None:
        stop = (system.stop_time - system.start_time) if system.stop_time else None
        if stop is None:
            system.close()
            raise ValueError("no stop time: give one (the SSP's default experiment has none)")
    try:
        n_steps, every = check_grid(stop, step, output_interval)
    except ValueError:
        system.close()
        raise
    pset = parameter_set or (sc.parameter_set if sc else None)
    over = dict(overrides or {})
    if seed is not None:
        over["wind.seed"] = seed
    # the scenario's names in this system (app/names.py: a one-component system such as
    # CraneWindOne.ssp takes "crane.x" as its component's variable "crane.x")
    over = {system_name(k, system.components): v for k, v in over.items()}
    error = None
    t_wall = time.perf_counter()
    try:
        check_ranges(system, pset, over)           # before any FMU is instantiated
        ex = Execution.from_ssp(system, step=step, parameter_set=pset, overrides=over,
                                clock=clock)
    except BaseException:
        system.close()
        raise
    mem = MemoryRecorder()
    csv_rec = None
    try:
        driven = sc.driven if sc else None
        known = ex.variables()
        profiles = {}
        for key, prof in {**(sc.drives if sc else {}), **(drives or {})}.items():
            full = system_name(key, ex.slaves)
            if "." in key and key.split(".")[0] in ex.slaves:
                comp, var = split_name(key)
            elif full != key and full in known:
                comp, var = split_name(full)
            elif driven is None:
                raise ValueError(f"drive {key!r}: name the component ('component.input')")
            else:
                comp, var = split_name(system_name(f"{driven}.{key}", ex.slaves))
            profiles[(comp, var)] = parse_profile(prof) if isinstance(prof, str) else prof
        for comp, var in profiles:
            if known.get(f"{comp}.{var}", ("",))[0] != "input":
                raise KeyError(f"drive {comp}.{var} is not an input of {comp}")
        if profiles:
            ex.add_manipulator(InputProfiles(profiles, look_ahead=sc.look_ahead if sc
                                             else False))
        for m in manipulators:
            ex.add_manipulator(m)
        cols = list(record) if record is not None else (
            list(sc.record) if sc else _default_record(ex))
        cols = [c if isinstance(c, str) else f"{c[0]}.{c[1]}" for c in cols]
        names = {c: system_name(c, ex.slaves) for c in cols}
        labels = {n: c for c, n in names.items() if n != c}
        relabel = (lambda o: Relabel(o, labels)) if labels else (lambda o: o)
        for c in map(names.get, cols):
            comp, var = split_name(c)
            if c not in known:
                raise KeyError(f"cannot record {c}: {comp} has no variable {var!r}"
                               f"{suggest(c, known)}"
                               if comp in ex.slaves else
                               f"cannot record {c}: no component {comp!r}; valid: "
                               f"{sorted(ex.slaves)}")
        kept = cols if keep == "all" else [c for c in (keep or []) if c in cols]
        extra = list(extra_columns)
        mem_extra = [c for c in extra if keep == "all" or c[0] in (keep or [])]
        gate = resume.wrap if resume is not None else (lambda o, csv=None: o)
        ex.add_observer(relabel(gate(ExtraColumns(mem, mem_extra) if mem_extra else mem)),
                        [names[c] for c in kept], every)
        if out_dir is not None:
            csv_rec = CsvRecorder(Path(out_dir) / f"{label}.csv")
            ex.add_observer(relabel(gate(ExtraColumns(csv_rec, extra) if extra else csv_rec,
                                         csv_rec)), [names[c] for c in cols], every)
        for obs, ocols, oevery in observers:
            ex.add_observer(gate(obs), ocols, oevery)
        for hook in hooks:
            ex.add_step_hook(hook)
        if checkpoint is not None or resume is not None:
            from .checkpoint import run_options

            options = run_options(sc, pset, output_interval, cols, extra, profiles,
                                  sc.look_ahead if sc else False)
            if resume is not None:
                resume.check(ex, options, ex.start_time + n_steps * step)
            if checkpoint is not None:
                checkpoint.attach(ex, options, csv_rec)
        show = False if progress is None else progress
        if progress is None:
            import sys

            show = sys.stderr.isatty()
        ex.add_observer(Progress(ex.start_time, ex.start_time + stop, label, show),
                        [names[c] for c in cols[:1]], max(every, round(1.0 / step)))
        try:
            ex.initialize()
            if resume is not None:
                resume.restore(ex)
            ex.simulate_until(ex.start_time + n_steps * step)
            if checkpoint is not None:
                checkpoint.final(ex)
        except SlaveError as e:
            error = e
    finally:
        ex.close()
    data = mem.arrays() if mem.columns or len(mem) else {"time": np.array([])}
    reached = float(data["time"][-1]) if len(data["time"]) else ex.start_time
    if csv_rec is not None and csv_rec.rows and not len(data["time"]):
        reached = csv_rec.last_time
    res = RunResult(label, data, csv_rec.path if csv_rec and csv_rec.rows else None, stop,
                    reached, error, time.perf_counter() - t_wall, ex.step_count,
                    parameters=ex.parameters, columns=cols, start_time=ex.start_time,
                    ssp=ssp_path)
    if plots and res.csv is not None:
        from ..engine.observers import read_csv
        from .plots import plot_results

        res.plots = plot_results(read_csv(res.csv), Path(out_dir), res.csv.stem)
    return res
