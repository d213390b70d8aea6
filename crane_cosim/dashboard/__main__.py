"""``python -m crane_cosim.dashboard``: a live dashboard's server process (started by
:class:`~crane_cosim.dashboard.process.LiveDashboard`, which talks to it on stdin/stdout)."""

import signal
import sys

from .process import _child

signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the parent's to handle
sys.exit(_child())
