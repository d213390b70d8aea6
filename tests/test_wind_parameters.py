"""Wind parameters: metadata, validation that names every problem, pressure helper."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wind_fmu import PAPER_DIRECTION, WindModel, WindParameters, parameter_info, wind_pressure
from wind_fmu.noise import BLOCK_SIZE, normal_block, stream_key

FMU_CONTRACT = {"mean.speed", "mean.direction", "reference.height", "profile.exponent",
                "turbulence.intensity", "seed", "onset.time", "onset.ramp"}


def test_every_field_is_documented_and_the_fmu_names_are_the_contract():
    infos = parameter_info()
    assert [i.name for i in infos] == [f.name for f in dataclasses.fields(WindParameters)]
    for i in infos:
        assert i.unit and i.description and i.source, i.name
        assert i.low is not None and i.high is not None and i.low < i.high, i.name
        default = getattr(WindParameters(), i.name)
        assert i.low <= default <= i.high, i.name
    # the contract names plus three settings the FMU exposes beyond the contract
    assert {i.fmu_name for i in infos} == FMU_CONTRACT | {
        "height.min", "turbulence.probe_correlation", "turbulence.grid_step"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        WindParameters().mean_speed = 1.0


def test_defaults_are_no_wind_and_the_paper_case_differs_only_in_speed():
    d = WindParameters().check()
    assert d.mean_speed == 0.0
    assert d.mean_direction == PAPER_DIRECTION == math.radians(30.0)
    assert d.onset_time == 100.0 and d.onset_ramp == 0.0 and d.profile_exponent == 0.0
    paper = WindParameters.paper_case().check()
    assert paper == d.replace(mean_speed=9.35)
    got = WindParameters.from_fmu({"mean.speed": 9.35, "seed": 3,
                                   "turbulence.intensity": 0.1})
    assert (got.mean_speed, got.seed, got.turbulence_intensity) == (9.35, 3, 0.1)
    with pytest.raises(KeyError, match="unknown wind parameter.*wind.speed"):
        WindParameters.from_fmu({"wind.speed": 1.0})


def test_validate_lists_every_problem_with_name_and_value():
    bad = WindParameters(mean_speed=-1.0, turbulence_intensity=-0.1, reference_height=0.0,
                         mean_direction=float("nan"), seed=-3, onset_ramp=math.inf,
                         profile_exponent="steep")
    problems = bad.problems()
    assert len(problems) == 7
    with pytest.raises(ValueError) as exc:
        WindModel(bad)
    msg = str(exc.value)
    for text in ("mean_speed (mean.speed) = -1.0 m/s is outside the valid range [0, 100]",
                 "turbulence_intensity (turbulence.intensity) = -0.1 1 is outside",
                 "reference_height (reference.height) = 0.0 m is outside the valid "
                 "range (0, 1000]",
                 "mean_direction (mean.direction) = nan is not a finite number",
                 "seed = -3 1 is outside the valid range [0, 2.14748e+09]",
                 "onset_ramp (onset.ramp) = inf is not a finite number",
                 "profile_exponent (profile.exponent) = 'steep' is not a number"):
        assert text in msg, (text, msg)


@pytest.mark.parametrize("changes, text", [
    (dict(mean_direction=30.0), "mean_direction (mean.direction) = 30.0 rad is outside"),
    (dict(seed=1.5), "seed = 1.5 must be an integer"),
    (dict(seed=True), "seed = True must be an integer, not a bool"),
    (dict(seed=2**31), "seed = 2147483648 1 is outside"),
    (dict(min_height=0.0), "min_height (height.min) = 0.0 m is outside the valid range (0, 100]"),
    (dict(probe_correlation=1.5),
     "probe_correlation (turbulence.probe_correlation) = 1.5 1 is outside"),
    (dict(grid_step=0.0), "grid_step (turbulence.grid_step) = 0.0 s is outside"),
    (dict(turbulence_intensity=float("nan")), "turbulence_intensity "
     "(turbulence.intensity) = nan is not a finite number"),
])
def test_single_bad_values_are_refused(changes, text):
    with pytest.raises(ValueError, match="invalid wind parameter") as exc:
        WindParameters(**changes).check()
    assert text in str(exc.value)
    assert len(WindParameters(**changes).problems()) == 1


def test_numpy_integer_seed_is_accepted():
    WindParameters(seed=np.int32(5)).check()
    assert WindModel(WindParameters(seed=np.int64(5), mean_speed=9.35, onset_time=0.0)
                     ).advance(1.0) == WindModel(WindParameters(
                         seed=5, mean_speed=9.35, onset_time=0.0)).advance(1.0)


def test_gbt3811_pressure():
    assert wind_pressure(10.0) == 62.5                     # 0.625 v^2
    assert wind_pressure(-10.0, air_density=1.225) == pytest.approx(61.25, rel=1e-15)
    arr = wind_pressure(np.array([[0.0, 2.0], [4.0, 9.35]]))
    assert np.allclose(arr, 0.625 * np.array([[0.0, 4.0], [16.0, 9.35**2]]), rtol=1e-15)
    with pytest.raises(ValueError, match=r"wind speed = nan m/s is not a finite number"):
        wind_pressure(float("nan"))
    with pytest.raises(ValueError, match=r"wind speed = inf m/s \(at index \(1,\)\)"):
        wind_pressure(np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match=r"air density = -1.0 kg/m\^3 must be >= 0"):
        wind_pressure(5.0, air_density=-1.0)


def test_noise_blocks_are_regenerable_standard_normal_and_distinct():
    k0, k1 = stream_key(1, 0), stream_key(1, 1)
    a = np.asarray(normal_block(k0, 3))                     # a list of floats
    assert np.array_equal(a, normal_block(k0, 3))          # regenerable
    assert a.shape == (BLOCK_SIZE,) and np.all(np.isfinite(a))
    others = [np.asarray(normal_block(k0, 4)), np.asarray(normal_block(k1, 3)),
              np.asarray(normal_block(stream_key(2, 0), 3))]
    big = np.concatenate([a, *others])
    n = big.size
    assert abs(big.mean()) < 4 / math.sqrt(n)
    assert abs(big.var() - 1.0) < 4 * math.sqrt(2 / n)
    for o in others:                                        # independent blocks
        assert abs(np.corrcoef(a, o)[0, 1]) < 4 / math.sqrt(BLOCK_SIZE)
    with pytest.raises(ValueError, match="block index must be >= 0, got -1"):
        normal_block(k0, -1)
