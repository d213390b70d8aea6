"""crane_cosim: the co-simulation master of crane-cosim, in layers that import downwards only.

* :mod:`crane_cosim.engine` -- the generic engine: SSP system, slaves, the fixed-step
  algorithm, manipulators, observers and :class:`~crane_cosim.engine.Execution`;
* :mod:`crane_cosim.app` -- the crane application on it: scenarios, drive profiles, the
  :func:`~crane_cosim.app.run.run` entry point, the summary beside the paper, plots;
* capabilities on the application: :mod:`crane_cosim.faults`, :mod:`crane_cosim.ensemble`,
  :mod:`crane_cosim.hil`, :mod:`crane_cosim.calibrate`;
* :mod:`crane_cosim.cli` -- the ``crane-cosim`` command, one module per command group;
* :mod:`crane_cosim.build` (beside) -- building ``Crane.fmu``, ``Wind.fmu`` and
  ``CraneWind.ssp``.

Importing this package loads none of them; ``crane_cosim.run`` and the engine's names below
are found on first use.
"""

from __future__ import annotations

import importlib

__all__ = ["run", "RunResult", "Execution", "InputProfiles", "MemoryRecorder", "SlaveError",
           "__version__"]

_LAZY = {"run": "crane_cosim.app.run", "RunResult": "crane_cosim.app.run",
         "Execution": "crane_cosim.engine", "InputProfiles": "crane_cosim.engine",
         "MemoryRecorder": "crane_cosim.engine", "SlaveError": "crane_cosim.engine"}


def __getattr__(name: str):
    if name == "__version__":
        from .build.sources import version

        return version()
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'crane_cosim' has no attribute {name!r}")
