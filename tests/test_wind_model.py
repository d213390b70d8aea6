"""Wind model: step independence, reproducibility, onset, profile, state, edge rules."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from wind_fmu import (
    OUTPUT_NAMES,
    WindModel,
    WindParameters,
    WindState,
    profile_speed,
    ramp_factor,
    time_constant,
)
from wind_fmu.noise import BLOCK_SIZE, normal_block, stream_key

ROOT = Path(__file__).resolve().parents[1]

# Wind on early, a ramp, a profile and turbulence: every part of the hot path.
PARAMS = WindParameters.paper_case(onset_time=3.0, onset_ramp=2.0,
                                   profile_exponent=0.14, seed=7)
T_END = 250.0        # crosses the first noise block boundary (204.8 s)


def _fixed_steps(h: float, n: int, params=PARAMS) -> tuple[np.ndarray, np.ndarray]:
    model = WindModel(params, 125.0, 65.0)
    times = [k * h for k in range(n + 1)]
    return np.array(times), model.sample(times)


# ------------------------------------------------------------ step independence
def test_same_values_for_any_communication_step():
    t01, out01 = _fixed_steps(0.01, 25_000)
    t37, out37 = _fixed_steps(0.37, 675)
    # common times: j * 0.37 == (37 j) * 0.01 (up to an ulp of t)
    assert np.allclose(t01[::37], t37, rtol=0, atol=1e-12)
    assert np.max(np.abs(out01[::37] - out37)) <= 1e-12

    # variable steps: random increments, some far below the grid step, one
    # jump (20 s -> 240 s) over a whole noise block, and the 0.37 s points of
    # the two stretches kept
    rng = np.random.default_rng(2024)
    extra = np.concatenate([rng.uniform(0.0, T_END, 400), [0.0001, 0.0002, 10.00001]])
    keep = lambda t: t < 20.0 or t > 240.0                         # noqa: E731
    common = [j for j in range(676) if keep(j * 0.37)]
    times = sorted({j * 0.37 for j in common} | {t for t in extra.tolist() if keep(t)})
    assert np.max(np.diff(times)) > BLOCK_SIZE * PARAMS.grid_step
    assert np.min(np.diff(times)) < 1e-3
    model = WindModel(PARAMS, 125.0, 65.0)
    out = model.sample(times)
    index = {t: i for i, t in enumerate(times)}
    picked = out[[index[j * 0.37] for j in common]]
    assert np.array_equal(picked, out37[common])   # same t bits: bitwise equal
    assert np.max(np.abs(picked - out01[::37][common])) <= 1e-12


def test_step_independence_is_not_trivial():
    """The outputs vary in time at the 1e-2 m/s level (the test above can fail)."""
    _, out = _fixed_steps(0.37, 675)
    on = out[20:]
    assert np.std(on[:, 4]) > 0.1 and np.std(on[:, 5]) > 0.1
    assert not np.allclose(on[:, 4] / PARAMS.mean_speed,
                           on[:, 5] / PARAMS.mean_speed, atol=1e-3)


def test_same_seed_twice_is_identical_other_seed_differs():
    _, a = _fixed_steps(0.1, 2000)
    _, b = _fixed_steps(0.1, 2000)
    _, c = _fixed_steps(0.1, 2000, PARAMS.replace(seed=8))
    assert np.array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.1


def test_path_is_the_documented_function_of_seed_and_time():
    """Rebuild Y from the documented recursion and the public noise blocks."""
    p = WindParameters(mean_speed=9.35, mean_direction=0.0, onset_time=0.0, seed=3,
                       probe_correlation=0.6)
    zh, zp = 125.0, 65.0
    model = WindModel(p, zh, zp)
    dt = p.grid_step
    m_count = BLOCK_SIZE + 100                  # crosses a block boundary
    xi = np.concatenate([normal_block(stream_key(3, 0), b) for b in (0, 1)])
    eta = np.concatenate([normal_block(stream_key(3, 1), b) for b in (0, 1)])
    th, tp = 10.5 * zh / 9.35, 10.5 * zp / 9.35
    ph, pp = math.exp(-dt / th), math.exp(-dt / tp)
    ch, cp = math.sqrt(1 - ph**2), math.sqrt(1 - pp**2)
    rho = 0.6
    kappa = rho * ch * cp / (1 - ph * pp)
    yh = np.empty(m_count + 1)
    yp = np.empty(m_count + 1)
    yh[0] = xi[0]
    yp[0] = kappa * xi[0] + math.sqrt(1 - kappa**2) * eta[0]
    for m in range(m_count):
        yh[m + 1] = ph * yh[m] + ch * xi[m + 1]
        yp[m + 1] = pp * yp[m] + cp * (rho * xi[m + 1] + math.sqrt(1 - rho**2) * eta[m + 1])
    sigma = 0.12 * 9.35
    for m in range(0, m_count, 7):
        for w in (0.0, 0.3):
            t = (m + w) * dt
            vx, _, px, _, _, _ = model.advance(t)
            assert vx == pytest.approx(9.35 + sigma * (yh[m] + w * (yh[m + 1] - yh[m])),
                                       abs=1e-11)
            assert px == pytest.approx(9.35 + sigma * (yp[m] + w * (yp[m + 1] - yp[m])),
                                       abs=1e-11)


# ------------------------------------------------------------------- onset
def test_onset_zero_before_ramp_then_full():
    base = dict(mean_speed=9.35, seed=5)
    ref = WindModel(WindParameters(onset_time=0.0, **base))
    ramped = WindModel(WindParameters(onset_time=100.0, onset_ramp=20.0, **base))
    step = WindModel(WindParameters(onset_time=100.0, **base))
    for k in range(15_001):
        t = k * 0.01
        a, b, c = ref.advance(t), ramped.advance(t), step.advance(t)
        if t < 100.0:
            assert b == (0.0,) * 6 and c == (0.0,) * 6
        else:
            assert c == a                                   # step: the same path
            r = 0.5 - 0.5 * math.cos(math.pi * (t - 100.0) / 20.0) if t < 120.0 else 1.0
            assert np.allclose(b, np.multiply(r, a), rtol=1e-13, atol=1e-13)
            if t >= 120.0:
                assert b == a
    assert ramp_factor(110.0, 100.0, 20.0) == pytest.approx(0.5, abs=1e-15)
    assert ramp_factor(99.9, 100.0, 0.0) == 0.0 and ramp_factor(100.0, 100.0, 0.0) == 1.0


def test_full_mean_after_ramp_without_turbulence():
    p = WindParameters(mean_speed=9.35, onset_time=100.0, onset_ramp=10.0,
                       turbulence_intensity=0.0)
    model = WindModel(p)
    assert model.advance(99.99) == (0.0,) * 6
    mid = model.advance(105.0)
    assert mid[4] == pytest.approx(9.35 / 2, rel=1e-14)
    for t in (110.0, 150.0, 400.0):
        out = model.advance(t)
        assert out[4] == 9.35 and out[5] == 9.35


# --------------------------------------------------------- profile, direction
@pytest.mark.parametrize("deg", [0.0, 30.0, 135.0, -100.0, 270.0])
@pytest.mark.parametrize("a", [0.0, 0.14, 0.3])
def test_profile_and_direction_components(deg, a):
    theta = math.radians(deg)
    p = WindParameters(mean_speed=9.35, mean_direction=theta, reference_height=10.0,
                       profile_exponent=a, turbulence_intensity=0.0, onset_time=0.0)
    zh, zp = 125.0, 65.0
    out = WindModel(p, zh, zp).advance(50.0)
    uh = 9.35 * (zh / 10.0) ** a
    up = 9.35 * (zp / 10.0) ** a
    expect = (uh * math.cos(theta), uh * math.sin(theta), up * math.cos(theta),
              up * math.sin(theta), uh, up)
    assert np.allclose(out, expect, rtol=1e-14, atol=1e-14)
    assert math.hypot(out[0], out[1]) == pytest.approx(out[4], rel=1e-14)
    if a == 0.0:
        assert out[4] == out[5] == 9.35


def test_paper_direction_blows_toward_plus_x_and_plus_y():
    out = WindModel(WindParameters.paper_case(turbulence_intensity=0.0)).advance(200.0)
    assert out[0] > 0 and out[1] > 0
    assert out[1] / out[0] == pytest.approx(math.tan(math.radians(30.0)), rel=1e-14)
    assert OUTPUT_NAMES == ("head.vel.x", "head.vel.y", "payload.vel.x",
                            "payload.vel.y", "head.speed", "payload.speed")


def test_time_constants_and_sigmas_follow_height_and_profile():
    p = WindParameters(mean_speed=9.35, profile_exponent=0.2)
    model = WindModel(p, 125.0, 65.0)
    vh, vp = 9.35 * 12.5**0.2, 9.35 * 6.5**0.2
    assert model.mean_speeds == pytest.approx((vh, vp), rel=1e-15)
    assert model.sigmas == pytest.approx((0.12 * vh, 0.12 * vp), rel=1e-15)
    assert model.time_constants == pytest.approx((10.5 * 125 / vh, 10.5 * 65 / vp),
                                                 rel=1e-15)
    assert time_constant(125.0, 9.35) == pytest.approx(140.37433155, rel=1e-9)
    assert profile_speed(65.0, 9.35, 10.0, 0.0) == 9.35


def test_changing_heights_use_the_height_last_set():
    p = WindParameters(mean_speed=9.35, profile_exponent=0.14, onset_time=0.0, seed=2)
    heights = [(125.0 + 3 * math.sin(0.05 * k), 65.0 + 10 * math.sin(0.03 * k))
               for k in range(3000)]

    def run(intensity):
        model = WindModel(p.replace(turbulence_intensity=intensity))
        rows = []
        for k, (zh, zp) in enumerate(heights):
            model.set_heights(zh, zp)
            rows.append(model.advance(k * 0.1))
        return np.array(rows)

    a, b = run(0.12), run(0.12)
    assert np.array_equal(a, b)                       # deterministic for one history
    calm = run(0.0)
    expect_h = [9.35 * (zh / 10.0) ** 0.14 for zh, _ in heights]
    expect_p = [9.35 * (zp / 10.0) ** 0.14 for _, zp in heights]
    assert np.allclose(calm[:, 4], expect_h, rtol=1e-14)
    assert np.allclose(calm[:, 5], expect_p, rtol=1e-14)


# ------------------------------------------------------------------- state
def _moving_run(model, k0, k1, h=0.01):
    rows = []
    for k in range(k0, k1):
        model.set_heights(125.0 + 0.01 * math.sin(0.7 * k * h),
                          65.0 + 0.5 * math.sin(0.2 * k * h))
        rows.append(model.advance(k * h))
    return np.array(rows)


def test_state_round_trip_is_bitwise():
    p = WindParameters.paper_case(onset_time=1.0, onset_ramp=5.0, seed=99,
                                  probe_correlation=0.7)
    model = WindModel(p)
    _moving_run(model, 0, 20_000)                   # 200 s, close to a block boundary
    state = model.get_state()
    out_at_state = model.outputs
    blob = json.dumps(state)                        # a tuple of numbers: JSON, bit for bit
    assert WindState(*json.loads(blob)) == state
    first = _moving_run(model, 20_000, 26_000)      # crosses 204.8 s
    assert first.shape == (6000, 6)

    model.set_state(state)                          # same instance, back in time
    assert model.get_state() == state
    again = _moving_run(model, 20_000, 26_000)
    fresh = WindModel(p, 1.0, 1.0)                   # other heights, empty cache
    fresh.set_state(json.loads(blob))
    assert fresh.outputs == out_at_state
    third = _moving_run(fresh, 20_000, 26_000)
    assert np.array_equal(first, again) and np.array_equal(first, third)


def test_state_of_an_unstarted_model_and_reset():
    model = WindModel(PARAMS)
    s0 = model.get_state()
    assert s0.grid_index == -1
    a = model.sample([k * 0.5 for k in range(200)])
    model.reset()
    assert model.get_state() == s0
    b = model.sample([k * 0.5 for k in range(200)])
    model.set_state(s0)
    c = model.sample([k * 0.5 for k in range(200)])
    assert np.array_equal(a, b) and np.array_equal(a, c)


def test_state_is_refused_when_it_does_not_fit():
    model = WindModel(PARAMS)
    model.advance(10.0)
    s = model.get_state()
    with pytest.raises(ValueError, match="seed 7 cannot be restored into a model of seed 8"):
        WindModel(PARAMS.replace(seed=8)).set_state(s)
    with pytest.raises(ValueError, match="a wind state is 9 numbers"):
        model.set_state(tuple(s)[:-1])
    with pytest.raises(ValueError, match="not in the grid interval"):
        model.set_state(s._replace(time=50.0))


# ------------------------------------------------------------ edge rules
def test_zero_mean_speed_is_valid_and_gives_zero_wind():
    p = WindParameters(mean_speed=0.0)         # the paper's windless cases
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        model = WindModel(p)
        assert model.time_constants == (math.inf, math.inf)
        assert model.sigmas == (0.0, 0.0)
        for k in range(0, 30_000, 7):
            assert model.advance(k * 0.01) == (0.0,) * 6
        assert model.probe_correlation == 1.0
        st = model.get_state()
        assert all(math.isfinite(v) for v in (st.head_y0, st.head_y1,
                                              st.payload_y0, st.payload_y1))


@pytest.mark.parametrize("z", [0.0, -5.0, 0.3])
def test_height_below_minimum_is_raised_to_minimum(z):
    p = WindParameters(mean_speed=9.35, profile_exponent=0.14, onset_time=0.0, seed=4)
    low = WindModel(p, 125.0, z)
    ref = WindModel(p, 125.0, p.min_height)
    assert low.heights == (125.0, p.min_height)
    assert low.time_constants[1] == pytest.approx(10.5 * 1.0 / (9.35 * 0.1**0.14))
    times = [k * 0.2 for k in range(500)]
    a, b = low.sample(times), ref.sample(times)
    assert np.all(np.isfinite(a)) and np.array_equal(a, b)


def test_bad_heights_and_times_are_refused_by_name():
    model = WindModel(PARAMS)
    model.advance(10.0)
    before = model.get_state()
    with pytest.raises(ValueError, match=r"head.height = nan m is not a finite number"):
        model.set_heights(float("nan"), 65.0)
    with pytest.raises(ValueError, match=r"payload.height = inf m is not a finite number"):
        model.set_heights(125.0, float("inf"))
    with pytest.raises(ValueError, match=r"head.height = 'x' m is not a number"):
        model.set_heights("x", 65.0)
    assert model.get_state() == before                  # refused input changed nothing
    with pytest.raises(ValueError, match=r"time t = nan s is not a finite number"):
        model.advance(float("nan"))
    with pytest.raises(ValueError, match=r"time t = inf s is not a finite number"):
        model.advance(math.inf)
    with pytest.raises(ValueError, match=r"time t = 5.0 s is before the grid point"):
        model.advance(5.0)
    with pytest.raises(ValueError, match=r"time t = -1.0 s must be >= 0"):
        WindModel(PARAMS).advance(-1.0)
    with pytest.raises(ValueError, match=r"height z = 0.0 m must be > 0: T_v"):
        time_constant(0.0, 9.35)
    with pytest.raises(ValueError, match=r"mean speed v_mean = -1.0 m/s must be >= 0"):
        time_constant(125.0, -1.0)
    with pytest.raises(ValueError, match=r"height z = nan m is not a finite number"):
        profile_speed(float("nan"), 9.35, 10.0, 0.1)
    with pytest.raises(ValueError, match=r"height z = -2.0 m must be > 0"):
        profile_speed(-2.0, 9.35, 10.0, 0.1)
    assert model.get_state() == before


# ------------------------------------------------------------- packaging
def test_no_fmi_module_is_imported():
    code = ("import sys, wind_fmu, wind_fmu.model, wind_fmu.noise, wind_fmu.parameters;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pythonfmu', 'fmpy', 'libcosimpy'));"
            "print(wind_fmu.__file__); print(bad)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=60)
    file_line, bad_line = res.stdout.strip().splitlines()
    assert Path(file_line).resolve() == ROOT / "wind_fmu" / "__init__.py"
    assert bad_line == "[]"
    for src in (ROOT / "wind_fmu").glob("*.py"):
        text = src.read_text()
        assert "import pythonfmu" not in text and "import fmpy" not in text, src
