"""The command line against a careless user and an attacker (issue 22 items 4, 6, 7, 9, 11,
13, 14, 15, 18, 19): each through the real command in a fresh process, exit 2 with one line
naming the option, before anything runs; nothing written outside the results folder."""

from __future__ import annotations

import socket
import subprocess
import zipfile

import pytest

from fmu_host import EXE


def cli(*args, cwd=None, timeout=180):
    r = subprocess.run([*EXE, *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd)
    return r.returncode, r.stdout, r.stderr.strip().splitlines()


def _one_line(rc, lines, *words):
    assert rc == 2, lines
    assert len(lines) == 1, lines
    for w in words:
        assert w in lines[0], lines[0]


@pytest.mark.parametrize("name", ["../../x", "/tmp/abs-x", ".hidden", "a/b"])
def test_a_sweep_spec_name_cannot_leave_the_results_folder(tmp_path, name):
    spec = tmp_path / "s.toml"
    spec.write_text(f'name = "{name}"\nscenario = "paper-slew-50t"\nstop = 1.0\n'
                    '[seeds]\ncount = 1\n')
    rc, _, lines = cli("sweep", spec, "--workers", "0", cwd=tmp_path)
    _one_line(rc, lines, "name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.parametrize("name", ["../x", "/tmp/abs-run"])
def test_run_name_cannot_leave_out(tmp_path, name):
    rc, _, lines = cli("run", "--ssp", "/nonexistent.ssp", "--name", name, "--out",
                       tmp_path / "o", cwd=tmp_path)
    _one_line(rc, lines, "--name")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("body, key", [
    ("[seeds]\ncount = 1000000000\n", "[seeds] count"),
    ('[grid]\n"crane.payload.mass" = [%s]\n"wind.mean.speed" = [%s]\n'
     '"wind.mean.direction" = [%s]\n' % ((", ".join(str(float(i)) for i in range(1000)),) * 3),
     "[grid]"),
    ('[lhs]\nn = 1000000000\n"wind.mean.speed" = [0.0, 10.0]\n', "[lhs] n"),
])
def test_sample_counts_are_bounded_before_allocating(tmp_path, body, key):
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "paper-slew-50t"\nstop = 1.0\n' + body)
    rc, _, lines = cli("sweep", spec, "--workers", "0", cwd=tmp_path, timeout=60)
    _one_line(rc, lines, key, "at most 100000")


def test_envelope_seeds_are_bounded(tmp_path):
    rc, _, lines = cli("envelope", "--seeds", "1000000000", "--workers", "0", "--out",
                       tmp_path / "e", cwd=tmp_path, timeout=60)
    _one_line(rc, lines, "at most 100000")


def _closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("address, words", [
    (lambda: f"tcp://127.0.0.1:{_closed_port()}", ["--scheduler", "refused"]),
    (lambda: "tcp://127.0.0.1:99999", ["--scheduler", "port"]),
    (lambda: "http://127.0.0.1:8786", ["--scheduler", "tcp://"]),
])
def test_a_scheduler_that_is_not_there_fails_at_once(tmp_path, address, words):
    """Before: 120 s of waiting that ignored Ctrl-C and SIGTERM (bounded here by the
    subprocess timeout, far below that)."""
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "paper-slew-50t"\nstop = 1.0\n[seeds]\ncount = 1\n')
    rc, _, lines = cli("sweep", spec, "--scheduler", address(), cwd=tmp_path, timeout=60)
    _one_line(rc, lines, *words)


def test_a_checkpoint_that_inflates_to_gigabytes_is_refused_before_reading(tmp_path):
    bomb = tmp_path / "ck.zip"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        with z.open("checkpoint.json", "w", force_zip64=True) as f:
            block = b" " * (1 << 20)
            for _ in range(1536):                           # 1.5 GiB of blanks
                f.write(block)
    assert bomb.stat().st_size < 4 << 20
    rc, _, lines = cli("run", "--resume", bomb, "--out", tmp_path / "o", cwd=tmp_path,
                       timeout=60)
    _one_line(rc, lines, "inflate")


def test_duplicate_record_columns_are_refused(tmp_path):
    rc, _, lines = cli("run", "--ssp", "/nonexistent.ssp", "--record",
                       "crane.slew.angle,crane.slew.angle", "--out", tmp_path, cwd=tmp_path)
    _one_line(rc, lines, "--record", "crane.slew.angle")


def test_an_output_interval_longer_than_the_run_is_refused(fmus, tmp_path):
    rc, _, lines = cli("run", "--ssp", fmus["SSP"], "--stop", "2", "--output-interval", "4",
                       "--no-plots", "--no-progress", "--out", tmp_path, cwd=tmp_path)
    _one_line(rc, lines, "output interval", "longer than the run")


def test_a_checkpoint_in_a_missing_folder_is_found_before_the_run(tmp_path):
    rc, _, lines = cli("run", "--ssp", "/nonexistent.ssp", "--checkpoint",
                       tmp_path / "no" / "such" / "ck.zip", "--out", tmp_path / "o",
                       cwd=tmp_path)
    _one_line(rc, lines, "--checkpoint", "no folder")


def test_out_that_is_a_file_is_named(tmp_path):
    (tmp_path / "afile").write_text("x")
    rc, _, lines = cli("run", "--ssp", "/nonexistent.ssp", "--out", "afile", cwd=tmp_path)
    _one_line(rc, lines, "--out afile: not a folder")


def test_out_on_a_read_only_file_system_is_named(tmp_path):
    """A read-only bind mount of a folder (root can write anywhere else)."""
    ro = tmp_path / "rodir"
    ro.mkdir()
    script = (f"mount --bind {ro} {ro} && mount -o remount,bind,ro {ro} && "
              + " ".join(f"'{a}'" for a in [*EXE, "run", "--ssp", "/nonexistent.ssp",
                                            "--out", str(ro)]))
    r = subprocess.run(["unshare", "--mount", "sh", "-c", script], capture_output=True,
                       text=True, timeout=120)
    if "unshare failed" in r.stderr or "mount:" in r.stderr:
        pytest.skip(f"no mount namespace here: {r.stderr.strip()}")
    lines = r.stderr.strip().splitlines()
    _one_line(r.returncode, lines, f"--out {ro}", "not writable")


def test_plot_without_a_time_column_names_file_and_columns(tmp_path):
    csv = tmp_path / "x.csv"
    csv.write_text("a,b\n1,2\n3,4\n")
    rc, _, lines = cli("plot", csv, cwd=tmp_path)
    _one_line(rc, lines, str(csv), "no 'time' column", "a, b")


def test_envelope_with_one_mass_draws_its_chart(fmus, tmp_path):
    """Before: every sample ran, then matplotlib's "Input z must be at least a (2, 2)"."""
    rc, out, lines = cli("envelope", "--ssp", fmus["SSP"], "--masses", "10000", "--winds",
                         "0,8", "--seeds", "1", "--stop", "2", "--workers", "0",
                         "--no-progress", "--out", tmp_path / "e", cwd=tmp_path, timeout=600)
    assert rc == 0, lines
    assert (tmp_path / "e" / "envelope.png").stat().st_size > 1000


@pytest.mark.parametrize("t0", [6e75, 1e300, 5e14])
def test_wind_fmu_refuses_a_start_time_past_its_range_in_one_line(fmus, t0):
    """Issue 22 item 17: a start time of about 6e75 s or later failed with a raw traceback
    ("counter must be positive and less than 2**256"); now fmi2ExitInitializationMode
    refuses it with one message naming the time and the supported range, as for negative
    times, and the host lives on."""
    from fmpy.fmi1 import FMICallException

    from fmu_host import Slave

    s = Slave(fmus["Wind"], name=f"late{t0:g}")
    try:
        with pytest.raises(FMICallException):
            s.init(t0=t0)
        err = s.errors()
        assert "past the supported range 0 <= t <" in err and f"{t0!r}" in err, err
        assert "Traceback" not in err and "counter" not in err, err
    finally:
        s.fmu.freeInstance()
    ok = Slave(fmus["Wind"], name="fine").init(t0=4e14)   # inside the range: runs
    try:
        ok.fmu.doStep(4e14, 0.01)
        assert all(v == v for v in ok.out().values())
    finally:
        ok.close()


def test_summary_peaks_come_from_every_step_whatever_the_output_interval(fmus, tmp_path):
    """Issue 22 item 11: with --output-interval 15 a 20 s run reported the peaks of its two
    recorded rows (0.03 / 2.11 deg instead of 0.91 / 3.12) and "to t = 15 s". The peaks are
    now taken over every communication step: equal, bitwise, to a run recording every step,
    and the end time is the run's."""
    import json

    got = {}
    for interval in ("15", "0.01"):
        rc, out, lines = cli("run", "paper-slew-50t", "--ssp", fmus["SSP"], "--stop", "20",
                             "--output-interval", interval, "--no-plots", "--no-progress",
                             "--out", tmp_path / interval, "--json", cwd=tmp_path)
        assert rc == 0, lines
        d = json.loads(out)
        assert d["reached_s"] == pytest.approx(20.0)
        got[interval] = {r["quantity"]: r["crane_cosim"] for r in d["summary"]}
    peaks = [q for q in got["15"] if q.startswith("peak swing")]
    assert len(peaks) == 2
    for q in peaks:
        assert got["15"][q] == got["0.01"][q], q
    assert got["15"]["peak swing, slewing plane [deg]"] > 1.0      # the slew's swing, not 0
