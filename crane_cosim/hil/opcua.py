"""The HIL bench's OPC UA server (issue 14): ``crane-cosim hil --opcua opc.tcp://HOST:PORT/PATH``.

Address space (namespace ``urn:crane-cosim``, registered first, so its index is **2**; a
client that wants to be sure reads the server's ``NamespaceArray`` and looks the URI up):

* one folder per component (``ns=2;s=crane``, ``ns=2;s=wind``, ``ns=2;s=bench``,
  ``ns=2;s=fault``) under ``Objects``;
* one variable per signal of the bench's command and state lists, node id
  ``ns=2;s=<component>.<variable>`` (e.g. ``ns=2;s=crane.payload.swing.x``), browse name the
  variable's name, ``Description`` the FMU variable's description;
* a measurement is a ``Double`` of type ``AnalogItemType`` (OPC UA Part 8) with the
  properties ``EURange`` (``Range``: the FMU variable's declared ``min``/``max``, an open side
  as -/+Infinity) and ``EngineeringUnits`` (``EUInformation``, UNECE code, :data:`UNECE`);
* a flag is a ``Boolean`` of type ``TwoStateDiscreteType`` (``TrueState``/``FalseState``)
  and a status an ``Int32`` (:data:`DATA_TYPES`: ``bench.watchdog`` and the fault flags
  ``fault.<name>`` are Booleans, ``bench.status`` an Int32; in 0.2.0 and before all were
  Doubles);
* always ``bench.time`` (simulation time of the last frame, s), ``bench.watchdog`` and
  ``bench.status`` (as in the UDP state datagram);
* every value carries a ``SourceTimestamp`` -- the wall-clock time (UTC) at which the bench
  started the frame that computed it, the CSV's ``wall_clock`` -- and a ``ServerTimestamp``
  (when the server thread wrote it into the address space); a value is written (and its
  timestamps renewed) when it changes;
* ``Server.ServerStatus.BuildInfo``: product ``crane-cosim``, its version, manufacturer,
  build date (:func:`build_info`).

Commands are writable (``CurrentRead | CurrentWrite``): a write of a finite Double reaches
the bench's command source at the next frame start like a UDP command and feeds the watchdog;
a non-finite value is refused with ``BadOutOfRange``, another type with ``BadTypeMismatch``.
Every other node of the namespace is read-only: a write is refused with ``BadNotWritable``.

Threads: the server runs in its own thread with its own asyncio event loop. The real-time
loop hands it a snapshot per frame through a single-slot mailbox (:meth:`OpcuaServer.publish`
stores a tuple in an attribute: no lock, no system call, no I/O); the server thread takes
the newest snapshot every ``period`` seconds of wall-clock time (default: one frame) and
writes the values that changed into its address space (subscriptions see them from there).
Command writes go the other way through a locked dict that the real-time loop takes only
when a counter says something is in it (:meth:`OpcuaServer.take_commands`).

Security (:func:`check_security`, decided before anything binds): an endpoint on loopback
(127.0.0.0/8, ``::1``, ``localhost``) takes anonymous clients without security. Any other
address needs either ``--opcua-users FILE`` -- then the server has a certificate (generated on
first use into ``--opcua-cert DIR``, default the users file's folder, and kept there; its
SHA-256 fingerprint is printed), offers only SecurityPolicy Basic256Sha256 with
SignAndEncrypt and only user name/password identities checked against the file -- or an
explicit ``--insecure``. The users file has one ``name:scrypt$N$r$p$salt$hash`` line per user
(hex salt and hash; ``#`` comments); ``python -m crane_cosim.hil.opcua adduser FILE NAME`` adds one
(it asks for the password). ``--opcua-trust DIR`` (with ``--opcua-users``): only client
application certificates found in DIR (``.der`` or ``.pem`` files) open a session; others are
refused with ``BadCertificateUntrusted`` (asyncua's ``TrustStore`` and
``CertificateValidator``, which also check the validity period and that the certificate's
URI is the client's application URI). Without it any client certificate is accepted.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import ipaddress
import math
import os
import re
import secrets
import sys
import threading
from datetime import datetime, timezone
from pathlib import Path
from urllib.parse import urlparse

__all__ = ["NAMESPACE", "UNECE", "DATA_TYPES", "OpcuaConfig", "OpcuaServer", "check_security",
           "parse_endpoint", "require_asyncua", "hash_password", "verify_password",
           "read_users", "unit_id", "data_type", "build_info", "trusted_certificates"]

NAMESPACE = "urn:crane-cosim"
#: SI unit as the FMUs declare it -> UNECE Recommendation 20 common code
UNECE = {"m": "MTR", "s": "SEC", "rad": "C81", "rad/s": "2A", "N": "NEW", "m/s": "MTS",
         "kg": "KGM", "N.m": "NU", "m/s2": "MSK", "N/m": "4P", "m2": "MTK", "kg/m3": "KMQ",
         "1/s": "C97", "1": "C62"}
UNECE_URI = "http://www.opcfoundation.org/UA/units/un/cefact"
ALWAYS = ("bench.time", "bench.watchdog", "bench.status")
#: signals that are no measurement: ``name: (OPC UA data type, TrueState, FalseState)``;
#: every other signal is a Double AnalogItemType; a fault flag ``fault.<name>`` is a Boolean
#: ("active"/"inactive")
DATA_TYPES = {"bench.watchdog": ("Boolean", "holding the drives", "released"),
              "bench.status": ("Int32", None, None)}
_FAULT_FLAG = ("Boolean", "active", "inactive")
#: the files asyncua's TrustStore loads from a trust folder (its own rule, repeated here so
#: that a file it would choke on is named before anything binds)
_TRUST_FILE = re.compile(r".*(der|pem)")
_SCRYPT = (2**14, 8, 1)


def unit_id(code: str) -> int:
    """The EUInformation ``UnitId`` of a UNECE code (OPC UA Part 8: the code's ASCII
    characters packed into an Int32, first character highest)."""
    v = 0
    for c in code:
        v = (v << 8) | ord(c)
    return v


def data_type(name: str, flags=()) -> tuple:
    """``(data type, TrueState, FalseState)`` of a signal on OPC UA (:data:`DATA_TYPES`);
    ``flags``: the fault flags in the bench's signal table."""
    if name in DATA_TYPES:
        return DATA_TYPES[name]
    return _FAULT_FLAG if name in flags else ("Double", None, None)


def build_info() -> dict:
    """What ``Server.ServerStatus.BuildInfo`` says: the installed distribution's name,
    version and author (``importlib.metadata``; the package's own ``__version__`` where it is
    not installed) and the build date: the modification time of the package's
    ``__init__.py`` (a wheel keeps the time it was built; a checkout the last edit)."""
    import importlib.metadata as md

    import crane_cosim

    try:
        meta = md.metadata("crane-cosim")
        version = meta["Version"]
        maker = meta.get("Author") or meta.get("Author-email") or ""
    except md.PackageNotFoundError:
        version, maker = crane_cosim.__version__, ""
    built = datetime.fromtimestamp(Path(crane_cosim.__file__).stat().st_mtime, timezone.utc)
    return {"product_uri": NAMESPACE, "manufacturer_name": maker or "crane-cosim project",
            "product_name": "crane-cosim", "software_version": str(version),
            "build_number": str(version), "build_date": built}


def trusted_certificates(folder) -> list[Path]:
    """The certificate files of a ``--opcua-trust`` folder (ValueError, one line, for a
    missing folder, a file that is not a DER or PEM certificate, or no certificate at all).
    PEM is read from ``.pem`` files, DER from any other (asyncua's rule)."""
    import asyncio

    from asyncua.crypto import uacrypto

    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"--opcua-trust {folder}: not a folder")
    files = sorted(p for p in folder.glob("*.*")
                   if p.is_file() and _TRUST_FILE.match(p.name.lower()))
    for p in files:
        try:
            asyncio.run(uacrypto.load_certificate(p))
        except OSError as e:
            raise ValueError(f"--opcua-trust {p}: cannot read ({e.strerror})") from None
        except Exception:  # noqa: BLE001 - cryptography's parse errors vary by version
            kind = "PEM" if p.suffix.lower() == ".pem" else "DER"
            raise ValueError(f"--opcua-trust {p}: not a {kind} X.509 certificate (PEM is "
                             "read from .pem files, DER from .der files)") from None
    if not files:
        raise ValueError(f"--opcua-trust {folder}: no certificate (.der or .pem file) in it; "
                         "every client would be refused")
    return files


def require_asyncua():
    try:
        import asyncua  # noqa: F401
    except ImportError:
        raise ValueError("--opcua needs asyncua: pip install 'crane-cosim[hil]'") from None


def parse_endpoint(url: str) -> tuple[str, int]:
    u = urlparse(str(url))
    if u.scheme != "opc.tcp":
        raise ValueError(f"--opcua {url!r}: expected opc.tcp://HOST:PORT/PATH")
    try:
        port = u.port
    except ValueError:
        raise ValueError(f"--opcua {url!r}: bad port") from None
    if not u.hostname or port is None:
        raise ValueError(f"--opcua {url!r}: expected opc.tcp://HOST:PORT/PATH (host and port)")
    return u.hostname, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:                   # a host name: not known to be loopback
        return False


# -- users ------------------------------------------------------------------------------------
def hash_password(password: str, salt: bytes | None = None) -> str:
    n, r, p = _SCRYPT
    salt = salt or secrets.token_bytes(16)
    h = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    return f"scrypt${n}${r}${p}${salt.hex()}${h.hex()}"


def verify_password(password: str, record: str) -> bool:
    try:
        scheme, n, r, p, salt, h = record.split("$")
        if scheme != "scrypt":
            return False
        got = hashlib.scrypt(password.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r),
                             p=int(p), dklen=len(h) // 2)
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got.hex(), h)


def _record_problem(rec: str) -> str | None:
    """What is wrong with a password record (None: usable): the scrypt parameters must be
    ones ``hashlib.scrypt`` takes, salt and hash hexadecimal, the hash 16 bytes or more."""
    parts = rec.split("$")
    if len(parts) != 6 or parts[0] != "scrypt":
        return "expected scrypt$N$r$p$salt$hash after the name"
    _, n, r, p, salt, h = parts
    if not all(x.isdigit() for x in (n, r, p)):
        return "N, r and p must be whole numbers"
    n_, r_, p_ = int(n), int(r), int(p)
    if n_ < 2 or n_ & (n_ - 1) or not 1 <= r_ <= 64 or not 1 <= p_ <= 64 \
            or 128 * n_ * r_ > 1 << 30:
        return f"scrypt N={n} r={r} p={p} is not usable (N a power of two, r, p 1..64)"
    try:
        salt_b, h_b = bytes.fromhex(salt), bytes.fromhex(h)
    except ValueError:
        return "salt and hash must be hexadecimal"
    if not salt_b or len(h_b) < 16:
        return "empty salt or a hash shorter than 16 bytes"
    return None


def read_users(path: str | Path) -> dict[str, str]:
    """``{name: record}`` of a users file (ValueError, one line, if unusable)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"--opcua-users {path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError as e:
        line = path.read_bytes()[:e.start].count(b"\n") + 1
        raise ValueError(f"--opcua-users {path}:{line}: not a text file (byte {e.start} is "
                         "not UTF-8)") from None
    users = {}
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, rec = line.partition(":")
        problem = _record_problem(rec) if sep and name else "expected name:scrypt$..."
        if problem:
            raise ValueError(f"--opcua-users {path}:{i}: {problem}; a line is "
                             "name:scrypt$N$r$p$salt$hash (python -m crane_cosim.hil.opcua "
                             "adduser FILE NAME)")
        if name in users:
            raise ValueError(f"--opcua-users {path}:{i}: user {name!r} named twice")
        users[name] = rec
    if not users:
        raise ValueError(f"--opcua-users {path}: no users")
    return users


class OpcuaConfig:
    """What ``--opcua*`` asked for, checked (:func:`check_security`) before anything binds."""

    def __init__(self, url, rate=None, users=None, cert=None, insecure=False, trust=None):
        self.url, self.rate, self.users_file, self.cert_dir = url, rate, users, cert
        self.trust_dir = trust
        self.trusted: list[Path] = []
        self.insecure = bool(insecure)
        self.host, self.port = parse_endpoint(url)
        self.secure = False
        self.users: dict[str, str] = {}


def check_security(cfg: OpcuaConfig) -> OpcuaConfig:
    """Decide the security mode; ValueError (one line) for a non-loopback endpoint without
    users (and so a certificate) or ``--insecure``. Binds nothing."""
    if cfg.rate is not None and not (math.isfinite(cfg.rate) and cfg.rate > 0):
        raise ValueError(f"--opcua-rate {cfg.rate!r} must be a finite number > 0 (Hz)")
    if cfg.users_file and cfg.insecure:
        raise ValueError("--opcua-users and --insecure exclude each other")
    if cfg.cert_dir and not cfg.users_file:
        raise ValueError("--opcua-cert needs --opcua-users FILE (the secure endpoint takes "
                         "user name/password identities only)")
    if cfg.trust_dir and not cfg.users_file:
        raise ValueError("--opcua-trust needs --opcua-users FILE (client certificates are "
                         "checked on the secure endpoint)")
    if cfg.users_file:
        cfg.users = read_users(cfg.users_file)
        if cfg.trust_dir:
            cfg.trusted = trusted_certificates(cfg.trust_dir)
        cfg.secure = True
        cfg.cert_dir = cfg.cert_dir or str(Path(cfg.users_file).resolve().parent)
    elif not is_loopback(cfg.host) and not cfg.insecure:
        raise ValueError(f"--opcua {cfg.url}: {cfg.host} is not loopback; refusing to serve it "
                         "without security: give --opcua-users FILE (Basic256Sha256 "
                         "SignAndEncrypt, certificate generated in --opcua-cert DIR) or "
                         "--insecure")
    return cfg


def _certificate(cert_dir: Path, host: str):
    """``(cert.der, key.pem, sha256 fingerprint, generated?)``: the stored certificate, made
    on first use (self-signed, RSA 2048, application URI ``urn:crane-cosim:bench``)."""
    from asyncua.crypto import cert_gen
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID

    cert_dir.mkdir(parents=True, exist_ok=True)
    der, pem = cert_dir / "crane-cosim-opcua.der", cert_dir / "crane-cosim-opcua.key.pem"
    made = False
    if not (der.is_file() and pem.is_file()):
        key = cert_gen.generate_private_key()
        names = [x509.UniformResourceIdentifier("urn:crane-cosim:bench"), x509.DNSName(host)]
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            pass
        cert = cert_gen.generate_self_signed_app_certificate(
            key, "crane-cosim bench", {}, names,
            extended=[ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH],
            days=3650)
        fd = os.open(pem, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(cert_gen.dump_private_key_as_pem(key))
        der.write_bytes(cert.public_bytes(serialization.Encoding.DER))
        made = True
    cert = x509.load_der_x509_certificate(der.read_bytes())
    fp = cert.fingerprint(hashes.SHA256()).hex(":").upper()
    return der, pem, fp, made


class _Users:
    """asyncua user manager: user name/password from the users file, nothing else."""

    def __init__(self, users):
        self.users = users

    def get_user(self, iserver, username=None, password=None, certificate=None):
        from asyncua.crypto.permission_rules import User, UserRole

        rec = self.users.get(username or "")
        if rec is not None and password is not None and verify_password(password, rec):
            return User(role=UserRole.User, name=username)
        return None


def _guard_sessions(server, ua, offered, trust=False) -> None:
    """Refuse CreateSession and ActivateSession (BadSecurityPolicyRejected) on a secure
    channel whose policy and mode are not among ``offered`` (``{(policy URI, mode)}``).

    OPC UA lets every server open a SecurityPolicy None channel for discovery
    (GetEndpoints), and asyncua then also creates and activates sessions on it: a client
    that skips endpoint matching could log in on the "SignAndEncrypt only" endpoint with
    its password in clear. With ``trust`` (``--opcua-trust``) a CreateSession must carry
    the channel's own client certificate (asyncua's validator sees only that one and skips
    the check when it is absent). The check runs in asyncua's per-connection message processor
    before the session services; servers without the attribute are not affected."""
    from asyncua.server import uaprocessor

    server.iserver.crane_cosim_channels = frozenset(offered)
    server.iserver.crane_cosim_trust = bool(trust)
    cls = uaprocessor.UaProcessor
    if getattr(cls, "_crane_cosim_guarded", False):
        return
    session_services = {ua.NodeId(ua.ObjectIds.CreateSessionRequest_Encoding_DefaultBinary),
                        ua.NodeId(ua.ObjectIds.ActivateSessionRequest_Encoding_DefaultBinary)}
    original = cls._process_message

    create = ua.NodeId(ua.ObjectIds.CreateSessionRequest_Encoding_DefaultBinary)

    async def _process_message(self, typeid, requesthdr, seqhdr, body):
        allowed = getattr(self.iserver, "crane_cosim_channels", None)
        if allowed is not None and typeid in session_services:
            policy = self._connection.security_policy
            if (policy.URI, policy.Mode) not in allowed:
                raise ua.uaerrors.BadSecurityPolicyRejected
            if typeid == create and getattr(self.iserver, "crane_cosim_trust", False):
                # asyncua validates the CreateSession's ClientCertificate only when one is
                # sent: with a trust list it must be there and be the channel's certificate
                from asyncua.ua.ua_binary import struct_from_binary

                params = struct_from_binary(ua.CreateSessionParameters, body.copy())
                if not params.ClientCertificate \
                        or params.ClientCertificate != policy.peer_certificate:
                    raise ua.uaerrors.BadCertificateInvalid
        return await original(self, typeid, requesthdr, seqhdr, body)

    cls._process_message = _process_message
    cls._crane_cosim_guarded = True


class _Validator:
    """asyncua's CertificateValidator on a TrustStore of the ``--opcua-trust`` folder (period
    of validity, application URI, trust); a refusal is one line on the bench's output."""

    def __init__(self, folder, out):
        from asyncua.crypto.truststore import TrustStore
        from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

        o = CertificateValidatorOptions
        self.store = TrustStore([Path(folder)], [])
        self.check = CertificateValidator(o.TIME_RANGE | o.URI | o.TRUSTED, self.store)
        self.folder, self.out, self.refused = folder, out, 0

    async def __call__(self, cert, app):
        from asyncua.common.utils import ServiceError
        from asyncua.ua import StatusCodes

        try:
            await self.check(cert, app)
        except ServiceError as e:
            self.refused += 1
            name = {v: k for k, v in vars(StatusCodes).items() if isinstance(v, int)}.get(
                e.code, hex(e.code))
            print(f"hil: OPC UA client {cert.subject.rfc4514_string()} "
                  f"({app.ApplicationUri}) refused: {name} (--opcua-trust {self.folder})",
                  file=self.out, flush=True)
            raise


class OpcuaServer:
    """The server thread. ``signals``: ``[(name, unit, description, writable[, min, max,
    (data type, TrueState, FalseState)])]`` in the order of the snapshot's values (without
    the last three: unbounded Doubles); ``period``: seconds of wall-clock time between
    updates."""

    def __init__(self, cfg: OpcuaConfig, signals, period: float, out=None):
        self.cfg = cfg
        self.signals = [tuple(s) + (None, None, ("Double", None, None))[len(s) - 4:]
                        for s in signals]
        self.names = [s[0] for s in self.signals]
        self.period = float(period)
        self.out = out or sys.stdout
        self.commands = [s[0] for s in self.signals if s[3]]
        self._slot = None                       # the newest snapshot (a tuple of values)
        self._lock = threading.Lock()
        self._pending: dict[str, float] = {}
        self.writes = 0                         # accepted command writes (server thread)
        self._taken = 0
        self.refused = 0
        self.updates = 0
        self._thread = None
        self._loop = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self.endpoint = cfg.url
        self.fingerprint = None
        #: ``{command name: (min, max)}``: a write outside is answered BadOutOfRange
        self.ranges: dict[str, tuple[float, float]] = {}

    # -- the real-time side -------------------------------------------------------------
    def publish(self, values: tuple, wall_ns: int | None = None) -> None:
        """The newest snapshot: ``values`` in the order of the signals, computed in the frame
        that started at ``wall_ns`` (``time.time_ns()``; None: now, taken by the server)."""
        self._slot = (values, wall_ns)

    def take_commands(self) -> dict | None:
        """The command writes since the last call (``{name: value}``), or None."""
        if self.writes == self._taken:
            return None
        with self._lock:
            got, self._pending = self._pending, {}
            self._taken = self.writes
        return got

    # -- life cycle ----------------------------------------------------------------------
    def start(self, timeout: float = 120.0) -> None:
        """Start the server thread and wait until it serves (asyncua's own start, loading
        the standard address space, took 21-36 s on the loaded 2-core development machine:
        hence the generous bound)."""
        self._thread = threading.Thread(target=self._main, name="opcua", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise ValueError(f"--opcua {self.cfg.url}: the server did not start within "
                             f"{timeout:g} s")
        if self._error is not None:
            e = self._error
            msg = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise ValueError(f"--opcua {self.cfg.url}: cannot start the server "
                             f"({' '.join(str(msg).split())})")

    def stop(self, timeout: float = 10.0) -> None:
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout)

    def _main(self):
        import logging

        logging.getLogger("asyncua").setLevel(logging.ERROR)
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as e:  # noqa: BLE001 - reported to the starting thread
            self._error = e
        finally:
            self._ready.set()
            loop.close()

    async def _serve(self):
        from asyncua import Server, ua

        self._stop = asyncio.Event()
        cfg = self.cfg
        server = Server(user_manager=_Users(cfg.users) if cfg.secure else None)
        await server.init()
        server.set_endpoint(cfg.url)
        server.set_server_name("crane-cosim HIL bench")
        await server.set_application_uri("urn:crane-cosim:bench")
        info = build_info()
        server.product_uri = info["product_uri"]
        await server.set_build_info(**info)
        self.validator = None
        if cfg.secure and cfg.trust_dir:
            import logging

            logging.getLogger("asyncuagds").setLevel(logging.CRITICAL)  # (tracebacks)
            self.validator = _Validator(cfg.trust_dir, self.out)
            await self.validator.store.load()
            server.set_certificate_validator(self.validator)
        if cfg.secure:
            der, pem, fp, made = _certificate(Path(cfg.cert_dir), cfg.host)
            await server.load_certificate(str(der))
            await server.load_private_key(str(pem))
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            server.set_identity_tokens([ua.UserNameIdentityToken])
            self.fingerprint = fp
            print(f"hil: OPC UA certificate {der}{' (generated)' if made else ''}, SHA-256 "
                  f"fingerprint {fp}", file=self.out, flush=True)
        else:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
            server.set_identity_tokens([ua.AnonymousIdentityToken])
        from asyncua.crypto import security_policies as sp

        _guard_sessions(server, ua, {(sp.SecurityPolicyBasic256Sha256.URI,
                                      ua.MessageSecurityMode.SignAndEncrypt)} if cfg.secure
                        else {(sp.SecurityPolicyNone.URI, ua.MessageSecurityMode.None_)},
                        trust=self.validator is not None)
        idx = await server.register_namespace(NAMESPACE)
        self.ns = idx
        await self._build(server, idx, ua)
        self._wrap_writes(server, ua)
        async with server:
            self._ready.set()
            await self._feed(server, ua)

    async def _build(self, server, idx, ua):
        """The folders and variables (module docstring): a Double as AnalogItemType with
        EURange and EngineeringUnits, a Boolean as TwoStateDiscreteType with TrueState and
        FalseState, an Int32 as BaseDataVariableType. The variables and their properties go
        in as two AddNodes calls (asyncua's ``instantiate`` browses the type per node: it
        took as long as the server's own start on a loaded machine)."""
        objects = server.nodes.objects
        folders = {}
        self._nodes, self._types = [], []
        O, read, write = ua.ObjectIds, ua.AccessLevel.CurrentRead.mask, \
            ua.AccessLevel.CurrentWrite.mask
        typedef = {"Double": O.AnalogItemType, "Boolean": O.TwoStateDiscreteType,
                   "Int32": O.BaseDataVariableType}
        initial = {"Double": 0.0, "Boolean": False, "Int32": 0}

        def item(nid, parent, qn, value, vt, datatype, desc, typedef_id, ref, access):
            a = ua.VariableAttributes()
            a.Description = ua.LocalizedText(desc)
            a.DisplayName = ua.LocalizedText(qn.Name)
            a.DataType = ua.NodeId(datatype)
            a.Value = ua.Variant(value, vt)
            a.ValueRank = ua.ValueRank.Scalar
            a.ArrayDimensions = None
            a.WriteMask = a.UserWriteMask = 0
            a.Historizing = False
            a.AccessLevel = a.UserAccessLevel = access
            n = ua.AddNodesItem()
            n.RequestedNewNodeId, n.BrowseName, n.NodeClass = nid, qn, ua.NodeClass.Variable
            n.ParentNodeId, n.ReferenceTypeId = parent, ua.NodeId(ref)
            n.TypeDefinition, n.NodeAttributes = ua.NodeId(typedef_id), a
            return n

        variables, properties = [], []

        def prop(name, parent, pname, value, vt, datatype):
            properties.append(item(ua.NodeId(f"{name}.{pname}", idx), parent,
                                   ua.QualifiedName(pname, 0), value, vt, datatype, pname,
                                   O.PropertyType, O.HasProperty, read))

        for name, unit, desc, writable, lo, hi, (kind, true, false) in self.signals:
            comp, _, var = name.partition(".")
            if comp not in folders:
                folders[comp] = await objects.add_folder(ua.NodeId(comp, idx),
                                                         ua.QualifiedName(comp, idx))
            nid = ua.NodeId(name, idx)
            vt = getattr(ua.VariantType, kind)
            variables.append(item(nid, folders[comp].nodeid, ua.QualifiedName(var, idx),
                                  initial[kind], vt, vt.value, desc or name, typedef[kind],
                                  O.HasComponent, read | (write if writable else 0)))
            if kind == "Double":
                rng = ua.Range(Low=-math.inf if lo is None else float(lo),
                               High=math.inf if hi is None else float(hi))
                prop(name, nid, "EURange", rng, ua.VariantType.ExtensionObject, O.Range)
                code = UNECE.get(unit)
                if code is not None:
                    eu = ua.EUInformation(NamespaceUri=UNECE_URI, UnitId=unit_id(code),
                                          DisplayName=ua.LocalizedText(unit),
                                          Description=ua.LocalizedText(f"{unit} (UNECE {code})"))
                    prop(name, nid, "EngineeringUnits", eu, ua.VariantType.ExtensionObject,
                         O.EUInformation)
            elif kind == "Boolean":
                for pname, text in (("TrueState", true), ("FalseState", false)):
                    prop(name, nid, pname, ua.LocalizedText(text),
                         ua.VariantType.LocalizedText, O.LocalizedText)
            self._nodes.append(nid)
            self._types.append((vt, bool if kind == "Boolean" else int if kind == "Int32"
                                else float))
        for batch in (variables, properties):
            for res in await server.iserver.isession.add_nodes(batch):
                res.StatusCode.check()
        self._readonly = {n for n, s in zip(self._nodes, self.signals) if not s[3]}
        self._command_of = {n: s[0] for n, s in zip(self._nodes, self.signals) if s[3]}

    def _wrap_writes(self, server, ua):
        """Our namespace's rules in front of asyncua's write service: BadNotWritable for a
        read-only node (asyncua says BadUserAccessDenied), finite Doubles only for a command;
        accepted command writes go to the mailbox."""
        svc = server.iserver.attribute_service
        orig = svc.write
        readonly, command_of, idx = self._readonly, self._command_of, self.ns
        ranges = self.ranges

        async def write(params, user=None, **kw):
            items = list(params.NodesToWrite)
            res = [None] * len(items)
            rest = []
            for i, wv in enumerate(items):
                nid = wv.NodeId
                if nid.NamespaceIndex != idx or wv.AttributeId != ua.AttributeIds.Value:
                    if nid.NamespaceIndex == idx:
                        res[i] = ua.StatusCode(ua.StatusCodes.BadNotWritable)
                    else:
                        rest.append(i)
                    continue
                if nid in readonly or nid not in command_of:
                    res[i] = ua.StatusCode(ua.StatusCodes.BadNotWritable)
                    continue
                var = wv.Value.Value if wv.Value is not None else None
                status = wv.Value.StatusCode if wv.Value is not None else None
                lo, hi = ranges.get(command_of[nid], (-math.inf, math.inf))
                if status is not None and not ua.StatusCode(status.value).is_good():
                    # a value its writer marks Bad (or Uncertain) is no command: refused,
                    # the node keeps its good value (writing a status is optional, Part 4)
                    res[i] = ua.StatusCode(ua.StatusCodes.BadWriteNotSupported)
                elif var is None or var.VariantType != ua.VariantType.Double \
                        or not isinstance(var.Value, float):
                    res[i] = ua.StatusCode(ua.StatusCodes.BadTypeMismatch)
                elif not (math.isfinite(var.Value) and lo <= var.Value <= hi):
                    res[i] = ua.StatusCode(ua.StatusCodes.BadOutOfRange)
                else:
                    rest.append(i)
            if rest:
                sub = ua.WriteParameters(NodesToWrite=[items[i] for i in rest])
                got = await (orig(sub, user=user) if user is not None else orig(sub))
                for i, st in zip(rest, got):
                    res[i] = st
                    nid = items[i].NodeId
                    if st.is_good() and nid in command_of:
                        with self._lock:
                            self._pending[command_of[nid]] = float(items[i].Value.Value.Value)
                            self.writes += 1
            self.refused += sum(1 for r in res if not r.is_good())
            return res

        svc.write = write

    async def _feed(self, server, ua):
        import time

        last = None
        shown = [None] * len(self._nodes)
        write = server.iserver.aspace.write_attribute_value
        Value, DataValue, Variant = ua.AttributeIds.Value, ua.DataValue, ua.Variant
        types = self._types
        utc, stamp = timezone.utc, datetime.fromtimestamp
        stop = self._stop
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), self.period)
                break
            except asyncio.TimeoutError:
                pass
            snap = self._slot
            if snap is None or snap is last:
                continue
            last = snap
            values, wall_ns = snap
            now = stamp(time.time_ns() * 1e-9, utc)
            source = now if wall_ns is None else stamp(wall_ns * 1e-9, utc)
            for i, v in enumerate(values):
                if v != shown[i]:
                    shown[i] = v
                    vt, cast = types[i]
                    await write(self._nodes[i], Value, DataValue(
                        Variant(cast(v), vt), SourceTimestamp=source, ServerTimestamp=now))
            self.updates += 1


def _adduser(argv):
    import getpass

    if len(argv) != 2:
        print("usage: python -m crane_cosim.hil.opcua adduser FILE NAME", file=sys.stderr)
        return 2
    path, name = Path(argv[0]), argv[1]
    if ":" in name or not name.strip():
        print("adduser: a user name without ':'", file=sys.stderr)
        return 2
    pw = getpass.getpass(f"password for {name}: ") if sys.stdin.isatty() else \
        sys.stdin.readline().rstrip("\n")
    if not pw:
        print("adduser: empty password", file=sys.stderr)
        return 2
    lines = [ln for ln in (path.read_text().splitlines() if path.exists() else [])
             if ln.partition(":")[0] != name]
    lines.append(f"{name}:{hash_password(pw)}")
    path.write_text("\n".join(lines) + "\n")
    os.chmod(path, 0o600)
    print(f"{path}: user {name}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "adduser":
        sys.exit(_adduser(sys.argv[2:]))
    print("usage: python -m crane_cosim.hil.opcua adduser FILE NAME", file=sys.stderr)
    sys.exit(2)
