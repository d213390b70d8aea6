"""The contract every physics component of the project implements (plain Python, no FMI
import): the crane (:mod:`crane_fmu`) and the wind (:mod:`wind_fmu`) follow it, and the FMU
adapter (:class:`crane_cosim_fmi.slave.TableSlave`) relies on it alone.

Parameters. A component's parameter set is a frozen dataclass deriving from
:class:`ParameterSet`, each field made by :func:`parameter` (SI value, FMU name, unit,
description, provenance, valid range). One vocabulary for both components:

* ``problems()`` -> every problem, one line each naming the parameter and its value (an
  empty list when valid); never raises;
* ``check()`` -> the set itself when valid, else :class:`ParameterError` listing them all;
* ``replace(**changes)``, ``from_fmu({"fmu.name": value})``, ``info()`` -> a tuple of
  :class:`ParameterInfo` (the table the FMU's variables, the docs and the tests are made
  from).

Running. A component refuses to start or to step by raising :class:`Refusal` with the reason
(its state stays at the last good point); its state is a plain tuple of numbers
(``get_state()`` / ``set_state()``), which the FMU packs as JSON.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
from dataclasses import dataclass, field
from typing import Any, Mapping

__all__ = ["ParameterInfo", "ParameterError", "Refusal", "ParameterSet", "parameter"]


class Refusal(ValueError):
    """A component refuses to start or to take a step; the message says why (its state is
    left at the last good point)."""


class ParameterError(ValueError):
    """A parameter set has one or more invalid values; ``problems`` lists them all."""

    def __init__(self, problems: list[str], kind: str = ""):
        self.problems = list(problems)
        what = f"{kind} parameter(s)" if kind else "parameter(s)"
        super().__init__(f"{len(self.problems)} invalid {what}:\n  "
                         + "\n  ".join(self.problems))

    def __reduce__(self):
        return (ParameterError, (self.problems,))


@dataclass(frozen=True)
class ParameterInfo:
    """One parameter: field name, FMU name, default, SI unit, description, provenance and the
    valid range ``[low, high]`` (``None``: unbounded; ``low_open``/``high_open`` open an
    end); ``integer`` for counts and seeds; ``display`` the unit humans read it in."""

    name: str
    fmu_name: str
    default: Any
    unit: str
    description: str
    source: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    display: str | None = None

    def range_text(self) -> str:
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if (self.low_open or self.low is None) else "["
        right = ")" if (self.high_open or self.high is None) else "]"
        return f"{left}{lo}, {hi}{right}"

    def problem(self, value) -> str | None:
        """Why ``value`` is not valid for this parameter (one line naming it, its FMU name
        and the value), or None."""
        who = self.name if self.fmu_name == self.name else f"{self.name} ({self.fmu_name})"
        label = f"{who} = {value!r}"
        v: float
        if self.integer:
            if isinstance(value, bool):
                return f"{label} must be an integer, not a bool"
            try:
                v = operator.index(value)
            except TypeError:
                return f"{label} must be an integer"
        else:
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                return f"{label} is not a number"
            v = float(value)
            if not math.isfinite(v):
                return f"{label} is not a finite number"
        lo, hi = self.low, self.high
        if (lo is not None and (v <= lo if self.low_open else v < lo)) or \
                (hi is not None and (v >= hi if self.high_open else v > hi)):
            return f"{label} {self.unit} is outside the valid range {self.range_text()}"
        return None


def parameter(default, fmu: str, unit: str, description: str, source: str, *,
              low: float | None = None, high: float | None = None, low_open: bool = False,
              high_open: bool = False, integer: bool = False, display: str | None = None):
    """A dataclass field of a :class:`ParameterSet`, with its :class:`ParameterInfo`."""
    return field(default=default, metadata=dict(
        fmu_name=fmu, unit=unit, description=description, source=source, low=low, high=high,
        low_open=low_open, high_open=high_open, integer=integer, display=display))


class ParameterSet:
    """Mixin of the frozen parameter dataclasses (see the module docstring)."""

    #: what the set is of, for messages ("crane", "wind")
    KIND = ""
    _info_cache: tuple[ParameterInfo, ...]       # per subclass, set by info()

    @classmethod
    def info(cls) -> tuple[ParameterInfo, ...]:
        cached = cls.__dict__.get("_info_cache")
        if cached is None:
            cached = tuple(ParameterInfo(name=f.name, default=f.default, **f.metadata)
                           for f in dataclasses.fields(cls))  # type: ignore[arg-type]
            cls._info_cache = cached
        return cached

    def problems(self) -> list[str]:
        out = []
        for i in self.info():
            p = i.problem(getattr(self, i.name))
            if p is not None:
                out.append(p)
        return out

    def check(self):
        problems = self.problems()
        if problems:
            raise ParameterError(problems, self.KIND)
        return self

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_fmu(cls, values: Mapping[str, Any]):
        """A set from FMU names (``{"payload.mass": 1e4}``); unknown names raise
        ``KeyError`` listing the valid ones."""
        by_fmu = {i.fmu_name: i.name for i in cls.info()}
        unknown = sorted(set(values) - set(by_fmu))
        if unknown:
            raise KeyError(f"unknown {cls.KIND} parameter(s) {unknown}; valid: "
                           f"{sorted(by_fmu)}")
        return cls(**{by_fmu[k]: v for k, v in values.items()})
