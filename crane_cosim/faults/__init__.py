"""Fault injection: a TOML schedule of faults (:mod:`.schedule`) applied as manipulators of
the execution core (:mod:`.manipulators`), for repeatable offline fault tests in
``crane-cosim run --faults FILE`` and for the HIL bench.

>>> sched = load_schedule("faults.toml")                                 # doctest: +SKIP
>>> mans = build_manipulators(sched, *system_interface("CraneWind.ssp"))  # doctest: +SKIP
>>> run("paper-slew-50t", manipulators=mans, extra_columns=sched.columns())  # doctest: +SKIP
"""

from .manipulators import (
    DRIVE_RATES,
    GUST_INPUTS,
    DelayFault,
    DriveLimitFault,
    DriveStuckFault,
    DropCommandsFault,
    DropDecision,
    FreezeFault,
    GustFault,
    NoiseFault,
    OffsetFault,
    build_manipulators,
    system_interface,
)
from .schedule import KINDS, Fault, FaultError, FaultSchedule, load_schedule, parse_schedule

__all__ = ["load_schedule", "parse_schedule", "Fault", "FaultSchedule", "FaultError", "KINDS",
           "build_manipulators", "system_interface", "DropDecision", "FreezeFault",
           "OffsetFault", "NoiseFault", "DelayFault", "GustFault", "DriveStuckFault",
           "DriveLimitFault", "DropCommandsFault", "GUST_INPUTS", "DRIVE_RATES"]
