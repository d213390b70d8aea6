"""Run the coupled system: the application's Python entry point, a thin user of
:class:`~crane_cosim.engine.Execution`.

>>> from crane_cosim import run
>>> res = run("paper-slew-50t", out_dir="results")        # doctest: +SKIP
>>> res.data["crane.payload.swing.y"].max()                # doctest: +SKIP

:func:`run` builds (through :mod:`.wiring`, the one way every front door wires a run) an
:class:`~crane_cosim.engine.Execution` from the SSP (the project's own,
built into the user cache on first use, or any other SSP), applies the scenario's parameter
set plus overrides, drives the scenario's inputs with its profiles, records to a CSV
streamed to disk (whole rows only, moved into place when the run ends) and to memory, and
runs to the stop time. When a component refuses a step the run stops there: the CSV keeps
every row reached, every FMU is freed, and the result says which component, when and why.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from .plots import PLOTS
from .scenarios import Scenario
from .wiring import (
    Attachments,
    Recording,
    RunResult,
    RunSpec,
    build_run,
    check_grid,
    default_ssp,
)

__all__ = ["run", "RunResult", "default_ssp", "check_grid"]


def run(scenario: str | Scenario | None = "paper-slew-50t", *, ssp: str | Path | None = None,
        parameter_set: str | None = None, stop_time: float | None = None,
        step: float = 0.01, output_interval: float = 0.05,
        out_dir: str | Path | None = "results", name: str | None = None, record=None,
        keep: Sequence[str] | str | None = "all", overrides: dict | None = None,
        drives: dict | None = None, seed: int | None = None, progress: bool | None = None,
        plots: bool | str = False, observers: Sequence = (), manipulators: Sequence = (),
        hooks: Sequence[Callable] = (), clock=None, extra_columns: Sequence = (),
        checkpoint=None, resume=None, peaks: Sequence[str] = ()) -> RunResult:
    """Run ``scenario`` (a name of :data:`~.scenarios.SCENARIOS`, a :class:`Scenario`, or
    None for a bare SSP run with its default parameter set and no drives).

    ``overrides``: ``{"crane.payload.mass": 2e4, ...}`` on top of the parameter set (a
    value may be a text with a unit, ``"20 t"``, converted by the FMU's unit definitions:
    :mod:`crane_cosim.engine.units`); ``drives``: ``{"component.input": profile}`` (a
    callable of t or a profile word, ``"1.8 deg/s"`` too; a bare input name means the
    scenario's driven component) replacing the scenario's; ``seed``:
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
    ``peaks``: columns whose largest magnitude over every step goes into ``res.peaks``.
    ``plots``: ``"overview"`` (or True) writes the overview PNG beside the CSV, ``"all"`` the
    single panels too (:func:`~.plots.plot_results`), False or ``"none"`` none.

    A keyword wrapper for scripts over :func:`~.wiring.build_run` (``RunSpec``,
    ``Recording``, ``Attachments``) and :meth:`~.wiring.Wiring.execute`.
    """
    if plots not in (True, False, None, *PLOTS):
        raise ValueError(f"plots {plots!r}: one of {', '.join(PLOTS)} (or True, False)")
    w = build_run(
        RunSpec(scenario=scenario, ssp=ssp, parameter_set=parameter_set,
                stop_time=stop_time, step=step, output_interval=output_interval,
                overrides=dict(overrides or {}), drives=dict(drives or {}), seed=seed),
        Recording(out_dir=out_dir, name=name, record=record, keep=keep,
                  extra_columns=extra_columns, progress=progress, peaks=peaks),
        Attachments(manipulators=manipulators, observers=observers, hooks=hooks,
                    clock=clock, checkpoint=checkpoint, resume=resume))
    res = w.execute()
    which = "overview" if plots is True else (plots or "none")
    if which != "none" and res.csv is not None:
        from ..engine.observers import read_csv
        from .plots import plot_results

        res.plots = plot_results(read_csv(res.csv), Path(out_dir), res.csv.stem,
                                 w.plan.scenario, which=which,
                                 peaks=res.peaks if resume is None else None)
    return res
