"""Calibration: fit free parameters of the FMUs to measured or reference responses.

* :mod:`.spec`: the calibration spec (TOML) and its checks against the SSP, with the
  targets (what a run is compared with: time series from a CSV, scalar features) and the
  reading of their CSVs;
* :mod:`.fit`: the targets' values from a run, bounded least squares (scipy's
  trust-region reflective) in scaled (and optionally log) parameter space, with a
  finite-difference Jacobian whose runs go to the ensemble's pool
  (:class:`crane_cosim.ensemble.pool.Pool`) in parallel; intervals and correlations from
  the Jacobian;
* :mod:`.output`: the fitted parameter sets (SSP 1.0 ``.ssv``, one per component), a copy
  of the SSP carrying them;
* :mod:`.report`: the markdown report and its figure;
* :mod:`.command`: ``crane-cosim calibrate`` end to end (spec, pool, fit, outputs).

Every evaluation is a co-simulation through the SSP (:func:`crane_cosim.app.run.run`, by the
ensemble's per-sample runner). Importing this package imports neither Dask nor the FMUs'
physics packages.
"""
