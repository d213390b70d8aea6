"""Ensemble samples on kept FMU instances (crane_cosim/engine/instances.py, ensemble/runner.py):
a sweep whose samples reuse one process's instances -- renewed by fmi2Reset or by
re-instantiation, serially, and in batches on a Dask worker -- equals, bitwise, the same
samples each run in a fresh process; a refusal mid-run does not reach the next sample. The
metrics observer's batched reduction equals a per-row reduction of every step's values;
the one-FMU system gives the two-FMU system's metrics. Real FMUs, real processes."""

from __future__ import annotations

import json
import math
import multiprocessing
import subprocess
import sys
import textwrap
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from crane_cosim.ensemble.runner import METRICS, Metrics, batch_size, run_sample  # noqa: E402
from crane_cosim.ensemble.table import read_table  # noqa: E402

from fmu_host import EXE  # noqa: E402

TIMEOUT = 240

# 12 short samples: 3 mean winds x 2 payloads x 2 seeds. The profile exponent 1 puts 60 m/s
# at the reference height far above the crane's input range at the boom head (150 m/s):
# the crane refuses the step at t = 1 s, when the wind sets in (fmi2Discard mid-run); the
# 12 m/s samples come right after those refusals, on the same instances.
SPEC = """
scenario = "paper-wind-10t"
stop = 3.0
[set]
"wind.onset.time" = 1.0
"wind.profile.exponent" = 1.0
[grid]
"wind.mean.speed" = [5.0, 60.0, 12.0]
"crane.payload.mass" = [20000.0, 30000.0]
[seeds]
count = 2
"""

# in one process: SPEC's samples on kept instances renewed by fmi2Reset, then on instances
# of their own renewed by re-instantiation; then one sample recording the metrics' columns
# at every step. Prints the rows, the pools' counters and the recorded signals.
_RUN = textwrap.dedent("""
    import json, sys
    from crane_cosim.ensemble.pool import prepare
    from crane_cosim.ensemble.runner import Metrics, run_sample, warm
    from crane_cosim.ensemble.spec import parse_spec
    prep = prepare(parse_spec(sys.argv[1]), sys.argv[2])
    out = {}
    for how in ("reset", "reinstantiate"):
        rows = [run_sample(s, prep.system.root, reuse=how) for s in prep.samples]
        pool = warm(prep.system.root, how)[1]
        out[how] = {"rows": rows, "made": pool.made, "renewed": pool.renewed}
    spec = parse_spec({"scenario": "paper-wind-10t", "stop": 4.0,
                       "set": {"wind.onset.time": 0.0}, "drives": {"slew": "paper2"},
                       "grid": {"wind.mean.speed": [14.0]}}, name="m")
    one = prepare(spec, sys.argv[2]).samples[0]
    row = run_sample(dict(one, record=Metrics.COLUMNS, output_interval=0.01),
                     prep.system.root)
    sig = row.pop("signals")
    out["recorded"] = {"row": row, "sig": {k: v.tolist() for k, v in sig.items()}}
    print(json.dumps(out))
""")


def same_metrics(a: dict, b: dict, keys=(*METRICS, "seed")) -> None:
    for k in keys:
        if k == "wall_s":
            continue
        u, v = a[k], b[k]
        if isinstance(u, float) and math.isnan(u):
            assert isinstance(v, float) and math.isnan(v), (a["sample_id"], k, u, v)
        else:
            assert u == v, (a["sample_id"], k, u, v)


@pytest.fixture(scope="module")
def fresh_rows(fmus, tmp_path_factory):
    """SPEC's samples, each in a process of its own (spawned, one sample per process)."""
    from crane_cosim.ensemble.pool import prepare
    from crane_cosim.ensemble.spec import parse_spec

    tmp = tmp_path_factory.mktemp("reuse")
    spec = tmp / "reuse.toml"
    spec.write_text(SPEC)
    prep = prepare(parse_spec(spec), fmus["SSP"])
    try:
        samples, root = prep.samples, str(prep.system.root)
    finally:
        prep.system.close()
    # a spawned interpreter per sample (max_tasks_per_child=1), nothing kept
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx, max_tasks_per_child=1) as ex:
        rows = list(ex.map(partial(run_sample, reuse=None), samples, [root] * len(samples),
                           timeout=TIMEOUT))
    assert len(rows) == 12
    return spec, samples, rows


def test_the_spec_refuses_mid_run_and_samples_follow_refusals(fresh_rows):
    _, samples, rows = fresh_rows
    refused = [r for r in rows if r["refused"]]
    assert [s["values"]["wind.mean.speed"] for s, r in zip(samples, rows) if r["refused"]] \
        == [60.0] * 4
    # refused in a step after the start (not before the run): at the wind's onset
    assert all("crane at t = 1 s" in r["reason"] and "wind.head.vel" in r["reason"]
               for r in refused), refused[0]["reason"]
    first_after = [i for i in range(1, 12) if rows[i - 1]["refused"] and not rows[i]["refused"]]
    assert first_after == [8]
    ok = [r for r in rows if not r["refused"]]
    assert all(r["max_payload_offset_m"] > 0.1 for r in ok)


@pytest.fixture(scope="module")
def kept_runs(fresh_rows, fmus):
    spec = fresh_rows[0]
    r = subprocess.run([sys.executable, "-c", _RUN, str(spec), str(fmus["SSP"])],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("how", ["reset", "reinstantiate"])
def test_kept_instances_equal_a_fresh_process_per_sample_bitwise(fresh_rows, kept_runs, how):
    spec, samples, fresh = fresh_rows
    out = kept_runs[how]
    # the two FMUs were instantiated once and renewed for each later sample
    assert (out["made"], out["renewed"]) == (2, 22)
    assert [x["sample_id"] for x in out["rows"]] == [s["id"] for s in samples]
    for a, b in zip(out["rows"], fresh):
        same_metrics(a, b, (*METRICS, "seed", "reason"))


def test_a_serial_sweep_equals_a_fresh_process_per_sample(fresh_rows, fmus, tmp_path):
    spec, samples, fresh = fresh_rows
    r = subprocess.run(EXE + ["sweep", str(spec), "--out", str(tmp_path / "out"), "--ssp",
                              str(fmus["SSP"]), "--workers", "0", "--no-progress"],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    rows = read_table(tmp_path / "out" / "samples.parquet")
    assert [x["sample_id"] for x in rows] == [s["id"] for s in samples]
    for a, b in zip(rows, fresh):
        same_metrics(a, b)


def test_batches_on_a_dask_worker_equal_a_fresh_process_per_sample(fresh_rows, fmus):
    from crane_cosim.ensemble.pool import Pool, prepare
    from crane_cosim.ensemble.spec import parse_spec

    spec, samples, fresh = fresh_rows
    prep = prepare(parse_spec(spec), fmus["SSP"])
    try:
        # one worker: 12 samples in batches of 3, the refused ones inside batches
        with Pool(prep.ssp, prep.system.root, workers=1, log=lambda m: None) as pool:
            assert [len(b) for b in pool.batches(prep.samples)] == [3, 3, 3, 3]
            rows = pool.evaluate(prep.samples)
    finally:
        prep.system.close()
    assert len({r["worker_pid"] for r in rows}) == 1
    for a, b in zip(rows, fresh):
        same_metrics(a, b)


def test_batch_size_follows_the_steps_and_keeps_every_worker_busy():
    def samples(n, stop):
        return [{"stop": stop, "step": 0.01}] * n

    assert batch_size(samples(1000, 150.0), 2) == 1           # 15000 steps: one a task
    assert batch_size(samples(1000, 5.0), 2) == 40            # 500 steps: 20000 a task
    assert batch_size(samples(40, 5.0), 2) == 5               # 4 tasks a worker at least
    assert batch_size(samples(3, 1.0), 8) == 1
    assert batch_size([], 2) == 1


def test_metrics_equal_a_row_by_row_reduction_of_every_step(kept_runs):
    """The buffered numpy reduction against plain Python over every step's recorded values
    (bitwise), on a run that slews and carries wind."""
    row, sig = kept_runs["recorded"]["row"], kept_runs["recorded"]["sig"]
    assert len(sig["time"]) == 401                        # every step and the start
    cols = [sig[c] for c in Metrics.COLUMNS]
    sx, sy, off, ten, dx, dy, dz, tq = cols
    ref = {"peak_swing_x_deg": math.degrees(max(abs(v) for v in sx)),
           "peak_swing_y_deg": math.degrees(max(abs(v) for v in sy)),
           "max_payload_offset_m": max(abs(v) for v in off),
           "max_rope_tension_N": max(ten), "min_rope_tension_N": min(ten),
           "slack_time_s": sum(1 for v in ten[1:] if v <= 0.0) * 0.01,
           "max_boom_head_deflection_m": max(math.sqrt(x * x + y * y + z * z)
                                             for x, y, z in zip(dx, dy, dz)),
           "max_slew_torque_Nm": max(abs(v) for v in tq)}
    assert row["peak_swing_y_deg"] > 0.1 and row["max_slew_torque_Nm"] > 1e5
    for k, v in ref.items():
        assert row[k] == v, (k, row[k], v)


def test_metrics_keep_a_nan_and_count_slack_per_step():
    m = Metrics(0.5)
    m.BATCH = 3                                          # reductions inside the run too
    m.start([])
    rows = [[0.1, 0.2, 0.3, 5.0, 1.0, 2.0, 2.0, -7.0],    # the start: slack not counted
            [0.4, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0, 1.0],    # slack
            [-0.5, 0.1, 0.2, -1.0, 0.0, 0.0, 0.0, 1.0],   # slack
            [0.2, 0.1, 0.2, 4.0, 0.0, 0.0, 0.0, 1.0],
            [0.2, float("nan"), 0.2, 4.0, 0.0, 0.0, 0.0, 1.0],
            [0.2, 9.0, 0.2, 4.0, 0.0, 0.0, 0.0, 1.0]]
    for r in rows:
        m.sample(0.0, r)
    v = m.values()
    assert v["peak_swing_x_deg"] == math.degrees(0.5)
    assert math.isnan(v["peak_swing_y_deg"])             # a NaN stays, whatever follows
    assert v["max_rope_tension_N"] == 5.0 and v["min_rope_tension_N"] == -1.0
    assert v["slack_time_s"] == 1.0                       # two steps of 0.5 s
    assert v["max_boom_head_deflection_m"] == 3.0 and v["max_slew_torque_Nm"] == 7.0
    empty = Metrics(0.01).values()
    assert all(math.isnan(x) for x in empty.values())


def test_the_one_fmu_system_gives_the_two_fmu_metrics(fresh_rows, fmus, tmp_path):
    """SPEC on CraneWindOne.ssp (CraneWind.fmu at its 10 ms coupling step): the metrics of
    CraneWind.ssp, bitwise, for every sample the two-FMU system does not refuse (the ids
    differ: they name the FMUs). Inside CraneWind.fmu the wind reaches the crane without
    crossing an FMU input, so the 60 m/s wind is not refused at the crane's input range
    there: those samples run on until the model refuses them itself, a little later."""
    spec, samples, two = fresh_rows
    out = tmp_path / "one"
    r = subprocess.run(EXE + ["sweep", str(spec), "--out", str(out), "--ssp",
                              str(fmus["SSP1"]), "--workers", "0", "--no-progress"],
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 0, r.stderr
    one = read_table(out / "samples.parquet")
    assert len(one) == 12
    assert {r["sample_id"] for r in two}.isdisjoint(r["sample_id"] for r in one)
    assert list(one[0])[1:4] == ["wind.mean.speed", "crane.payload.mass", "seed"]
    compared = 0
    for s, a, b in zip(samples, two, one):
        assert (b["wind.mean.speed"], b["crane.payload.mass"]) == \
            (s["values"]["wind.mean.speed"], s["values"]["crane.payload.mass"])
        if a["refused"]:
            # refused later, by the model's validity (the boom head's deflection)
            assert b["refused"] and "exceeds" in b["reason"], b["reason"]
            assert b["reason"].startswith(("cranewind at t = 1.3", "cranewind at t = 1.4"))
            continue
        same_metrics(a, b)
        compared += 1
    assert compared == 8
