"""Print the FMUs' variable tables of the docs (docs/fmus.md) from the variable tables.

    python docs/variable_tables.py

The one source is each FMU's ``VARIABLES`` (:mod:`crane_fmu.interface`,
:mod:`wind_fmu.interface`); a test checks that the docs contain exactly what this prints.
"""

from crane_cosim_fmi.table import markdown_table
from crane_fmu.interface import VARIABLES as CRANE
from wind_fmu.interface import VARIABLES as WIND

if __name__ == "__main__":
    print("### Crane.fmu\n\n" + markdown_table(CRANE) + "\n\n### Wind.fmu\n\n"
          + markdown_table(WIND))
