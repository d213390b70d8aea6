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

from typing import TYPE_CHECKING

if TYPE_CHECKING:                  # for type checkers and static documentation tools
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

#: name -> the submodule it is defined in, imported on first use (``import
#: crane_cosim.engine.hints`` then costs no numpy, and the command line starts fast)
_LAZY = {
    "Algorithm": "algorithm",
    "FixedStepJacobi": "algorithm",
    "Clock": "execution",
    "Execution": "execution",
    "ExecutionState": "execution",
    "split_name": "execution",
    "Identified": "manipulators",
    "InputFilter": "manipulators",
    "InputProfiles": "manipulators",
    "Manipulator": "manipulators",
    "OutputFilter": "manipulators",
    "Source": "manipulators",
    "Stateful": "manipulators",
    "capabilities": "manipulators",
    "CsvRecorder": "observers",
    "MemoryRecorder": "observers",
    "Observer": "observers",
    "Progress": "observers",
    "RestoreListener": "observers",
    "read_csv": "observers",
    "FMUSlave": "slaves",
    "PythonSlave": "slaves",
    "Slave": "slaves",
    "SlaveError": "slaves",
    "Component": "system",
    "Connection": "system",
    "System": "system",
    "Variable": "system",
    "load_system": "system",
    "UnitError": "units",
    "Units": "units",
}

__all__ = ["Execution", "ExecutionState", "Clock", "split_name", "Algorithm",
           "FixedStepJacobi", "InputProfiles", "Manipulator", "Source", "InputFilter",
           "OutputFilter", "Stateful", "Identified", "capabilities", "CsvRecorder",
           "MemoryRecorder", "Observer", "RestoreListener", "Progress", "read_csv",
           "FMUSlave", "PythonSlave", "Slave", "SlaveError", "Component", "Connection",
           "System", "Variable", "load_system", "Units", "UnitError"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
