"""Build and check Crane.fmu, Wind.fmu and CraneWind.ssp into build/ (see crane_cosim/build/).

Usage: ``python build_fmus.py [--out DIR] [--no-check] [--stock-binary] [Crane] [Wind]``
"""

import sys

from crane_cosim.build import main

if __name__ == "__main__":
    sys.exit(main())
