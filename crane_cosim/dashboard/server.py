"""The dashboard's web server: Bokeh's server (tornado) in a thread of its own with its own
event loop, serving :func:`~.page.build_document` at ``/`` to every browser that connects.

Security (:func:`check_security`, decided before anything binds): a loopback address
(127.0.0.0/8, ``::1``, ``localhost``) serves anyone on this machine, without TLS. Any other
address needs either a users file (``--dashboard-users FILE``, the format of OPC UA's
``--opcua-users``: one ``name:scrypt$...`` line per user, ``python -m crane_cosim.hil.opcua
adduser FILE NAME``) -- then the page is served over HTTPS only (a self-signed certificate
made on first use in the users file's folder, its SHA-256 fingerprint printed) behind a
log-in form checked against the file -- or an explicit ``--insecure``.
"""

from __future__ import annotations

import ipaddress
import sys
import threading

__all__ = ["DashboardConfig", "DashboardServer", "check_security", "require_bokeh",
           "parse_dashboard_address"]


def require_bokeh() -> None:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        raise ValueError("--dashboard needs bokeh: pip install 'crane-cosim[dashboard]'") \
            from None


def parse_dashboard_address(text: str, what: str = "--dashboard") -> tuple[str, int]:
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT (e.g. 127.0.0.1:5006)")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{what} {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{what} {text!r}: port {p} out of range")
    return host, p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:                     # a host name: not known to be loopback
        return False


class DashboardConfig:
    """What ``--dashboard*`` asked for; :func:`check_security` decides, binding nothing.
    ``users``: ``{name: record}`` read from the users file by the caller; ``verify(name,
    password)``: the check of a log-in; ``tls``: ``(certfile, keyfile)`` PEM paths, made by
    the caller's ``make_tls()`` once security is decided."""

    def __init__(self, address: str, users_file=None, insecure: bool = False,
                 rate: float = 10.0):
        self.text = address
        self.rate = rate
        self.host, self.port = parse_dashboard_address(address)
        self.users_file = users_file
        self.insecure = bool(insecure)
        self.secure = False
        self.verify = None
        self.tls = None
        self.fingerprint = None


def check_security(cfg: DashboardConfig) -> DashboardConfig:
    """ValueError (one line) for a non-loopback address without a users file or
    ``--insecure``; a users file is read (and checked) as OPC UA reads its own. Binds
    nothing."""
    import math

    if not (isinstance(cfg.rate, (int, float)) and math.isfinite(cfg.rate)
            and 0 < cfg.rate <= 50):
        raise ValueError(f"--dashboard-rate {cfg.rate!r} must be a number > 0 and <= 50 "
                         "(page updates per second)")
    if cfg.users_file and cfg.insecure:
        raise ValueError("--dashboard-users and --insecure exclude each other for the "
                         "dashboard")
    if cfg.users_file:
        from ..hil.opcua import read_users, verify_password

        try:
            users = read_users(cfg.users_file)
        except ValueError as e:                 # its messages name OPC UA's option
            raise ValueError(str(e).replace("--opcua-users", "--dashboard-users")) from None
        cfg.secure = True
        cfg.verify = lambda name, password: (name in users
                                             and verify_password(password, users[name]))
    elif not is_loopback(cfg.host) and not cfg.insecure:
        raise ValueError(f"--dashboard {cfg.text}: {cfg.host} is not loopback; refusing to "
                         "serve it without security: give --dashboard-users FILE (HTTPS "
                         "and a log-in, the users file of --opcua-users) or --insecure")
    return cfg


class DashboardServer:
    """Bokeh's server in its own thread. ``make_doc(doc)`` fills each session's document."""

    def __init__(self, cfg: DashboardConfig, make_doc, out=None):
        self.cfg = cfg
        self.make_doc = make_doc
        self.out = out or sys.stdout
        self._thread = None
        self._loop = None
        self._server = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.port = None
        self.sessions = 0

    @property
    def url(self) -> str:
        scheme = "https" if self.cfg.tls else "http"
        host = self.cfg.host
        if ":" in host:
            host = f"[{host}]"
        return f"{scheme}://{host}:{self.port}/"

    def start(self, timeout: float = 30.0) -> None:
        self._thread = threading.Thread(target=self._main, name="dashboard", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise ValueError(f"--dashboard {self.cfg.text}: the server did not start within "
                             f"{timeout:g} s")
        if self._error is not None:
            e = self._error
            msg = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
            raise ValueError(f"--dashboard {self.cfg.text}: cannot serve "
                             f"({' '.join(str(msg).split())})")

    def stop(self, timeout: float = 10.0) -> None:
        loop = self._loop
        if loop is not None and self._thread is not None and self._thread.is_alive():
            loop.add_callback(self._shutdown)
        if self._thread is not None:
            self._thread.join(timeout)

    def _shutdown(self):
        try:
            if self._server is not None:
                self._server.stop(wait=False)
        finally:
            self._loop.stop()

    def _main(self):
        import asyncio
        import logging

        for name in ("bokeh", "tornado"):
            logging.getLogger(name).setLevel(logging.ERROR)
        aloop = asyncio.new_event_loop()
        asyncio.set_event_loop(aloop)
        try:
            # bokeh's plotting modules load here, not in the first session's callback
            import bokeh.layouts  # noqa: F401
            import bokeh.plotting  # noqa: F401
            from tornado.ioloop import IOLoop

            self._loop = IOLoop.current()
            self._server = self._make_server(self._loop)
            self.port = self._server.port
            self._server.start()
        except BaseException as e:  # noqa: BLE001 - reported to the starting thread
            self._error = e
            self._ready.set()
            aloop.close()
            return
        self._ready.set()
        try:
            self._loop.start()
        finally:
            try:
                self._server.unlisten() if hasattr(self._server, "unlisten") else None
            except Exception:  # noqa: BLE001
                pass
            self._loop.close(all_fds=True)

    def _make_server(self, loop):
        from bokeh.application import Application
        from bokeh.application.handlers.function import FunctionHandler
        from bokeh.server.server import Server

        cfg = self.cfg

        def make(doc):
            self.sessions += 1
            self.make_doc(doc)

        kw = {}
        host = cfg.host if cfg.host != "localhost" else "127.0.0.1"
        # a loopback page answers pages of this machine's addresses only (Bokeh appends
        # the bound port); elsewhere the browser's host name cannot be known here
        origins = ["*"] if not is_loopback(cfg.host) else sorted(
            {"localhost", "127.0.0.1", host})
        if cfg.tls:
            kw["ssl_certfile"], kw["ssl_keyfile"] = cfg.tls
        if cfg.secure:
            from .auth import FileAuth

            kw["auth_provider"] = FileAuth(cfg.verify)
            kw["cookie_secret"] = _secret()
        return Server({"/": Application(FunctionHandler(make))}, io_loop=loop,
                      address=host, port=cfg.port, allow_websocket_origin=origins,
                      check_unused_sessions_milliseconds=2000,
                      unused_session_lifetime_milliseconds=5000, **kw)


def _secret() -> str:
    import secrets

    return secrets.token_hex(32)
