"""Prescribed drive motions (re-exported from :mod:`crane_drives`).

The profiles live in their own package so that a co-simulation master can use them without
importing ``crane_fmu``: a process that has imported ``crane_fmu`` makes every Crane.fmu it
loads run that copy instead of the one bundled (and compiled) in the FMU.
"""

from crane_drives import (  # noqa: F401
                          Held,
                          PiecewiseLinearRate,
                          Profile,
                          QuadraticSegment,
                          SmoothRate,
                          drive_inputs,
)

__all__ = ["SmoothRate", "PiecewiseLinearRate", "QuadraticSegment", "Held", "drive_inputs",
           "Profile"]
