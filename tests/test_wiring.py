"""The one way to wire a run (crane_cosim.app.wiring): resolution refuses what cannot run
before anything is instantiated, and run() is a thin wrapper over the builder."""

import numpy as np
import pytest

from crane_cosim.app.wiring import Attachments, Recording, RunSpec, build_run, plan_run


@pytest.mark.parametrize("spec, error, message", [
    (RunSpec(stop_time=1.005), ValueError, "whole number of steps"),
    (RunSpec(output_interval=0.015), ValueError, "output interval"),
    (RunSpec(drives={"crane.payload.mass": "0.1"}), KeyError, "not an input"),
    (RunSpec(overrides={"crane.slew.rate.cmd": 1.0}), KeyError, "not a parameter"),
    (RunSpec(overrides={"crane.no.such": 1.0}), KeyError, "not a parameter"),
    (RunSpec(parameter_set="nope"), KeyError, "unknown parameter set"),
])
def test_resolution_refuses_what_cannot_run(fmus, spec, error, message):
    spec.ssp = fmus["SSP"]
    with pytest.raises(error, match=message):
        plan_run(spec)


def test_the_plan_resolves_parameters_and_drives(fmus):
    plan = plan_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=2.0, seed=7,
                            overrides={"crane.payload.mass": 2e4}))
    try:
        assert plan.parameter_set == "paper-slew-50t" and plan.n_steps == 200
        assert plan.parameters["crane"]["payload.mass"] == 2e4
        assert plan.parameters["wind"]["seed"] == 7
        assert list(plan.profiles) == [("crane", "slew.rate.cmd")] and plan.look_ahead
        assert plan.end_time == pytest.approx(plan.start_time + 2.0)
    finally:
        plan.close()


def test_run_is_the_builder_with_keywords(fmus, tmp_path):
    from crane_cosim import run

    seen = []
    res = run("paper-slew-50t", ssp=fmus["SSP"], stop_time=3.0, out_dir=tmp_path / "a",
              progress=False, hooks=[lambda ex: seen.append(ex.step_count)])
    w = build_run(RunSpec("paper-slew-50t", ssp=fmus["SSP"], stop_time=3.0),
                  Recording(out_dir=tmp_path / "b", progress=False), Attachments())
    assert w.execution.manipulators and w.columns == res.columns
    direct = w.execute()
    assert seen == list(range(1, 301)) and direct.steps == res.steps == 300
    for k in res.data:
        np.testing.assert_array_equal(res.data[k], direct.data[k])
    assert res.csv.read_bytes() == direct.csv.read_bytes()
