"""``python -m crane_cosim.cli``: the ``crane-cosim`` command."""

from . import entry

entry()
