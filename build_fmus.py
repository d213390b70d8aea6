"""Build and check Crane.fmu, Wind.fmu and CraneWind.ssp into build/ (see crane_cosim/build/).

Usage: ``python build_fmus.py [--out DIR] [--no-check] [--stock-binary] [--host-python]
[--stock-win64] [Crane] [Wind] [CraneWind]`` (``--help``): the options of ``crane-cosim build``,
from one definition (``crane_cosim.build.add_arguments``).
"""

import sys

from crane_cosim.build import main

if __name__ == "__main__":
    sys.exit(main())
