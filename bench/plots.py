"""Benchmark: the cost of the plots of ``crane-cosim run`` beside the cost of the run.

Prints, on this machine (wall and CPU seconds, and the load average, since the machine may
be shared):

1. the run of the scenario (default ``paper-slew-50t``, the main job) without plots, to a CSV;
2. reading the CSV back (what ``run`` does before it plots);
3. ``plot_results(which="overview")`` (the default), the first one in the process (with the
   import of matplotlib), then the median of ``--repeat`` more;
4. ``plot_results(which="all")`` (the overview and each panel cut out of the same drawing);
5. for comparison, the way of 0.2.0: one figure per panel plus an overview drawing them again,
   each with constrained layout (``--legacy``).

The target (issue 23): the default plots take no longer than the run.

Run: ``python bench/plots.py [--scenario paper-slew-50t] [--ssp CraneWind.ssp]
[--repeat 3] [--legacy]`` (builds the SSP into the user cache when ``--ssp`` is not given).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _timed(f):
    w, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w, time.process_time() - c


def _legacy(data, out_dir, name):
    """0.2.0's plots: a figure per panel, then an overview drawing every panel again, each
    laid out by constrained layout (kept here only to measure against)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from crane_cosim.app.plots import PANELS

    t = np.asarray(data["time"])
    panels = [(k, v) for k, v in PANELS.items() if k != "hook-load"]

    def draw(ax, title, lines, ylabel):
        for col, label, scale in lines:
            if col in data:
                ax.plot(t, scale(np.asarray(data[col])), label=label, lw=1.0)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)

    for key, (title, lines, ylabel, _) in panels:
        fig, ax = plt.subplots(figsize=(8, 3.2), constrained_layout=True)
        draw(ax, f"{name}: {title}", lines, ylabel)
        fig.savefig(Path(out_dir) / f"legacy-{key}.png", dpi=110)
        plt.close(fig)
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels)), sharex=True,
                             constrained_layout=True)
    for ax, (_, (title, lines, ylabel, _)) in zip(axes, panels):
        draw(ax, title, lines, ylabel)
    fig.savefig(Path(out_dir) / "legacy.png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper-slew-50t")
    ap.add_argument("--ssp", help="SSP (default: the project's, from the user cache)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--legacy", action="store_true", help="also time 0.2.0's six PNGs")
    a = ap.parse_args()

    from crane_cosim.app.run import run
    from crane_cosim.app.scenarios import get_scenario
    from crane_cosim.app.summary import PEAKS
    from crane_cosim.engine.observers import read_csv

    sc = get_scenario(a.scenario)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} CPUs)")
    with tempfile.TemporaryDirectory() as tmp:
        res, w, c = _timed(lambda: run(sc.name, ssp=a.ssp, out_dir=tmp, progress=False,
                                       peaks=PEAKS).raise_for_error())
        print(f"run {sc.name} ({res.steps} steps, CSV of {len(res.data['time'])} rows): "
              f"{w:.2f} s wall, {c:.2f} s CPU (execution alone: {res.wall_time:.2f} s wall)")
        run_wall = w
        data, w, c = _timed(lambda: read_csv(res.csv))
        print(f"read the CSV back: {w:.3f} s wall, {c:.3f} s CPU")
        from crane_cosim.app.plots import plot_results

        def plot(which):
            return plot_results(data, tmp, res.csv.stem, sc, which=which, peaks=res.peaks)

        _, w, c = _timed(lambda: plot("overview"))
        print(f"overview, first in the process (imports matplotlib): {w:.2f} s wall, "
              f"{c:.2f} s CPU")
        first = w
        for which in ("overview", "all"):
            ws, cs = [], []
            for _ in range(a.repeat):
                paths, w, c = _timed(lambda which=which: plot(which))
                ws.append(w)
                cs.append(c)
            print(f"{which} ({len(paths)} PNG{'s' if len(paths) > 1 else ''}), median of "
                  f"{a.repeat}: {statistics.median(ws):.2f} s wall, "
                  f"{statistics.median(cs):.2f} s CPU")
        if a.legacy:
            _, w, c = _timed(lambda: _legacy(data, tmp, res.csv.stem))
            print(f"0.2.0's six PNGs (a figure per panel + overview, constrained layout): "
                  f"{w:.2f} s wall, {c:.2f} s CPU")
    print(f"default plots / run: {first / run_wall:.2f} (wall, first overview incl. the "
          f"import over the whole run); target <= 1")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
