"""The command line under bad input and signals: one line naming the file or option, exit 2,
never a traceback; results whole and never damaged; Ctrl-C and SIGTERM end a run at the next
step with every row so far and no temporary folder left behind."""

import os
import shutil
import signal
import subprocess
import time
import zipfile

import pytest

from crane_cosim.engine import read_csv

from fmu_host import EXE


def cli(*args, cwd=None, env=None, timeout=300):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=env)


def one_line_exit_2(r, *words):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    err = r.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


@pytest.fixture
def run_args(fmus, tmp_path):
    return ["run", "--ssp", str(fmus["SSP"]), "--out", str(tmp_path / "out"), "--no-plots",
            "--no-progress"]


@pytest.mark.parametrize("args, words", [
    (["--set", "crane.rope.falls=8.9"], ["rope.falls", "Integer"]),
    (["--set", "crane.rope.falls=true"], ["rope.falls"]),
    (["--set", "crane.payload.mass=true"], ["payload.mass", "Real"]),
    (["--set", "crane.payload.mass=heavy"], ["--set", "heavy"]),
    (["--set", "crane.nothing=1"], ["crane.nothing"]),
    (["--seed", "4294967303"], ["seed", "32-bit"]),
    (["--stop", "1e308", "--step", "1e-300"], ["stop time"]),
    (["--stop", "nan"], ["stop time"]),
    (["--slew", "inf"], ["finite"]),
    (["--record", "crane.nothing"], ["crane.nothing"]),
])
def test_bad_options_are_one_line_and_exit_2(run_args, args, words):
    one_line_exit_2(cli(*run_args, "--stop", "1", *args) if "--stop" not in args
                    else cli(*run_args, *args), *words)


def test_bad_files_are_named(fmus, tmp_path, run_args):
    binary = tmp_path / "slew.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    one_line_exit_2(cli(*run_args, "--stop", "1", "--slew", str(binary)), "slew.csv")
    one_line_exit_2(cli("plot", str(binary)), "slew.csv")
    notdir = tmp_path / "file"
    notdir.write_text("x")
    one_line_exit_2(cli(*run_args[:3], "--out", str(notdir / "sub"), "--stop", "1",
                        "--no-plots"), "file")
    # a damaged member of the SSP
    bad = tmp_path / "damaged.ssp"
    with zipfile.ZipFile(fmus["SSP"]) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename.endswith("Crane.fmu"):
                data = data[:len(data) // 2] + bytes(1000) + data[len(data) // 2 + 1000:]
            zout.writestr(item, data)
    with open(bad, "r+b") as f:                       # flip bytes inside a stored member
        raw = bytearray(f.read())
        i = raw.find(b"resources/Crane.fmu") + 200
        raw[i:i + 64] = bytes(64)
        f.seek(0)
        f.write(raw)
    one_line_exit_2(cli("run", "--ssp", str(bad), "--stop", "1", "--no-plots",
                        "--out", str(tmp_path / "o")), "damaged")
    # a malformed parameter file in an SSP folder
    folder = tmp_path / "unpacked"
    with zipfile.ZipFile(fmus["SSP"]) as z:
        z.extractall(folder)
    ssv = folder / "resources" / "paper-slew-10t.crane.ssv"
    ssv.write_text(ssv.read_text().replace('<ssv:Real value="10000.0"/>',
                                           '<ssv:Real value="ten tonnes"/>', 1)
                   .replace("10000.0", "ten tonnes", 1))
    one_line_exit_2(cli("run", "paper-slew-10t", "--ssp", str(folder), "--stop", "1",
                        "--out", str(tmp_path / "o")), "paper-slew-10t.crane.ssv")
    ssv.write_text("<ssv:ParameterSet")
    one_line_exit_2(cli("list", "parameter-sets", "--ssp", str(folder)),
                    "paper-slew-10t.crane.ssv", "XML")


def test_a_csv_profile_with_a_byte_order_mark_is_read(run_args, tmp_path):
    prof = tmp_path / "slew.csv"
    prof.write_bytes("\ufefftime,rate\n0,0\n0.5,0.02\n".encode())
    r = cli(*run_args, "--stop", "1", "--slew", str(prof))
    assert r.returncode == 0, r.stderr
    d = read_csv(tmp_path / "out" / "paper-slew-50t.csv")
    assert d["crane.slew.rate.cmd"][-1] == pytest.approx(0.02)
    bom_csv = tmp_path / "bom.csv"
    bom_csv.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "out" / "paper-slew-50t.csv").read_bytes())
    assert "time" in read_csv(bom_csv)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_run_with_every_row_and_no_temporary_folder(run_args, tmp_path, sig,
                                                                      code):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    p = subprocess.Popen([*EXE, *run_args, "--stop", "100000", "--name", "long"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out = tmp_path / "out"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:           # wait until it records
            parts = list(out.glob(".long.csv.part-*")) if out.exists() else []
            if parts and parts[0].stat().st_size > 50_000:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the run never started recording")
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == code, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    d = read_csv(out / "long.csv")                   # whole rows, readable
    assert len(d["time"]) > 100 and d["time"][-1] < 100000
    assert not list(out.glob(".long.csv.part-*"))
    assert [p.name for p in tmp.iterdir()] == []     # unzipped FMUs and SSP removed


def test_a_full_disk_keeps_whole_rows(run_args, tmp_path):
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("needs root to mount a small tmpfs")
    small = tmp_path / "small"
    small.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(small)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        r = cli(*run_args[:3], "--out", str(small), "--stop", "200", "--no-plots",
                "--no-progress")
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        assert "No space left" in r.stderr and len(r.stderr.strip().splitlines()) == 1
        d = read_csv(small / "paper-slew-50t.csv")   # truncated to the last whole row
        assert 10 < len(d["time"]) < 4001
        assert not list(small.glob(".*.part-*"))
    finally:
        subprocess.run(["umount", str(small)], capture_output=True)
