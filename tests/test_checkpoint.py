"""Checkpoint and resume of `crane-cosim run`: a run interrupted and resumed equals the
uninterrupted one bitwise; damaged or foreign checkpoints are refused in one line with exit
status 2 and nothing is overwritten. Real FMUs through the SSP, the real command."""

import io
import json
import shutil
import signal
import subprocess
import time
import zipfile

import pytest

from fmu_host import EXE, crane_cosim


def rows_after(path, t0):
    lines = path.read_text().splitlines()
    return lines[0], [ln for ln in lines[1:] if float(ln.split(",", 1)[0]) > t0 + 1e-9]


CASES = {
    "paper-slew-50t": [],
    # the wind from 20 s, so the turbulence (the wind FMU's generator) runs across 60 s
    "paper-wind-10t": ["--set", "wind.onset.time=20"],
}


@pytest.mark.parametrize("scenario", sorted(CASES))
def test_interrupted_at_60_s_and_resumed_equals_the_uninterrupted_run(fmus, tmp_path,
                                                                       scenario):
    common = [scenario, *CASES[scenario], "--ssp", fmus["SSP"], "--no-plots", "--no-baseline",
              "--no-progress", "--name", "r"]
    crane_cosim("run", *common, "--stop", 150, "--out", tmp_path / "full")
    full = (tmp_path / "full" / "r.csv").read_bytes()
    ck = tmp_path / "part" / "ck.zip"
    crane_cosim("run", *common, "--stop", 60, "--out", tmp_path / "part", "--checkpoint", ck,
                "--checkpoint-every", 25)
    with zipfile.ZipFile(ck) as z:
        head = json.loads(z.read("checkpoint.json"))
    assert head["time"] == 60.0 and head["step_count"] == 6000
    if scenario == "paper-wind-10t":      # the turbulence is live at the checkpoint
        assert abs(head["algorithm"]["inputs"]["crane"][0]) > 0.1
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(ck, alone / "ck.zip")
    r = crane_cosim("run", *common, "--stop", 150, "--out", tmp_path / "part", "--resume", ck)
    assert (tmp_path / "part" / "r.csv").read_bytes() == full        # the whole run, bitwise
    assert "boom-head" in r.stdout                                   # summary of the whole run
    # without the first part's CSV (moved away): the resumed run records the rows after 60 s
    (tmp_path / "part" / "r.csv").rename(tmp_path / "part" / "moved.csv")
    r = crane_cosim("run", *common, "--stop", 150, "--out", alone, "--resume",
                    alone / "ck.zip")
    assert "rows after it" in r.stderr
    header, after = rows_after(alone / "r.csv", 60.0)
    assert rows_after(tmp_path / "full" / "r.csv", 60.0) == (header, after)
    assert len(after) == 1800 and abs(float(after[0].split(",")[0]) - 60.05) < 1e-9
    assert (alone / "r.csv").read_text().count("\n") == 1801      # nothing before 60 s


def test_resume_restores_the_faults_noise_delay_freeze_and_stuck_drive(fmus, tmp_path):
    sched = tmp_path / "f.toml"
    sched.write_text("""
[[fault]]
kind = "noise"
start = 15.0
end = 30.0
target = "crane.payload.swing.y"
sigma = 0.01
seed = 4

[[fault]]
kind = "delay"
start = 10.0
end = 30.0
target = "crane.boom.head.pos.z"
frames = 7

[[fault]]
kind = "freeze"
start = 18.0
end = 25.0
target = "crane.payload.swing.x"

[[fault]]
kind = "drive-stuck"
start = 19.0
end = 22.0
target = "crane.slew.rate.cmd"

[[fault]]
kind = "drop"
start = 15.0
end = 24.0
target = "commands"
fraction = 0.3
seed = 2
""")
    common = ["paper-wind-10t", "--set", "wind.onset.time=5", "--ssp", fmus["SSP"],
              "--slew", "0.02", "--no-plots", "--no-baseline", "--no-progress", "--name", "r",
              "--faults", sched,
              "--fault-columns"]
    crane_cosim("run", *common, "--stop", 35, "--out", tmp_path / "full")
    ck = tmp_path / "ck"
    crane_cosim("run", *common, "--stop", 20, "--out", tmp_path / "part", "--checkpoint", ck)
    crane_cosim("run", *common, "--stop", 35, "--out", tmp_path / "part", "--resume", ck,
                "--checkpoint", ck)
    full = (tmp_path / "full" / "r.csv").read_bytes()
    assert (tmp_path / "part" / "r.csv").read_bytes() == full
    assert b"fault.noise-1" in full.splitlines()[0]
    with zipfile.ZipFile(ck) as z:                        # the latest: the resumed run's end
        assert json.loads(z.read("checkpoint.json"))["time"] == 35.0
    assert not list(tmp_path.glob(".ck.tmp-*"))


def _interrupted(args, ck, signals):
    """``crane-cosim ARGS`` sent ``signals`` (10 ms apart) once its first checkpoint ``ck``
    exists: ``(exit status, stdout, stderr)``; skips if the run ended first."""
    p = subprocess.Popen(EXE + [str(a) for a in args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ck.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        for i, sig in enumerate(signals):
            if i:
                time.sleep(0.01)
            p.send_signal(sig)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    if p.returncode == 0:
        pytest.skip("the run ended before it could be interrupted (a very fast machine)")
    return p.returncode, out, err


def test_sigint_writes_the_checkpoint_at_the_interruption_and_resume_continues(fmus,
                                                                                tmp_path):
    common = ["paper-wind-10t", "--set", "wind.onset.time=20", "--ssp", fmus["SSP"],
              "--no-plots", "--no-baseline", "--no-progress", "--name", "r", "--stop", 600]
    crane_cosim("run", *common, "--out", tmp_path / "full")
    ck = tmp_path / "ck"
    args = ["run", *common, "--out", tmp_path / "part", "--checkpoint", ck,
            "--checkpoint-every", 10]
    rc, out, err = _interrupted(args, ck, [signal.SIGINT])
    assert rc == 130, err
    with zipfile.ZipFile(ck) as z:
        t = json.loads(z.read("checkpoint.json"))["time"]
    assert 10.0 <= t < 600.0 and f"checkpoint: {ck} (t = {t:g} s" in out and "interrupted" in err
    crane_cosim("run", *common, "--out", tmp_path / "part", "--resume", ck)
    assert ((tmp_path / "part" / "r.csv").read_bytes()
            == (tmp_path / "full" / "r.csv").read_bytes())


def _rezip(src, dst, edit):
    """A copy of the zip ``src`` with ``edit(name, data) -> data`` applied to each member."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, edit(info.filename, zin.read(info.filename)))


def test_damaged_or_foreign_checkpoints_are_refused_and_nothing_is_overwritten(fmus,
                                                                                tmp_path):
    common = ["paper-slew-50t", "--ssp", fmus["SSP"], "--no-plots", "--no-progress",
              "--name", "r", "--out", tmp_path / "out"]
    ck = tmp_path / "ck"
    crane_cosim("run", *common, "--stop", 10, "--checkpoint", ck)
    good = ck.read_bytes()
    csv = (tmp_path / "out" / "r.csv").read_bytes()
    bad = tmp_path / "bad"
    # another FMU build: the same SSP with a Crane.fmu that differs by one extra file
    other_ssp = tmp_path / "other.ssp"

    def touch_fmu(name, data):
        if not name.endswith("Crane.fmu"):
            return data
        buf = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(data)) as zi, zipfile.ZipFile(buf, "w") as zo:
            for i in zi.infolist():
                zo.writestr(i, zi.read(i.filename))
            zo.writestr("documentation/rebuilt.txt", "another build")
        return buf.getvalue()

    _rezip(fmus["SSP"], other_ssp, touch_fmu)
    flipped = bytearray(good)
    flipped[len(good) // 3] ^= 0x55

    def patch_header(edit):
        def f(name, data):
            if name != "checkpoint.json":
                return data
            h = json.loads(data)
            edit(h)
            return json.dumps(h).encode()
        return f

    def other_blob(name, data):
        return data[:-8] + b"00000000" if name == "slaves/crane.bin" else data

    cases = [
        (lambda: bad.write_bytes(good[: len(good) // 2]), [], "damaged"),
        (lambda: bad.write_bytes(bytes(flipped)), [], "damaged"),
        (lambda: bad.write_text("time,x\n0,1\n"), [], "damaged"),
        (lambda: _rezip(ck, bad, other_blob), [], "fails its checksum"),
        (lambda: _rezip(ck, bad, patch_header(lambda h: h.update(version=99))), [],
         "format version 99"),
        (lambda: bad.write_bytes(good), ["--set", "crane.payload.mass=4e4"],
         "other parameters: parameters.crane.payload.mass"),
        (lambda: bad.write_bytes(good), ["--slew", "0.01"], "drives"),
        (lambda: bad.write_bytes(good), ["--output-interval", "0.1"], "output_interval"),
        (lambda: bad.write_bytes(good), ["--stop", "5"], "not before the stop time"),
        (lambda: bad.write_bytes(good), ["--ssp", other_ssp], "other FMUs"),
    ]
    for make, extra, words in cases:
        make()
        before = bad.read_bytes()
        args = list(common)
        if "--ssp" in extra:
            i = args.index("--ssp")
            args[i + 1] = other_ssp
            extra = []
        r = crane_cosim("run", *args, "--stop", 20, *extra, "--resume", bad, "--checkpoint",
                        bad, check=False)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and words in lines[0], (words, r.stderr)
        assert bad.read_bytes() == before                       # the checkpoint untouched
        assert (tmp_path / "out" / "r.csv").read_bytes() == csv  # and the results
        assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
            ".crane-cosim-locks", "r.csv"]
    r = crane_cosim("run", *common, "--stop", 20, "--resume", tmp_path / "none", check=False)
    assert r.returncode == 2 and "no checkpoint" in r.stderr
    assert ck.read_bytes() == good


@pytest.mark.parametrize("tries", range(3))
def test_a_second_sigterm_during_the_graceful_stop_is_counted_not_acted_on(fmus, tmp_path,
                                                                          tries):
    """Issue 22 item 8: SIGTERM twice 10 ms apart: exit 143 (the first signal's), the final
    checkpoint written and readable, the CSV whole (before: 130 in some tries, the checkpoint
    missing in 4 of 9, once ``'ZipFile' object has no attribute '_writing'``)."""
    from crane_cosim.engine.checkpoint import read_checkpoint
    from crane_cosim.engine.observers import read_csv

    ck = tmp_path / "ck.zip"
    args = ["run", "paper-wind-10t", "--ssp", fmus["SSP"], "--no-plots", "--no-progress",
            "--name", "r", "--stop", 600, "--out", tmp_path, "--checkpoint", ck,
            "--checkpoint-every", 5]
    rc, out, err = _interrupted(args, ck, [signal.SIGTERM, signal.SIGTERM])
    assert rc == 143, err
    t = read_checkpoint(ck).time
    assert f"checkpoint: {ck} (t = {t:g} s" in out, out
    rows = read_csv(tmp_path / "r.csv")["time"]
    assert rows[-1] <= t + 1e-9 and len(rows) >= 2
