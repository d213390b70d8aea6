"""Static equilibrium: the state a run starts from, so it starts without a transient.

With the drives at rest and a steady wind the free coordinates settle where every force
balances. The balance has a closed form (docs/model.md section 8; without wind it is the
calibration of section 10):

* the payload hangs along the resultant of its weight and its wind load, ``F_q = (W_qx,
  W_qy, -m_q g)`` in the slewing frame: the rope direction is ``e = F_q / |F_q|`` (so
  ``theta_y = asin(e_y)``, ``theta_x = atan2(e_x, -e_z)``) and the rope force is ``|F_q|``,
  giving the stretch ``delta = |F_q| / kg(l)``;
* the boom head carries its own weight and wind load plus the rope's pull, so
  ``u = K^-1 R_beta^T (F_r + F_q)``; without wind ``uz = -(m_r + m_q) g cos(beta) / kz``.

Wind loads at rest use the full air velocity (the bodies do not move). A payload mass of zero
(the unladen boom of the paper's calibration) is accepted here: the rope then hangs plumb and
unstretched. The dynamic model itself needs a payload mass > 0.
"""

from __future__ import annotations

import math
from typing import Sequence

from .parameters import CraneParameters

__all__ = ["static_equilibrium"]


def static_equilibrium(params: CraneParameters, beta: float | None = None,
                       l: float | None = None, alpha: float | None = None,
                       wind: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> list[float]:
    """The 12-value state ``[ux, uy, uz, delta, tx, ty, 0 x 6]`` at rest.

    ``beta``, ``l``, ``alpha`` default to the set's start values; ``wind`` is ``(head_x,
    head_y, payload_x, payload_y)`` in m/s, global frame.
    """
    p = params
    beta = p.luff_angle_start if beta is None else beta
    l = p.rope_length_start if l is None else l
    alpha = p.slew_angle_start if alpha is None else alpha
    if not (l > 0.0 and math.isfinite(l)):
        raise ValueError(f"rope length l = {l!r} m must be > 0")
    ca, sa = math.cos(alpha), math.sin(alpha)
    g = p.gravity

    def load(kw_coef: float, vx: float, vy: float) -> tuple[float, float]:
        sx, sy = ca * vx + sa * vy, -sa * vx + ca * vy          # to the slewing frame
        f = kw_coef * math.hypot(sx, sy)
        return f * sx, f * sy

    half_rho = 0.5 * p.air_density
    Frx, Fry = load(half_rho * p.boom_drag_coefficient * p.boom_drag_area, wind[0], wind[1])
    Fqx, Fqy = load(half_rho * p.payload_drag_coefficient * p.payload_drag_area,
                    wind[2], wind[3])
    Fqz = -p.payload_mass * g
    T = math.sqrt(Fqx * Fqx + Fqy * Fqy + Fqz * Fqz)
    if T > 0.0:
        ex, ey, ez = Fqx / T, Fqy / T, Fqz / T
        ty = math.asin(max(-1.0, min(1.0, ey)))
        tx = math.atan2(ex, -ez)
    else:
        tx = ty = 0.0
    kg = p.rope_stiffness * p.rope_length_start / l
    delta = T / kg
    # boom head: K u = R_beta^T (F_r + F_q), F_q the payload's total load carried by the rope
    Fx, Fy, Fz = Frx + Fqx, Fry + Fqy, -p.boom_head_mass * g + Fqz
    cb, sb = math.cos(beta), math.sin(beta)
    ux = (cb * Fx + sb * Fz) / p.boom_stiffness_x
    uy = Fy / p.boom_stiffness_y
    uz = (-sb * Fx + cb * Fz) / p.boom_stiffness_z
    return [ux, uy, uz, delta, tx, ty, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
