r"""Equations of motion of the 9-DOF rigid-flexible boom-hoisting model (docs/model.md 2-7).

Coordinates (docs/model.md section 3)::

    q = [alpha, beta, ux, uy, uz, l, delta, theta_x, theta_y]
         slew   luff  boom-head elastic  rope stretch  payload swing
                      (boom frame)   length

alpha, beta and l are imposed by the drives (position, rate and acceleration given); the six
free coordinates ``p = [ux, uy, uz, delta, theta_x, theta_y]`` are integrated. The state of
the integrated system is ``x = [p, dp/dt]`` (12 floats) and the input vector is::

    u = [alpha, alpha', alpha'', beta, beta', beta'', l, l', l'',
         wind_head_x, wind_head_y, wind_payload_x, wind_payload_y]     (13 floats)

with the air velocities in the global frame (m/s). ``rhs(t, x, u, c)`` returns dx/dt; ``c``
is the :class:`Constants` derived from a validated :class:`CraneParameters` set.

Frames and signs::

          z (up)                 slewing frame: global frame turned by alpha about z
          |     x3 (along boom)  boom frame:    x3 = ( cos b, 0, sin b)
          |    /                                z3 = (-sin b, 0, cos b)   (up/back)
          |   /  beta                           y3 = (0, 1, 0)            (lateral)
    ------o--+----------- x (slewing frame)
          |<a>  luffing pivot at r_a = (a, 0, 0)

    boom head  s_r = r_a + R_beta (r_b + u),   r_b = (lb, 0, 0)
    payload    s_q = s_r + L e,   L = l + delta,
               e   = ( sin tx cos ty, sin ty, -cos tx cos ty )     (slewing frame)

How the equations are solved in closed form
-------------------------------------------
The model is exactly Lagrange's equations for two point masses (``M = m_r J_r'J_r + m_q
J_q'J_q``, every velocity-product term kept, no small angles). Their Jacobian blocks are
orthogonal: the boom-head coordinates move the head along the orthonormal boom frame
(``d s_r / d u = R_beta``) and the payload coordinates move the payload along the
orthonormal spherical frame ``(e, e1, e2)`` with scale factors ``(1, L cos ty, L)``, where::

    e1 = ( cos tx, 0, sin tx)          d e / d tx = cos ty e1
    e2 = (-sin tx sin ty, cos ty, cos tx sin ty)     d e / d ty = e2

Projected on that frame, the three payload equations give the payload's inertial acceleration
outright, ``m_q A_q = F_q - T e + (Q_tx / (L cos ty)) e1 + (Q_ty / L) e2``, and the three
boom equations then give the head's, ``m_r A_r = F_r + N - R_beta (K u + C u')`` with ``N``
the rope's pull on the head. The coordinate accelerations follow by subtracting the known
velocity-product and drive terms and projecting back: no matrix is formed or solved. A test
checks this against a generic linear solve of ``M_ff p'' = Q_f - h_f - M_fd q_d''`` and against
an independent sympy derivation of Lagrange's equations.

Forces
------
* gravity ``-m g e_z`` on both masses; boom springs ``diag(kx, ky, kz)`` and Rayleigh dampers
  ``c_i = 2 m_r xi_r sqrt(k_i / m_r)`` on u;
* rope: ``kg(l) = EA / l`` with ``EA = kg0 l0``; force ``T = max(0, kg delta + cg delta')``,
  ``cg = 2 xi_g sqrt(kg m_q)``; a rope that would push is slack (T = 0, flagged);
* swing damping: ``Q_t = -(c_theta + 2 mu_g m_q L^2 s) theta'`` with ``c_theta = 2 xi_q m_q L^2
  sqrt(g / L)`` and ``s = cos^2 ty`` for tx, 1 for ty (the air damping ``mu_g theta'^T M_thth
  theta'`` of the paper's Eq. 10 as a Rayleigh function);
* wind (GB/T 3811): ``F = 1/2 rho C A |v_rel| v_rel`` in the horizontal plane, ``v_rel`` the air
  velocity minus the body's horizontal velocity, on the boom head and on the payload.

Drive reactions (docs/model.md section 6, outputs): the generalised forces the drives must apply,
``(M q'' + h - Q)`` on the driven rows. Because the boom is rigid and massless apart from the
lumped head, they reduce to moments of the boom spring force and the rope's pull::

    slew torque   tau_a = -e_z . ( s_r x R_beta f_el  +  L e x N )
    luff torque   tau_b = -(d s_r / d beta) . R_beta f_el,     f_el = K u + C u'
    hoist         tau_l = -T - kg delta+^2 / (2 l)     (the last term: kg depends on l)

``hoist_force = -tau_l`` is the pull the hoist exerts on the hook block (positive when holding
the load; the line pull at the drum is hoist_force / n). Power delivered by the drives:
``tau_a alpha' + tau_b beta' - hoist_force l'``.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from .parameters import CraneParameters

__all__ = [
    "Constants", "derive", "rhs", "evaluate", "Outputs", "outputs", "energy",
    "STATE_NAMES", "INPUT_NAMES", "N_STATE", "state_problem", "SWING_LIMIT",
]

STATE_NAMES = ("ux", "uy", "uz", "delta", "theta_x", "theta_y",
               "dux", "duy", "duz", "ddelta", "dtheta_x", "dtheta_y")
INPUT_NAMES = ("alpha", "dalpha", "ddalpha", "beta", "dbeta", "ddbeta", "l", "dl", "ddl",
               "wind_head_x", "wind_head_y", "wind_payload_x", "wind_payload_y")
N_STATE = 12

#: Swing angles beyond this magnitude (rad) leave the model's validity: the spherical
#: parametrisation is singular at |theta_y| = 90 deg, and a crane payload swinging past
#: 60 deg is far outside any lifting plan, where the point-mass rope model is no guide.
SWING_LIMIT = math.radians(60.0)


class Constants(NamedTuple):
    """Derived constants of a validated parameter set, as plain floats for the hot path."""

    m_r: float          # kg, boom-head mass
    m_q: float          # kg, payload mass
    lb: float           # m, boom length
    a: float            # m, pivot offset
    kx: float           # N/m
    ky: float
    kz: float
    cx: float           # N.s/m, boom dampers 2 m_r xi_r sqrt(k/m_r)
    cy: float
    cz: float
    ea: float           # N, kg * l = n eps E A, from rope_stiffness at rope_length_start
    cg_coef: float      # cg = cg_coef / sqrt(l), cg_coef = 2 xi_g sqrt(EA m_q)
    g: float            # m/s2
    cth_coef: float     # c_theta = cth_coef * L^1.5, cth_coef = 2 xi_q m_q sqrt(g)
    mu2mq: float        # 2 mu_g m_q
    kw_r: float         # 1/2 rho C A of the boom, kg/m
    kw_q: float         # 1/2 rho C A of the payload
    params: CraneParameters


def derive(params: CraneParameters) -> Constants:
    """Validate ``params`` (raising ParameterError listing every problem) and derive the
    constants the equations use."""
    p = params.check()
    m_r, m_q = float(p.boom_head_mass), float(p.payload_mass)
    xi = p.boom_damping_ratio
    ea = p.rope_stiffness * p.rope_length_start
    return Constants(
        m_r=m_r, m_q=m_q, lb=float(p.boom_length), a=float(p.boom_foot_offset),
        kx=float(p.boom_stiffness_x), ky=float(p.boom_stiffness_y),
        kz=float(p.boom_stiffness_z),
        cx=2.0 * xi * math.sqrt(p.boom_stiffness_x * m_r),
        cy=2.0 * xi * math.sqrt(p.boom_stiffness_y * m_r),
        cz=2.0 * xi * math.sqrt(p.boom_stiffness_z * m_r),
        ea=float(ea),
        cg_coef=2.0 * p.rope_damping_ratio * math.sqrt(ea * m_q),
        g=float(p.gravity),
        cth_coef=2.0 * p.payload_swing_damping_ratio * m_q * math.sqrt(p.gravity),
        mu2mq=2.0 * p.payload_air_damping * m_q,
        kw_r=0.5 * p.air_density * p.boom_drag_coefficient * p.boom_drag_area,
        kw_q=0.5 * p.air_density * p.payload_drag_coefficient * p.payload_drag_area,
        params=p,
    )


def evaluate(x: Sequence[float], u: Sequence[float], c: Constants, full: bool = True):
    """Evaluate the model at state ``x`` and inputs ``u``.

    Returns ``(dxdt, aux)``: ``dxdt`` the 12 state derivatives (list of floats) and ``aux`` the
    tuple ``(s_r, rho, f_el_slew, N, tension, slack, kg, ca, sa, v_r, v_q)`` of slewing-frame
    vectors that :func:`outputs` turns into drive reactions and positions; with ``full=False``
    only ``dxdt`` (the integrators' hot path). This is the only place the equations of motion
    are written.
    """
    m_r, m_q, lb, a, kx, ky, kz, cdx, cdy, cdz, ea, cg_coef, g, cth_coef, mu2mq, kw_r, kw_q, _ = c
    ux, uy, uz, dl, tx, ty, vux, vuy, vuz, vdl, wx, wy = x
    al, w, wd, be, bd, bdd, l, ld, ldd, whx, why, wpx, wpy = u
    cos, sin, sqrt = math.cos, math.sin, math.sqrt

    ca = cos(al); sa = sin(al); cb = cos(be); sb = sin(be)
    ctx = cos(tx); stx = sin(tx); cty = cos(ty); sty = sin(ty)
    ww = w * w; bb = bd * bd

    # --- boom head, slewing frame ------------------------------------------------------
    wX = lb + ux
    px = cb * wX - sb * uz; py = uy; pz = sb * wX + cb * uz        # R_beta (r_b + u)
    vx = cb * vux - sb * vuz; vz = sb * vux + cb * vuz              # R_beta u'
    srx = a + px
    dsx = vx - bd * pz; dsy = vuy; dsz = vz + bd * px               # s_r' (slewing frame)
    # known part of the inertial acceleration of the head: luffing and slewing terms
    brx = -2.0 * bd * vz - bdd * pz - bb * px - 2.0 * w * dsy - wd * py - ww * srx
    bry = 2.0 * w * dsx + wd * srx - ww * py
    brz = 2.0 * bd * vx + bdd * px - bb * pz
    Vrx = dsx - w * py; Vry = dsy + w * srx                         # inertial velocity

    # --- payload: spherical frame (e, e1, e2) --------------------------------------------
    ex = stx * cty; ey = sty; ez = -ctx * cty
    e2x = -stx * sty; e2z = ctx * sty                               # e1 = (ctx, 0, stx)
    L = l + dl; Ld = ld + vdl
    Lwx = L * cty * wx; Lwy = L * wy
    rx = L * ex; ry = L * ey; rz = L * ez                           # rho = L e
    drx = Ld * ex + Lwx * ctx + Lwy * e2x                           # rho'
    dry = Ld * ey + Lwy * cty
    drz = Ld * ez + Lwx * stx + Lwy * e2z
    Vqx = Vrx + drx - w * ry; Vqy = Vry + dry + w * rx

    # --- wind loads (GB/T 3811, relative air velocity, horizontal) -----------------------
    ux_ = ca * whx + sa * why - Vrx; uy_ = ca * why - sa * whx - Vry
    f = kw_r * sqrt(ux_ * ux_ + uy_ * uy_)
    Frx = f * ux_; Fry = f * uy_
    ux_ = ca * wpx + sa * wpy - Vqx; uy_ = ca * wpy - sa * wpx - Vqy
    f = kw_q * sqrt(ux_ * ux_ + uy_ * uy_)
    Fqx = f * ux_; Fqy = f * uy_

    # --- rope and swing damping ----------------------------------------------------------
    kg = ea / l
    tension = kg * dl + cg_coef / sqrt(l) * vdl
    slack = tension < 0.0
    if slack:
        tension = 0.0
    cth = cth_coef * L * sqrt(L)
    LL = L * L
    f1 = -(cth + mu2mq * LL * cty * cty) * wx / (L * cty)           # along e1 on the payload
    f2 = -(cth + mu2mq * LL) * wy / L                               # along e2
    Nx = tension * ex - f1 * ctx - f2 * e2x                         # pull on the boom head
    Ny = tension * ey - f2 * cty
    Nz = tension * ez - f1 * stx - f2 * e2z

    # --- accelerations ------------------------------------------------------------------
    iq = 1.0 / m_q
    Aqx = (Fqx - Nx) * iq; Aqy = (Fqy - Ny) * iq; Aqz = -g - Nz * iq
    fx = kx * ux + cdx * vux; fy = ky * uy + cdy * vuy; fz = kz * uz + cdz * vuz
    Rfx = cb * fx - sb * fz; Rfz = sb * fx + cb * fz                # R_beta f_el
    ir = 1.0 / m_r
    Arx = (Frx + Nx - Rfx) * ir; Ary = (Fry + Ny - fy) * ir; Arz = -g + (Nz - Rfz) * ir
    hx = Arx - brx; hz = Arz - brz; hy = Ary - bry
    aux_ = cb * hx + sb * hz; auz = cb * hz - sb * hx               # u'' = R_beta^T (A_r - b_r)
    # rho'' in the slewing frame
    qx = Aqx - Arx + 2.0 * w * dry + wd * ry + ww * rx
    qy = Aqy - Ary - 2.0 * w * drx - wd * rx + ww * ry
    qz = Aqz - Arz
    add = qx * ex + qy * ey + qz * ez - ldd + L * (cty * cty * wx * wx + wy * wy)
    atx = (qx * ctx + qz * stx - 2.0 * Ld * cty * wx + 2.0 * L * sty * wx * wy) / (L * cty)
    aty = (qx * e2x + qy * cty + qz * e2z - 2.0 * Ld * wy - L * cty * sty * wx * wx) / L

    dx = [vux, vuy, vuz, vdl, wx, wy, aux_, hy, auz, add, atx, aty]
    if not full:
        return dx
    aux = ((srx, py, pz), (rx, ry, rz), (Rfx, fy, Rfz), (Nx, Ny, Nz), tension, slack, kg,
           ca, sa, (Vrx, Vry, dsz), (Vqx, Vqy, dsz + drz))
    return dx, aux


def rhs(t: float, x: Sequence[float], u: Sequence[float], c: Constants) -> list[float]:
    """dx/dt of the six free coordinates and their rates (see the module docstring)."""
    return evaluate(x, u, c, False)


class Outputs(NamedTuple):
    """Computed outputs at one instant. Positions in the global frame (m); reactions are the
    generalised forces the drives apply (see the module docstring for signs)."""

    slew_torque: float      # N.m, about +z
    luff_torque: float      # N.m, positive raises the boom
    hoist_force: float      # N, pull of the hoist on the hook block (positive holds)
    tension: float          # N, rope force (all falls) between boom head and payload
    slack: bool             # the rope would push: tension clipped to 0
    head_pos: tuple         # (x, y, z) of the boom-head mass, m
    payload_pos: tuple      # (x, y, z) of the payload, m
    payload_offset: float   # m, horizontal distance of the payload from the head's plumb line


def outputs(x: Sequence[float], u: Sequence[float], c: Constants) -> Outputs:
    """Drive reactions, rope tension and global positions at state ``x``, inputs ``u``."""
    _, aux = evaluate(x, u, c)
    (srx, sry, srz), (rx, ry, rz), (Rfx, Rfy, Rfz), (Nx, Ny, Nz), T, slack, kg, ca, sa, _, _ = aux
    tau_a = -((srx * Rfy - sry * Rfx) + (rx * Ny - ry * Nx))
    # d s_r / d beta = (-pz, 0, px) with p = s_r - r_a
    px = srx - c.a
    tau_b = -(-srz * Rfx + px * Rfz)
    dl = x[3]
    dpos = dl if dl > 0.0 else 0.0
    hoist = T + 0.5 * kg * dpos * dpos / u[6]
    sqx, sqy, sqz = srx + rx, sry + ry, srz + rz
    head = (ca * srx - sa * sry, sa * srx + ca * sry, srz)
    pay = (ca * sqx - sa * sqy, sa * sqx + ca * sqy, sqz)
    return Outputs(tau_a, tau_b, hoist, T, slack, head, pay, math.hypot(rx, ry))


def energy(x: Sequence[float], u: Sequence[float], c: Constants) -> tuple[float, float]:
    """``(kinetic, potential)`` energy in J: T of both masses (inertial velocities), gravity
    with z = 0 at the luffing pivot height, boom springs and the rope spring (zero when
    slack)."""
    _, aux = evaluate(x, u, c)
    (_, _, srz), (_, _, rz), _, _, _, _, kg, _, _, (Vrx, Vry, Vrz), (Vqx, Vqy, Vqz) = aux
    kin = 0.5 * c.m_r * (Vrx * Vrx + Vry * Vry + Vrz * Vrz) \
        + 0.5 * c.m_q * (Vqx * Vqx + Vqy * Vqy + Vqz * Vqz)
    ux, uy, uz, dl = x[0], x[1], x[2], x[3]
    dpos = dl if dl > 0.0 else 0.0
    pot = c.g * (c.m_r * srz + c.m_q * (srz + rz)) \
        + 0.5 * (c.kx * ux * ux + c.ky * uy * uy + c.kz * uz * uz) + 0.5 * kg * dpos * dpos
    return kin, pot


def state_problem(x: Sequence[float], u: Sequence[float], c: Constants) -> str | None:
    """A message if the state or inputs leave the model's validity, else None.

    Checked: every state and input finite; rope length l > 0; swing angles within
    :data:`SWING_LIMIT`; luffing angle in (0, 90 deg); boom-head elastic displacement within
    10 % of the boom length (the linear springs are meaningless beyond that).
    """
    if not math.isfinite(sum(x, 0.0) + sum(u, 0.0)):    # one test on the hot path
        for name, v in zip(STATE_NAMES, x):
            if not math.isfinite(v):
                return f"state {name} is not finite ({v!r})"
        for name, v in zip(INPUT_NAMES, u):
            if not math.isfinite(v):
                return f"input {name} is not finite ({v!r})"
        return "the state or the inputs overflowed"
    if not u[6] > 0.0:
        return f"rope length l = {u[6]!r} m must stay > 0"
    if not 0.0 < u[3] < 0.5 * math.pi:
        return f"luffing angle beta = {math.degrees(u[3]):.3f} deg left (0, 90) deg"
    if max(abs(x[4]), abs(x[5])) > SWING_LIMIT:
        for name, v in (("theta_x", x[4]), ("theta_y", x[5])):
            if abs(v) > SWING_LIMIT:
                return (f"payload swing {name} = {math.degrees(v):.2f} deg exceeds the model's "
                        f"validity limit of {math.degrees(SWING_LIMIT):.0f} deg")
    lim = 0.1 * c.lb
    if max(abs(x[0]), abs(x[1]), abs(x[2])) > lim:
        for name, v in (("ux", x[0]), ("uy", x[1]), ("uz", x[2])):
            if abs(v) > lim:
                return (f"boom-head elastic displacement {name} = {v:.3f} m exceeds 10 % of the "
                        f"boom length ({lim:.1f} m): outside the linear-spring model")
    return None
