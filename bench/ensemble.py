"""Benchmark: sweeps of 150 s paper samples against a lean fmpy loop of the same steps;
kept instances (fmi2Reset / re-instantiation / new ones); the metrics observer's cost; serial
and 2-worker throughput; memory per worker. Issue 27.

Prints, from one run (the ``paper-slew-50t`` case, 150 s of simulated time at 10 ms = 15000
steps, the payload mass varied so every sample is a distinct run):

1. the **lean loop**: the two FMUs stepped by fmpy's ``FMU2Slave`` with nothing but the
   FMI calls the coupling needs (preallocated ctypes arrays, one ``fmi2SetReal``, two
   ``fmi2DoStep``, two ``fmi2GetReal`` and the wind's ``fmi2SetReal`` per step; the slew
   profile evaluated in the loop), the same parameters and steps; in a fresh process, the
   FMUs already unpacked, instantiation not counted; best of 2; beside it the same loop
   through fmpy's ``FMU2Slave.setReal/getReal`` (lists converted at every call);
2. in one process, samples run by :func:`crane_cosim.ensemble.runner.run_sample`: the
   start-up of a sample (a 1-step sample) on new instances, on kept instances renewed by
   ``fmi2Reset`` and by re-instantiation, and a 150 s sample's wall and CPU time on kept
   instances, against (1);
3. the metrics observer: the master loop of a 150 s sample with and without it, per step;
4. ``crane-cosim sweep --workers 0`` and ``--workers 2`` of ``--samples`` samples: wall
   time of the command, samples per minute, CPU of the command and its processes per
   sample; the speed-up 2 workers / serial; the max RSS of each worker after each of its
   samples (flat when nothing leaks);
5. with ``--one``: the same serial sweep on CraneWindOne.ssp (the one-FMU system);
6. with ``--envelope N``: N samples of the 1000-sample envelope (5 payloads x 8 winds x
   5 directions x 5 seeds, 60 s each) on 2 workers, and the time the 1000 would take at
   that rate.

Run: ``python bench/ensemble.py [--build DIR] [--samples 12] [--one] [--envelope 40]``.
The machine is shared: the load average is printed beside the numbers; CPU times hold
better than wall times on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from bench_common import EXE

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCENARIO = "paper-slew-50t"

_LEAN = textwrap.dedent("""
    import json, sys, time
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference
    from crane_cosim.app.wiring import RunSpec, plan_run
    from crane_cosim.engine.unpack import unpacked_fmu
    ssp, stop, scenario = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    plan = plan_run(RunSpec(scenario=scenario, ssp=ssp, stop_time=stop))
    system, h = plan.system, plan.spec.step
    (key, prof), = plan.profiles.items()
    best = {}
    for mode in ("raw", "raw", "api", "api"):
        slaves, vrs, types = {}, {}, {}
        for name, comp in system.components.items():
            d = str(unpacked_fmu(comp.fmu))
            md = read_model_description(d)
            vrs[name] = {v.name: v.valueReference for v in md.modelVariables}
            types[name] = {v.name: v.type for v in md.modelVariables}
            s = FMU2Slave(guid=md.guid, unzipDirectory=d,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            s.instantiate()
            slaves[name] = s
        for name, s in slaves.items():
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            for k, v in plan.parameters[name].items():
                vr, typ = [vrs[name][k]], types[name][k]
                if typ == "Real":
                    s.setReal(vr, [float(v)])
                elif typ == "Integer":
                    s.setInteger(vr, [int(v)])
                elif typ == "Boolean":
                    s.setBoolean(vr, [bool(v)])
                else:
                    s.setString(vr, [str(v)])
        for s in slaves.values():
            s.exitInitializationMode()
        cr, wi = slaves["crane"], slaves["wind"]
        conns = system.connections
        c_out = [vrs["crane"][c.output] for c in conns if c.source == "crane"]
        w_in = [vrs["wind"][c.input] for c in conns if c.source == "crane"]
        w_out = [vrs["wind"][c.output] for c in conns if c.source == "wind"]
        c_in = [vrs["crane"][key[1]]] + [vrs["crane"][c.input] for c in conns
                                         if c.source == "wind"]
        def arr(v):
            return (fmi2ValueReference * len(v))(*v), (fmi2Real * len(v))(), len(v)
        ci, ci_v, nci = arr(c_in); co, co_v, nco = arr(c_out)
        wii, _, nwi = arr(w_in); wo, wo_v, nwo = arr(w_out)
        f = lambda s, n: s._functions[n]
        cS, cG, cD = f(cr, "fmi2SetReal"), f(cr, "fmi2GetReal"), f(cr, "fmi2DoStep")
        wS, wG, wD = f(wi, "fmi2SetReal"), f(wi, "fmi2GetReal"), f(wi, "fmi2DoStep")
        cc, wc = cr.component, wi.component
        wG(wc, wo, nwo, wo_v)
        n = plan.n_steps
        w0, c0 = time.perf_counter(), time.process_time()
        if mode == "raw":                 # the C functions, preallocated ctypes arrays
            for k in range(n):
                t = k * h
                ci_v[0] = prof(t + h)
                ci_v[1:] = wo_v[:]
                cS(cc, ci, nci, ci_v)
                cD(cc, t, h, 1)
                wD(wc, t, h, 1)
                wG(wc, wo, nwo, wo_v)
                cG(cc, co, nco, co_v)
                wS(wc, wii, nwi, co_v)
        else:                             # fmpy's FMU2Slave methods (lists in and out)
            wv = wi.getReal(w_out)
            for k in range(n):
                t = k * h
                cr.setReal(c_in, [prof(t + h)] + wv)
                cr.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                wi.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                wv = wi.getReal(w_out)
                wi.setReal(w_in, cr.getReal(c_out))
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        for s in slaves.values():
            s.terminate(); s.freeInstance()
        if mode not in best or cpu < best[mode]["cpu"]:
            best[mode] = {"wall": wall, "cpu": cpu, "steps": n}
    print(json.dumps(best))
""")

_INPROC = textwrap.dedent("""
    import json, statistics, sys, time
    from crane_cosim.app.names import system_name
    from crane_cosim.app.wiring import Attachments, Recording, RunSpec, build_run
    from crane_cosim.ensemble.pool import prepare
    from crane_cosim.ensemble.runner import Metrics, run_sample, warm
    from crane_cosim.ensemble.spec import parse_spec
    ssp, stop, scenario, n = sys.argv[1], float(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    def spec(stop, k):
        return parse_spec({"scenario": scenario, "stop": stop, "grid": {
            "crane.payload.mass": [20000.0 + 500.0 * i for i in range(k)]}}, name="b")
    out = {}
    short = prepare(spec(0.05, 6), ssp)
    root = short.system.root
    for how in (None, "reset", "reinstantiate"):
        cpu, wall = [], []
        for s in short.samples:
            w0, c0 = time.perf_counter(), time.process_time()
            run_sample(s, root, reuse=how)
            wall.append(time.perf_counter() - w0); cpu.append(time.process_time() - c0)
        # the first of a kept pool makes the instances: the later ones are what repeats
        k = 0 if how is None else 1
        out[f"startup_{how}"] = {"wall": statistics.median(wall[k:]),
                                 "cpu": statistics.median(cpu[k:])}
    long = prepare(spec(stop, n), ssp)
    cpu, wall = [], []
    for s in long.samples:
        w0, c0 = time.perf_counter(), time.process_time()
        r = run_sample(s, root, reuse="reset")
        assert not r["refused"], r["reason"]
        wall.append(time.perf_counter() - w0); cpu.append(time.process_time() - c0)
    out["sample"] = {"wall": statistics.median(wall[1:]), "cpu": statistics.median(cpu[1:]),
                     "n": len(cpu) - 1}
    # the master loop of one sample with and without the metrics observer: the two runs
    # side by side, alternating in chunks of 250 steps (the load of a shared machine
    # shifts from second to second); per configuration the fastest chunk, and the median
    # of the paired differences
    system, pool = warm(root, "reset")
    cols = [system_name(c, system.components) for c in Metrics.COLUMNS]
    runs = {}
    for what in ("bare", "metrics"):
        obs = [(Metrics(0.01), cols, 1)] if what == "metrics" else []
        w = build_run(RunSpec(scenario=scenario, ssp=system, stop_time=stop),
                      Recording(out_dir=None, memory=False, progress=False),
                      Attachments(observers=obs, instances=pool))
        w.execution.initialize()
        runs[what] = w
    loops = {"bare": [], "metrics": []}
    chunk = 250
    for j in range(1, runs["bare"].plan.n_steps // chunk + 1):
        for what, w in runs.items():
            c0 = time.process_time()
            w.execution.simulate_until(j * chunk * 0.01)
            loops[what].append((time.process_time() - c0) / chunk)
    for w in runs.values():
        w.execution.close()
    diffs = sorted(m - b for b, m in zip(loops["bare"], loops["metrics"]))
    out["loop_diff"] = diffs[len(diffs) // 2]
    out["loop"] = {k: min(v) for k, v in loops.items()}
    print(json.dumps(out))
""")


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _json_run(code: str, *args) -> dict:
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                       text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-3000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def sweep(spec: Path, out: Path, ssp: Path, workers: int) -> tuple[float, float, list]:
    """(wall, CPU of the command and all its processes, journal rows)."""
    c = _children_cpu()
    t = time.perf_counter()
    subprocess.run([*EXE, "sweep", str(spec), "--out", str(out), "--ssp", str(ssp),
                    "--workers", str(workers), "--no-progress"], check=True,
                   capture_output=True, timeout=7200)
    wall, cpu = time.perf_counter() - t, _children_cpu() - c
    rows = [json.loads(x) for x in (out / "samples.journal.jsonl").read_text().splitlines()]
    return wall, cpu, rows


def ok(cond: bool) -> str:
    return "met" if cond else "NOT met"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", type=Path, help="a build folder (CraneWind.ssp, "
                    "CraneWindOne.ssp); default the one crane-cosim run uses")
    ap.add_argument("--samples", type=int, default=12, help="samples per sweep")
    ap.add_argument("--stop", type=float, default=150.0)
    ap.add_argument("--one", action="store_true", help="also sweep CraneWindOne.ssp")
    ap.add_argument("--envelope", type=int, default=0, metavar="N",
                    help="run N samples of the 1000-sample envelope on 2 workers")
    a = ap.parse_args()
    if a.build is None:
        from crane_cosim.app.run import default_ssp

        a.build = default_ssp().parent
    ssp = a.build / "CraneWind.ssp"
    print(f"[{load()}] on {os.cpu_count()} cores; {SCENARIO}, {a.stop:g} s samples "
          f"({round(a.stop / 0.01)} steps of 10 ms); build {a.build}")

    leans = _json_run(_LEAN, ssp, a.stop, SCENARIO)
    lean, api = leans["raw"], leans["api"]
    print(f"1. lean two-FMU fmpy loop, {lean['steps']} steps (best of 2): the C functions "
          f"with preallocated arrays {lean['wall']:.3f} s wall, {lean['cpu']:.3f} s CPU "
          f"({lean['cpu'] / lean['steps'] * 1e6:.1f} us CPU a step); FMU2Slave's "
          f"setReal/getReal {api['wall']:.3f} s wall, {api['cpu']:.3f} s CPU "
          f"({api['cpu'] / api['steps'] * 1e6:.1f} us a step). The first is the baseline "
          f"below  [{load()}]")

    inp = _json_run(_INPROC, ssp, a.stop, SCENARIO, min(a.samples, 6) + 1)
    print("2. one process, run_sample:")
    for how, label in (("None", "new instances, SSP loaded (reuse=None)"),
                       ("reset", "kept instances, fmi2Reset"),
                       ("reinstantiate", "kept instances, re-instantiated")):
        s = inp[f"startup_{how}"]
        print(f"   start-up of a sample, {label:40} {s['wall'] * 1e3:7.1f} ms wall "
              f"{s['cpu'] * 1e3:7.1f} ms CPU")
    s = inp["sample"]
    print(f"   {a.stop:g} s sample on kept instances (median of {s['n']}): {s['wall']:.3f} s "
          f"wall, {s['cpu']:.3f} s CPU = {s['cpu'] / lean['cpu']:.2f}x the lean loop's CPU "
          f"(target <= 1.15: {ok(s['cpu'] / lean['cpu'] <= 1.15)}); wall "
          f"{s['wall'] / lean['wall']:.2f}x its wall  [{load()}]")
    lp = inp["loop"]
    extra = inp["loop_diff"]
    print(f"3. master loop a step (fastest of 60 chunks of 250 steps): "
          f"{lp['bare'] * 1e6:.1f} us CPU bare, {lp['metrics'] * 1e6:.1f} us with the "
          f"metrics observer; median paired difference {extra * 1e6:+.1f} us = "
          f"{100 * extra / lp['bare']:+.1f} % of a step (target: a few %)")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        masses = [20000.0 + 1000.0 * i for i in range(a.samples)]
        spec = tmp / "bench.toml"
        spec.write_text(f'scenario = "{SCENARIO}"\nstop = {a.stop}\n[grid]\n'
                        f'"crane.payload.mass" = {masses}\n')
        res = {}
        systems = [("CraneWind.ssp", ssp, 0), ("CraneWind.ssp", ssp, 2)]
        if a.one:
            systems.append(("CraneWindOne.ssp", a.build / "CraneWindOne.ssp", 0))
        print(f"4. crane-cosim sweep, {a.samples} samples:")
        for name, path, workers in systems:
            wall, cpu, rows = sweep(spec, tmp / f"out-{name}-{workers}", path, workers)
            assert len(rows) == a.samples and not any(r["refused"] for r in rows)
            res[name, workers] = wall
            res[name, workers, "cpu"] = cpu / a.samples
            inner = statistics.median(r["wall_s"] for r in rows[1:] or rows)
            label = "serial (--workers 0)" if workers == 0 else f"{workers} workers"
            print(f"   {name} {label}: {wall:.2f} s = {60 * a.samples / wall:.1f} samples/min; "
                  f"{cpu / a.samples:.3f} s CPU a sample (all processes); median sample "
                  f"wall_s {inner:.3f} s = {inner / lean['wall']:.2f}x the lean loop's wall"
                  f"  [{load()}]")
            if workers:
                by_pid = {}
                for r in rows:
                    by_pid.setdefault(r["worker_pid"], []).append(r["worker_max_rss_mb"])
                for pid, rss in by_pid.items():
                    print(f"     worker {pid}: {len(rss)} samples, max RSS "
                          f"{' '.join(f'{x:.0f}' for x in rss)} MB")
        serial = res["CraneWind.ssp", 0]
        rate = 60 * a.samples / serial
        print(f"   serial throughput {rate:.1f} samples/min = {rate / 36.6:.2f}x issue 27's "
              f"36.6 (target >= 2.5x: {ok(rate >= 2.5 * 36.6)})")
        sp = serial / res["CraneWind.ssp", 2]
        print(f"   speed-up 2 workers / serial: {sp:.2f}x measured (target >= 1.85: "
              f"{ok(sp >= 1.85)}; 2 cores shared with other work: {load()}); on 2 idle "
              f"cores, from CPU a sample: "
              f"{2 * res['CraneWind.ssp', 0, 'cpu'] / res['CraneWind.ssp', 2, 'cpu']:.2f}x")
        if a.envelope:
            out = tmp / "envelope"
            w = ("--masses", "5000,10000,20000,30000,40000",
                 "--winds", "0,3,6,9,12,15,18,21",
                 "--directions", "0,45,90,135,180", "--seeds", "5")
            # N of the 1000: a prefix of the same runs (the first payloads' samples)
            cmd = [*EXE, "envelope", *w, "--workers", "2", "--out", str(out),
                   "--no-progress", "--ssp", str(ssp)]
            t = time.perf_counter()
            p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 start_new_session=True)
            journal = out / "samples.journal.jsonl"
            try:
                while p.poll() is None:
                    if journal.exists() and len(journal.read_text().splitlines()) >= a.envelope:
                        break
                    time.sleep(0.5)
            finally:
                if p.poll() is None:
                    import signal

                    os.killpg(p.pid, signal.SIGINT)
                    p.wait(120)
            wall = time.perf_counter() - t
            done = len(journal.read_text().splitlines()) if journal.exists() else 0
            print(f"6. envelope, {done} of its 1000 samples (60 s each) on 2 workers in "
                  f"{wall:.1f} s (cluster start included): 1000 would take "
                  f"{wall / max(done, 1) * 1000 / 60:.1f} min at this rate (target <= 15: "
                  f"{ok(wall / max(done, 1) * 1000 <= 900)})  [{load()}]")


if __name__ == "__main__":
    main()
