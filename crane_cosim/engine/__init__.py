"""The co-simulation engine: generic, it knows no crane.

* :mod:`.system` -- an SSP package read (components, connections, parameter sets);
* :mod:`.slaves` -- one slave protocol, an FMU implementation (fmpy) and a Python one;
* :mod:`.algorithm` -- the fixed-step Jacobi data flow;
* :mod:`.manipulators` -- sources, input filters and output filters of values;
* :mod:`.observers` -- CSV streaming, memory, progress;
* :mod:`.execution` -- :class:`Execution`, the object that owns a running system;
* :mod:`.checkpoint` -- an execution's whole state in one file;
* :mod:`.ssv` -- SSP parameter-values files, read and written;
* :mod:`.files` -- the file utilities of every layer: atomic writes, zip rewriting, TOML
  input files.
"""

from .execution import Execution, ExecutionState, split_name
from .manipulators import InputProfiles, Manipulator
from .observers import CsvRecorder, MemoryRecorder, Observer, Progress, read_csv
from .slaves import FMUSlave, PythonSlave, Slave, SlaveError
from .system import Component, Connection, System, load_system

__all__ = ["Execution", "ExecutionState", "split_name", "InputProfiles", "Manipulator",
           "CsvRecorder", "MemoryRecorder", "Observer", "Progress", "read_csv", "FMUSlave",
           "PythonSlave", "Slave", "SlaveError", "Component", "Connection", "System",
           "load_system"]
