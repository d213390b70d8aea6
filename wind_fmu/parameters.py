"""Parameters of the wind model (docs/model.md sections 9-10).

All values are SI: m, s, m/s, rad, and dimensionless numbers. :class:`WindParameters`
follows the project's component contract (:mod:`crane_cosim_fmi.component`, the same as the
crane's): each field is described by a :class:`~crane_cosim_fmi.component.ParameterInfo`
(the FMU variable name, a product contract of Wind.fmu, the unit, a description, the valid
range and the provenance: "paper ...", or "assumed: why").

Constructing a :class:`WindParameters` does not check anything, so that a wrapper can build
one from whatever an importer set; ``problems()`` lists every bad field with its value and
``check()`` raises one :class:`~crane_cosim_fmi.component.ParameterError` (a ``ValueError``)
naming them all. :class:`wind_fmu.model.WindModel` checks its parameters on construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from crane_cosim_fmi.component import ParameterInfo, ParameterSet, parameter

__all__ = [
    "WindParameters",
    "ParameterInfo",
    "parameter_info",
    "PAPER_MEAN_SPEED",
    "PAPER_DIRECTION",
    "PAPER_ONSET_TIME",
    "DEFAULT_MEAN_SPEED",
    "SEED_MAX",
]

#: Paper Sect. 4.1: grade-5 mean wind speed used in the wind case [m/s].
PAPER_MEAN_SPEED = 9.35
#: Paper Sect. 4.3: wind direction, 30 deg [rad].
PAPER_DIRECTION = math.radians(30.0)
#: Paper Sect. 4.3: "the model applies wind load at 100 s" [s].
PAPER_ONSET_TIME = 100.0
#: Default mean speed [m/s]: a standalone Wind.fmu shows wind (Beaufort 5, the paper's
#: grade, spans 8.0-10.7 m/s; 10 m/s is also the usual reference of wind statistics).
DEFAULT_MEAN_SPEED = 10.0
#: Largest seed: an FMI 2.0 Integer is a signed 32-bit int; seeds are 0..2**31-1.
SEED_MAX = 2**31 - 1


def _p(default, *, fmu, unit, desc, source, low=None, high=None, low_open=False,
       high_open=False, integer=False):
    return parameter(default, fmu, unit, desc, source, low=low, high=high,
                     low_open=low_open, high_open=high_open, integer=integer,
                     display="deg" if unit == "rad" else None)


@dataclass(frozen=True)
class WindParameters(ParameterSet):
    """Frozen parameter set of the wind model; SI units throughout.

    Defaults give a **meaningful standalone wind**: 10 m/s from t = 0
    (:data:`DEFAULT_MEAN_SPEED`), so that a bare run of Wind.fmu shows wind; the
    paper's cases set their values (9.35 m/s applied at 100 s, or no wind) in
    the SSP's parameter sets and in :meth:`paper_case`.  See each field's
    ``metadata`` (or :func:`parameter_info`) for unit, range and provenance.
    """

    mean_speed: float = _p(
        DEFAULT_MEAN_SPEED, fmu="mean.speed", unit="m/s", low=0.0, high=100.0,
        desc="mean horizontal wind speed v_ref at the reference height",
        source="assumed: 10 m/s so that a standalone run shows wind (Beaufort 5); the "
               "paper's 9.35 m/s (Sect. 4.1, grade-5 wind) and its windless cases are in "
               "the SSP's parameter sets; 100 m/s cap catches unit mistakes")
    mean_direction: float = _p(
        PAPER_DIRECTION, fmu="mean.direction", unit="rad",
        low=-2.0 * math.pi, high=2.0 * math.pi,
        desc="angle from global +x, counter-clockwise about +z, of the direction "
             "TOWARD which the wind blows",
        source="paper Sect. 4.3: 30 deg; range +-2 pi rejects degrees passed as "
               "radians (e.g. 30)")
    reference_height: float = _p(
        10.0, fmu="reference.height", unit="m", low=0.0, high=1000.0, low_open=True,
        desc="height z_ref at which mean_speed is given",
        source="assumed: 10 m, the standard anemometer height; irrelevant while "
               "profile_exponent = 0 (paper: uniform wind)")
    profile_exponent: float = _p(
        0.0, fmu="profile.exponent", unit="1", low=0.0, high=1.0,
        desc="power-law exponent a of v(z) = v_ref (z / z_ref)**a",
        source="paper: uniform wind (a = 0); ~0.14 for open terrain if wanted")
    turbulence_intensity: float = _p(
        0.12, fmu="turbulence.intensity", unit="1", low=0.0, high=0.5,
        desc="I = sigma / v_mean(z): stationary std of v_turb over mean speed",
        source="assumed: not in the paper. IEC 61400-1 ed.3 turbulence category C "
               "(I_ref = 0.12, the open sites where wind turbines are erected); "
               "EN 1991-1-4 Eq. 4.7, terrain II (z0 = 0.05 m), gives "
               "1/ln(z/z0) = 0.128 at 125 m and 0.139 at 65 m. Above 0.5 the "
               "Gaussian model reverses the wind too often")
    seed: int = _p(
        0, fmu="seed", unit="1", low=0, high=SEED_MAX, integer=True,
        desc="seed of the turbulence; the sample path is a function of (seed, t)",
        source="assumed: FMI Integer, non-negative int32")
    onset_time: float = _p(
        0.0, fmu="onset.time", unit="s", low=0.0, high=1.0e9,
        desc="time t_on before which the wind is exactly zero",
        source="assumed: 0, wind from the start of a standalone run; the paper's wind "
               "case applies it at 100 s (Sect. 4.3), in its parameter set")
    onset_ramp: float = _p(
        0.0, fmu="onset.ramp", unit="s", low=0.0, high=1.0e6,
        desc="duration of the raised-cosine ramp from 0 to full wind after t_on; "
             "0 = a step at t_on",
        source="paper Sect. 4.3: a step (wind 'applied at 100 s')")
    min_height: float = _p(
        1.0, fmu="height.min", unit="m", low=0.0, high=100.0, low_open=True,
        desc="probe heights below this are raised to it (T_v = 10.5 z / v_mean "
             "needs z > 0; a payload resting on the ground has z ~ 0)",
        source="assumed: 1 m, about the half-height of a 10 t payload")
    probe_correlation: float = _p(
        1.0, fmu="turbulence.probe_correlation", unit="1", low=0.0, high=1.0,
        desc="correlation rho of the standardised white noises driving the head "
             "and payload OU processes (1 = one common noise)",
        source="assumed: Davenport coherence exp(-C f dz / U), C ~ 10, dz = 60 m, "
               "U = 9.35 m/s, is 0.88-0.93 at the OU corner frequencies "
               "1/(2 pi T_v); common noise gives a probe correlation "
               "2 sqrt(T1 T2)/(T1 + T2) = 0.95 in the paper case")
    grid_step: float = _p(
        0.05, fmu="turbulence.grid_step", unit="s", low=1.0e-3, high=1.0,
        desc="internal grid on which the OU is propagated exactly; linear "
             "interpolation between grid points",
        source="assumed: 0.05 s << T_v (~140 s at 125 m and 9.35 m/s), 10 Hz "
               "Nyquist, a multiple of 10 ms and 1 ms steps; changing it changes "
               "the sample path of a seed")

    # ------------------------------------------------------------------ helpers
    @classmethod
    def paper_case(cls, **changes: Any) -> "WindParameters":
        """The paper's wind case: 9.35 m/s toward 30 deg, step on at 100 s."""
        return cls(**{"mean_speed": PAPER_MEAN_SPEED, "onset_time": PAPER_ONSET_TIME,
                      **changes})

    KIND = "wind"


def parameter_info() -> tuple[ParameterInfo, ...]:
    """One :class:`ParameterInfo` per field of :class:`WindParameters`, in order."""
    return WindParameters.info()
