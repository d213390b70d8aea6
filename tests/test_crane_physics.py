"""Physics checks of the crane library against closed forms (docs/model.md section 14)."""

import math

import numpy as np
import pytest

from crane_fmu import (
    PAPER,
    Held,
    SmoothRate,
    derive,
    drive_inputs,
    energy,
    evaluate,
    outputs,
    simulate_reference,
    static_equilibrium,
)

from crane_helpers import UNDAMPED, held_inputs, perturbed_start, zero_crossings


def total_energy(t, X, inputs, c):
    return np.array([sum(energy(x.tolist(), inputs(tt), c)) for tt, x in zip(t, X)])


# --- energy ------------------------------------------------------------------------------

def test_energy_constant_with_drives_at_rest_and_no_damping():
    c = derive(UNDAMPED)
    inputs = held_inputs(UNDAMPED, alpha=0.4)
    x0 = perturbed_start(UNDAMPED, seed=1)
    t, X = simulate_reference(c, x0, inputs, (0.0, 100.0), t_eval=np.linspace(0, 100, 501),
                              rtol=1e-11, atol=1e-13)
    E = total_energy(t, X, inputs, c)
    kin = np.array([energy(x.tolist(), inputs(tt), c)[0] for tt, x in zip(t, X)])
    drift = np.max(np.abs(E - E[0]))
    assert drift / abs(E[0]) < 1e-8                 # docs/model.md section 14
    assert drift / kin.max() < 1e-8                  # and against the energy that moves
    assert kin.max() > 1e3                           # the run really oscillates


def test_energy_decays_with_damping():
    """With the paper's damping the same start loses energy monotonically (a sanity check
    that the dissipation terms dissipate)."""
    p = PAPER.replace(air_density=0.0)
    c = derive(p)
    inputs = held_inputs(p)
    t, X = simulate_reference(c, perturbed_start(p, seed=2), inputs, (0.0, 60.0),
                              t_eval=np.linspace(0, 60, 241), rtol=1e-10, atol=1e-12)
    E = total_energy(t, X, inputs, c)
    assert np.all(np.diff(E) < 1e-6 * abs(E[0]) * 1e-6)
    assert E[-1] < E[0] - 100.0


# --- static equilibrium ------------------------------------------------------------------

@pytest.mark.parametrize("m_q, beta_deg, l", [(50e3, 75.0, 60.0), (10e3, 60.0, 35.0),
                                              (120e3, 82.0, 110.0)])
def test_static_equilibrium_matches_closed_form(m_q, beta_deg, l):
    p = PAPER.replace(payload_mass=m_q)
    beta = math.radians(beta_deg)
    x = static_equilibrium(p, beta=beta, l=l)
    g = p.gravity
    uz = -(p.boom_head_mass + m_q) * g * math.cos(beta) / p.boom_stiffness_z
    ux = -(p.boom_head_mass + m_q) * g * math.sin(beta) / p.boom_stiffness_x
    kg = p.rope_stiffness * p.rope_length_start / l
    delta = m_q * g / kg
    assert x[2] == pytest.approx(uz, rel=1e-9)
    assert x[0] == pytest.approx(ux, rel=1e-9)
    assert x[3] == pytest.approx(delta, rel=1e-9)
    assert x[1] == 0.0 and x[4] == 0.0 and x[5] == 0.0
    # and it is an equilibrium of the dynamic model: every acceleration vanishes
    u = [0.0, 0.0, 0.0, beta, 0.0, 0.0, l, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    acc = np.array(evaluate(x, u, derive(p))[0][6:])
    scale = np.array([1.0, 1.0, 1.0, 1.0, 1.0 / l, 1.0 / l]) * g
    assert np.all(np.abs(acc) < 1e-12 * scale / 1e-3)


def test_paper_preset_deflections():
    uz_laden = static_equilibrium(PAPER)[2]
    uz_unladen = static_equilibrium(PAPER.replace(payload_mass=0.0))[2]
    assert uz_laden * 1e3 == pytest.approx(-1767.3, abs=1.0)
    assert uz_unladen * 1e3 == pytest.approx(-1000.0, abs=1.0)
    assert PAPER.boom_head_mass == pytest.approx(65.2e3, rel=2e-3)
    assert PAPER.boom_stiffness_z == pytest.approx(1.655e5, rel=2e-3)


def test_static_equilibrium_with_steady_wind_is_at_rest():
    """With wind the closed-form start is still an equilibrium: a run stays put."""
    p = PAPER.replace(payload_mass=10e3)
    v = 9.35
    wind = (v * math.cos(math.radians(30)), v * math.sin(math.radians(30))) * 2
    x0 = static_equilibrium(p, wind=wind, alpha=0.3)
    c = derive(p)
    inputs = held_inputs(p, alpha=0.3, wind=wind)
    assert x0[4] != 0.0 and x0[5] != 0.0                      # the payload leans downwind
    t, X = simulate_reference(c, x0, inputs, (0.0, 20.0), t_eval=[20.0])
    assert np.max(np.abs(X[-1] - np.array(x0))) < 1e-9
    # the payload leans by the wind-force to weight ratio
    F = 0.5 * p.air_density * p.payload_drag_coefficient * p.payload_drag_area * v * v
    out = outputs(x0, inputs(0.0), c)
    L = p.rope_length_start + x0[3]
    assert out.payload_offset == pytest.approx(L * F / math.hypot(F, 10e3 * p.gravity),
                                               rel=1e-12)


# --- pendulum, conical pendulum, symmetry ----------------------------------------------

def test_small_swing_period_of_stiff_crane_is_the_pendulum_period():
    p = UNDAMPED.replace(boom_stiffness_x=1e8, boom_stiffness_y=1e8, boom_stiffness_z=1e8,
                         rope_stiffness=1e9)
    c = derive(p)
    x0 = static_equilibrium(p)
    x0[4] = 0.005
    L = p.rope_length_start + x0[3]
    T0 = 2 * math.pi * math.sqrt(L / p.gravity)
    t, X = simulate_reference(c, x0, held_inputs(p), (0.0, 4.2 * T0),
                              t_eval=np.linspace(0, 4.2 * T0, 8001), rtol=1e-11, atol=1e-13)
    zc = zero_crossings(t, X[:, 4])
    period = np.mean(np.diff(zc))
    assert len(zc) >= 4
    assert period == pytest.approx(T0, rel=1e-3)
    # the actual residual is far smaller: finite amplitude (theta0^2/16 = 1.6e-6) and the
    # boom compliance (head moving m_q g theta / k: L grows by m_q g / k, 8e-5 relative)
    assert abs(period / T0 - 1) < 1e-4


def test_constant_slew_rate_settles_at_the_conical_pendulum_angle():
    p = PAPER.replace(air_density=0.0, payload_swing_damping_ratio=0.3, boom_damping_ratio=0.3,
                      rope_damping_ratio=0.3, payload_mass=20e3)
    c = derive(p)
    w = math.radians(3.0)
    slew = SmoothRate(ramps=[(0.0, 20.0, w)])
    inputs = drive_inputs(slew, Held(p.luff_angle_start), Held(p.rope_length_start))
    t, X = simulate_reference(c, static_equilibrium(p), inputs, (0.0, 400.0),
                              t_eval=[400.0], breakpoints=slew.breakpoints(),
                              rtol=1e-11, atol=1e-13)
    x = X[-1].tolist()
    s_rx = p.boom_foot_offset + (p.boom_length + x[0]) * math.cos(p.luff_angle_start) \
        - x[2] * math.sin(p.luff_angle_start)
    L = p.rope_length_start + x[3]
    theta = x[4]
    assert theta > 0.005                                    # the payload flies outward
    assert math.tan(theta) == pytest.approx(w * w * (s_rx + L * math.sin(theta)) / p.gravity,
                                            abs=1e-9)
    rhs_theta = math.atan(w * w * (s_rx + L * math.sin(theta)) / p.gravity)
    assert abs(theta - rhs_theta) < 1e-6
    assert abs(x[5]) < 1e-6
    assert np.max(np.abs(x[6:])) < 1e-6                    # settled


def test_in_plane_motion_stays_exactly_in_plane():
    """No slewing, no wind, a start in the luffing plane: uy, theta_y and their rates stay
    exactly zero, even with luffing and hoisting moving and the in-plane motion excited."""
    p = PAPER
    c = derive(p)
    b0 = p.luff_angle_start
    luff = SmoothRate(q0=b0, ramps=[(1.0, 4.0, -0.01), (8.0, 4.0, 0.01)])
    hoist = SmoothRate(q0=p.rope_length_start, ramps=[(2.0, 3.0, -0.5), (6.0, 3.0, 0.5)])
    inputs = drive_inputs(Held(0.7), luff, hoist)
    x0 = perturbed_start(p, seed=3)
    x0[1] = x0[5] = x0[7] = x0[11] = 0.0
    t, X = simulate_reference(c, x0, inputs, (0.0, 30.0), t_eval=np.linspace(0, 30, 301),
                              breakpoints=luff.breakpoints() + hoist.breakpoints())
    assert np.all(X[:, [1, 5, 7, 11]] == 0.0)
    assert np.ptp(X[:, 4]) > 1e-3 and np.ptp(X[:, 2]) > 1e-3   # in-plane motion happened


# --- work and energy with moving drives ----------------------------------------------

def drive_power(t, x, u, c):
    o = outputs(x, u, c)
    return [o.slew_torque * u[1] + o.luff_torque * u[4] - o.hoist_force * u[7]]


@pytest.mark.parametrize("which", ["luff+hoist", "slew+luff+hoist"])
def test_drive_work_equals_energy_change(which):
    p = UNDAMPED
    c = derive(p)
    b0, l0 = p.luff_angle_start, p.rope_length_start
    luff = SmoothRate(q0=b0, ramps=[(2.0, 6.0, -0.02), (14.0, 6.0, 0.02)])      # ~ -10 deg
    hoist = SmoothRate(q0=l0, ramps=[(1.0, 5.0, -1.0), (12.0, 5.0, 1.0)])       # ~ 11 m up
    slew = SmoothRate(ramps=[(0.0, 3.0, 0.03), (15.0, 3.0, -0.03)]) if "slew" in which \
        else Held(0.0)
    inputs = drive_inputs(slew, luff, hoist)
    bps = luff.breakpoints() + hoist.breakpoints() + getattr(slew, "breakpoints", list)()
    x0 = static_equilibrium(p)
    t, Y = simulate_reference(c, x0, inputs, (0.0, 25.0), t_eval=np.linspace(0, 25, 51),
                              breakpoints=bps,
                              extra=lambda tt, x, u: drive_power(tt, x, u, c), rtol=1e-12,
                              atol=1e-12)
    X, W = Y[:, :12], Y[:, 12]
    E = total_energy(t, X, inputs, c)
    dE = E - E[0]
    assert abs(inputs(25.0)[6] - l0) > 5.0 and abs(inputs(25.0)[3] - b0) > 0.1
    assert abs(W[-1]) > 1e6                                   # the drives did real work
    assert np.max(np.abs(W - dE)) < 1e-6 * np.max(np.abs(W))


def test_hoist_force_includes_the_rope_stiffness_scaling_term():
    """At rest the hoist carries the rope tension plus kg delta^2 / (2 l), the l-derivative of
    the rope's strain energy; tension alone would fail the work balance above."""
    c = derive(PAPER)
    x = static_equilibrium(PAPER)
    u = held_inputs(PAPER)(0.0)
    o = outputs(x, u, c)
    kg = PAPER.rope_stiffness
    assert o.tension == pytest.approx(PAPER.payload_mass * PAPER.gravity, rel=1e-12)
    assert o.hoist_force - o.tension == pytest.approx(0.5 * kg * x[3] ** 2 / 60.0, rel=1e-9)
    # luffing torque holds both weights at the head's horizontal lever arm
    lever = (PAPER.boom_length + x[0]) * math.cos(PAPER.luff_angle_start) \
        - x[2] * math.sin(PAPER.luff_angle_start)
    W = (PAPER.boom_head_mass + PAPER.payload_mass) * PAPER.gravity
    assert o.luff_torque == pytest.approx(W * lever, rel=1e-12)
    assert o.slew_torque == 0.0


def test_slack_rope_gives_zero_tension_and_a_flag():
    c = derive(PAPER)
    x = static_equilibrium(PAPER)
    x[3] = -0.01
    u = held_inputs(PAPER)(0.0)
    o = outputs(x, u, c)
    assert o.slack and o.tension == 0.0 and o.hoist_force == 0.0
    # the payload falls freely (-g) while the boom head, relieved of the rope's pull, springs
    # up at m_q g / m_r: the stretch grows at g (1 + m_q / m_r)
    acc = evaluate(x, u, c)[0]
    g = PAPER.gravity
    assert acc[9] == pytest.approx(g * (1 + PAPER.payload_mass / PAPER.boom_head_mass),
                                   rel=1e-9)


# --- modes --------------------------------------------------------------------------------

def linearisation(c, x0, u):
    """Central-difference Jacobian of rhs at (x0, u)."""
    n = len(x0)
    A = np.empty((n, n))
    for k in range(n):
        h = 1e-6 * max(1.0, abs(x0[k]))
        xp, xm = list(x0), list(x0)
        xp[k] += h; xm[k] -= h
        A[:, k] = (np.array(evaluate(xp, u, c)[0]) - np.array(evaluate(xm, u, c)[0])) / (2 * h)
    return A


@pytest.mark.parametrize("m_q", [10e3, 50e3])
def test_lateral_modes_are_the_two_mass_eigenproblem(m_q):
    """Out of the luffing plane, boom head (ky) and payload pendulum (T/L) form a two-mass
    chain: the linearised model's lateral frequencies are its eigenvalues."""
    p = UNDAMPED.replace(payload_mass=m_q)
    c = derive(p)
    x0 = static_equilibrium(p)
    A = linearisation(c, x0, held_inputs(p)(0.0))
    lat = [1, 5]                                         # uy, theta_y
    sub = A[np.ix_([6 + i for i in lat], lat)]           # accelerations wrt positions
    w_model = np.sort(np.sqrt(-np.linalg.eigvals(sub).real))
    L = p.rope_length_start + x0[3]
    k_p = m_q * p.gravity / L
    K = np.array([[p.boom_stiffness_y + k_p, -k_p], [-k_p, k_p]])
    Mi = np.diag([1 / p.boom_head_mass, 1 / m_q])
    w_2mass = np.sort(np.sqrt(np.linalg.eigvals(Mi @ K).real))
    assert w_model == pytest.approx(w_2mass, rel=1e-6)
    # the coupling really shifts them from the uncoupled sqrt(k/m) and sqrt(g/L)
    w_unc = np.sort([math.sqrt(p.boom_stiffness_y / p.boom_head_mass), math.sqrt(p.gravity / L)])
    assert np.max(np.abs(w_2mass / w_unc - 1)) > 1e-3          # 0.5 % at 10 t, 2.5 % at 50 t
    # and the lateral block decouples from the in-plane coordinates at this equilibrium
    inplane = [0, 2, 3, 4]
    assert np.max(np.abs(A[np.ix_([6 + i for i in lat], inplane)])) < 1e-6
