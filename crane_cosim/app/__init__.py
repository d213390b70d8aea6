"""The crane application on the engine: scenarios (:mod:`.scenarios`), drive profiles
(:mod:`.profiles`), the one way to wire a run onto the engine (:mod:`.wiring`: ``RunSpec``,
``Recording``, ``Attachments`` -> a configured ``Execution``, used by every front door), the
:func:`~.run.run` entry point (a keyword wrapper over it), the summary beside the paper
(:mod:`.summary`), plots (:mod:`.plots`), checkpoint files (:mod:`.checkpoint`) and the one
error for bad user input (:mod:`.errors`). The command line is :mod:`crane_cosim.cli`."""
