"""Statistics of the wind turbulence against the Ornstein-Uhlenbeck theory.

Long runs (10 000 head time constants) with fixed seeds.  Every tolerance is
4 standard errors derived from the run length with the large-sample formulas
for a sampled AR(1) / OU process (phi = exp(-delta / T_v) per sample of spacing
delta, N samples, so the effective number of independent samples is about
N (1 - phi) / (1 + phi) ~ D / (2 T_v)):

* sample mean:            var = sigma^2 / N (1 + phi) / (1 - phi)
* sample variance:        var = 2 sigma^4 / N (1 + phi^2) / (1 - phi^2)
* autocorrelation lag k:  var = 1/N [(1 + phi^2)(1 - phi^2k)/(1 - phi^2) - 2k phi^2k]
                          (Bartlett)
* correlation of two independent AR(1): var = 1/N (1 + phi1 phi2)/(1 - phi1 phi2)

The heights and speed are chosen for short time constants (T_v = 10 s at the
head, 5 s at the payload) so a run of 10^4 T_v takes about a second; the
formula T_v = 10.5 z / v_mean itself is exercised because the expectations use
it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wind_fmu import WindModel, WindParameters

V = 10.5            # m/s: T_v = 10.5 z / V = z seconds
Z_HEAD, Z_PAY = 10.0, 5.0
T_HEAD, T_PAY = 10.5 * Z_HEAD / V, 10.5 * Z_PAY / V
INTENSITY = 0.12
SIGMA = INTENSITY * V
DELTA = 0.5         # s between samples
DURATION = 10_000 * T_HEAD
NSIG = 4.0


def _run(seed: int, rho: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """v_turb at head and payload, sampled every DELTA s over DURATION."""
    params = WindParameters(mean_speed=V, mean_direction=0.0, onset_time=0.0,
                            turbulence_intensity=INTENSITY, seed=seed,
                            probe_correlation=rho)
    model = WindModel(params, Z_HEAD, Z_PAY)
    n = int(DURATION / DELTA) + 1
    out = model.sample(k * DELTA for k in range(n))
    # direction 0: vx is the along-wind speed exactly, vy is 0.
    assert np.all(out[:, 1] == 0.0) and np.all(out[:, 3] == 0.0)
    return out[:, 0] - V, out[:, 2] - V


@pytest.fixture(scope="module")
def run_a():
    return _run(seed=11)


@pytest.fixture(scope="module")
def run_b():
    return _run(seed=12)


def _acf(x: np.ndarray, k: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-k], x[k:]) / np.dot(x, x))


@pytest.mark.parametrize("probe, T", [(0, T_HEAD), (1, T_PAY)], ids=["head", "payload"])
def test_mean_and_std_match_sigma(run_a, probe, T):
    v = run_a[probe]
    n = v.size
    phi = math.exp(-DELTA / T)
    se_mean = SIGMA * math.sqrt((1 + phi) / (1 - phi) / n)
    se_std = SIGMA * math.sqrt(2 * (1 + phi**2) / (1 - phi**2) / n) / 2.0
    assert abs(v.mean()) < NSIG * se_mean, (v.mean(), se_mean)
    assert abs(v.std() - SIGMA) < NSIG * se_std, (v.std(), SIGMA, se_std)


@pytest.mark.parametrize("probe, T", [(0, T_HEAD), (1, T_PAY)], ids=["head", "payload"])
@pytest.mark.parametrize("lag", [0.1, 0.5, 1.0])
def test_autocorrelation_is_exponential(run_a, probe, T, lag):
    v = run_a[probe]
    k = round(lag * T / DELTA)
    assert abs(k * DELTA - lag * T) < 1e-12          # lags fall on samples
    n = v.size
    phi = math.exp(-DELTA / T)
    var = ((1 + phi**2) * (1 - phi**(2 * k)) / (1 - phi**2) - 2 * k * phi**(2 * k)) / n
    expected = math.exp(-lag)
    got = _acf(v, k)
    assert abs(got - expected) < NSIG * math.sqrt(var), (got, expected, math.sqrt(var))


def test_two_seeds_are_uncorrelated(run_a, run_b):
    for probe, T in ((0, T_HEAD), (1, T_PAY)):
        x, y = run_a[probe], run_b[probe]
        phi = math.exp(-DELTA / T)
        se = math.sqrt((1 + phi * phi) / (1 - phi * phi) / x.size)
        r = float(np.corrcoef(x, y)[0, 1])
        assert abs(r) < NSIG * se, (probe, r, se)
        assert not np.array_equal(x, y)


def _expected_probe_correlation(rho: float, dt: float = 0.05) -> float:
    """Stationary correlation of two AR(1) on the grid driven by rho-correlated noise."""
    ph, pp = math.exp(-dt / T_HEAD), math.exp(-dt / T_PAY)
    return rho * math.sqrt(1 - ph**2) * math.sqrt(1 - pp**2) / (1 - ph * pp)


@pytest.mark.parametrize("rho", [1.0, 0.5])
def test_probe_correlation_matches_the_documented_rule(run_a, rho):
    head, pay = run_a if rho == 1.0 else _run(seed=13, rho=rho)
    expected = _expected_probe_correlation(rho)
    # continuous-time value 2 sqrt(T1 T2)/(T1 + T2) = 0.943 for rho = 1
    assert abs(_expected_probe_correlation(1.0) - 2 * math.sqrt(T_HEAD * T_PAY)
               / (T_HEAD + T_PAY)) < 1e-4
    # conservative: the standard error of an uncorrelated pair (it shrinks as
    # the true correlation grows)
    ph, pp = math.exp(-DELTA / T_HEAD), math.exp(-DELTA / T_PAY)
    se = math.sqrt((1 + ph * pp) / (1 - ph * pp) / head.size)
    r = float(np.corrcoef(head, pay)[0, 1])
    assert abs(r - expected) < NSIG * se, (r, expected, se)
    model = WindModel(WindParameters(mean_speed=V, probe_correlation=rho), Z_HEAD, Z_PAY)
    assert model.probe_correlation == pytest.approx(expected, rel=1e-12)
