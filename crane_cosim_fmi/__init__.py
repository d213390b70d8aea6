"""FMI plumbing shared by the project's FMUs (bundled into each of them).

* :mod:`.table` -- the variable-table record and the unit definitions (plain data, no FMI
  import): one table per FMU registers the variables, patches units into the
  modelDescription.xml and drives the tests.
* :mod:`.slave` -- helpers for pythonfmu slave classes: registration from a table, fast
  value access through one flat list indexed by value reference, exception-proof
  callbacks, FMU-state packing.

The package is bundled under this name into every FMU of the project; in one process the
first copy imported serves all of them, so its interface is versioned
(:data:`SUPPORT_VERSION`) and each slave checks it.
"""

#: the crane-cosim release (one source: pyproject.toml reads it, the FMUs carry it)
__version__ = "0.2.0"

SUPPORT_VERSION = 2
