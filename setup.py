"""Build hooks beyond pyproject.toml.

* ``build_py`` copies the checkout's top-level ``ssp/`` (the SSD and the parameter sets)
  into the wheel as ``crane_cosim/_ssp/``, where the build finds it when installed
  (:mod:`crane_cosim.build.sources`), and builds ``Crane.fmu``, ``Wind.fmu`` and
  ``CraneWind.ssp`` with the project's own build (``python -m crane_cosim.build``, in its
  own process, from these sources) into ``crane_cosim/_fmus/``: the wheel ships them and
  an installed copy never builds (:mod:`crane_cosim.build.cache`). An editable install
  builds nothing here: it builds into the user cache on first use, as a checkout does.
* ``bdist_wheel`` marks the wheel impure and tags it for this CPython ABI and the oldest
  glibc the FMUs' binaries accept, e.g. ``cp311-cp311-manylinux_2_35_x86_64``.

``CRANE_COSIM_WHEEL_FMUS=0`` builds a pure ``py3-none-any`` wheel without FMUs (it builds
them on first use, as before).
"""

import os
import platform
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:                                      # setuptools < 70.1
    from wheel.bdist_wheel import bdist_wheel

ROOT = Path(__file__).resolve().parent
WITH_FMUS = os.environ.get("CRANE_COSIM_WHEEL_FMUS", "1") != "0"


class BuildPy(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return                                      # the checkout's ssp/ is used as is
        pkg = Path(self.build_lib) / "crane_cosim"
        target = pkg / "_ssp"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(ROOT / "ssp", target)
        if WITH_FMUS:
            self._build_fmus(pkg / "_fmus")

    def _build_fmus(self, out: Path) -> None:
        shutil.rmtree(out, ignore_errors=True)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
        r = subprocess.run([sys.executable, "-m", "crane_cosim.build", "--out", str(out)],
                           cwd=ROOT, env=env)
        if r.returncode != 0:
            raise SystemExit("building the FMUs for the wheel failed (see above); "
                             "CRANE_COSIM_WHEEL_FMUS=0 builds a wheel without them")
        for name in ("Crane.fmu", "Wind.fmu", "CraneWind.fmu", "CraneWind.ssp",
                     "CraneWindOne.ssp"):
            if not (out / name).is_file():
                raise SystemExit(f"the build wrote no {name} into {out}")
        with zipfile.ZipFile(out / "Crane.fmu") as z:
            if "resources/crane_cosim_python.cfg" not in z.namelist():
                raise SystemExit("the FMUs were built without the native FMI layer (no C "
                                 "compiler or Python headers?): not shipping them")


def _glibc_floor(folder: Path) -> str:
    """``major_minor`` of the oldest glibc the shipped FMUs' binaries accept."""
    sys.path.insert(0, str(ROOT))
    try:
        from crane_cosim.build.runtime import glibc_minimum
    finally:
        sys.path.pop(0)
    blobs = []
    for fmu in sorted(folder.glob("*.fmu")):
        with zipfile.ZipFile(fmu) as z:
            blobs += [z.read(n) for n in z.namelist()
                      if n.endswith((".so", "-worker")) or ".so." in n]
    floor = glibc_minimum(blobs) or "2.17"
    return floor.replace(".", "_")


class BinaryDistribution(Distribution):
    """A distribution with platform-specific contents (the FMUs' binaries): installed to
    platlib, so the wheel's root holds the packages."""

    def has_ext_modules(self):
        return WITH_FMUS


class BdistWheel(bdist_wheel):
    def finalize_options(self):
        super().finalize_options()
        if WITH_FMUS:
            self.root_is_pure = False

    def get_tag(self):
        impl, abi, plat = super().get_tag()
        if WITH_FMUS and plat.startswith("linux_"):
            shipped = Path(self.bdist_dir or "", "crane_cosim", "_fmus")
            if not shipped.is_dir():
                shipped = Path(self.get_finalized_command("build_py").build_lib,
                               "crane_cosim", "_fmus")
            plat = f"manylinux_{_glibc_floor(shipped)}_{platform.machine()}"
        return impl, abi, plat


setup(distclass=BinaryDistribution, cmdclass={"build_py": BuildPy, "bdist_wheel": BdistWheel})
