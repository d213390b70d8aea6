"""Tests of the independent symbolic Lagrange reference (tests/lagrange_reference.py) itself.

The checks here are coded independently of sympy: positions are re-implemented with numpy, the
velocities are taken by complex-step differentiation, and the Lagrange operator is re-applied by
finite differences, so an error in the reference derivation shows up as a failure.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import lagrange_reference as ref  # noqa: E402

P = dict(m_r=65163.6, m_q=50000.0, lb=130.0, a=2.0, kx=2e7, ky=1.655e5, kz=1.655e5,
         EA=5.442e8, g=9.81)
FREE = np.array([2, 3, 4, 6, 7, 8])       # ux, uy, uz, delta, tx, ty
DRIVEN = np.array([0, 1, 5])              # alpha, beta, l
IA, IB, IUX, IUY, IUZ, IL, ID, ITX, ITY = range(9)


# ---------------------------------------------------------------- independent numpy model
def pos_np(q, p=P):
    """Global positions (r_r, r_q) coded from docs/model.md section 3 (works for complex q)."""
    al, be, ux, uy, uz, l, de, tx, ty = q
    ca, sa, cb, sb = np.cos(al), np.sin(al), np.cos(be), np.sin(be)
    Ra = np.array([[ca, -sa, 0 * ca], [sa, ca, 0 * ca], [0 * ca, 0 * ca, 1 + 0 * ca]])
    Rb = np.array([[cb, 0 * cb, -sb], [0 * cb, 1 + 0 * cb, 0 * cb], [sb, 0 * cb, cb]])
    head = Rb @ np.array([p["lb"] + ux, uy, uz])
    lq = (l + de) * np.array([np.sin(tx) * np.cos(ty), np.sin(ty), -np.cos(tx) * np.cos(ty)])
    ra = np.array([p["a"], 0.0, 0.0])
    return Ra @ (head + ra), Ra @ (head + lq + ra)


def vel_np(q, qd, p=P):
    """Velocities by complex step: exact to rounding for the analytic position map."""
    h = 1e-30
    zr, zq = pos_np(np.asarray(q, float) + 1j * h * np.asarray(qd, float), p)
    return zr.imag / h, zq.imag / h


def TV_np(q, qd, p=P):
    vr, vq = vel_np(q, qd, p)
    rr, rq = pos_np(np.asarray(q, float), p)
    T = 0.5 * p["m_r"] * vr @ vr + 0.5 * p["m_q"] * vq @ vq
    ux, uy, uz, l, de = q[IUX], q[IUY], q[IUZ], q[IL], q[ID]
    V = (p["m_r"] * p["g"] * rr[2] + p["m_q"] * p["g"] * rq[2]
         + 0.5 * (p["kx"] * ux**2 + p["ky"] * uy**2 + p["kz"] * uz**2)
         + 0.5 * p["EA"] / l * de**2)
    return T, V


def jac_fd(q, p=P, h=1e-6):
    """Position Jacobians (3x9 each) by central differences of pos_np."""
    Jr, Jq = np.zeros((3, 9)), np.zeros((3, 9))
    for j in range(9):
        e = np.zeros(9)
        e[j] = h
        rp, qp = pos_np(q + e, p)
        rm, qm = pos_np(q - e, p)
        Jr[:, j] = (rp - rm) / (2 * h)
        Jq[:, j] = (qp - qm) / (2 * h)
    return Jr, Jq


def random_state(rng, vel_scale=0.3):
    q = np.array([
        rng.uniform(-math.pi, math.pi),     # alpha
        rng.uniform(0.4, 1.45),             # beta
        rng.uniform(-0.05, 0.05),           # ux
        rng.uniform(-0.5, 0.5),             # uy
        rng.uniform(-2.0, 0.5),             # uz
        rng.uniform(20.0, 110.0),           # l
        rng.uniform(0.0, 0.1),              # delta
        rng.uniform(-0.4, 0.4),             # tx
        rng.uniform(-0.4, 0.4),             # ty
    ])
    scale = vel_scale * np.array([0.2, 0.1, 0.1, 1, 1, 2, 0.2, 1, 1])
    qd = rng.normal(size=9) * scale
    qdd = rng.normal(size=9) * scale
    return q, qd, qdd


def solve_free(q, qd, qdd_driven):
    """qdd with the free rows of the residual zero, for given driven accelerations."""
    qdd = np.zeros(9)
    qdd[DRIVEN] = qdd_driven
    M = ref.mass_matrix(P, q)
    rhs = -ref.residual(P, q, qd, qdd)          # = -(h_f + M_fd qdd_d) on the free rows
    qdd[FREE] = np.linalg.solve(M[np.ix_(FREE, FREE)], rhs[FREE])
    return qdd


# ---------------------------------------------------------------- tests
def test_derivation_is_cached():
    fns = ref.compiled()
    assert ref.DERIVATION_SECONDS is not None    # timed (printed by the module), not judged
    assert ref.compiled() is fns                 # cached, no second derivation


def test_docstring_and_param_keys():
    assert "independent test reference" in ref.__doc__
    assert set(ref.PARAM_KEYS) == set(P)
    with pytest.raises(KeyError):
        ref.energy({k: v for k, v in P.items() if k != "EA"}, np.ones(9), np.zeros(9))


def test_positions_match_numpy():
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, _, _ = random_state(rng)
        rr, rq = ref.positions(P, q)
        nr, nq = pos_np(q)
        np.testing.assert_allclose(rr, nr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rq, nq, rtol=0, atol=1e-9)


def test_mass_matrix_symmetric_psd_and_free_block_spd():
    rng = np.random.default_rng(2)
    for _ in range(25):
        q, _, _ = random_state(rng)
        M = ref.mass_matrix(P, q)
        assert np.allclose(M, M.T, rtol=0, atol=1e-9 * np.abs(M).max())
        w = np.linalg.eigvalsh(M)
        assert w.min() > -1e-10 * w.max()
        # two point masses: exactly 6 translational DOF; l and delta enter T only as l+delta
        assert np.sum(w > 1e-9 * w.max()) == 6
        nullvec = np.zeros(9)
        nullvec[IL], nullvec[ID] = 1.0, -1.0
        assert np.linalg.norm(M @ nullvec) < 1e-9 * w.max()
        wf = np.linalg.eigvalsh(M[np.ix_(FREE, FREE)])
        assert wf.min() > 1e3                     # free block SPD (smallest ~ m_r or m_q scale)


def test_mass_matrix_equals_numeric_JtmJ():
    rng = np.random.default_rng(3)
    for _ in range(15):
        q, _, _ = random_state(rng)
        Jr, Jq = jac_fd(q)
        Mn = P["m_r"] * Jr.T @ Jr + P["m_q"] * Jq.T @ Jq
        M = ref.mass_matrix(P, q)
        d = np.sqrt(np.abs(np.diag(Mn)) + 1.0)
        tol = 1e-7 * np.outer(d, d)               # |M_ij| <= sqrt(M_ii M_jj)
        assert np.all(np.abs(M - Mn) <= tol), np.max(np.abs(M - Mn) / tol)


def test_energy_matches_numpy():
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, qd, _ = random_state(rng)
        T, V = ref.energy(P, q, qd)
        Tn, Vn = TV_np(q, qd)
        assert T == pytest.approx(Tn, rel=1e-10, abs=1e-6)
        assert V == pytest.approx(Vn, rel=1e-10, abs=1e-6)
        M = ref.mass_matrix(P, q)
        assert T == pytest.approx(0.5 * qd @ M @ qd, rel=1e-9, abs=1e-6)


def test_residual_is_affine_in_qdd():
    rng = np.random.default_rng(5)
    for _ in range(10):
        q, qd, qdd = random_state(rng)
        E = ref.residual(P, q, qd, qdd)
        M = ref.mass_matrix(P, q)
        h = ref.bias(P, q, qd)
        scale = np.abs(M) @ np.abs(qdd) + np.abs(h) + 1.0
        assert np.all(np.abs(E - (M @ qdd + h)) <= 1e-10 * scale)


def test_residual_equals_numerical_lagrange_operator():
    """E = d/dt(dL/dqd) - dL/dq, both evaluated by finite differences of the numpy L."""
    rng = np.random.default_rng(6)

    def L(q, qd):
        T, V = TV_np(q, qd)
        return T - V

    def dL_dqd(q, qd):
        # L is quadratic in qd, so the central difference is exact up to rounding
        out = np.zeros(9)
        for j in range(9):
            e = np.zeros(9)
            e[j] = 1.0
            out[j] = (L(q, qd + e) - L(q, qd - e)) / 2.0
        return out

    def dL_dq(q, qd):
        out = np.zeros(9)
        for j in range(9):
            h = 1e-4 * max(1.0, abs(q[j]))
            e = np.zeros(9)
            e[j] = h
            out[j] = (-L(q + 2 * e, qd) + 8 * L(q + e, qd) - 8 * L(q - e, qd)
                      + L(q - 2 * e, qd)) / (12 * h)
        return out

    for _ in range(6):
        q, qd, qdd = random_state(rng)
        ht = 1e-3

        def p_at(t):
            return dL_dqd(q + qd * t + 0.5 * qdd * t * t, qd + qdd * t)

        dpdt = (-p_at(2 * ht) + 8 * p_at(ht) - 8 * p_at(-ht) + p_at(-2 * ht)) / (12 * ht)
        En = dpdt - dL_dq(q, qd)
        E = ref.residual(P, q, qd, qdd)
        M = ref.mass_matrix(P, q)
        scale = np.abs(M) @ np.abs(qdd) + np.abs(ref.bias(P, q, qd)) + np.sqrt(np.diag(M)) + 1.0
        rel = np.abs(E - En) / scale
        assert rel.max() < 1e-8, (rel, E, En)


def test_power_identity_all_nine_coordinates():
    """dE/dt = sum_i qd_i E_i for any (q, qd, qdd): conservative L with no explicit t."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        q, qd, qdd = random_state(rng)

        def H(t):
            T, V = ref.energy(P, q + qd * t + 0.5 * qdd * t * t, qd + qdd * t)
            return T + V

        ht = 1e-3
        dHdt = (-H(2 * ht) + 8 * H(ht) - 8 * H(-ht) + H(-2 * ht)) / (12 * ht)
        E = ref.residual(P, q, qd, qdd)
        power = qd @ E
        scale = np.abs(qd) @ (np.abs(E) + np.abs(ref.bias(P, q, qd))) + 1.0
        assert abs(dHdt - power) < 1e-9 * scale, (dHdt, power)
        # and with the free rows solved from the residual, the power is the drive power only
        qdd_s = solve_free(q, qd, qdd[DRIVEN])
        Es = ref.residual(P, q, qd, qdd_s)
        assert np.all(np.abs(Es[FREE]) < 1e-6 * (np.abs(ref.bias(P, q, qd))[FREE] + 1.0))

        def Hs(t):
            T, V = ref.energy(P, q + qd * t + 0.5 * qdd_s * t * t, qd + qdd_s * t)
            return T + V

        dHs = (-Hs(2 * ht) + 8 * Hs(ht) - 8 * Hs(-ht) + Hs(-2 * ht)) / (12 * ht)
        assert abs(dHs - qd[DRIVEN] @ Es[DRIVEN]) < 1e-9 * scale


def _rk4_free(q0, qd0, drive, t_end, dt):
    """Integrate the 6 free coordinates with the drives prescribed; also integrate the
    drive work W' = qd_d . E_d. drive(t) -> (q_d, qd_d, qdd_d)."""

    def rhs(t, y):
        pf, vf = y[:6], y[6:12]
        qd_, vd, ad = drive(t)
        q = np.zeros(9); qd = np.zeros(9)
        q[DRIVEN], qd[DRIVEN] = qd_, vd
        q[FREE], qd[FREE] = pf, vf
        qdd = solve_free(q, qd, ad)
        Ed = ref.residual(P, q, qd, qdd)[DRIVEN]
        return np.concatenate([vf, qdd[FREE], [vd @ Ed]])

    y = np.concatenate([q0[FREE], qd0[FREE], [0.0]])
    t = 0.0
    n = int(round(t_end / dt))
    for _ in range(n):
        k1 = rhs(t, y)
        k2 = rhs(t + dt / 2, y + dt / 2 * k1)
        k3 = rhs(t + dt / 2, y + dt / 2 * k2)
        k4 = rhs(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    qd_, vd, _ = drive(t)
    q = np.zeros(9); qd = np.zeros(9)
    q[DRIVEN], qd[DRIVEN] = qd_, vd
    q[FREE], qd[FREE] = y[:6], y[6:12]
    return q, qd, y[12]


def _start_state():
    q = np.array([0.3, math.radians(75), -0.02, 0.05, -1.0, 60.0, 0.04, 0.05, -0.04])
    qd = np.array([0.0, 0.0, 0.01, -0.05, 0.1, 0.0, 0.02, 0.03, 0.02])
    return q, qd


def test_energy_conserved_with_drives_at_rest():
    q0, qd0 = _start_state()
    const = q0[DRIVEN].copy()

    def drive(t):
        return const, np.zeros(3), np.zeros(3)

    H0 = sum(ref.energy(P, q0, qd0))
    T0 = ref.energy(P, q0, qd0)[0]
    q1, qd1, W = _rk4_free(q0, qd0, drive, t_end=1.0, dt=1e-3)
    H1 = sum(ref.energy(P, q1, qd1))
    assert W == 0.0
    assert abs(H1 - H0) < 1e-6 * (T0 + P["kx"] * 0.02**2)
    assert not np.allclose(q1, q0)                # something actually moved


def test_energy_balance_with_driven_slew_luff_hoist():
    """E(t) - E(0) equals the work done by the drives (the driven rows of E)."""
    q0, qd0 = _start_state()
    w, tr = 0.05, 0.5          # slew: smooth ramp to 0.05 rad/s over 0.5 s

    def drive(t):
        s = min(t / tr, 1.0)
        ad_a = w / tr * (1 - math.cos(2 * math.pi * s)) if t < tr else 0.0
        vd_a = w * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
        pa = (w * tr * (s * s / 2 + (math.cos(2 * math.pi * s) - 1) / (4 * math.pi**2))
              if t < tr else w * tr * 0.5 + w * (t - tr))
        b = q0[IB] + 0.01 * math.sin(2 * t)
        l = q0[IL] - 0.3 * math.sin(1.5 * t)
        return (np.array([q0[IA] + pa, b, l]),
                np.array([vd_a, 0.02 * math.cos(2 * t), -0.45 * math.cos(1.5 * t)]),
                np.array([ad_a, -0.04 * math.sin(2 * t), 0.675 * math.sin(1.5 * t)]))

    qs, vs, _ = drive(0.0)
    q0 = q0.copy(); qd0 = qd0.copy()
    q0[DRIVEN], qd0[DRIVEN] = qs, vs
    H0 = sum(ref.energy(P, q0, qd0))
    q1, qd1, W = _rk4_free(q0, qd0, drive, t_end=1.0, dt=1e-3)
    H1 = sum(ref.energy(P, q1, qd1))
    assert abs(W) > 1e4                            # the drives did real work
    assert abs((H1 - H0) - W) < 1e-6 * abs(W), (H1 - H0, W)


@pytest.mark.parametrize("swing", [ITX, ITY])
def test_simple_pendulum_limit(swing):
    """Boom fixed: the swing row is exactly m_q L^2 (th'' + g/L sin th) in either plane."""
    rng = np.random.default_rng(8)
    for th in (1e-3, 0.05, 0.4):
        q, _, _ = random_state(rng)
        q[ITX] = q[ITY] = 0.0
        q[swing] = th
        qd = np.zeros(9); qdd = np.zeros(9)
        qd[swing] = rng.normal() * 0.2
        qdd[swing] = rng.normal()
        L = q[IL] + q[ID]
        E = ref.residual(P, q, qd, qdd)
        expect = P["m_q"] * L**2 * (qdd[swing] + P["g"] / L * math.sin(th))
        assert E[swing] == pytest.approx(expect, rel=1e-10)
        # small-angle limit: linear pendulum, frequency sqrt(g/L)
        if th < 0.01:
            M = ref.mass_matrix(P, q)
            k = ref.bias(P, q, np.zeros(9))[swing] / th
            assert math.sqrt(k / M[swing, swing]) == pytest.approx(math.sqrt(P["g"] / L), rel=1e-6)


def test_static_equilibrium_and_drive_loads():
    b, l = math.radians(75), 60.0
    m = P["m_r"] + P["m_q"]
    q = np.zeros(9)
    q[IB], q[IL] = b, l
    q[IUX] = -m * P["g"] * math.sin(b) / P["kx"]
    q[IUZ] = -m * P["g"] * math.cos(b) / P["kz"]
    q[ID] = P["m_q"] * P["g"] * l / P["EA"]
    h = ref.bias(P, q, np.zeros(9))
    assert np.all(np.abs(h[FREE]) < 1e-6)
    assert q[IUZ] == pytest.approx(-1.7673, abs=2e-3)          # docs/model.md section 10
    assert h[IA] == pytest.approx(0.0, abs=1e-6)
    arm = (P["lb"] + q[IUX]) * math.cos(b) - q[IUZ] * math.sin(b)
    assert h[IB] == pytest.approx(m * P["g"] * arm, rel=1e-12)
    assert h[IL] == pytest.approx(-P["m_q"] * P["g"] - P["EA"] * q[ID]**2 / (2 * l * l),
                                  rel=1e-12)


def test_conical_pendulum_centrifugal_sign():
    """Constant slew rate w: the payload rests outward at tan th = w^2 (R + L sin th) / g."""
    w = math.radians(3.0)
    q = np.array([0.7, math.radians(75), -0.01, 0.0, -1.5, 60.0, 0.05, 0.0, 0.0])
    L = q[IL] + q[ID]
    R = P["a"] + (P["lb"] + q[IUX]) * math.cos(q[IB]) - q[IUZ] * math.sin(q[IB])
    th = 0.0
    for _ in range(200):
        th = math.atan(w * w * (R + L * math.sin(th)) / P["g"])
    assert th > 0.0
    q[ITX] = th
    qd = np.zeros(9); qd[IA] = w
    E = ref.bias(P, q, qd)
    assert abs(E[ITX]) < 1e-6 * P["m_q"] * P["g"] * L
    assert abs(E[ITY]) < 1e-6 * P["m_q"] * P["g"] * L
    assert abs(E[IA]) < 1e-6                   # steady rotation needs no slew torque
    q[ITX] = -th                               # the mirrored angle is not an equilibrium
    assert abs(ref.bias(P, q, qd)[ITX]) > 0.1 * P["m_q"] * P["g"] * L * th


def test_coriolis_terms_on_the_swing_rows():
    """Hanging payload, slew rate w, swing rate s: Coriolis 2 m w (e_z x v_rel) in each plane."""
    w, s = 0.04, 0.3
    q = np.array([-1.1, math.radians(70), 0.01, 0.2, -1.2, 50.0, 0.03, 0.0, 0.0])
    L = q[IL] + q[ID]
    m = P["m_q"]
    R = P["a"] + (P["lb"] + q[IUX]) * math.cos(q[IB]) - q[IUZ] * math.sin(q[IB])
    Y = q[IUY]
    # swing in the luffing plane (v_rel = L s e_x): force on ty row = 2 m w L^2 s - m w^2 Y L
    qd = np.zeros(9); qd[IA], qd[ITX] = w, s
    E = ref.bias(P, q, qd)
    assert E[ITY] == pytest.approx(m * L * (2 * w * L * s - w * w * Y), rel=1e-9)
    assert E[ITX] == pytest.approx(-m * L * w * w * R, rel=1e-9)
    # swing in the slewing plane (v_rel = L s e_y): force on tx row = -2 m w L^2 s - m w^2 R L
    qd = np.zeros(9); qd[IA], qd[ITY] = w, s
    E = ref.bias(P, q, qd)
    assert E[ITX] == pytest.approx(-m * L * (2 * w * L * s + w * w * R), rel=1e-9)
    assert E[ITY] == pytest.approx(-m * L * w * w * Y, rel=1e-9)
