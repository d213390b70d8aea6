"""``crane-cosim calibrate SPEC.toml``: the spec, the fit, the files."""

from __future__ import annotations

import sys
from pathlib import Path

from .spec import parse_spec, profile_parameter, validate_spec

__all__ = ["run_calibration"]


def _ssp_path(spec, ssp):
    from ..app.run import default_ssp

    if ssp:
        return Path(ssp)
    if spec.ssp:
        return spec.relative(spec.ssp)
    return default_ssp(quiet=False)


def run_calibration(spec_path, *, out=None, ssp=None, ssp_out=None, workers=None,
                    scheduler=None, plots=True, stop=None, log=None):
    """Parse and check the spec, fit it, write ``out``: the parameter sets, ``report.md``,
    ``report.png``, ``calibration.json`` (and ``ssp_out``, a copy of the SSP with the sets).
    Returns ``(FitResult, [written paths])``. Bad input raises
    :class:`~crane_cosim.calibrate.spec.SpecError` (one line)."""
    from ..engine.system import load_system
    from ..ensemble.pool import MissingDependency, Pool
    from ..ensemble.samples import fmu_identity
    from . import output, report
    from .fit import calibrate

    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    spec = parse_spec(spec_path)
    out = Path(out) if out else Path("results") / spec.name
    if not (workers == 0 and scheduler is None):
        try:
            import distributed  # noqa: F401
        except ImportError as e:
            raise MissingDependency(f"parallel evaluations need dask.distributed ({e}): pip "
                                    "install 'crane-cosim[ensemble]' (or --workers 0)") from None
    path = _ssp_path(spec, ssp)
    system = load_system(path)
    try:
        validate_spec(spec, system)
        fmus = fmu_identity(system)
        n_runs = len({r.key() for t in spec.targets for r in (t.run, t.baseline) if r})
        log(f"calibrate {spec.name}: {len(spec.parameters)} parameters, {len(spec.targets)} "
            f"targets, {n_runs} runs per evaluation, on "
            + ("this process (serially)" if workers == 0 and scheduler is None else
               scheduler or f"{workers or 'one per core'} worker processes"))
        with Pool(path, system.root, workers=workers, scheduler=scheduler, log=log) as pool:
            fr = calibrate(spec, system, fmus, pool, stop=stop, log=log)
        fitted = dict(zip(fr.names, fr.values))
        note = ("Fitted to " + ", ".join(t.name for t in spec.targets
                                          if any(w > 0 for w in t.weight.values()))
                + "; see the report "
                "for intervals and correlations.")
        # the drive-profile parameters are the master's, not FMU parameters: the sets carry
        # them as <set>.profiles.toml (output.profile_files), not in an .ssv
        files = output.parameter_files(
            spec, system, {k: v for k, v in fitted.items() if not profile_parameter(k)}, note)
        files.update(output.profile_files(spec, report.run_profiles(fr), note))
        written = output.write_files(files, out)
        if ssp_out:
            written.append(output.ssp_with_sets(path, system.root, files, Path(ssp_out)))
        if plots:
            written.append(report.figure(fr, out / "report.png"))
        written.append(report.write_json(fr, out / "calibration.json",
                                         {"ssp": str(path), "files": [p.name for p in written]}))
        md = report.markdown(fr, figure_name="report.png" if plots else None,
                             files=[p.name for p in written])
        (out / "report.md").write_text(md)
        written.append(out / "report.md")
        return fr, written
    finally:
        system.close()
