"""A small sweep: ``crane-cosim sweep examples/sweep.toml --workers 0`` (serially, in the
command's own process, no Dask), then the table it writes.

    python examples/sweep.py [CraneWind.ssp]           # default: build/CraneWind.ssp
    # needs the ensemble extra: pip install 'crane-cosim[ensemble]'

Writes ``samples.csv`` and ``samples.parquet`` (one row per sample: its stable id, the
varied keys, the seed, the metrics) into a temporary folder and prints the table.
"""

import csv
import subprocess
import sys
import tempfile
from pathlib import Path

ssp = Path(sys.argv[1] if len(sys.argv) > 1 else "build/CraneWind.ssp")
spec = Path(__file__).with_name("sweep.toml")
out = Path(tempfile.mkdtemp(prefix="sweep-"))
subprocess.run([sys.executable, "-m", "crane_cosim.cli", "sweep", str(spec), "--workers", "0",
                "--ssp", str(ssp), "--out", str(out), "--no-progress"],
               check=True, timeout=600)
rows = list(csv.DictReader(open(out / "samples.csv")))
for r in rows:
    print(f"{r['sample_id'][:12]}  wind {float(r['wind.mean.speed']):5.1f} m/s  seed {r['seed']}"
          f"  peak swing x {float(r['peak_swing_x_deg']):.3f} deg"
          f"  max offset {float(r['max_payload_offset_m']):.3f} m  refused {r['refused']}")
assert len(rows) == 4 and (out / "samples.parquet").is_file()
assert {float(r["wind.mean.speed"]) for r in rows} == {6.0, 12.0}
