"""How the application's names (``crane.slew.rate.cmd``, ``wind.seed``: a scenario's, a
``--set``'s, a ``--record``'s) name the variables of the system it runs.

A scenario names its components as the two-component SSP does (``crane``, ``wind``). In a
system that has such a component, a name means that component's variable, as it always
did. In a **one-component system** whose component couples several models inside (the
project's ``CraneWindOne.ssp``: component ``cranewind`` = CraneWind.fmu, whose variables are
``crane.<name>`` and ``wind.<name>``), a name whose first part names no component is that
component's variable of the same full name: ``crane.slew.rate.cmd`` ->
``cranewind.crane.slew.rate.cmd``. Recorded columns keep the names they were asked by, so a
run of either system writes the same CSV columns (docs/cranewind.md).
"""

from __future__ import annotations

from typing import Iterable

__all__ = ["system_name", "Relabel"]


def system_name(name: str, components: Iterable[str]) -> str:
    """The ``component.variable`` name in the system whose components are ``components``
    (unchanged when its first part is a component, or the system has several)."""
    comps = list(components)
    first = str(name).partition(".")[0]
    if first in comps or len(comps) != 1:
        return name
    return f"{comps[0]}.{name}"


class Relabel:
    """An observer seen under other column names: ``labels`` maps the system's names to
    the names asked for (others pass unchanged)."""

    def __init__(self, observer, labels: dict[str, str]):
        self.observer, self.labels = observer, dict(labels)

    def start(self, columns):
        self.observer.start([self.labels.get(c, c) for c in columns])

    def sample(self, t, row):
        self.observer.sample(t, row)

    def finish(self):
        self.observer.finish()

    def __getattr__(self, name):
        return getattr(self.observer, name)
