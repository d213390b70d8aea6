"""cosim: the co-simulation master of crane-cosim, in three parts.

* :mod:`cosim.engine` -- the generic engine: SSP system, slaves, the fixed-step algorithm,
  manipulators, observers and :class:`~cosim.engine.Execution`, the object that runs it;
* :mod:`cosim.app` -- the crane application on it: scenarios, drive profiles, the
  :func:`~cosim.app.run.run` entry point, summary beside the paper, plots, the
  ``crane-cosim`` command;
* :mod:`cosim.build` -- building ``Crane.fmu``, ``Wind.fmu`` and ``CraneWind.ssp``.
"""

from .app.run import RunResult, run
from .build.sources import version as _version
from .engine import Execution, InputProfiles, MemoryRecorder, SlaveError

__version__ = _version()

__all__ = ["run", "RunResult", "Execution", "InputProfiles", "MemoryRecorder", "SlaveError",
           "__version__"]
