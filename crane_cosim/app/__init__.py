"""The crane application on the engine: scenarios (:mod:`.scenarios`), drive profiles
(:mod:`.profiles`), the :func:`~.run.run` entry point, the summary beside the paper
(:mod:`.summary`), plots (:mod:`.plots`), checkpoint files (:mod:`.checkpoint`) and the one
error for bad user input (:mod:`.errors`). The command line is :mod:`crane_cosim.cli`."""
