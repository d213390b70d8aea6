"""The co-simulation engine: generic, it knows no crane.

* :mod:`.system` -- an SSP package read (components, connections, parameter sets);
* :mod:`.slaves` -- one slave protocol, an FMU implementation (fmpy) and a Python one;
* :mod:`.algorithm` -- the algorithm protocol and the fixed-step Jacobi data flow;
* :mod:`.manipulators` -- the capabilities (sources, input and output filters, state) as
  protocols, and drive profiles;
* :mod:`.observers` -- CSV streaming, memory, progress;
* :mod:`.execution` -- :class:`Execution`, the object that owns a running system;
* :mod:`.instances` -- FMU instances kept across runs in one process (an ensemble worker's);
* :mod:`.checkpoint` -- an execution's whole state in one file;
* :mod:`.units` -- values with units (``75deg``, ``50t``) converted to a variable's unit by
  its FMU's unit definitions;
* :mod:`.ssv` -- SSP parameter-values files, read and written;
* :mod:`.files` -- the file utilities of every layer: atomic writes, zip rewriting, TOML
  input files.
"""

from .algorithm import Algorithm, FixedStepJacobi
from .execution import Clock, Execution, ExecutionState, split_name
from .manipulators import (
    Identified,
    InputFilter,
    InputProfiles,
    Manipulator,
    OutputFilter,
    Source,
    Stateful,
    capabilities,
)
from .observers import (
    CsvRecorder,
    MemoryRecorder,
    Observer,
    Progress,
    RestoreListener,
    read_csv,
)
from .slaves import FMUSlave, PythonSlave, Slave, SlaveError
from .system import Component, Connection, System, Variable, load_system
from .units import UnitError, Units

__all__ = ["Execution", "ExecutionState", "Clock", "split_name", "Algorithm",
           "FixedStepJacobi", "InputProfiles", "Manipulator", "Source", "InputFilter",
           "OutputFilter", "Stateful", "Identified", "capabilities", "CsvRecorder",
           "MemoryRecorder", "Observer", "RestoreListener", "Progress", "read_csv",
           "FMUSlave", "PythonSlave", "Slave", "SlaveError", "Component", "Connection",
           "System", "Variable", "load_system", "Units", "UnitError"]
