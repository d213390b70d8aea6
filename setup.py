"""Build hooks beyond pyproject.toml: the wheel carries the checkout's top-level ``ssp/``
(the SSD and the parameter sets) as ``crane_cosim/_ssp/``, where the build finds it when
installed (:mod:`crane_cosim.build.sources`)."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildPy(build_py):
    def run(self):
        super().run()
        target = Path(self.build_lib) / "crane_cosim" / "_ssp"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(ROOT / "ssp", target)


setup(cmdclass={"build_py": BuildPy})
