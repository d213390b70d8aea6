"""The live dashboard's server process.

A live dashboard (``hil --dashboard``, ``run --dashboard``) serves from a process of its
own, ``python -m crane_cosim.dashboard``: Bokeh's server, its sessions and the
browser traffic then share no interpreter lock with the frames, which only write rows into
the shared :class:`~.feed.Ring`. The parent (:class:`LiveDashboard`) sends the child its
configuration as one JSON line on stdin and reads one line back (``port N`` once the
server listens, or ``error MESSAGE``); closing the child's stdin stops it (so does the
parent's end, however it ends: the child never outlives it).
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import threading
import time

__all__ = ["LiveDashboard"]


class LiveDashboard:
    """Parent side: ``ring`` (a :class:`~.feed.Ring` it owns), ``spec`` (a
    :class:`~.page.PageSpec`), ``cfg`` (a checked :class:`~.server.DashboardConfig`)."""

    def __init__(self, cfg, ring, spec, out=None):
        self.cfg, self.ring, self.spec = cfg, ring, spec
        self.out = out or sys.stdout
        self.proc = None
        self.port = None

    @property
    def url(self) -> str:
        host = self.cfg.host
        host = f"[{host}]" if ":" in host else host
        return f"{'https' if self.cfg.tls else 'http'}://{host}:{self.port}/"

    def start(self, timeout: float = 60.0) -> None:
        from dataclasses import asdict

        conf = {"ring": self.ring.fd, "names": self.ring.names,
                "spec": asdict(self.spec), "host": self.cfg.host, "port": self.cfg.port,
                "tls": self.cfg.tls, "users_file": self.cfg.users_file,
                "secure": self.cfg.secure, "text": self.cfg.text}
        env = dict(os.environ)
        # the child imports this very package, wherever it is
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        self.proc = subprocess.Popen([sys.executable, "-m", "crane_cosim.dashboard"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, env=env, text=True,
                                     start_new_session=True, pass_fds=[self.ring.fd])
        self.proc.stdin.write(json.dumps(conf) + "\n")
        self.proc.stdin.flush()
        line = ""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.5)
            if ready:
                line = self.proc.stdout.readline().strip()
                break
            if self.proc.poll() is not None:
                break
        if line.startswith("port "):
            self.port = int(line.split()[1])
            threading.Thread(target=self._drain, daemon=True).start()
            return
        self.stop()
        if line.startswith("error "):
            raise ValueError(line[len("error "):])
        raise ValueError(f"--dashboard {self.cfg.text}: the server did not start within "
                         f"{timeout:g} s" if not line else line)

    def _drain(self):
        try:
            for _ in self.proc.stdout:
                pass
        except (OSError, ValueError):
            pass

    def stop(self, timeout: float = 10.0) -> None:
        p = self.proc
        if p is not None:
            try:
                p.stdin.close()
            except OSError:
                pass
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            self.proc = None
        self.ring.close()


def _child() -> int:
    """The server process: serve until stdin closes."""
    from .feed import Ring
    from .page import PageSpec, build_document
    from .server import DashboardConfig, DashboardServer

    conf = json.loads(sys.stdin.readline())
    try:
        ring = Ring.attach(conf["ring"], conf["names"])
        spec = PageSpec(**conf["spec"])
        cfg = DashboardConfig(f"{conf['host']}:{conf['port']}", conf["users_file"])
        cfg.text = conf["text"]
        cfg.tls = tuple(conf["tls"]) if conf["tls"] else None
        if conf["secure"]:
            from .server import check_security

            check_security(cfg)
        server = DashboardServer(cfg, lambda doc: build_document(doc, spec, ring=ring),
                                 out=sys.stderr)
        server.start()
    except (ValueError, OSError) as e:
        print(f"error {' '.join(str(e).split())}", flush=True)
        return 2
    print(f"port {server.port}", flush=True)
    try:
        sys.stdin.read()                   # until the parent closes it (or ends)
    except (OSError, ValueError, KeyboardInterrupt):
        pass
    server.stop()
    return 0

