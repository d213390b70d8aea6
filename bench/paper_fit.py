"""The paper-fit calibration, timed: `python bench/paper_fit.py [--install]`.

Runs `crane-cosim calibrate docs/paper-fit.toml --workers 2` (an embedded cluster of two
worker processes) into results/paper-fit/, prints the wall time, the number of runs and the
load average, and writes the committed doc figure (docs/paper-fit.md and docs/paper-fit.png).
With --install it also copies the parameter sets into ssp/calibrated/ (the built SSP then
carries them; the FMUs' build digest changes, so the next `crane-cosim run` rebuilds).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from bench_common import EXE

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    out = ROOT / "results" / "paper-fit"
    shutil.rmtree(out, ignore_errors=True)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    r = subprocess.run([*EXE, "calibrate",
                        str(ROOT / "docs" / "paper-fit.toml"), "--workers", "2", "--out",
                        str(out), "--quiet"], timeout=1800)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    if r.returncode != 0:
        return r.returncode
    res = json.loads((out / "calibration.json").read_text())
    load = f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end"
    print(f"paper-fit: {res['runs']} runs ({res['points']} points, {res['jacobians']} "
          f"Jacobians) in {wall:.1f} s wall for the whole command (fit {res['wall_s']:.1f} s), "
          f"load average {load}")
    md = (out / "report.md").read_text()
    intro = (f"`crane-cosim calibrate docs/paper-fit.toml --workers 2` ({res['runs']} runs of "
             f"the SSP, {wall:.0f} s for the whole command on the 2-core development machine, "
             f"load average {load}; `python bench/paper_fit.py` reproduces it). What the fit "
             "frees and why: the spec's header and the docs page [Calibration](calibration.md).")
    md = md.replace("# Calibration paper-fit", "# Calibration to the paper's peak swings, wind "
                    "increments and sags, with the slew ramps (paper-fit)\n\n" + intro, 1)
    md = md.replace("](report.png)", "](paper-fit.png)")
    (ROOT / "docs" / "paper-fit.md").write_text(md)
    shutil.copy(out / "report.png", ROOT / "docs" / "paper-fit.png")
    print(f"wrote {ROOT / 'docs' / 'paper-fit.md'} and paper-fit.png")
    if "--install" in sys.argv[1:]:
        for f in sorted(out.glob("paper-fit*.ssv")) + sorted(out.glob("paper-fit*.profiles.toml")):
            shutil.copy(f, ROOT / "ssp" / "calibrated" / f.name)
            print(f"installed {f.name} into ssp/calibrated/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
