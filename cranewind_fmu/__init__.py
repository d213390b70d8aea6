"""cranewind_fmu: the crane and the wind coupled in one FMU (CraneWind.fmu).

:mod:`.coupling` is the coupling itself (plain Python, no FMI import): one fixed-step Jacobi
step of :class:`crane_fmu.simulator.CraneSimulator` and :class:`wind_fmu.model.WindModel`
with the connections of ``ssp/SystemStructure.ssd``. :mod:`.interface` is the variable table,
derived from the crane's and the wind's tables; ``cranewind_slave.py`` is the pythonfmu
adapter. See docs/cranewind.md.
"""

from .coupling import CONNECTIONS, CraneWindCoupling, steps_in

__all__ = ["CONNECTIONS", "CraneWindCoupling", "steps_in"]
