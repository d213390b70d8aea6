"""The equations themselves: an independent sympy derivation, a generic linear solve of the
Lagrange system, the mass matrix, integrator convergence, parameter validation."""

import math

import numpy as np
import pytest

from crane_fmu import (
    PAPER,
    CraneParameters,
    FixedStepRK4,
    Held,
    ParameterError,
    SmoothRate,
    derive,
    drive_inputs,
    outputs,
    simulate_fixed,
    simulate_reference,
    state_problem,
)

import lagrange_reference as ref
from crane_helpers import UNDAMPED, accelerations, perturbed_start, random_state

FREE = [2, 3, 4, 6, 7, 8]        # ux, uy, uz, delta, tx, ty in q
DRIVEN = [0, 1, 5]               # alpha, beta, l


def ref_params(p):
    return dict(m_r=p.boom_head_mass, m_q=p.payload_mass, lb=p.boom_length,
                a=p.boom_foot_offset, kx=p.boom_stiffness_x, ky=p.boom_stiffness_y,
                kz=p.boom_stiffness_z, EA=p.rope_stiffness * p.rope_length_start,
                g=p.gravity)


def full_coordinates(x, u, acc):
    """(q, qd, qdd) of all nine coordinates from the model's state, inputs, accelerations."""
    q = [u[0], u[3], x[0], x[1], x[2], u[6], x[3], x[4], x[5]]
    qd = [u[1], u[4], x[6], x[7], x[8], u[7], x[9], x[10], x[11]]
    qdd = [u[2], u[5], acc[0], acc[1], acc[2], u[8], acc[3], acc[4], acc[5]]
    return np.array(q), np.array(qd), np.array(qdd)


# --- independent positions and Jacobians (complex step: exact to round-off) ----------------

def positions(p, q):
    al, be, ux, uy, uz, l, dl, tx, ty = q
    Ra = np.array([[np.cos(al), -np.sin(al), 0 * al], [np.sin(al), np.cos(al), 0 * al],
                   [0 * al, 0 * al, 1 + 0 * al]])
    Rb = np.array([[np.cos(be), 0 * be, -np.sin(be)], [0 * be, 1 + 0 * be, 0 * be],
                   [np.sin(be), 0 * be, np.cos(be)]])
    head = Rb @ np.array([p.boom_length + ux, uy, uz]) + np.array([p.boom_foot_offset, 0, 0])
    lq = (l + dl) * np.array([np.sin(tx) * np.cos(ty), np.sin(ty), -np.cos(tx) * np.cos(ty)])
    return Ra @ head, Ra @ (head + lq)


def jacobians(p, q):
    Jr = np.empty((3, 9)); Jq = np.empty((3, 9))
    for k in range(9):
        qc = np.array(q, dtype=complex)
        qc[k] += 1e-30j
        r, s = positions(p, qc)
        Jr[:, k] = r.imag / 1e-30
        Jq[:, k] = s.imag / 1e-30
    return Jr, Jq


def generalised_nonconservative(p, q, qd):
    """Q of damping and wind from their definitions (docs/model.md section 4), via J^T F."""
    Jr, Jq = jacobians(p, q)
    vr, vq = Jr @ qd, Jq @ qd
    return Jr, Jq, vr, vq


# --- tests -------------------------------------------------------------------------------

def test_mass_matrix_is_symmetric_positive_definite_on_the_free_block():
    rng = np.random.default_rng(11)
    p = PAPER
    for _ in range(50):
        x, u = random_state(rng, p)
        q = full_coordinates(x, u, [0] * 6)[0]
        Jr, Jq = jacobians(p, q)
        M = p.boom_head_mass * Jr.T @ Jr + p.payload_mass * Jq.T @ Jq
        assert np.allclose(M, M.T, rtol=0, atol=1e-9 * np.abs(M).max())
        Mff = M[np.ix_(FREE, FREE)]
        assert np.all(np.linalg.eigvalsh(Mff) > 0)
        np.linalg.cholesky(Mff)
        # the reference's symbolic Hessian of T is the same matrix
        assert np.allclose(ref.mass_matrix(ref_params(p), q), M, rtol=1e-12,
                           atol=1e-12 * np.abs(M).max())


def test_closed_form_accelerations_equal_a_generic_linear_solve():
    """M_ff p'' = Q_f - h_f - M_fd qd'' solved with numpy, every force built from its definition
    (damping as Rayleigh forces, wind as J^T F with relative air velocity)."""
    rng = np.random.default_rng(12)
    p = PAPER.replace(payload_air_damping=0.02)
    c = derive(p)
    rp = ref_params(p)
    worst = 0.0
    n = 0
    while n < 40:
        x, u = random_state(rng, p)
        q, qd, _ = full_coordinates(x, u, [0] * 6)
        Jr, Jq = jacobians(p, q)
        vr, vq = Jr @ qd, Jq @ qd
        l, L = q[5], q[5] + q[6]
        kg = rp["EA"] / l
        cg = 2 * p.rope_damping_ratio * math.sqrt(kg * p.payload_mass)
        if kg * q[6] + cg * qd[6] <= 0:
            continue                     # slack states are covered elsewhere
        n += 1
        M = p.boom_head_mass * Jr.T @ Jr + p.payload_mass * Jq.T @ Jq
        h = ref.bias(rp, q, qd)           # velocity products + dV/dq (incl. the rope spring)
        Q = np.zeros(9)
        for kk, idx in ((p.boom_stiffness_x, 2), (p.boom_stiffness_y, 3),
                        (p.boom_stiffness_z, 4)):
            Q[idx] -= 2 * p.boom_damping_ratio * math.sqrt(kk * p.boom_head_mass) * qd[idx]
        Q[6] -= cg * qd[6]
        cth = 2 * p.payload_swing_damping_ratio * p.payload_mass * L ** 2 * \
            math.sqrt(p.gravity / L)
        Mth = p.payload_mass * L ** 2 * np.array([math.cos(q[8]) ** 2, 1.0])
        Q[7:9] -= cth * qd[7:9] + 2 * p.payload_air_damping * Mth * qd[7:9]
        for J, v, wind, C, A in ((Jr, vr, u[9:11], p.boom_drag_coefficient, p.boom_drag_area),
                                 (Jq, vq, u[11:13], p.payload_drag_coefficient,
                                  p.payload_drag_area)):
            rel = np.array([wind[0] - v[0], wind[1] - v[1], 0.0])
            F = 0.5 * p.air_density * C * A * np.linalg.norm(rel) * rel
            Q += J.T @ F
        qdd_d = np.array([u[2], u[5], u[8]])
        rhs_ = Q[FREE] - h[FREE] - M[np.ix_(FREE, DRIVEN)] @ qdd_d
        generic = np.linalg.solve(M[np.ix_(FREE, FREE)], rhs_)
        closed = accelerations(x, u, c)
        err = np.max(np.abs(generic - closed)) / np.max(np.abs(closed))
        worst = max(worst, err)
    assert worst < 1e-12


def test_equations_match_an_independent_sympy_lagrange_derivation():
    """Lagrange's equation applied symbolically to T and V (tests/lagrange_reference.py):
    with damping and wind off, the free rows vanish along the model's accelerations and the
    driven rows equal the model's drive reactions."""
    rng = np.random.default_rng(13)
    p = UNDAMPED
    c = derive(p)
    rp = ref_params(p)
    worst_free = worst_drive = 0.0
    for _ in range(40):
        x, u = random_state(rng, p)
        u[9:] = [0.0] * 4
        acc = accelerations(x, u, c)
        q, qd, qdd = full_coordinates(x, u, acc)
        if outputs(x, u, c).slack:
            continue
        E = ref.residual(rp, q, qd, qdd)
        # scale: the size of the terms that cancel on each row
        scale = np.abs(ref.mass_matrix(rp, q) @ qdd) + np.abs(ref.bias(rp, q, qd)) + 1.0
        worst_free = max(worst_free, np.max(np.abs(E[FREE]) / scale[FREE]))
        o = outputs(x, u, c)
        mine = np.array([o.slew_torque, o.luff_torque, -o.hoist_force])
        worst_drive = max(worst_drive, np.max(np.abs(E[DRIVEN] - mine) / scale[DRIVEN]))
    assert worst_free < 1e-11
    assert worst_drive < 1e-11


def test_a_flipped_coriolis_sign_would_be_caught():
    """The comparison above is sensitive: the slewing Coriolis term on the payload alone,
    2 w x rho', is tens of orders above the tolerance at ordinary states."""
    rng = np.random.default_rng(14)
    p = UNDAMPED
    rp = ref_params(p)
    c = derive(p)
    x, u = random_state(rng, p)
    u[9:] = [0.0] * 4
    acc = accelerations(x, u, c)
    q, qd, qdd = full_coordinates(x, u, acc)
    L = q[5] + q[6]
    # perturb theta_y'' by the Coriolis-sized amount 2 w L' / L: the residual must notice
    qdd2 = qdd.copy()
    qdd2[8] += 2 * 2 * u[1] * qd[6] / L + 1e-6
    E = ref.residual(rp, q, qd, qdd2)
    scale = np.abs(ref.mass_matrix(rp, q) @ qdd2) + np.abs(ref.bias(rp, q, qd)) + 1.0
    assert np.max(np.abs(E[FREE]) / scale[FREE]) > 1e-9


# --- integrator ---------------------------------------------------------------------------

def test_rk4_converges_at_fourth_order_and_agrees_with_the_reference():
    p = PAPER
    c = derive(p)
    slew = SmoothRate(ramps=[(1.0, 4.0, 0.05), (12.0, 4.0, -0.05)])
    inputs = drive_inputs(slew, Held(p.luff_angle_start), Held(p.rope_length_start))
    x0 = perturbed_start(p, seed=5)
    T = 20.0
    _, Xr = simulate_reference(c, x0, inputs, (0.0, T), t_eval=[T],
                               breakpoints=slew.breakpoints(), rtol=1e-12, atol=1e-14)
    errs, final = [], {}
    for h in (0.04, 0.02, 0.01):
        _, X = simulate_fixed(c, x0, inputs, T, h)
        final[h] = np.abs(X[-1] - Xr[-1])
        errs.append(np.max(final[h]))
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    orders = np.log2(ratios)
    assert np.all((orders > 3.6) & (orders < 4.4)), (errs, orders)
    # at a 10 ms step: 0.2 um on the deflections and stretch, 1e-8 rad on the swing
    assert np.max(final[0.01][:4]) < 2e-7 and np.max(final[0.01][4:6]) < 1e-8
    assert np.max(final[0.01][6:]) < 2e-6


def test_rk4_substeps_and_integer_time():
    c = derive(PAPER)
    rk = FixedStepRK4(c, max_step=0.004)
    assert rk.substeps(0.01) == 3 and rk.substeps(0.012) == 3 and rk.substeps(0.0121) == 4
    assert rk.substeps(1e-4) == 1
    seen = []
    inputs = drive_inputs(Held(0.0), Held(PAPER.luff_angle_start), Held(60.0))
    rk.advance(perturbed_start(PAPER), 7.0, 0.01, lambda t: seen.append(t) or inputs(t))
    # stage times t0 + i h (+ h/2, + h) from the integer sub-step index, not a running sum
    h = 0.01 / 3
    expect = []
    for i in range(3):
        t = 7.0 + i * h
        expect += [t, t + h / 2, t + h]
    assert seen == expect
    with pytest.raises(ValueError):
        FixedStepRK4(c, max_step=0.0)


# --- parameters and validity -------------------------------------------------------------

def test_bad_parameter_set_lists_every_problem():
    bad = PAPER.replace(payload_mass=-5.0, rope_length_start=0.0, luff_angle_start=2.0,
                        boom_damping_ratio=-0.1, boom_stiffness_x=float("nan"), rope_falls=0,
                        gravity=0.0)
    problems = bad.problems()
    assert len(problems) == 7
    with pytest.raises(ValueError) as e:
        derive(bad)
    msg = str(e.value)
    for name, value in (("payload_mass", "-5.0"), ("rope_length_start", "0.0"),
                        ("luff_angle_start", "2.0"), ("boom_damping_ratio", "-0.1"),
                        ("boom_stiffness_x", "nan"), ("rope_falls", "0"), ("gravity", "0.0")):
        assert f"{name}" in msg and value in msg, name
    assert "payload.mass" in msg and "rope.length.start" in msg      # FMU names too
    assert isinstance(e.value, ParameterError) and len(e.value.problems) == 7
    assert PAPER.problems() == []


def test_parameter_types_and_fmi_names():
    assert "must be an integer" in " ".join(PAPER.replace(rope_falls=8.0).problems())
    assert "is not a number" in " ".join(PAPER.replace(gravity="9.81").problems())
    p = CraneParameters.from_fmu({"payload.mass": 1e4, "luff.angle.start": 1.2})
    assert p.payload_mass == 1e4 and p.luff_angle_start == 1.2
    with pytest.raises(KeyError, match="payload.mass"):
        CraneParameters.from_fmu({"payload.mas": 1.0})


def test_state_problem_names_what_left_validity():
    c = derive(PAPER)
    x = perturbed_start(PAPER)
    u = [0.0, 0, 0, PAPER.luff_angle_start, 0, 0, 60.0, 0, 0, 0, 0, 0, 0]
    assert state_problem(x, u, c) is None
    assert "theta_y" in state_problem(x[:5] + [1.2] + x[6:], u, c)
    assert "not finite" in state_problem(x[:3] + [float("nan")] + x[4:], u, c)
    assert "wind_payload_x" in state_problem(x, u[:11] + [float("inf"), 0.0], c)
    assert "rope length" in state_problem(x, u[:6] + [0.0] + u[7:], c)
    assert "uz" in state_problem(x[:2] + [-14.0] + x[3:], u, c)
