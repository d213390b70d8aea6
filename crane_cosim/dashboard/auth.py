"""The dashboard off loopback: HTTPS with a self-signed certificate and a log-in form checked
against a users file (the OPC UA server's format; the caller gives ``cfg.verify``).

The certificate (RSA 2048, ten years, the host as subject alternative name) and its key are
made on first use in the users file's folder (``crane-cosim-dashboard.pem``,
``crane-cosim-dashboard.key.pem``, the key readable by its owner only) and kept; the
SHA-256 fingerprint is printed so that a user can check what the browser shows. A log-in
sets a signed cookie (secure, HttpOnly, SameSite=Strict) valid for the server's life.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path

__all__ = ["FileAuth", "make_certificate", "secure_setup"]

COOKIE = "crane_cosim_user"

_FORM = """<!doctype html><html><head><title>crane-cosim dashboard: log in</title></head>
<body style="font-family:sans-serif;max-width:24em;margin:4em auto">
<h2>crane-cosim dashboard</h2>{error}
<form method="post" action="/login">
<input type="hidden" name="next" value="{next}">
<p><label>user <input name="username" autofocus></label></p>
<p><label>password <input name="password" type="password"></label></p>
<p><button type="submit">log in</button></p></form></body></html>"""


def _safe_next(url: str) -> str:
    return url if url.startswith("/") and not url.startswith("//") else "/"


def _auth_provider_base():
    from bokeh.server.auth_provider import AuthProvider

    return AuthProvider


class FileAuth:
    """A Bokeh ``AuthProvider`` (made by :meth:`__new__` on first use so that bokeh is
    imported only when a secure dashboard is served)."""

    def __new__(cls, verify):
        import html

        from tornado.web import RequestHandler

        base = _auth_provider_base()

        class Login(RequestHandler):
            def get(self):
                nxt = html.escape(_safe_next(self.get_argument("next", "/")))
                self.write(_FORM.format(error="", next=nxt))

            def post(self):
                user = self.get_argument("username", "")
                ok = False
                try:
                    ok = verify(user, self.get_argument("password", ""))
                except Exception:  # noqa: BLE001 - a bad log-in is a refusal
                    ok = False
                if ok:
                    self.set_secure_cookie(COOKIE, user, expires_days=None, secure=True,
                                           httponly=True, samesite="Strict")
                    self.redirect(_safe_next(self.get_argument("next", "/")))
                    return
                self.set_status(401)
                self.write(_FORM.format(error="<p style='color:#d62728'>wrong user name "
                                        "or password</p>",
                                        next=html.escape(_safe_next(
                                            self.get_argument("next", "/")))))

        class _Provider(base):
            @property
            def get_user(self):
                def get_user(handler):
                    v = handler.get_secure_cookie(COOKIE)
                    return v.decode() if v else None
                return get_user

            @property
            def login_url(self):
                return "/login"

            @property
            def login_handler(self):
                return Login

        return _Provider()


def make_certificate(folder: Path, host: str):
    """``(cert.pem, key.pem, sha256 fingerprint, made?)`` in ``folder`` (made on first use)."""
    try:
        import datetime

        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import rsa
        from cryptography.x509.oid import NameOID
    except ImportError:
        raise ValueError("--dashboard-users needs cryptography for its TLS certificate: pip "
                         "install 'crane-cosim[dashboard]'") from None
    folder.mkdir(parents=True, exist_ok=True)
    cert_p, key_p = folder / "crane-cosim-dashboard.pem", folder / "crane-cosim-dashboard.key.pem"
    made = False
    if not (cert_p.is_file() and key_p.is_file()):
        key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "crane-cosim dashboard")])
        alt = [x509.DNSName(host)]
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            pass
        now = datetime.datetime.now(datetime.timezone.utc)
        cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=3650))
                .add_extension(x509.SubjectAlternativeName(alt), critical=False)
                .sign(key, hashes.SHA256()))
        fd = os.open(key_p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key.private_bytes(serialization.Encoding.PEM,
                                      serialization.PrivateFormat.TraditionalOpenSSL,
                                      serialization.NoEncryption()))
        cert_p.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        made = True
    cert = x509.load_pem_x509_certificate(cert_p.read_bytes())
    return cert_p, key_p, cert.fingerprint(hashes.SHA256()).hex(":").upper(), made


def secure_setup(cfg, out) -> None:
    """The TLS files of a secure ``cfg`` (``cfg.verify`` set by the caller), printed."""
    folder = Path(cfg.users_file).resolve().parent
    cert, key, fp, made = make_certificate(folder, cfg.host)
    cfg.tls = (str(cert), str(key))
    cfg.fingerprint = fp
    print(f"dashboard: TLS certificate {cert}{' (generated)' if made else ''}, SHA-256 "
          f"fingerprint {fp}", file=out, flush=True)
