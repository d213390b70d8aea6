"""The execution core (crane_cosim.engine.Execution) driven from a script: observers,
manipulators (sources, input and output filters), per-step hooks, simulate_until, state
save/restore of the whole system, close; with Python slaves and with the real FMUs."""

import math
import pickle

import numpy as np
import pytest

from crane_cosim.engine import (
    Connection,
    Execution,
    InputProfiles,
    MemoryRecorder,
    PythonSlave,
    SlaveError,
)

# --- a small system of Python slaves --------------------------------------------------------

def pair():
    """a integrates its input u (y' = u, explicit Euler), b doubles: y -> x, z = 2 x."""
    state = {"y": 0.0}

    def step_a(t, h, u):
        state["y"] += h * u["u"]
        return {"y": state["y"]}

    a = PythonSlave("a", {"u": 0.0}, {"y": 0.0}, step_a)
    b = PythonSlave("b", {"x": 0.0}, {"z": 0.0}, lambda t, h, u: {"z": 2.0 * u["x"]},
                    outputs0=lambda u, p: {"z": 2.0 * u["x"]})
    return {"a": a, "b": b}, [Connection("a", "y", "b", "x")]


class Recorder:
    """An observer of the script's own."""

    def __init__(self):
        self.started, self.rows, self.finished = None, [], 0

    def start(self, columns):
        self.started = list(columns)

    def sample(self, t, row):
        self.rows.append((t, *row))

    def finish(self):
        self.finished += 1


class Ramp:
    """A source manipulator of the script's own: u = t (at the step start)."""

    def inputs(self):
        return [("a", "u")]

    def values(self, t, h):
        return [t]


def test_a_scripts_observer_manipulator_and_hook_run_once_per_step():
    slaves, conns = pair()
    ex = Execution(slaves, conns, step=0.5)
    rec, calls = Recorder(), []
    ex.add_observer(rec, ["a.y", "b.z"])
    ex.add_manipulator(Ramp())
    ex.add_step_hook(lambda e: calls.append(e.time))
    with ex:
        assert ex.simulate_until(2.0) == 2.0
    assert calls == [0.5, 1.0, 1.5, 2.0]                       # once per step, after it
    assert rec.started == ["a.y", "b.z"] and rec.finished == 1
    # y_k+1 = y_k + h t_k (Euler of y' = t): 0, 0, .25, .75, 1.5
    ys = [r[1] for r in rec.rows]
    assert ys == pytest.approx([0.0, 0.0, 0.25, 0.75, 1.5])
    zs = [r[2] for r in rec.rows]                      # Jacobi: b steps with y from t_k
    assert zs[1:] == pytest.approx([2 * y for y in ys[:-1]])
    assert [r[0] for r in rec.rows] == [0.0, 0.5, 1.0, 1.5, 2.0]


def test_a_hook_returning_false_ends_simulate_until_and_time_comes_from_the_step_count():
    slaves, conns = pair()
    ex = Execution(slaves, conns, step=0.1)
    ex.add_step_hook(lambda e: e.step_count != 3)
    with ex:
        assert ex.simulate_until(1.0) == pytest.approx(0.3)
        assert ex.step_count == 3
        assert ex.simulate_until(0.7) == 0.1 * 7                # t0 + k h, not a sum
        assert ex.steps_until(0.7) == 0


def test_filters_change_what_the_system_sees_not_the_slaves_own_value():
    slaves, conns = pair()

    class Clamp:                                    # input filter: |u| <= 0.4
        def input_filters(self):
            return [("a", "u")]

        def filter_inputs(self, t, h, values):
            return [max(-0.4, min(0.4, v)) for v in values]

    class Offset:                                   # output filter on a.y: +10
        def output_filters(self):
            return [("a", "y")]

        def filter_outputs(self, t, values):
            return [v + 10.0 for v in values]

    ex = Execution(slaves, conns, step=0.5)
    rec = MemoryRecorder()
    ex.add_observer(rec, ["a.y", "b.x", "a.u"])
    ex.add_manipulator(Ramp())
    ex.add_manipulator(Clamp())
    ex.add_manipulator(Offset())
    with ex:
        ex.simulate_until(2.0)
        own_y = slaves["a"].get_reals(["y"])[0]
    d = rec.arrays()
    # u = min(t, 0.4) at t = 0, .5, 1, 1.5 -> y = 0, 0, .2, .4, .6 (own value)
    assert own_y == pytest.approx(0.6)
    assert d["a.y"] == pytest.approx(np.array([0.0, 0.0, 0.2, 0.4, 0.6]) + 10.0)  # seen
    assert d["b.x"][1:] == pytest.approx(d["a.y"][:-1])  # b steps with the filtered value
    assert np.all(d["a.u"] <= 0.4)


def test_simulate_until_twice_gives_the_rows_of_one_call(fmus):
    def rows(splits):
        with Execution.from_ssp(fmus["SSP"], parameter_set="paper-slew-10t") as ex:
            rec = MemoryRecorder()
            ex.add_observer(rec, ["crane.payload.swing.y", "crane.slew.angle",
                                  "wind.head.speed"], every=5)
            ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"):
                                              lambda t: 0.05 if t > 0.5 else 0.0}))
            for t in splits:
                ex.simulate_until(t)
            return rec.arrays()

    one, two = rows([3.0]), rows([1.37, 3.0])
    assert len(one["time"]) == 61
    for k in one:
        np.testing.assert_array_equal(one[k], two[k])
    assert np.max(np.abs(one["crane.payload.swing.y"])) > 1e-4      # it moved


def test_state_of_the_whole_system_restores_bitwise_also_into_a_fresh_execution(fmus):
    over = {"wind.onset.time": 0.0, "wind.turbulence.intensity": 0.2}
    probe = {"crane": ["payload.swing.x", "payload.swing.y", "rope.tension"],
             "wind": ["head.speed"]}

    def make(log):
        ex = Execution.from_ssp(fmus["SSP"], parameter_set="paper-wind-10t", overrides=over)
        ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"): lambda t: 0.03}))
        refs = {s: ex.slaves[s].refs(v) for s, v in probe.items()}
        ex.add_step_hook(lambda e: log.append(
            (e.time, *[v for s, r in refs.items() for v in e.slaves[s].get_reals(r)])))
        return ex

    first = []
    with make(first) as ex:
        ex.simulate_until(1.0)
        snap = ex.save_state()
        blob = pickle.dumps((snap.time, snap.algorithm, ex.serialize_state(snap),
                             snap.manipulators))
        ex.simulate_until(2.0)
        ex.restore_state(snap)
        assert ex.time == 1.0 and ex.step_count == 100
        ex.simulate_until(2.0)
        ex.free_state(snap)
    assert len(first) == 300 and first[200:] == first[100:200]
    fresh_log = []
    with make(fresh_log) as fresh:                   # a fresh execution, through bytes
        fresh.initialize()
        t, alg, slaves, mans = pickle.loads(blob)
        fresh.restore_state(fresh.deserialize_state(t, alg, slaves, mans))
        fresh.simulate_until(2.0)
    assert fresh_log == first[100:200]
    speeds = [r[4] for r in first[:200]]
    assert max(speeds) - min(speeds) > 0.01          # turbulence was on


def test_a_refusal_raises_a_named_error_and_close_still_frees(fmus):
    ex = Execution.from_ssp(fmus["SSP"], parameter_set="paper-slew-50t")
    ex.add_manipulator(InputProfiles({("crane", "slew.rate.cmd"):
                                      lambda t: math.nan if t > 0.2 else 0.0}))
    with pytest.raises(SlaveError) as e:
        with ex:
            ex.simulate_until(1.0)
    assert e.value.component == "crane" and e.value.status == "discard"
    assert e.value.time == pytest.approx(0.21, abs=0.011)
    err = pickle.loads(pickle.dumps(e.value))                    # gathers across processes
    assert (err.component, err.time, err.status, err.message) == \
        (e.value.component, e.value.time, e.value.status, e.value.message)
    with pytest.raises(RuntimeError, match="closed"):
        ex.step()
    ex.close()                                                   # twice is fine


def test_misuse_is_refused_with_a_message():
    slaves, conns = pair()
    with pytest.raises(ValueError, match="finite number > 0"):
        Execution(slaves, conns, step=0.0)
    ex = Execution(slaves, conns, step=0.1)
    with pytest.raises(ValueError, match="component.variable"):
        ex.add_observer(Recorder(), ["ay"])
    with pytest.raises(KeyError, match="valid"):
        ex.add_observer(Recorder(), ["c.y"])
    ex.initialize()
    with pytest.raises(RuntimeError, match="before the execution is initialized"):
        ex.add_manipulator(Ramp())
    with pytest.raises(ValueError, match="finite"):
        ex.simulate_until(math.inf)
    ex.close()


def test_the_docs_scripting_example_runs(fmus):
    """The example of docs/master.md, section Scripting the execution core, runs as shown."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "master.md").read_text()
    block = re.search(r"## Scripting the execution core.*?```python\n(.*?)```", page,
                      re.S).group(1)
    assert len(block.strip().splitlines()) <= 14
    code = block.replace("default_ssp()", repr(str(fmus["SSP"]))) + \
        "\nimport numpy as np\nassert len(swing) == 2401 and np.abs(swing).max() > 1e-3\n" \
        "print('ok')\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_each_components_messages_reach_its_own_error(fmus):
    """fmpy's logger proxy is process-wide; the master routes every message to the slave
    whose FMU logged it, so a refusal by the wind names the wind and quotes its reason."""
    ex = Execution.from_ssp(fmus["SSP"], parameter_set="paper-wind-10t",
                            overrides={"wind.mean.speed": -3.0})
    with pytest.raises(SlaveError) as e:
        with ex:
            ex.initialize()
    assert e.value.component == "wind"
    assert "mean_speed" in e.value.message or "mean.speed" in e.value.message
    assert "logged no reason" not in e.value.message
    assert not [m for _, _, m in ex.slaves["crane"].messages if "mean" in m]


def test_a_closed_execution_refuses_to_run(fmus):
    ex = Execution.from_ssp(fmus["SSP"], parameter_set="paper-slew-50t")
    ex.simulate_until(0.1)
    ex.close()
    for call in (ex.step, lambda: ex.simulate_until(1.0), ex.initialize):
        with pytest.raises(RuntimeError, match="closed"):
            call()


# --- the engine's declared capabilities -----------------------------------------------------

def test_the_system_answers_which_variables_it_has_once_for_every_caller(fmus):
    from crane_cosim.engine import load_system
    from crane_cosim.faults import system_interface
    from crane_cosim.hil.bench import signal_table

    system = load_system(fmus["SSP"])
    try:
        variables = system.variables()
        swing = variables["crane.payload.swing.y"]
        assert (swing.component, swing.name, swing.causality, swing.type, swing.unit) == \
            ("crane", "payload.swing.y", "output", "Real", "rad")
        assert swing.qualified == "crane.payload.swing.y" and swing.description
        assert system.connected_inputs() == {f"{c.target}.{c.input}"
                                             for c in system.connections}
        assert all(variables[n].causality == "input" for n in system.connected_inputs())
        table, connected = signal_table(system)                 # the bench's view
        assert connected == system.connected_inputs()
        assert {n for n in table if not n.startswith("bench.")} == \
            {n for n, v in variables.items() if v.type == "Real"}
    finally:
        system.close()
    faults_vars, faults_connected = system_interface(fmus["SSP"])  # the faults' view
    assert faults_vars == {n: (v.causality, v.type) for n, v in variables.items()}
    assert faults_connected == connected
    with Execution.from_ssp(fmus["SSP"], parameter_set="paper-slew-50t") as ex:
        assert ex.variables() == faults_vars                     # the instantiated slaves'
        assert ex.connected_inputs() == connected
        assert ex.connections == system.connections and ex.manipulators == []


def timed():
    """A slave whose state is all in the slave (what save/restore keeps): y = t + h + u."""
    return {"a": PythonSlave("a", {"u": 0.0}, {"y": 0.0},
                             lambda t, h, u: {"y": t + h + u["u"]})}, []


def test_observers_hear_restored_after_restore_state():
    class Listener(Recorder):
        def __init__(self):
            super().__init__()
            self.restores = []

        def restored(self, t):
            self.restores.append(t)

    slaves, conns = timed()
    ex = Execution(slaves, conns, step=0.5)
    heard, mem, plain = Listener(), MemoryRecorder(), Recorder()
    for obs in (heard, mem, plain):
        ex.add_observer(obs, ["a.y"])
    ex.add_manipulator(Ramp())
    with ex:
        ex.simulate_until(1.0)
        snap = ex.save_state()
        blob = {n: s.serialize_state(snap.slaves[n]) for n, s in slaves.items()}
        ex.simulate_until(2.0)
        ex.restore_state(snap)
        assert heard.restores == [1.0] and ex.time == 1.0
        ex.simulate_until(2.0)
    # a recorder keeps every sample it was given (the README's example relies on it)
    assert list(mem.arrays()["time"]) == [0.0, 0.5, 1.0, 1.5, 2.0, 1.5, 2.0]
    assert [r[0] for r in plain.rows] == [0.0, 0.5, 1.0, 1.5, 2.0, 1.5, 2.0]
    assert heard.rows == plain.rows
    assert plain.rows[5:] == plain.rows[3:5]                  # the same future again

    # a fresh execution put into a saved state (a resumed run): the observers start at the
    # restore, hear it, and see no sample of the start or of the restored time
    slaves2, conns2 = timed()
    fresh = Execution(slaves2, conns2, step=0.5)
    late = Listener()
    fresh.add_observer(late, ["a.y"])
    fresh.add_manipulator(Ramp())
    with fresh:
        fresh.restore_state(fresh.deserialize_state(snap.time, snap.algorithm, blob,
                                                    snap.manipulators))
        assert late.started == ["a.y"] and late.rows == [] and late.restores == [1.0]
        fresh.simulate_until(2.0)
    assert late.rows == plain.rows[3:5]


def test_stop_ends_simulate_until_at_the_next_step_from_a_hook():
    slaves, conns = pair()
    ex = Execution(slaves, conns, step=0.1)
    ex.add_step_hook(lambda e: e.stop() if e.step_count == 3 else None)
    with ex:
        assert ex.simulate_until(1.0) == pytest.approx(0.3)
        assert ex.simulate_until(0.5) == pytest.approx(0.5)       # the stop was consumed
        ex.stop()                                  # asked between runs: the next ends at once
        assert ex.simulate_until(1.0) == pytest.approx(0.5)
        assert ex.simulate_until(1.0) == pytest.approx(1.0)


def test_stop_from_another_thread_ends_a_paced_run():
    import threading
    import time

    class Sleepy:                                    # a clock of the script's own: 1 ms a step
        def start(self, t0, step):
            pass

        def wait(self, k):
            time.sleep(0.001)

    for clock in (Sleepy(), None):                  # paced, and the plain loop
        slaves, conns = pair()
        if clock is None:
            slaves["a"]._step = _slow(slaves["a"]._step)
        ex = Execution(slaves, conns, step=0.01, clock=clock)
        with ex:
            threading.Timer(0.1, ex.stop).start()
            t = ex.simulate_until(1e5)
        assert 0.0 < t < 100.0 and ex.step_count == round(t / 0.01)


def _slow(step):
    import time

    def slow(t, h, u):
        time.sleep(0.001)
        return step(t, h, u)
    return slow


def test_an_injected_algorithm_runs_the_execution():
    from crane_cosim.engine import FixedStepJacobi

    class Counting(FixedStepJacobi):
        steps = 0

        def step(self):
            Counting.steps += 1
            return super().step()

    def rows(algorithm):
        slaves, conns = pair()
        ex = Execution(slaves, conns, step=0.5, algorithm=algorithm)
        rec = Recorder()
        ex.add_observer(rec, ["a.y", "b.z"])
        ex.add_manipulator(Ramp())
        with ex:
            ex.simulate_until(2.0)
        return ex, rec.rows

    ex, counted = rows(Counting)                      # a factory (the class)
    assert Counting.steps == 4 and isinstance(ex.algorithm, Counting)
    assert counted == rows(None)[1]                    # FixedStepJacobi, the default
    slaves, conns = pair()
    made = Counting(slaves, conns, 0.25)               # an object made for these slaves
    ex = Execution(slaves, conns, step=0.25, algorithm=made)
    with ex:
        ex.simulate_until(1.0)
    assert ex.algorithm is made and Counting.steps == 8 and ex.time == 1.0
    with pytest.raises(TypeError, match="not an Algorithm"):
        Execution(*pair(), step=0.5, algorithm=lambda *a: object())


def test_a_manipulator_or_clock_that_declares_a_capability_wrongly_is_refused():
    class HalfSource:                                # inputs without values
        def inputs(self):
            return [("a", "u")]

    class BadFilter:                                 # filter_inputs is not callable
        filter_inputs = 0.4

        def input_filters(self):
            return [("a", "u")]

    class HalfState(Ramp):                           # a source with get_state, no set_state
        def get_state(self):
            return {}

    class Nothing:
        pass

    ex = Execution(*pair(), step=0.5)
    for bad, message in ((HalfSource(), "source capability wrongly .*no values"),
                         (BadFilter(), "input filter capability wrongly .*not callable"),
                         (HalfState(), "state capability wrongly .*no set_state"),
                         (Nothing(), "not a manipulator")):
        with pytest.raises(TypeError, match=message):
            ex.add_manipulator(bad)
    assert ex.manipulators == []
    ex.add_manipulator(Ramp())                         # a whole capability is fine
    assert len(ex.manipulators) == 1

    class NoWait:
        def start(self, t0, step):
            pass

    with pytest.raises(TypeError, match="not a Clock"):
        Execution(*pair(), step=0.5, clock=NoWait())
    ex.close()
