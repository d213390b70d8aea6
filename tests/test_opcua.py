"""The HIL bench's OPC UA server (issue 14) with a real asyncua client on 127.0.0.1.

Every bench is a `crane-cosim hil` process at factor 4 on ephemeral ports, with a timeout
and killed in ``finally``; no wall-clock assertions (bounds in simulation frames from the
CSV, or bounded waits that only fail when nothing ever happens).
"""

from __future__ import annotations

import asyncio
import re
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402

from crane_cosim.engine.observers import read_csv  # noqa: E402
from crane_cosim.hil import opcua  # noqa: E402

from fmu_host import EXE, BenchProcess, free_port  # noqa: E402


class OpcuaBench(BenchProcess):
    """A `crane-cosim hil --opcua` process; :attr:`url` once the server is up. It never
    stops for overruns (``--max-overruns 0``): these tests are about OPC UA, and a loaded
    machine makes a factor-4 bench overrun for seconds on end."""

    def __init__(self, ssp, out, *args, timeout=90):
        self.out = Path(out)
        for _attempt in range(3):                 # (a port taken between probe and bind)
            self.url = f"opc.tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}/crane-cosim"
            self.p = subprocess.Popen(
                [*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--out", str(out),
                 "--stats-json", str(self.out / "stats.json"), "--factor", "4", "--quiet",
                 "--no-plots", "--max-overruns", "0", "--opcua", self.url, *args],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            self.timeout = timeout
            lines = []
            for _ in range(4):
                lines.append(self.p.stdout.readline())
                if "OPC UA on" in lines[-1] or not lines[-1]:
                    break
            if any("OPC UA on" in ln for ln in lines):
                self.lines = lines
                return
            self.kill()
            err = self.p.stderr.read()
            if "cannot start" not in err:
                break
        raise AssertionError(f"bench did not start: {lines!r} {err}")



def run_client(coro, timeout=60):
    return asyncio.run(asyncio.wait_for(coro, timeout))


def test_units_and_unit_ids():
    # OPC UA Part 8: the UNECE code's characters packed into the UnitId
    assert opcua.unit_id("MTR") == (ord("M") << 16) | (ord("T") << 8) | ord("R")
    assert opcua.unit_id("2A") == (ord("2") << 8) | ord("A")
    assert {opcua.UNECE[u] for u in ("m", "s", "rad", "rad/s", "N", "m/s", "kg", "N.m")} == {
        "MTR", "SEC", "C81", "2A", "NEW", "MTS", "KGM", "NU"}


def test_read_write_refuse_and_subscribe(ssp, tmp_path):
    """A client reads swing.x and sees it change, writes the slew command and the slew rate
    follows (the watchdog fed by OPC UA writes alone), a write to a state is refused with
    BadNotWritable, and a 50 ms subscription to the states delivers changes."""
    bench = OpcuaBench(ssp, tmp_path, "--duration", "400", "--command-timeout", "2")
    RATE = 0.03

    async def session():
        async with Client(bench.url, timeout=10) as c:
            assert await c.get_namespace_index("urn:crane-cosim") == 2
            swing = c.get_node("ns=2;s=crane.payload.swing.x")
            rate = c.get_node("ns=2;s=crane.slew.rate")
            cmd = c.get_node("ns=2;s=crane.slew.rate.cmd")
            t_node = c.get_node("ns=2;s=bench.time")
            wd = c.get_node("ns=2;s=bench.watchdog")
            # metadata: description and EngineeringUnits (UNECE)
            assert "swing" in (await swing.read_description()).Text
            eu = await (await swing.get_child("0:EngineeringUnits")).read_value()
            assert eu.UnitId == opcua.unit_id("C81") and eu.DisplayName.Text == "rad"
            eu = await (await rate.get_child("0:EngineeringUnits")).read_value()
            assert eu.UnitId == opcua.unit_id("2A")
            assert await wd.read_value() is True                  # no command yet
            # a write to a state node: BadNotWritable, the value untouched
            with pytest.raises(ua.UaStatusCodeError) as e:
                await rate.write_value(ua.DataValue(ua.Variant(1.0, ua.VariantType.Double)))
            assert e.value.code == ua.StatusCodes.BadNotWritable
            with pytest.raises(ua.UaStatusCodeError) as e:
                await wd.write_value(ua.DataValue(ua.Variant(False, ua.VariantType.Boolean)))
            assert e.value.code == ua.StatusCodes.BadNotWritable
            # a non-finite command: refused, never reaches the FMU
            with pytest.raises(ua.UaStatusCodeError) as e:
                await cmd.write_value(ua.DataValue(ua.Variant(float("nan"),
                                                              ua.VariantType.Double)))
            assert e.value.code == ua.StatusCodes.BadOutOfRange
            # subscription at 50 ms to every state
            got = []

            class Handler:
                def datachange_notification(self, node, val, data):
                    got.append((node.nodeid.Identifier, val))

            sub = await c.create_subscription(50, Handler())
            states = ["crane.slew.angle", "crane.slew.rate", "crane.payload.swing.x",
                      "crane.payload.swing.y", "bench.time"]
            await sub.subscribe_data_change([c.get_node(f"ns=2;s={n}") for n in states])
            t_write = await t_node.read_value()
            swings, rates = [], []
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                await cmd.write_value(ua.DataValue(ua.Variant(RATE, ua.VariantType.Double)))
                swings.append(await swing.read_value())
                rates.append(await rate.read_value())
                if (len(set(swings)) > 3 and rates[-1] == pytest.approx(RATE, rel=1e-6)
                        and len({n for n, _ in got}) == len(states)):
                    break
                await asyncio.sleep(0.05)
            assert await wd.read_value() is False                 # fed by OPC UA writes
            t_seen = await t_node.read_value()
            await sub.delete()
            return t_write, t_seen, swings, rates, got

    try:
        t_write, t_seen, swings, rates, got = run_client(session())
        assert len(set(swings)) > 3, swings[:20]                   # swing.x changes
        assert rates[-1] == pytest.approx(RATE, rel=1e-6)          # the slew rate followed
        assert t_seen > t_write
        names = {n for n, _ in got}
        assert "crane.payload.swing.x" in names and "bench.time" in names
        times = [v for n, v in got if n == "bench.time"]
        assert len(times) >= 3 and times == sorted(times)
        bench.p.send_signal(signal.SIGINT)               # done: end the run (exit 130)
        assert bench.wait() == 130, bench.stderr
    finally:
        bench.kill()
    st = bench.stats()
    assert st["opcua"]["command_writes"] >= 3 and st["opcua"]["refused_writes"] == 3
    assert st["datagrams"]["opcua_writes"] >= 1
    # in the CSV: the first frame with the command in force, and the rate moving within a
    # few frames of it (the drive's own ramp)
    d = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    cmd = d["crane.slew.rate.cmd"]
    assert set(np.unique(cmd)) <= {0.0, RATE}
    k = int(np.argmax(cmd == RATE))
    assert cmd[k] == RATE
    moved = np.nonzero(np.abs(d["crane.slew.rate"][k:]) > 0)[0]
    assert moved.size and moved[0] <= 3, moved[:5]


def _refused(ssp, tmp_path, *args, env=None, prefix=None):
    r = subprocess.run([*(prefix or EXE), "hil", "--ssp", ssp, "--listen", "127.0.0.1:0",
                        "--duration", "1", "--out", str(tmp_path), *args], capture_output=True,
                       text=True, timeout=60, env=env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stdout + r.stderr
    assert len(lines) == 1 and lines[0].startswith("crane-cosim: "), r.stderr
    assert "hil: listening" not in r.stdout                     # nothing was bound
    assert not list(tmp_path.glob("*.csv"))
    return lines[0]


@pytest.mark.parametrize("host", ["192.0.2.1", "crane-bench.invalid", "0.0.0.0"])
def test_non_loopback_without_security_refused_before_binding(ssp, tmp_path, host):
    # (the refusal comes before anything binds: no address but loopback is ever bound here;
    # 192.0.2.1 is TEST-NET-1, which this machine does not have anyway)
    msg = _refused(ssp, tmp_path, "--opcua", f"opc.tcp://{host}:4840/crane-cosim")
    assert "not loopback" in msg and "--insecure" in msg and "--opcua-users" in msg


def test_security_decision_in_process(tmp_path):
    """check_security binds nothing: --insecure and a users file both pass off loopback."""
    cfg = opcua.check_security(opcua.OpcuaConfig("opc.tcp://192.0.2.1:4840/x", insecure=True))
    assert not cfg.secure
    users = tmp_path / "users"
    users.write_text(f"# bench users\nop:{opcua.hash_password('s3cret')}\n")
    cfg = opcua.check_security(opcua.OpcuaConfig("opc.tcp://192.0.2.1:4840/x",
                                                 users=str(users)))
    assert cfg.secure and cfg.cert_dir == str(tmp_path.resolve())
    assert opcua.verify_password("s3cret", cfg.users["op"])
    assert not opcua.verify_password("wrong", cfg.users["op"])
    assert "scrypt$" in users.read_text() and "s3cret" not in users.read_text()
    for bad in ("ftp://127.0.0.1:1/x", "opc.tcp://127.0.0.1/x"):
        with pytest.raises(ValueError):
            opcua.OpcuaConfig(bad)
    with pytest.raises(ValueError, match="no users"):
        (tmp_path / "empty").write_text("# none\n")
        opcua.check_security(opcua.OpcuaConfig("opc.tcp://127.0.0.1:1/x",
                                               users=str(tmp_path / "empty")))


def test_missing_asyncua_one_line(ssp, tmp_path):
    prefix = [sys.executable, "-c", "import sys; sys.modules['asyncua'] = None; "
              "from crane_cosim.cli import entry; entry()"]
    msg = _refused(ssp, tmp_path, "--opcua", "opc.tcp://127.0.0.1:4840/crane-cosim",
                   prefix=prefix)
    assert "crane-cosim[hil]" in msg


def test_secure_endpoint_on_loopback(ssp, tmp_path):
    """With --opcua-users the server has a certificate (generated, stored, fingerprint
    printed), offers Basic256Sha256 SignAndEncrypt only and checks passwords."""
    from asyncua.crypto import cert_gen
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID

    users = tmp_path / "users"
    users.write_text(f"op:{opcua.hash_password('s3cret')}\n")
    key = cert_gen.generate_private_key()
    cert = cert_gen.generate_self_signed_app_certificate(
        key, "test client", {}, [x509.UniformResourceIdentifier("urn:crane-cosim:test")],
        extended=[ExtendedKeyUsageOID.CLIENT_AUTH])
    (tmp_path / "c.der").write_bytes(cert.public_bytes(serialization.Encoding.DER))
    (tmp_path / "c.pem").write_bytes(cert_gen.dump_private_key_as_pem(key))
    bench = OpcuaBench(ssp, tmp_path, "--opcua-users", str(users), "--opcua-cert",
                       str(tmp_path / "pki"))
    sec = f"Basic256Sha256,SignAndEncrypt,{tmp_path / 'c.der'},{tmp_path / 'c.pem'}"

    async def connect(user, password, security=True):
        c = Client(bench.url, timeout=10)
        c.application_uri = "urn:crane-cosim:test"
        if security:
            await c.set_security_string(sec)
        c.set_user(user)
        c.set_password(password)
        async with c:
            return await c.get_node("ns=2;s=bench.time").read_value()

    try:
        assert any("fingerprint" in ln and "(generated)" in ln for ln in bench.lines)
        assert (tmp_path / "pki" / "crane-cosim-opcua.der").is_file()
        assert (tmp_path / "pki" / "crane-cosim-opcua.key.pem").stat().st_mode & 0o077 == 0
        t = run_client(connect("op", "s3cret"))
        assert t >= 0.0
        for user, pw, security in (("op", "wrong", True), ("nobody", "s3cret", True),
                                   ("op", "s3cret", False)):
            with pytest.raises(Exception):           # noqa: B017 - refused, however asyncua says it
                run_client(connect(user, pw, security), timeout=30)
    finally:
        bench.kill()
    fp = re.search(r"fingerprint ([0-9A-F:]+)", "".join(bench.lines)).group(1)
    assert len(fp) == 95                                      # 32 bytes as hex pairs


def test_secure_endpoint_refuses_a_session_on_a_policy_none_channel(ssp, tmp_path,
                                                                     monkeypatch):
    """Issue 22 item 1: a client that skips endpoint matching (``find_endpoint`` returning
    the first endpoint, whatever its policy) opens a SecurityPolicy None channel, which OPC
    UA allows for discovery, and tries to create and activate a user-name session on it with
    the right password: refused, and no command write reaches the bench."""
    users = tmp_path / "users"
    users.write_text(f"op:{opcua.hash_password('s3cret')}\n")
    bench = OpcuaBench(ssp, tmp_path, "--opcua-users", str(users), "--opcua-cert",
                       str(tmp_path / "pki"), "--duration", "600")
    monkeypatch.setattr(Client, "find_endpoint",
                        staticmethod(lambda endpoints, mode, uri: endpoints[0]))

    async def intrude():
        c = Client(bench.url, timeout=10)
        c.set_user("op")
        c.set_password("s3cret")
        async with c:
            node = c.get_node("ns=2;s=crane.slew.rate.cmd")
            await node.write_value(ua.DataValue(ua.Variant(0.01, ua.VariantType.Double)))
            return True

    try:
        with pytest.raises(Exception) as e:          # noqa: B017 - refused by the server
            run_client(intrude(), timeout=30)
        assert "BadSecurityPolicyRejected" in repr(e.value) or "PolicyRejected" in str(
            e.value), repr(e.value)
        bench.p.send_signal(signal.SIGINT)
        bench.wait()
    finally:
        bench.kill()
    assert bench.stats()["opcua"]["command_writes"] == 0


@pytest.mark.parametrize("content, words", [
    (b"\x89PNG\r\n\x1a\n\xff\xfe binary", ["users", ":1:", "not a text file"]),
    (b"op:scrypt$16384$8$1$zz$00\n", ["users", ":1:", "hexadecimal"]),
    (b"# ok\nop:scrypt$16384$8$1$00ff$0011\n", ["users", ":2:", "shorter than 16 bytes"]),
    (b"op:scrypt$1000$8$1$00ff$" + b"00" * 32 + b"\n", ["users", ":1:", "power of two"]),
    (b"op:scrypt$x$8$1$00ff$" + b"00" * 32 + b"\n", ["users", ":1:", "whole numbers"]),
])
def test_users_file_problems_name_the_file_and_line(ssp, tmp_path, content, words):
    """Issue 22 item 16: a binary file or a malformed record: one line naming the file and
    the line, exit 2, before anything binds (before: a bare codec error, or a record
    accepted at start with which nobody could ever log in)."""
    users = tmp_path / "users"
    users.write_bytes(content)
    r = subprocess.run([*EXE, "hil", "--ssp", ssp, "--listen", "127.0.0.1:0", "--opcua",
                        "opc.tcp://127.0.0.1:4840/x", "--opcua-users", str(users)],
                       capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, lines
    assert all(w in lines[0] for w in words), lines[0]


def test_bad_status_and_out_of_range_writes_are_refused(ssp, tmp_path):
    """Issue 22 items 12 and 5: a DataValue whose StatusCode is Bad is refused (before:
    answered Good and applied, the node then reading Null), and so is a finite value outside
    the command's declared range (BadOutOfRange, as a datagram would be dropped); the node
    keeps its last good value."""
    bench = OpcuaBench(ssp, tmp_path, "--duration", "400")

    async def session():
        async with Client(bench.url, timeout=10) as c:
            cmd = c.get_node("ns=2;s=crane.slew.rate.cmd")
            await cmd.write_value(ua.DataValue(ua.Variant(0.01, ua.VariantType.Double)))
            bad = ua.DataValue(ua.Variant(0.02, ua.VariantType.Double),
                               StatusCode=ua.StatusCode(ua.StatusCodes.BadSensorFailure))
            with pytest.raises(ua.UaStatusCodeError) as e:
                await cmd.write_value(bad)
            codes = [e.value.code]
            lo, hi = await _range(c, cmd)
            if hi is not None:
                with pytest.raises(ua.UaStatusCodeError) as e:
                    await cmd.write_value(ua.DataValue(ua.Variant(1e300,
                                                                  ua.VariantType.Double)))
                codes.append(e.value.code)
            dv = await cmd.read_data_value()
            return codes, dv.Value.Value, dv.StatusCode.is_good(), hi

    async def _range(c, node):
        # the FMU's declared max, when the modelDescription carries one
        from fmpy import read_model_description

        with zipfile.ZipFile(ssp) as z:
            import io
            md = read_model_description(io.BytesIO(z.read("resources/Crane.fmu")))
        v = next(v for v in md.modelVariables if v.name == "slew.rate.cmd")
        return (v.min, v.max) if v.max is not None else (None, None)

    try:
        codes, value, good, hi = run_client(session())
        bench.p.send_signal(signal.SIGINT)
        bench.wait()
    finally:
        bench.kill()
    assert codes[0] == ua.StatusCodes.BadWriteNotSupported
    if hi is not None:
        assert codes[1] == ua.StatusCodes.BadOutOfRange
    assert value in (0.0, 0.01) and good                 # never the refused 0.02 or 1e300
    assert bench.stats()["opcua"]["refused_writes"] == len(codes)
    cmd = read_csv(tmp_path / "hil-paper-slew-50t.csv")["crane.slew.rate.cmd"]
    assert set(np.unique(cmd)) <= {0.0, 0.01}


def _client_cert(folder, name, uri, days=30):
    """A self-signed OPC UA client application certificate made with ``cryptography``
    (RSA 2048, SubjectAltName URI, client-auth): ``(cert.der, key.pem)``."""
    import datetime as dt

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(days=1))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.SubjectAlternativeName([x509.UniformResourceIdentifier(uri)]),
                           critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=True,
                                         key_encipherment=True, data_encipherment=True,
                                         key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(key, hashes.SHA256()))
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    der, pem = folder / f"{name}.der", folder / f"{name}.key.pem"
    der.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    pem.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                      serialization.PrivateFormat.TraditionalOpenSSL,
                                      serialization.NoEncryption()))
    return der, pem, cert


def test_timestamps_analog_items_flags_build_info_and_trust(ssp, tmp_path):
    """Issue 24, on one secured bench with ``--opcua-trust DIR`` (one bench start for all):

    * only a client certificate found in DIR opens a session; another one (right password
      and all) is refused with BadCertificateUntrusted and the bench says so in one line;
      the trusted certificate under another application URI is refused too;
    * every value has a SourceTimestamp (the wall-clock start of its frame, as the CSV's
      ``wall_clock`` records it: within one frame) and a ServerTimestamp no earlier than it
      and no later than the client's read;
    * measurements are AnalogItemType with EURange = the FMU's declared min/max (open:
      -/+inf) and EngineeringUnits; the watchdog is a Boolean (TwoStateDiscreteType), the
      status an Int32; BuildInfo names the product and its version."""
    import datetime as dt
    import importlib.metadata as md

    from crane_cosim.engine.system import load_system

    declared = load_system(ssp).variables()
    users = tmp_path / "users"
    users.write_text(f"op:{opcua.hash_password('s3cret')}\n")
    trust = tmp_path / "trust"
    good = _client_cert(tmp_path / "good", "trusted-client", "urn:crane-cosim:test:good")
    bad = _client_cert(tmp_path / "bad", "stranger", "urn:crane-cosim:test:bad")
    trust.mkdir()
    (trust / "trusted-client.der").write_bytes(good[0].read_bytes())
    bench = OpcuaBench(ssp, tmp_path, "--opcua-users", str(users), "--opcua-cert",
                       str(tmp_path / "pki"), "--opcua-trust", str(trust))
    FACTOR, FRAME = 4.0, 0.01
    MEASURED = ("crane.slew.rate.cmd", "crane.hoist.rate.cmd", "crane.payload.swing.x",
                "crane.rope.tension", "crane.payload.offset", "wind.head.speed")

    def client(cert, uri):
        der, pem, _ = cert
        c = Client(bench.url, timeout=10)
        c.application_uri = uri
        c.set_user("op")
        c.set_password("s3cret")
        return c, f"Basic256Sha256,SignAndEncrypt,{der},{pem}"

    async def refused(cert, uri):
        c, sec = client(cert, uri)
        await c.set_security_string(sec)
        async with c:
            return await c.get_node("ns=2;s=bench.time").read_value()

    async def session():
        c, sec = client(good, "urn:crane-cosim:test:good")
        await c.set_security_string(sec)
        async with c:
            out = {"samples": []}
            t_node = c.get_node("ns=2;s=bench.time")
            swing = c.get_node("ns=2;s=crane.payload.swing.x")
            for _ in range(6):
                dv = await t_node.read_data_value()
                sw = await swing.read_data_value()
                after = dt.datetime.now(dt.timezone.utc)
                out["samples"].append((dv.Value.Value, dv.SourceTimestamp, dv.ServerTimestamp,
                                       after, sw.SourceTimestamp, sw.ServerTimestamp))
                await asyncio.sleep(0.1)
            analog = ua.NodeId(ua.ObjectIds.AnalogItemType)
            for name in MEASURED:
                node = c.get_node(f"ns=2;s={name}")
                assert await node.read_type_definition() == analog, name
                assert await node.read_data_type() == ua.NodeId(ua.ObjectIds.Double), name
                rng = await (await node.get_child("0:EURange")).read_value()
                eu = await (await node.get_child("0:EngineeringUnits")).read_value()
                out[name] = (rng.Low, rng.High, eu.UnitId, eu.DisplayName.Text, eu.NamespaceUri)
            wd = c.get_node("ns=2;s=bench.watchdog")
            st = c.get_node("ns=2;s=bench.status")
            out["wd"] = (await wd.read_data_value(), await wd.read_data_type(),
                         await wd.read_type_definition(),
                         (await (await wd.get_child("0:TrueState")).read_value()).Text)
            out["st"] = (await st.read_data_value(), await st.read_data_type())
            out["build"] = await c.get_node(
                ua.ObjectIds.Server_ServerStatus_BuildInfo).read_value()
            return out

    try:
        assert any("1 trusted client certificate(s)" in ln for ln in bench.lines), bench.lines
        got = run_client(session())
        with pytest.raises(ua.UaStatusCodeError) as e:
            run_client(refused(bad, "urn:crane-cosim:test:bad"), timeout=30)
        assert e.value.code == ua.StatusCodes.BadCertificateUntrusted, repr(e.value)
        with pytest.raises(ua.UaStatusCodeError) as e:
            run_client(refused(good, "urn:crane-cosim:test:other"), timeout=30)
        assert e.value.code == ua.StatusCodes.BadCertificateUriInvalid, repr(e.value)
        bench.p.send_signal(signal.SIGINT)
        assert bench.wait() == 130, bench.stderr
    finally:
        bench.kill()
    refusals = [ln for ln in bench.stdout.splitlines() if "refused" in ln]
    assert any("CN=stranger" in ln and "BadCertificateUntrusted" in ln for ln in refusals), \
        bench.stdout
    assert not any("trusted-client" in ln and "Untrusted" in ln for ln in refusals)
    # timestamps against the bench's own record of its frames
    d = read_csv(tmp_path / "hil-paper-slew-50t.csv")
    frame_wall = FRAME / FACTOR
    times = [s[0] for s in got["samples"]]
    assert times == sorted(times) and len(set(times)) > 1             # the clock advanced
    for t, src, srv, after, sw_src, sw_srv in got["samples"]:
        assert None not in (src, srv, sw_src, sw_srv)
        k = int(np.argmin(np.abs(d["time"] - t)))
        assert abs(d["time"][k] - t) < 1e-9, t                         # a recorded frame
        assert abs(src.timestamp() - d["wall_clock"][k]) <= frame_wall, (t, src)
        assert src <= srv <= after                                     # written, then read
        assert sw_src <= sw_srv <= after
    for name in MEASURED:
        lo, hi, unit_id, text, uri = got[name]
        v = declared[name]
        assert lo == (v.min if v.min is not None else -np.inf), name
        assert hi == (v.max if v.max is not None else np.inf), name
        assert text == v.unit and unit_id == opcua.unit_id(opcua.UNECE[v.unit]), name
        assert uri == "http://www.opcfoundation.org/UA/units/un/cefact"
    assert got["crane.slew.rate.cmd"][:2] == (-3.0, 3.0)               # as the FMU declares
    assert got["crane.payload.swing.x"][:3] == (-np.inf, np.inf, opcua.unit_id("C81"))  # rad
    assert got["crane.rope.tension"][2] == opcua.unit_id("NEW")        # N
    wd_dv, wd_type, wd_def, true_state = got["wd"]
    assert wd_dv.Value.VariantType == ua.VariantType.Boolean and wd_dv.Value.Value is True
    assert wd_type == ua.NodeId(ua.ObjectIds.Boolean)
    assert wd_def == ua.NodeId(ua.ObjectIds.TwoStateDiscreteType) and true_state
    st_dv, st_type = got["st"]
    assert st_dv.Value.VariantType == ua.VariantType.Int32 and st_dv.Value.Value == 0
    assert st_type == ua.NodeId(ua.ObjectIds.Int32)
    b = got["build"]
    assert b.ProductName == "crane-cosim" and b.ProductUri == "urn:crane-cosim"
    assert b.SoftwareVersion == md.version("crane-cosim") and "FreeOpcUa" not in (
        b.ManufacturerName + b.ProductName)
    assert b.BuildDate.year >= 2024


@pytest.mark.parametrize("files, words", [
    ({}, ["no certificate"]),
    ({"junk.der": b"not a certificate"}, ["junk.der", "not a DER"]),
    ({"cert.pem": b"-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n"},
     ["cert.pem", "not a PEM"]),
])
def test_trust_folder_problems_in_process(tmp_path, files, words):
    """check_security (before anything binds) names the trust folder's problem."""
    users = tmp_path / "users"
    users.write_text(f"op:{opcua.hash_password('s3cret')}\n")
    trust = tmp_path / "trust"
    trust.mkdir()
    for name, data in files.items():
        (trust / name).write_bytes(data)
    url = "opc.tcp://127.0.0.1:4840/crane-cosim"
    with pytest.raises(ValueError) as e:
        opcua.check_security(opcua.OpcuaConfig(url, users=str(users), trust=str(trust)))
    msg = str(e.value)
    assert msg.startswith("--opcua-trust") and all(w in msg for w in words), msg
    assert "\n" not in msg
    with pytest.raises(ValueError, match="--opcua-trust needs --opcua-users"):
        opcua.check_security(opcua.OpcuaConfig(url, trust=str(trust)))


def test_trust_folder_problem_exits_2_before_binding(ssp, tmp_path):
    users = tmp_path / "users"
    users.write_text(f"op:{opcua.hash_password('s3cret')}\n")
    (tmp_path / "trust").mkdir()
    (tmp_path / "trust" / "junk.der").write_bytes(b"not a certificate")
    msg = _refused(ssp, tmp_path, "--opcua", "opc.tcp://127.0.0.1:4840/crane-cosim",
                   "--opcua-users", str(users), "--opcua-trust", str(tmp_path / "trust"))
    assert "junk.der" in msg and "not a DER" in msg
