"""Compile the crane's hot path with mypyc when an FMU is built.

The equations stay plain Python (``crane_fmu/model.py`` and the integrator and simulator
that call them); at build time mypyc compiles those same source files to C extension modules
that the FMU bundles beside the sources. Python's import picks an extension module before a
source file of the same name when its ABI tag matches the running interpreter, and falls
back to the source otherwise, so one FMU serves every host: compiled where it can, pure
Python elsewhere. Measured: one right-hand side 3.0 -> 0.9 us, one 1 ms crane step
26 -> 12.5 us, results bitwise identical (tests/test_compiled.py). Wind.fmu compiles its noise
generator (``wind_fmu/noise.py``) the same way.

Why mypyc: it compiles ordinary type-annotated Python (no second source, no numba JIT: no
run-time compiler, no cache that recompiles when an FMU is unpacked elsewhere, no exit-time
hooks) and is maintained with mypy. Set ``CRANE_COSIM_PURE_PYTHON=1`` to build pure-Python
FMUs; without mypy or a C compiler the build warns and does that.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = ["COMPILED_MODULES", "compile_modules"]

#: FMU name -> source files (relative to the staging folder) compiled together
COMPILED_MODULES = {
    "Crane": ["crane_fmu/model.py", "crane_fmu/integrate.py", "crane_fmu/simulator.py"],
    # the counter-based noise (Philox4x64-10 on native 64-bit integers, Box-Muller): one
    # block of 4096 normals 5.4 -> 1.1 ms; keys, raw bits and normals bitwise the source's
    "Wind": ["wind_fmu/noise.py"],
}
COMPILED_MODULES["CraneWind"] = COMPILED_MODULES["Crane"]     # the same crane, compiled alike


def compile_modules(stage: Path, modules: list[str]) -> tuple[list[Path], str | None]:
    """Compile ``modules`` in place inside ``stage``; returns the shared runtime libraries
    mypyc put at the stage's root (to bundle at the FMU's resources root) and a warning
    (None when compiled)."""
    if not modules:
        return [], None
    if os.environ.get("CRANE_COSIM_PURE_PYTHON"):
        return [], "CRANE_COSIM_PURE_PYTHON is set: the FMU runs pure Python"
    try:
        import mypyc  # noqa: F401
    except ImportError:
        return [], "mypy (mypyc) is not installed: the FMU runs pure Python (slower)"
    before = set(stage.glob("*.so"))
    # type errors of the modules they import (not compiled) do not stop the compilation
    r = subprocess.run([sys.executable, "-m", "mypyc", "--follow-imports=silent", *modules],
                       cwd=stage,
                       capture_output=True, text=True, timeout=900)
    shutil.rmtree(stage / "build", ignore_errors=True)
    shutil.rmtree(stage / ".mypy_cache", ignore_errors=True)
    if r.returncode != 0:
        for m in modules:                        # leave no half-compiled package behind
            for so in (stage / m).parent.glob(Path(m).stem + ".*.so"):
                so.unlink()
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-5:])
        return [], f"mypyc failed, the FMU runs pure Python:\n{tail}"
    return sorted(set(stage.glob("*.so")) - before), None
