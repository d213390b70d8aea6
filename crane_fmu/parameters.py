"""Physical parameters of the boom-hoisting model, with units, ranges and provenance.

One frozen dataclass, :class:`CraneParameters`, holds every physical parameter of the
9-DOF model in SI units. It follows the project's component contract
(:mod:`crane_cosim_fmi.component`, the same as the wind's): each field is described by a
:class:`~crane_cosim_fmi.component.ParameterInfo` (read them with :func:`parameter_info`):

=========== =============================================================================
attribute   meaning
=========== =============================================================================
fmu_name    the structured FMU variable name (``boom.head.stiffness.z``), a product contract
unit        SI unit symbol as declared in the FMU (``m``, ``kg``, ``N/m``, ``rad`` ...)
display     a display unit for humans where one helps (``deg``, ``t``, ``mm``)
description one line: what the parameter is, frame and sign where they matter
low, high   valid range; ``low_open`` / ``high_open`` say whether the bound is excluded
source      provenance: ``paper ...``, ``calibrated: ...`` or ``assumed: why``
=========== =============================================================================

Building a set never raises: :meth:`~crane_cosim_fmi.component.ParameterSet.problems` lists
every problem at once, :meth:`~crane_cosim_fmi.component.ParameterSet.check` raises one
:class:`ParameterError` (a ``ValueError``) that lists them all. The dynamic model checks the
set it is given.

The ``paper`` preset (:data:`PAPER`, docs/model.md section 10) is the 50 t slewing case of the
source paper. The boom-head mass ``m_r`` and the boom-normal stiffness ``kz`` are calibrated
from the paper's two static deflections (1000 mm unladen, 1767.3 mm with 50 t) through
``uz = -(m_r + m_q) g cos(beta) / kz``; everything the paper does not give is an assumption
justified in its ``source`` line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from crane_cosim_fmi.component import ParameterError, ParameterInfo, ParameterSet, parameter

__all__ = [
    "CraneParameters",
    "ParameterError",
    "ParameterInfo",
    "parameter_info",
    "PAPER",
    "PRESETS",
    "paper_calibration",
]


def _p(default, fmu_name, unit, desc, source, *, display=None, **bounds):
    return parameter(default, fmu_name, unit, desc, source, display=display or unit, **bounds)


# --- the paper's calibration (docs/model.md section 10) -------------------------------------
_G = 9.81                      # m/s2, the value GB/T 3811 and the paper's era use
_BETA_PAPER = math.radians(75.0)
_UZ_UNLADEN = 1.0000           # m, boom-head Z deflection, payload on the ground (paper Fig. 7)
_UZ_LADEN = 1.7673             # m, with the 50 t payload hanging (paper Sect. 4.2)
_MQ_PAPER = 50_000.0           # kg


def paper_calibration(uz_unladen: float = _UZ_UNLADEN, uz_laden: float = _UZ_LADEN,
                      payload_mass: float = _MQ_PAPER, beta: float = _BETA_PAPER,
                      gravity: float = _G) -> tuple[float, float]:
    """Return ``(m_r, kz)`` such that ``uz = -(m_r + m_q) g cos(beta) / kz`` gives both
    deflections: ``kz = m_q g cos(beta) / (uz_laden - uz_unladen)`` and
    ``m_r = kz uz_unladen / (g cos(beta))`` (deflections as positive magnitudes, m)."""
    kz = payload_mass * gravity * math.cos(beta) / (uz_laden - uz_unladen)
    m_r = kz * uz_unladen / (gravity * math.cos(beta))
    return m_r, kz


_M_R, _KZ = paper_calibration()


@dataclass(frozen=True)
class CraneParameters(ParameterSet):
    """Every physical parameter of the boom-hoisting model (SI units).

    Frames (docs/model.md section 2): global o-xyz at the turntable centre, z up; the slewing
    frame turns with the slew angle alpha about z; the boom frame has x3 along the boom,
    z3 normal to it in the luffing plane (up/back), y3 lateral.
    """

    boom_length: float = _p(
        130.0, "boom.length", "m", "boom length lb, luffing pivot to boom-head mass point",
        "paper Sect. 4.1: 14 sections, 130 m fully assembled; range [1, 500] m: the hook "
        "block needs 1 m of rope under the boom head, and 500 m is twice the longest lattice "
        "boom built (a larger value is a unit mistake, e.g. mm)", low=1.0, high=500.0)
    boom_foot_offset: float = _p(
        2.0, "boom.foot_offset", "m",
        "horizontal distance a from the slewing axis to the luffing pivot (boom foot)",
        "assumed: typical boom-foot offset of large crawler cranes (1.5-2.5 m); the paper "
        "gives none; range [0, 50] m: no boom foot is farther from the slewing axis",
        low=0.0, high=50.0)
    boom_head_mass: float = _p(
        _M_R, "boom.head.mass", "kg",
        "equivalent boom mass m_r lumped at the boom head",
        "calibrated: 1000 mm Z deflection unladen and 1767.3 mm with 50 t (paper Sect. 4.2) "
        "via uz = -(m_r + m_q) g cos(beta)/kz; range [10 kg, 10000 t]: outside it a unit "
        "mistake, and a mass near 0 makes the boom modes' frequency sqrt(k/m_r) unbounded",
        low=10.0, high=1.0e7, display="t")
    boom_stiffness_x: float = _p(
        2.0e7, "boom.head.stiffness.x", "N/m",
        "boom-head stiffness kx along the boom axis x3",
        "assumed: axial EA/lb of four main chords (~4 x 5e-3 m2 x 2.1e11 Pa / 130 m = 3.2e7) "
        "reduced for lacing and joint slip; range [100, 1e10] N/m: 1e10 is 300 times the axial "
        "stiffness of the paper's boom; beyond, the modes need RK4 sub-steps shorter than "
        "any sensible solver.max_step (and 1e300 overflows)", low=1.0e2, high=1.0e10)
    boom_stiffness_y: float = _p(
        _KZ, "boom.head.stiffness.y", "N/m",
        "boom-head stiffness ky in the lateral direction y3",
        "assumed: equal to the calibrated kz; the paper gives one boom-head stiffness and a "
        "lattice boom of near-square section bends alike in both planes; range [100, 1e10] "
        "N/m: 1e10 is 300 times the axial "
        "stiffness of the paper's boom; beyond, the modes need RK4 sub-steps shorter than "
        "any sensible solver.max_step (and 1e300 overflows)", low=1.0e2, high=1.0e10)
    boom_stiffness_z: float = _p(
        _KZ, "boom.head.stiffness.z", "N/m",
        "boom-head stiffness kz normal to the boom in the luffing plane (z3)",
        "calibrated: with m_r from the paper's two Z deflections (docs/model.md section 10); "
        "range [100, 1e10] N/m: 1e10 is 300 times the axial "
        "stiffness of the paper's boom; beyond, the modes need RK4 sub-steps shorter than "
        "any sensible solver.max_step (and 1e300 overflows)", low=1.0e2, high=1.0e10)
    boom_damping_ratio: float = _p(
        0.02, "boom.damping_ratio", "1",
        "damping ratio xi_r of the three boom-head modes, c_i = 2 m_r xi_r sqrt(k_i/m_r)",
        "assumed: 2 %, usual structural damping of bolted steel lattice structures",
        low=0.0, high=2.0)
    boom_drag_coefficient: float = _p(
        1.6, "boom.drag.coefficient", "1",
        "GB/T 3811 wind force coefficient C of the boom lattice",
        "assumed: GB/T 3811-2008 range 1.3-1.7 for plane lattices of rolled/tubular members",
        low=0.0, high=5.0)
    boom_drag_area: float = _p(
        40.0, "boom.drag.area", "m2",
        "windward area of the boom lumped at the boom head (moment-equivalent: half the net "
        "lattice area under uniform pressure)",
        "assumed: net area ~80 m2 (130 m x ~2 m x solidity 0.3), half lumped at the head; "
        "range [0, 1e4] m2: the gross area of a 500 m boom", low=0.0, high=1.0e4)
    rope_falls: int = _p(
        8, "rope.falls", "1", "number of hoist rope falls n (reeving)",
        "paper Sect. 4.1: rope multiplication 8", low=1, high=64, integer=True)
    rope_stiffness: float = _p(
        9.07e6, "rope.stiffness", "N/m",
        "stiffness kg of the reeved hoist rope at rope.length.start; scales as 1/l "
        "(kg = n eps E A / l)", "paper Sect. 4.1: kg = 9.07e6 N/m; range [100, 1e10] N/m: "
        "1e10 is 1000 times the paper's rope; beyond, the stretch mode needs RK4 sub-steps "
        "shorter than any sensible solver.max_step", low=1.0e2, high=1.0e10)
    rope_damping_ratio: float = _p(
        0.02, "rope.damping_ratio", "1",
        "damping ratio xi_g of the rope stretch mode, cg = 2 xi_g sqrt(kg m_q)",
        "assumed: the paper has none; 2 % is small internal friction of a steel wire rope",
        low=0.0, high=2.0)
    rope_length_start: float = _p(
        60.0, "rope.length.start", "m",
        "hoist rope length l (boom-head sheave to payload, unstretched) at the start",
        "assumed: gives a 15.5 s pendulum period, consistent with the paper's reported swing "
        "amplitudes; with kg = 9.07e6 N/m it means n eps E A = 5.4e8 N (8 falls of ~33 mm "
        "rope); range (0, 2000] m: no hoist drum holds more rope (rope.length.start must "
        "also be >= 1 m, the hook block at the sheaves)", low=0.0, high=2000.0, low_open=True)
    payload_mass: float = _p(
        _MQ_PAPER, "payload.mass", "kg",
        "payload mass m_q including the hook block, a point mass on the rope",
        "paper Sect. 4.2: 50 t (slewing case); range [1 kg, 10000 t]: a hook block alone "
        "weighs hundreds of kg, no crane lifts 10000 t, and a mass near 0 (1e-300) makes the "
        "rope mode's frequency sqrt(kg/m_q) unbounded", low=1.0, high=1.0e7, display="t")
    payload_drag_coefficient: float = _p(
        1.2, "payload.drag.coefficient", "1",
        "GB/T 3811 wind force coefficient C of the payload",
        "assumed: GB/T 3811-2008 value for box-like enclosed bodies (1.1-1.3)",
        low=0.0, high=5.0)
    payload_drag_area: float = _p(
        10.0, "payload.drag.area", "m2", "windward area of the payload",
        "assumed: a wind-turbine hub or nacelle part of about 3 m x 3.3 m; range [0, 1e4] "
        "m2: a 100 m x 100 m sail", low=0.0, high=1.0e4)
    payload_swing_damping_ratio: float = _p(
        0.01, "payload.swing.damping_ratio", "1",
        "internal damping ratio xi_q of the swing, c_theta = 2 xi_q m_q L^2 sqrt(g/L)",
        "assumed: 1 %, sheave and rope internal friction; the paper gives no value",
        low=0.0, high=2.0)
    payload_air_damping: float = _p(
        0.0, "payload.air_damping", "1/s",
        "air damping coefficient mu_g of the paper's Eq. 10, F = mu_g thetadot' M_thth "
        "thetadot",
        "assumed: 0, because the payload drag already uses the air velocity relative to the "
        "payload (aerodynamic damping); a non-zero value would count it twice",
        low=0.0, high=10.0)
    slew_angle_start: float = _p(
        0.0, "slew.angle.start", "rad", "slew angle alpha at the start, from global +x, about +z",
        "assumed: boom along global +x at the start", low=-1e3, high=1e3, display="deg")
    luff_angle_start: float = _p(
        _BETA_PAPER, "luff.angle.start", "rad",
        "luffing angle beta at the start, boom elevation above the horizontal",
        "paper Sect. 4.1: boom amplitude angle 75 deg", low=0.0, high=math.pi / 2,
        low_open=True, high_open=True, display="deg")
    air_density: float = _p(
        1.25, "air.density", "kg/m3", "air density rho in the wind pressure p = rho v^2 / 2",
        "GB/T 3811-2008: working-state wind pressure p = 0.625 v^2", low=0.0, high=2.0)
    gravity: float = _p(
        _G, "gravity", "m/s2", "gravitational acceleration g, along -z",
        "assumed: 9.81 m/s2, the value the calibration of m_r and kz uses",
        low=0.0, high=30.0, low_open=True)

    KIND = "crane"


def parameter_info() -> tuple[ParameterInfo, ...]:
    """The parameter table: one :class:`ParameterInfo` per field, in order."""
    return CraneParameters.info()


#: The paper's 50 t slewing case (docs/model.md section 10).
PAPER = CraneParameters()

#: Named presets.
PRESETS = {"paper": PAPER}
