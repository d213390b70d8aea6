"""Ensembles: parameter sweeps and wind-seed replications of the coupled system on Dask,
and the operability envelope built from them.

* :mod:`.spec`: the sweep spec (TOML) and its checks;
* :mod:`.samples`: expansion into samples with stable ids;
* :mod:`.runner`: one sample in the current process (an Execution through the SSP);
* :mod:`.pool`: many samples on dask.distributed (or serially): :func:`~.pool.sweep` and
  the :class:`~.pool.Pool` the calibration evaluates on;
* :mod:`.table`: the crash-safe results table;
* :mod:`.envelope`: the highest allowable mean wind per payload.

Importing this package imports neither Dask nor the FMUs' physics packages.
"""
