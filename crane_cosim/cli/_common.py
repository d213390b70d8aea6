"""What the command groups share: values as written on the command line, signals that end
a run at the next step, and the ``--faults``/``--checkpoint``/``--resume`` wiring."""

from __future__ import annotations

import math
from pathlib import Path

from ..app.errors import UsageError

__all__ = ["UsageError", "parse_value", "Interrupts", "names", "holds_scenario",
           "faults_and_checkpoints"]


def parse_value(text: str, name: str = ""):
    """An override's value as written: an integer literal stays an int (the FMU refuses it
    for a Real if it must), a number a float, true/false a bool, a number with a unit
    (``75deg``, ``50 t``) the text, converted to the variable's unit by the run
    (:mod:`crane_cosim.engine.units`). NaN and infinities are refused."""
    from ..engine.units import UnitError, parse

    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    where = f"--set {name}={t}" if name else f"--set value {t!r}"
    try:
        value = float(t)
    except ValueError:
        value = None
    if value is not None and math.isfinite(value):
        return value
    try:
        g = parse(t)
    except UnitError as e:
        if value is not None:                        # nan, inf
            raise UsageError(f"{where}: {e}") from None
        raise UsageError(f"{where}: not a number, a number with a unit (75deg, 1.8 deg/s, "
                         "50t, 0.5 m) or true/false") from None
    return g.magnitude if g.unit is None else g.text


class Interrupts:
    """SIGINT and SIGTERM set a flag instead of raising inside whatever code runs (the FMUs'
    included); a step hook ends the run at the next step, so every row so far is kept, every
    FMU freed, every temporary folder removed. Exit 130 (Ctrl-C) or 143 (SIGTERM), by the
    first signal; later ones during the stop are only counted."""

    def __init__(self):
        self.signal = None
        self.repeated = 0                          # signals after the first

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
        # once a stop has begun, further signals are counted, never acted on: the
        # checkpoint, the CSV and the statistics are written whole (SIGKILL still ends it)
        if self.signal is not None:
            self.repeated += 1
            return
        self.signal = signum

    def hook(self, execution) -> bool:
        return self.signal is None

    def __exit__(self, *exc):
        import signal

        if self.signal is not None:
            # a stop is under way: signals stay counted until the process has exited, so a
            # second one while the results are closed and the command returns cannot kill it
            return
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @property
    def exit_code(self) -> int:

        return 128 + int(self.signal) if self.signal is not None else 0


def names(text):
    return [n.strip() for n in text.split(",") if n.strip()] if text is not None else None


def holds_scenario(ssp: str, name: str) -> bool:
    """Whether the SSP ``ssp`` can run the scenario ``name`` (it has the scenario's parameter
    set and driven component, whose driven inputs are open): the project's own SSP, wherever
    it was copied."""
    from ..app.names import system_name
    from ..app.scenarios import get_scenario
    from ..engine.execution import split_name
    from ..engine.system import load_system

    sc = get_scenario(name)
    system = load_system(Path(ssp))
    try:
        connected = {(c.target, c.input) for c in system.connections}
        driven = [split_name(system_name(f"{sc.driven}.{k}", system.components))
                  for k in sc.drives]
        return (sc.parameter_set in system.parameter_sets
                and all(c in system.components and (c, k) not in connected
                        for c, k in driven))
    finally:
        system.close()


def faults_and_checkpoints(a):
    """The manipulators and flag columns of ``--faults``, the ``--checkpoint`` writer and the
    ``--resume`` reader (the checkpoint is read and verified here, before anything runs)."""
    manipulators, extra, checkpoint, resume = [], [], None, None
    if a.fault_columns and not a.faults:
        raise UsageError("--fault-columns needs --faults FILE")
    if a.checkpoint_every is not None and not a.checkpoint:
        raise UsageError("--checkpoint-every needs --checkpoint FILE")
    if a.faults:
        from ..app.run import default_ssp
        from ..faults import build_manipulators, load_schedule, system_interface

        schedule = load_schedule(a.faults)
        variables, connected, units = system_interface(a.ssp or default_ssp(), units=True)
        manipulators = build_manipulators(schedule, variables, connected, units=units)
        if a.fault_columns:
            extra = schedule.columns()
    if a.resume:
        from ..app.checkpoint import Resume

        resume = Resume(a.resume)
    if a.checkpoint:
        from ..app.checkpoint import Checkpointer
        checkpoint = Checkpointer(a.checkpoint, a.checkpoint_every)
    return manipulators, extra, checkpoint, resume
