"""One way to wire a run: from what to run to a configured
:class:`~crane_cosim.engine.Execution` with its recorders.

Every front door onto the engine builds through here: :func:`crane_cosim.app.run.run` (and
``crane-cosim run``), the HIL bench (:mod:`crane_cosim.hil.bench`: the pacer as the clock,
the UDP command source and the watchdog as manipulators, the state sender and OPC UA as
observers, the status line as a hook), the ensemble's samples
(:mod:`crane_cosim.ensemble.runner`) and so the calibration that runs them.

Two steps, each a small function of dataclasses:

1. :func:`plan_run` -- **resolution** of a :class:`RunSpec`: the scenario, the SSP (the
   project's own by default), the stop time, the grid check (:func:`check_grid`), the
   parameter set plus overrides (one ``{component: {variable: value}}``, checked against the
   FMUs' parameters: the place for any further check of ``--set`` values) and the drive
   profiles (checked against the open inputs). Returns a :class:`RunPlan`; nothing is
   instantiated yet.
2. :func:`wire` -- **construction**: the execution from the plan, the drives and the
   :class:`Attachments`' manipulators, the recorders of a :class:`Recording` (memory, CSV
   streamed to disk, extra columns), the attachments' observers, hooks and clock, checkpoint
   writing and resume checking. Returns a :class:`Wiring`, which owns the execution;
   :meth:`Wiring.execute` runs it to the plan's end and returns a :class:`RunResult`.

>>> spec = RunSpec("paper-slew-50t", stop_time=10.0)                # doctest: +SKIP
>>> res = build_run(spec, Recording(out_dir=None)).execute()        # doctest: +SKIP
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..engine.execution import Execution, split_name
from ..engine.hints import suggest
from ..engine.manipulators import InputProfiles
from ..engine.observers import (
    CsvRecorder,
    ExtraColumns,
    MemoryRecorder,
    PeakRecorder,
    Progress,
)
from ..engine.ranges import check_ranges, check_value
from ..engine.slaves import SlaveError
from ..engine.system import System, load_system
from ..engine.units import UnitError, parse
from .names import Relabel, system_name
from .profiles import is_constant, parse_profile
from .scenarios import Scenario, get_scenario

__all__ = ["RunSpec", "Recording", "Attachments", "RunPlan", "Wiring", "RunResult",
           "plan_run", "wire", "build_run", "check_grid", "default_ssp"]


def default_ssp(quiet: bool = False) -> Path:
    """The project's ``CraneWind.ssp`` from the user build cache, built on first use."""
    from ..build.cache import ensure_built

    return ensure_built(quiet=quiet)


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
    return n_steps, every


# -- what to run ---------------------------------------------------------------------------
@dataclass
class RunSpec:
    """What to run: the identity of a run.

    ``scenario``: a name of :data:`~.scenarios.SCENARIOS`, a :class:`~.scenarios.Scenario`,
    or None (a bare SSP run: its default parameter set, no drives); ``ssp``: the SSP (None:
    the project's, built into the user cache on first use; a loaded
    :class:`~crane_cosim.engine.system.System` is taken over); ``parameter_set``: default the
    scenario's; ``stop_time``: s from the start time (default the scenario's, else the SSP's
    default experiment); ``step``, ``output_interval``: s; ``overrides``:
    ``{"component.variable": value}`` on top of the parameter set (a value may be a text
    with a unit, ``"75deg"``: converted to the variable's unit by
    :func:`~crane_cosim.engine.ranges.check_ranges`); ``drives``:
    ``{"component.input": profile}`` (a callable of t or a profile word; a bare input name
    means the scenario's driven component) replacing the scenario's; ``seed``: the wind's
    seed (``wind.seed``). ``on_grid``: the stop time must be a whole number of steps (False:
    the run ends at the last step before it, as a bench's ``--duration``)."""

    scenario: str | Scenario | None = "paper-slew-50t"
    ssp: str | Path | System | None = None
    parameter_set: str | None = None
    stop_time: float | None = None
    step: float = 0.01
    output_interval: float = 0.05
    overrides: dict = field(default_factory=dict)
    drives: dict = field(default_factory=dict)
    seed: int | None = None
    on_grid: bool = True


@dataclass
class Recording:
    """What is recorded. ``out_dir``: the CSV's folder (None: no CSV); ``name``: its stem
    (default the scenario's name, else ``run``; a second run writing the same name at the
    same time gets a unique one); ``record``: ``"component.variable"`` names (default the
    scenario's list, or every output and open input of any other SSP); ``keep``: which
    recorded columns the memory recorder keeps (``"all"``, a list, or None); ``memory``:
    record to memory at all; ``extra_columns``: ``[(name, f(t))]`` appended to the recorded
    rows (fault flags, a bench's signals); ``progress``: a progress bar (None: when stderr
    is a terminal); ``peaks``: columns whose largest magnitude over every communication
    step the result carries (:attr:`RunResult.peaks`), whatever the recording interval."""

    out_dir: str | Path | None = "results"
    name: str | None = None
    record: Sequence | None = None
    keep: Sequence[str] | str | None = "all"
    memory: bool = True
    extra_columns: Sequence = ()
    progress: bool | None = None
    peaks: Sequence[str] = ()


@dataclass
class Attachments:
    """What else joins the run. ``manipulators`` (added after the drives), ``observers``
    (``(observer, columns, every)`` triples, after the recorders; ``first_observers``
    before them: a real-time bench sends its state before the CSV row is written),
    ``hooks`` (step hooks), ``clock`` (an :class:`~crane_cosim.engine.execution.Clock`),
    ``checkpoint`` (a :class:`~.checkpoint.Checkpointer`), ``resume`` (a
    :class:`~.checkpoint.Resume`: the run continues from its state to the end; the CSV
    continues the earlier run's when found), ``checkpoint_options`` (the options a resume
    must repeat; default :func:`~.checkpoint.run_options` of the run), ``instances`` (an
    :class:`~crane_cosim.engine.instances.InstancePool`: the FMU instances come from it,
    kept ones renewed, and go back to it when the run closes; an ensemble worker's)."""

    manipulators: Sequence = ()
    observers: Sequence = ()
    first_observers: Sequence = ()
    hooks: Sequence[Callable] = ()
    clock: object = None
    checkpoint: object = None
    resume: object = None
    checkpoint_options: dict | None = None
    instances: object = None


@dataclass
class RunPlan:
    """A :class:`RunSpec` resolved by :func:`plan_run`: the loaded system (closed by
    :meth:`close` unless an execution took it over), the parameter set's name and the
    resolved parameters, the drive profiles ``{(component, input): f(t)}``, the stop time,
    the steps and steps per recorded row, the start and end time."""

    spec: RunSpec
    scenario: Scenario | None
    ssp: Path
    system: System
    parameter_set: str | None
    parameters: dict
    profiles: dict
    stop: float
    n_steps: int
    every: int

    @property
    def start_time(self) -> float:
        return self.system.start_time

    @property
    def end_time(self) -> float:
        if self.spec.on_grid:
            return self.start_time + self.n_steps * self.spec.step
        return self.start_time + self.stop

    @property
    def look_ahead(self) -> bool:
        return self.scenario.look_ahead if self.scenario else False

    def close(self) -> None:
        self.system.close()


def plan_run(spec: RunSpec) -> RunPlan:
    """Resolve ``spec`` (see :class:`RunPlan`); ``ValueError``/``KeyError`` naming the
    option for anything that cannot run. Loads the system, instantiates nothing."""
    sc = get_scenario(spec.scenario) if isinstance(spec.scenario, str) else spec.scenario
    stop = (sc.stop_time if sc else None) if spec.stop_time is None else spec.stop_time
    if isinstance(spec.ssp, System):
        system, ssp_path = spec.ssp, Path(spec.ssp.root)
    else:
        ssp_path = Path(spec.ssp) if spec.ssp else default_ssp()
        system = load_system(ssp_path)
    try:
        if stop is None:
            stop = (system.stop_time - system.start_time) if system.stop_time else None
            if stop is None:
                raise ValueError("no stop time: give one (the SSP's default experiment has "
                                 "none)")
        if spec.on_grid:
            n_steps, every = check_grid(stop, spec.step, spec.output_interval)
            if every > n_steps:
                raise ValueError(f"output interval {spec.output_interval:g} s is longer than "
                                 f"the run ({stop:g} s): no row but the first would be "
                                 "recorded")
        else:
            every = check_grid(spec.step, spec.step, spec.output_interval)[1]
            n_steps = max(0, math.floor(stop / spec.step + 1e-9))
        pset = spec.parameter_set or (sc.parameter_set if sc else None)
        over = dict(spec.overrides or {})
        if spec.seed is not None:
            over["wind.seed"] = spec.seed
        # the scenario's names in this system (app/names.py: a one-component system such as
        # CraneWindOne.ssp takes "crane.x" as its component's variable "crane.x")
        over = {system_name(k, system.components): v for k, v in over.items()}
        # the parameters the run starts from: the one place where values are checked, by
        # name and against the FMUs' declared min/max, before any FMU is instantiated; a
        # value with a unit ("75deg") is converted to its variable's unit here
        over = check_ranges(system, pset, over)
        parameters = system.resolve_parameters(pset, None, over)
        profiles = _profiles(system, set_profile_scenario(system, pset, sc), spec.drives)
    except BaseException:
        system.close()
        raise
    return RunPlan(spec, sc, ssp_path, system, pset, parameters, profiles, stop, n_steps,
                   every)


def set_profiles(system: System, pset: str | None) -> dict[str, str]:
    """The profile words a parameter set carries (issue 26): ``resources/<set>.profiles.toml``
    beside the set's ``.ssv`` files, ``paper1 = "paper1:accel=2.1,decel=9.5"``: the paper
    signal a scenario drives, replaced by that word when the run uses the set. ``{}`` when the
    set has none; ``ValueError`` naming the file for a malformed one."""
    import tomllib

    from .profiles import is_profile_word

    if not pset:
        return {}
    f = Path(system.root) / "resources" / f"{pset}.profiles.toml"
    if not f.is_file():
        return {}
    try:
        data = tomllib.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{f.name}: not a readable TOML file ({e})") from None
    for k, v in data.items():
        if k not in ("paper1", "paper2") or not (isinstance(v, str) and is_profile_word(v)
                                                 and v.strip().lower().startswith(k)):
            raise ValueError(f"{f.name}: {k} = {v!r}: expected paper1/paper2 = a word of that "
                             "signal, e.g. paper1 = \"paper1:accel=2,decel=10\"")
    return dict(data)


def set_profile_scenario(system: System, pset: str | None, sc: Scenario | None):
    """``sc`` with the paper-signal drives replaced by the words the parameter set carries
    (:func:`set_profiles`); drives given to the run explicitly are not touched."""
    words = set_profiles(system, pset)
    if sc is None or not words:
        return sc
    from dataclasses import replace

    drives = {k: words.get(str(v).strip().lower(), v) for k, v in sc.drives.items()}
    return replace(sc, drives=drives)


def _profiles(system: System, sc: Scenario | None, drives: dict | None) -> dict:
    """``{(component, input): f(t)}`` of the scenario's drives and ``drives``, every one an
    input of the system."""
    driven = sc.driven if sc else None
    known = system.variables()
    profiles = {}
    units = []                                  # the system's Units, made once if needed
    for key, prof in {**(sc.drives if sc else {}), **(drives or {})}.items():
        full = system_name(key, system.components)
        if "." in key and key.split(".")[0] in system.components:
            comp, var = split_name(key)
        elif full != key and full in known:
            comp, var = split_name(full)
        elif driven is None:
            raise ValueError(f"drive {key!r}: name the component ('component.input')")
        else:
            comp, var = split_name(system_name(f"{driven}.{key}", system.components))
        v = known.get(f"{comp}.{var}")
        if v is None or v.causality != "input":
            raise KeyError(f"drive {comp}.{var} is not an input of {comp}")
        if isinstance(prof, str):
            def convert(text, name=f"{comp}.{var}"):
                if not units:
                    units.append(system.units())
                return units[0].convert(name, text)
            try:
                word = prof.strip()
                prof = parse_profile(word, convert)
            except UnitError as e:
                raise UnitError(f"drive {comp}.{var} {word}: {e}", e.name) from None
            if is_constant(word):             # a constant outside the input's range: now
                g = parse(word)
                check_value(system, f"{comp}.{var}", prof(0.0), g, "drive ")
        profiles[(comp, var)] = prof
    return profiles


# -- the run wired ---------------------------------------------------------------------------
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
    end_time: float | None = None                      # the time the execution reached
    peaks: dict = field(default_factory=dict)          # {column: (max |value|, t)}

    @property
    def ok(self) -> bool:
        return self.error is None

    def raise_for_error(self) -> "RunResult":
        if self.error is not None:
            raise self.error
        return self


@dataclass
class Wiring:
    """A configured run: the :class:`~crane_cosim.engine.Execution` (owned: use ``with
    wiring:`` or :meth:`execute`, which close it), its plan, the recorders (``memory``,
    ``csv``, None when not recorded), the recorded ``columns``, the ``label`` (the CSV's
    stem), the ``options`` a checkpoint keeps and the ``peaks`` recorder (or None)."""

    execution: Execution
    plan: RunPlan
    memory: MemoryRecorder | None
    csv: CsvRecorder | None
    columns: list[str]
    label: str
    options: dict | None
    attachments: Attachments
    started_wall: float = 0.0
    peaks: PeakRecorder | None = None

    def start(self) -> None:
        """Initialise the execution, or put it into the resumed checkpoint's state."""
        resume = self.attachments.resume
        if resume is not None:
            resume.restore(self.execution)
        else:
            self.execution.initialize()

    def run(self) -> SlaveError | None:
        """Start, run to the plan's end (or a stop), write the final checkpoint; a
        component's refusal is returned, not raised (the CSV keeps every row reached)."""
        ex = self.execution
        try:
            self.start()
            ex.simulate_until(self.plan.end_time)
            if self.attachments.checkpoint is not None:
                self.attachments.checkpoint.final(ex)
        except SlaveError as e:
            return e
        return None

    def execute(self) -> RunResult:
        """:meth:`run`, close, and the :class:`RunResult`."""
        ex = self.execution
        try:
            error = self.run()
        finally:
            ex.close()
        mem, csv_rec = self.memory, self.csv
        data = mem.arrays() if mem is not None and (mem.columns or len(mem)) else {
            "time": np.array([])}
        reached = float(data["time"][-1]) if len(data["time"]) else ex.start_time
        if csv_rec is not None and csv_rec.rows and not len(data["time"]):
            reached = csv_rec.last_time
        return RunResult(self.label, data, csv_rec.path if csv_rec and csv_rec.rows else None,
                         self.plan.stop, reached, error,
                         time.perf_counter() - self.started_wall, ex.step_count,
                         parameters=ex.parameters, columns=self.columns,
                         start_time=ex.start_time, ssp=self.plan.ssp, end_time=ex.time,
                         peaks=self.peaks.peaks if self.peaks is not None else {})

    def __enter__(self) -> "Wiring":
        return self

    def __exit__(self, *exc) -> None:
        self.execution.__exit__(*exc)


def _default_record(ex: Execution) -> list[str]:
    """Every output of every component, then every input driven from outside the system
    (what a user of any SSP wants to see when they named nothing)."""
    connected = ex.connected_inputs()
    outs, ins = [], []
    for name, var in ex.variables().items():
        causality, typ = var
        if typ != "Real":
            continue
        if causality == "output":
            outs.append(name)
        elif causality == "input" and name not in connected:
            ins.append(name)
    return outs + ins


def wire(plan: RunPlan, recording: Recording | None = None,
         attach: Attachments | None = None) -> Wiring:
    """The execution of ``plan`` with the recorders of ``recording`` and the
    ``attach``-ments, ready to run (:class:`Wiring`). On any failure everything made is
    closed (the plan's system too)."""
    recording = recording or Recording()
    attach = attach or Attachments()
    sc = plan.scenario
    t_wall = time.perf_counter()
    try:
        ex = Execution.from_ssp(plan.system, step=plan.spec.step,
                                parameters=plan.parameters, clock=attach.clock,
                                instances=attach.instances)
    except BaseException:
        plan.close()
        raise
    try:
        return _wire(ex, plan, recording, attach, sc, t_wall)
    except BaseException:
        ex.close()
        raise


def _wire(ex, plan, recording, attach, sc, t_wall) -> Wiring:
    if plan.profiles:
        ex.add_manipulator(InputProfiles(plan.profiles, look_ahead=plan.look_ahead))
    for m in attach.manipulators:
        ex.add_manipulator(m)
    known = ex.variables()
    cols = list(recording.record) if recording.record is not None else (
        list(sc.record) if sc else _default_record(ex))
    cols = [c if isinstance(c, str) else f"{c[0]}.{c[1]}" for c in cols]
    # the columns keep the names asked for; the system's names may differ (app/names.py)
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
    for obs, ocols, oevery in attach.first_observers:
        ex.add_observer(obs, ocols, oevery)
    keep = recording.keep
    extra = list(recording.extra_columns)
    mem = None
    if recording.memory:
        mem = MemoryRecorder()
        kept = cols if keep == "all" else [c for c in (keep or []) if c in cols]
        mem_extra = [c for c in extra if keep == "all" or c[0] in (keep or [])]
        ex.add_observer(relabel(ExtraColumns(mem, mem_extra) if mem_extra else mem),
                        [names[c] for c in kept], plan.every)
    csv_rec = None
    label = recording.name or (sc.name if sc else "run")
    if recording.out_dir is not None:
        csv_rec = CsvRecorder(Path(recording.out_dir) / f"{label}.csv")
        ex.add_observer(relabel(ExtraColumns(csv_rec, extra) if extra else csv_rec),
                        [names[c] for c in cols], plan.every)
    peaks = None
    if recording.peaks:                          # every step: no peak between rows is lost
        peaks = PeakRecorder()
        plabels = {system_name(c, ex.slaves): c for c in recording.peaks}
        ex.add_observer(Relabel(peaks, plabels), list(plabels), 1)
    for obs, ocols, oevery in attach.observers:
        ex.add_observer(obs, ocols, oevery)
    for hook in attach.hooks:
        ex.add_step_hook(hook)
    options = attach.checkpoint_options
    checkpoint, resume = attach.checkpoint, attach.resume
    if checkpoint is not None or resume is not None:
        if options is None:
            from .checkpoint import run_options

            options = run_options(sc, plan.parameter_set, plan.spec.output_interval, cols,
                                  extra, plan.profiles, plan.look_ahead)
        if resume is not None:
            resume.check(ex, options, plan.end_time)
            if csv_rec is not None:
                resume.continue_csv(csv_rec)
        if checkpoint is not None:
            checkpoint.attach(ex, options, csv_rec)
    show = recording.progress
    if show is None:
        show = sys.stderr.isatty()
    if show:
        ex.add_observer(Progress(ex.start_time, ex.start_time + plan.stop, label, True),
                        [names[c] for c in cols[:1]], max(plan.every, round(1.0 / plan.spec.step)))
    return Wiring(ex, plan, mem, csv_rec, cols, label, options, attach, t_wall, peaks)


def build_run(spec: RunSpec, recording: Recording | None = None,
              attach: Attachments | None = None) -> Wiring:
    """:func:`plan_run` then :func:`wire`."""
    return wire(plan_run(spec), recording, attach)
