"""``crane-cosim calibrate``: fit free parameters to measured or reference responses."""

from __future__ import annotations

import sys

from ._common import Interrupts, UsageError


def _cmd_calibrate(a) -> int:
    from ..calibrate.command import run_calibration
    from ..calibrate.report import console
    from ..ensemble.pool import EvaluationFailed, Interrupted, MissingDependency

    if a.scheduler:
        from ..ensemble.pool import check_scheduler

        check_scheduler(a.scheduler)      # a refused or bad address: at once
    if a.workers is not None and a.workers < 0:
        raise UsageError(f"--workers {a.workers}: must be >= 0 (0: serially, no Dask)")
    if a.ssp_out:
        from ..engine.files import writable_file

        writable_file(a.ssp_out, "--ssp-out")
    with Interrupts() as intr:
        try:
            fr, written = run_calibration(a.spec, out=a.out, ssp=a.ssp, ssp_out=a.ssp_out,
                                          workers=a.workers, scheduler=a.scheduler,
                                          plots=not a.no_plots,
                                          stop=lambda: intr.signal is not None,
                                          log=None if not a.quiet else (lambda m: None))
        except MissingDependency as e:
            raise UsageError(str(e)) from None
        except Interrupted:
            print("calibrate: interrupted; nothing written", file=sys.stderr)
            return intr.exit_code or 130
        except EvaluationFailed as e:
            print(f"calibrate: {' '.join(str(e).split())}", file=sys.stderr)
            return 1
    print(console(fr))
    for p in written:
        print(f"wrote:   {p}")
    return 0


def add_parsers(sub) -> None:
    ca = sub.add_parser("calibrate", help="fit free parameters to measured or reference "
                        "responses (a TOML spec)")
    ca.add_argument("spec", help="the calibration spec (TOML; see docs/calibration.md)")
    ca.add_argument("--workers", type=int,
                    help="evaluations in parallel on an embedded cluster of N worker "
                         "processes (default: one per core; 0: serially in this process)")
    ca.add_argument("--scheduler", metavar="ADDRESS",
                    help="evaluate on an existing Dask cluster, e.g. tcp://host:8786")
    ca.add_argument("--out", help="output folder (default results/<spec name>/)")
    ca.add_argument("--ssp", help="SSP package (default: the spec's ssp key, else the "
                                  "project's)")
    ca.add_argument("--ssp-out", metavar="PATH",
                    help="also write a copy of the SSP with the fitted parameter sets added")
    ca.add_argument("--no-plots", action="store_true", help="no report.png")
    ca.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    ca.set_defaults(func=_cmd_calibrate)
