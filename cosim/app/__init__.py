"""The crane application on the engine: scenarios (:mod:`.scenarios`), drive profiles
(:mod:`.profiles`), the :func:`~.run.run` entry point, the summary beside the paper
(:mod:`.summary`), plots (:mod:`.plots`) and the ``crane-cosim`` command (:mod:`.cli`)."""
