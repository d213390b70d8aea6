"""What the bench scripts share: the command line, free ports and a fresh build of the FMUs.
(The benches run as ``python bench/NAME.py``, so this folder is on ``sys.path``.)"""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: ``crane-cosim`` in a fresh process (``python -m crane_cosim.cli`` is the console script's
#: ``entry()``)
EXE = [sys.executable, "-m", "crane_cosim.cli"]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port of 127.0.0.1 free now (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def build_fmus(out: Path, *flags: str) -> dict[str, Path]:
    """Crane.fmu and Wind.fmu built into ``out`` by ``build_fmus.py --no-check FLAGS``."""
    cmd = [sys.executable, str(ROOT / "build_fmus.py"), "--out", str(out), "--no-check", *flags]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return {name: out / f"{name}.fmu" for name in ("Crane", "Wind")}
