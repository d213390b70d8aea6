"""cosim: the co-simulation master of crane-cosim, built on fmpy's FMU classes.

Small pieces, after libcosim's layout: :mod:`.system` (the SSP), :mod:`.slaves` (an FMU
slave and a Python one behind one protocol), :mod:`.algorithm` (fixed-step Jacobi,
manipulators, observers), :mod:`.observers` (CSV streaming, memory, progress),
:mod:`.profiles` (drive input profiles), :mod:`.scenarios`, :mod:`.run` (the Python entry
point), :mod:`.summary`, :mod:`.plots`, :mod:`.cli` (``crane-cosim``) and :mod:`.build`
(FMUs and SSP).
"""

from .run import RunResult, run

__all__ = ["run", "RunResult"]
