"""Parameters of the wind model (docs/model.md sections 9-10).

All values are SI: m, s, m/s, rad, and dimensionless numbers.  Each field of
:class:`WindParameters` carries in its ``metadata`` the FMU variable name (a
product contract of Wind.fmu, ``None`` for the
library-only fields), the unit, a description, the valid range and the
provenance ("paper ...", or "assumed: why").

Constructing a :class:`WindParameters` does not check anything, so that a
wrapper can build one from whatever an importer set; :meth:`WindParameters.validate`
checks every field at once and raises one ``ValueError`` that names every bad
field with its value.  :class:`wind_fmu.model.WindModel` validates its
parameters on construction.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass, field
from typing import Any, Mapping

__all__ = [
    "WindParameters",
    "ParameterInfo",
    "parameter_info",
    "PAPER_MEAN_SPEED",
    "PAPER_DIRECTION",
    "PAPER_ONSET_TIME",
    "SEED_MAX",
]

#: Paper Sect. 4.1: grade-5 mean wind speed used in the wind case [m/s].
PAPER_MEAN_SPEED = 9.35
#: Paper Sect. 4.3: wind direction, 30 deg [rad].
PAPER_DIRECTION = math.radians(30.0)
#: Paper Sect. 4.3: "the model applies wind load at 100 s" [s].
PAPER_ONSET_TIME = 100.0
#: Largest seed: an FMI 2.0 Integer is a signed 32-bit int; seeds are 0..2**31-1.
SEED_MAX = 2**31 - 1


@dataclass(frozen=True)
class ParameterInfo:
    """Description of one parameter: FMU name, unit, range and provenance.

    The range is ``[low, high]``; ``low_open``/``high_open`` make an end open.
    ``None`` as an end means unbounded on that side.
    """

    name: str
    fmu_name: str | None
    unit: str
    description: str
    low: float | None
    high: float | None
    low_open: bool
    high_open: bool
    source: str
    integer: bool = False

    def range_text(self) -> str:
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if (self.low_open or self.low is None) else "["
        right = ")" if (self.high_open or self.high is None) else "]"
        return f"{left}{lo}, {hi}{right}"


def _p(default, *, fmu, unit, desc, low=None, high=None, low_open=False,
       high_open=False, source, integer=False):
    return field(default=default, metadata=dict(
        fmu_name=fmu, unit=unit, description=desc, low=low, high=high,
        low_open=low_open, high_open=high_open, source=source, integer=integer))


@dataclass(frozen=True)
class WindParameters:
    """Frozen parameter set of the wind model; SI units throughout.

    Defaults give **no wind** (``mean_speed = 0``), the FMU's default; every
    other default is the paper's case or a documented assumption, so setting
    only ``mean_speed = 9.35`` reproduces the paper's wind case
    (:meth:`paper_case`).  See each field's ``metadata`` (or
    :func:`parameter_info`) for unit, range and provenance.
    """

    mean_speed: float = _p(
        0.0, fmu="mean.speed", unit="m/s", low=0.0, high=100.0,
        desc="mean horizontal wind speed v_ref at the reference height",
        source="paper Sect. 4.1 uses 9.35 m/s (grade-5 wind); default 0 = no "
               "wind until set (FMU contract); 100 m/s cap catches unit mistakes")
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
        PAPER_ONSET_TIME, fmu="onset.time", unit="s", low=0.0, high=1.0e9,
        desc="time t_on before which the wind is exactly zero",
        source="paper Sect. 4.3: wind applied at 100 s")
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
        return cls(**{"mean_speed": PAPER_MEAN_SPEED, **changes})

    @classmethod
    def from_fmu_values(cls, values: Mapping[str, Any]) -> "WindParameters":
        """Build from FMU variable names (``"mean.speed"`` ...) or field names."""
        by_fmu = {i.fmu_name: i.name for i in parameter_info() if i.fmu_name}
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs = {}
        for key, value in values.items():
            name = by_fmu.get(key, key)
            if name not in names:
                raise ValueError(f"unknown wind parameter {key!r}")
            kwargs[name] = value
        return cls(**kwargs)

    def replace(self, **changes: Any) -> "WindParameters":
        return dataclasses.replace(self, **changes)

    def problems(self) -> list[str]:
        """Every problem of this parameter set, one message each (empty if valid)."""
        out = []
        for info in parameter_info():
            value = getattr(self, info.name)
            label = info.name if info.fmu_name in (None, info.name) else \
                f"{info.name} ({info.fmu_name})"
            if info.integer:
                if isinstance(value, bool):
                    out.append(f"{label} = {value!r} must be an integer, not a bool")
                    continue
                try:
                    v = operator.index(value)
                except TypeError:
                    out.append(f"{label} = {value!r} must be an integer")
                    continue
            else:
                try:
                    v = float(value)
                except (TypeError, ValueError):
                    out.append(f"{label} = {value!r} is not a number")
                    continue
                if not math.isfinite(v):
                    out.append(f"{label} = {v!r} is not a finite number")
                    continue
            bad = ((info.low is not None and (v < info.low or (info.low_open and v == info.low)))
                   or (info.high is not None and (v > info.high or (info.high_open and v == info.high))))
            if bad:
                out.append(f"{label} = {v!r} {info.unit} is outside the valid range "
                           f"{info.range_text()}")
        return out

    def validate(self) -> "WindParameters":
        """Raise ``ValueError`` listing every invalid field (name and value).

        Returns ``self`` when valid, so ``WindParameters(...).validate()`` chains.
        """
        problems = self.problems()
        if problems:
            raise ValueError("invalid wind parameters: " + "; ".join(problems))
        return self


def parameter_info() -> tuple[ParameterInfo, ...]:
    """One :class:`ParameterInfo` per field of :class:`WindParameters`, in order."""
    return _INFO


_INFO = tuple(
    ParameterInfo(name=f.name, fmu_name=f.metadata["fmu_name"], unit=f.metadata["unit"],
                  description=f.metadata["description"], low=f.metadata["low"],
                  high=f.metadata["high"], low_open=f.metadata["low_open"],
                  high_open=f.metadata["high_open"], source=f.metadata["source"],
                  integer=f.metadata["integer"])
    for f in dataclasses.fields(WindParameters))
