"""Run the coupled system: the master's Python entry point.

>>> from cosim import run
>>> res = run("paper-slew-50t", out_dir="results")        # doctest: +SKIP
>>> res.data["crane.payload.swing.y"].max()                # doctest: +SKIP

:func:`run` loads the SSP, instantiates every component as an FMU slave, applies the
scenario's parameter set (plus overrides), drives the crane with the scenario's profiles,
steps with :class:`~cosim.algorithm.FixedStepJacobi` and records to a CSV streamed to disk
(and to memory). When a component refuses a step the run stops there: the CSV keeps every
row reached, every FMU is freed, and the result says which component, when and why.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .algorithm import FixedStepJacobi, InputProfiles
from .observers import CsvRecorder, MemoryRecorder, Progress
from .profiles import parse_profile
from .scenarios import DEFAULT_RECORD, get_scenario
from .slaves import FMUSlave, SlaveError
from .system import load_system

__all__ = ["run", "RunResult", "ensure_built", "DEFAULT_SSP"]

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SSP = ROOT / "build" / "CraneWind.ssp"


@dataclass
class RunResult:
    scenario: str
    data: dict[str, np.ndarray]            # "time" and "component.variable" columns
    csv: Path | None
    stop_time: float                        # requested
    reached: float                          # last time recorded
    error: SlaveError | None = None
    wall_time: float = 0.0
    steps: int = 0
    plots: list[Path] = field(default_factory=list)
    parameters: dict = field(default_factory=dict)     # applied {component: {var: value}}

    @property
    def ok(self) -> bool:
        return self.error is None

    def raise_for_error(self) -> "RunResult":
        if self.error is not None:
            raise self.error
        return self


def ensure_built(ssp: Path = DEFAULT_SSP, quiet: bool = False) -> Path:
    """Build the FMUs and the SSP (in a separate process) when ``ssp`` is missing."""
    ssp = Path(ssp)
    if ssp.exists():
        return ssp
    if ssp != DEFAULT_SSP:
        raise FileNotFoundError(f"SSP {ssp} does not exist")
    if not quiet:
        print(f"{ssp} is missing: building the FMUs and the SSP ...", file=sys.stderr)
    r = subprocess.run([sys.executable, "-m", "cosim.build", "--out", str(ssp.parent)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"building failed:\n{r.stdout}\n{r.stderr}")
    return ssp


def _split(name: str) -> tuple[str, str]:
    comp, _, var = name.partition(".")
    if not var:
        raise ValueError(f"{name!r} must be 'component.variable'")
    return comp, var


def run(scenario: str = "paper-slew-50t", *, ssp: str | Path | None = None,
        parameter_set: str | None = None, stop_time: float | None = None,
        step: float = 0.01, output_interval: float = 0.05,
        out_dir: str | Path | None = "results", record=None, overrides: dict | None = None,
        drives: dict | None = None, seed: int | None = None, progress: bool | None = None,
        plots: bool = False, look_ahead: bool = True) -> RunResult:
    """Run ``scenario``; see the module docstring.

    ``overrides``: ``{"crane.payload.mass": 2e4, ...}`` on top of the parameter set;
    ``drives``: ``{"slew.rate.cmd": profile}`` (a callable of t or a profile word) replacing
    the scenario's; ``seed``: the wind's seed; ``record``: (component, variable) pairs or
    ``"component.variable"`` names; ``out_dir=None`` keeps the results in memory only.
    """
    sc = get_scenario(scenario)
    stop = sc.stop_time if stop_time is None else float(stop_time)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"communication step {step!r} s must be a finite number > 0")
    if not (math.isfinite(stop) and stop > 0):
        raise ValueError(f"stop time {stop!r} s must be a finite number > 0")
    n_steps = round(stop / step)
    if abs(n_steps * step - stop) > 1e-9 * stop:
        raise ValueError(f"stop time {stop} must be a whole number of steps {step}")
    if not (math.isfinite(output_interval) and output_interval > 0):
        raise ValueError(f"output interval {output_interval!r} s must be a finite number > 0")
    every = round(output_interval / step)
    if every < 1 or abs(every * step - output_interval) > 1e-9:
        raise ValueError(f"output interval {output_interval} must be a whole number of steps "
                         f"{step}")
    ssp_path = ensure_built(Path(ssp) if ssp else DEFAULT_SSP)
    system = load_system(ssp_path)
    slaves: dict[str, FMUSlave] = {}
    csv_rec = None
    mem = MemoryRecorder()
    error = None
    t_wall = time.perf_counter()
    algo = None
    params: dict = {}
    try:
        params = {c: dict(v) for c, v in system.parameters(parameter_set or
                                                           sc.parameter_set).items()}
        for name, value in (overrides or {}).items():
            comp, var = _split(name)
            if comp not in params:
                raise KeyError(f"override {name!r}: unknown component {comp!r}; valid: "
                               f"{sorted(params)}")
            params[comp][var] = value
        if seed is not None:
            params.setdefault("wind", {})["seed"] = int(seed)
        for name, comp in system.components.items():
            slaves[name] = FMUSlave(name, comp.fmu)
        for comp, values in params.items():
            known = slaves[comp].variables()
            for var in values:
                if known.get(var, ("",))[0] != "parameter":
                    raise KeyError(f"{comp}.{var} is not a parameter of {comp}; parameters: "
                                   f"{sorted(n for n, (c, _) in known.items() if c == 'parameter')}")
        algo = FixedStepJacobi(slaves, system.connections, step, system.start_time)
        profiles = {k: parse_profile(v) if isinstance(v, str) else v
                    for k, v in {**sc.drives, **(drives or {})}.items()}
        algo.add_manipulator(InputProfiles({("crane", k): f for k, f in profiles.items()},
                                           look_ahead=look_ahead))
        cols = [(_split(c) if isinstance(c, str) else tuple(c))
                for c in (record or DEFAULT_RECORD)]
        algo.add_observer(mem, cols, every)
        if out_dir is not None:
            csv_rec = CsvRecorder(Path(out_dir) / f"{scenario}.csv")
            algo.add_observer(csv_rec, cols, every)
        show = sys.stderr.isatty() if progress is None else progress
        algo.add_observer(Progress(system.start_time, system.start_time + stop, scenario, show),
                          cols[:1], max(every, round(1.0 / step)))
        algo.initialize(params)
        for _ in range(n_steps):
            algo.step()
    except SlaveError as e:
        error = e
    finally:
        if algo is not None:
            try:
                algo.finish()
            except Exception:  # noqa: BLE001 - closing files must not hide the cause
                pass
        for s in slaves.values():
            s.close()
        system.close()
    data = mem.arrays() if mem.columns else {"time": np.array([])}
    reached = float(data["time"][-1]) if len(data["time"]) else system.start_time
    res = RunResult(scenario, data, csv_rec.path if csv_rec else None, stop, reached, error,
                    time.perf_counter() - t_wall, algo.k if algo else 0, parameters=params)
    if plots and out_dir is not None and len(data["time"]):
        from .plots import plot_results

        res.plots = plot_results(data, Path(out_dir), scenario)
    return res
