"""PNG plots of a run: swing angles, boom-head Z deflection, payload offset, wind speed and the
drive signal, one file each plus an overview."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_results", "PANELS"]

# file stem -> (title, [(column, label, scale)], y label)
PANELS = {
    "swing": ("Payload swing", [("crane.payload.swing.x", "luffing plane (theta_x)", np.degrees),
                                ("crane.payload.swing.y", "slewing plane (theta_y)", np.degrees)],
              "angle [deg]"),
    "boom-head-z": ("Boom-head Z deflection (boom frame)",
                    [("crane.boom.head.deflection.z", "u_z", lambda v: 1e3 * v)],
                    "deflection [mm]"),
    "payload-offset": ("Payload offset from the boom-head plumb line",
                       [("crane.payload.offset", "offset", lambda v: v)], "offset [m]"),
    "wind-speed": ("Wind speed", [("wind.head.speed", "boom head", lambda v: v),
                                  ("wind.payload.speed", "payload", lambda v: v)],
                   "speed [m/s]"),
    "drive": ("Slew drive", [("crane.slew.rate", "slew rate", np.degrees),
                             ("crane.slew.rate.cmd", "command", np.degrees)],
              "rate [deg/s]"),
}


def plot_results(data: dict, out_dir: Path, name: str) -> list[Path]:
    """Write ``<name>-<panel>.png`` for every panel whose columns were recorded, and
    ``<name>.png`` with all of them; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(data["time"])
    panels = [(k, v) for k, v in PANELS.items() if any(c in data for c, _, _ in v[1])]
    if not panels:                  # another system: one panel per component, as recorded
        by_comp: dict[str, list] = {}
        for c in data:
            if c != "time":
                by_comp.setdefault(c.partition(".")[0], []).append(
                    (c, c.partition(".")[2], lambda v: v))
        panels = [(comp, (comp, cols[:8], "value (SI)")) for comp, cols in by_comp.items()]
    if not panels:
        return []
    paths = []

    def draw(ax, title, lines, ylabel):
        for col, label, scale in lines:
            if col in data:
                ax.plot(t, scale(np.asarray(data[col])), label=label, lw=1.0)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(lines) > 1:
            ax.legend(fontsize=8)

    for key, (title, lines, ylabel) in panels:
        fig, ax = plt.subplots(figsize=(8, 3.2), constrained_layout=True)
        draw(ax, f"{name}: {title}", lines, ylabel)
        ax.set_xlabel("time [s]")
        p = out_dir / f"{name}-{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels)), sharex=True,
                             constrained_layout=True)
    for ax, (_, (title, lines, ylabel)) in zip(np.atleast_1d(axes), panels):
        draw(ax, title, lines, ylabel)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.suptitle(name)
    p = out_dir / f"{name}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
