"""Named scenarios: a parameter set of the SSP, drive profiles, a stop time, and what the
paper reports for the case (docs/model.md section 13), for the side-by-side summary."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..engine.hints import suggest

__all__ = ["Scenario", "SCENARIOS", "get_scenario", "DEFAULT_RECORD"]


#: (component, variable) pairs recorded by default.
DEFAULT_RECORD = [("crane", v) for v in (
    "slew.angle", "slew.rate", "slew.rate.cmd", "luff.angle", "rope.length",
    "boom.head.deflection.x", "boom.head.deflection.y", "boom.head.deflection.z",
    "boom.head.pos.x", "boom.head.pos.y", "boom.head.pos.z",
    "payload.pos.x", "payload.pos.y", "payload.pos.z", "payload.swing.x", "payload.swing.y",
    "payload.offset", "rope.tension", "slew.torque", "luff.torque", "hoist.force")] + \
    [("wind", v) for v in ("head.speed", "payload.speed", "head.vel.x", "head.vel.y",
                           "payload.vel.x", "payload.vel.y")]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    parameter_set: str                    # a parameter set of the SSP (<set>.<component>.ssv)
    stop_time: float                      # s
    drives: dict = field(default_factory=dict)   # crane input -> profile word (profiles.py)
    slew_end: float = 0.0                 # s, when the slewing has stopped
    # the windless case the summary compares with; the summary runs it as this very run with
    # the wind off (app/summary.py: run_baseline), which for the paper's case is this scenario
    baseline: str | None = None
    paper: dict = field(default_factory=dict)    # quantity -> (paper model, ADAMS); None: n/a
    driven: str = "crane"                 # the component whose inputs ``drives`` names
    # the crane's drive reaches its command at the end of a step: sample profiles there
    look_ahead: bool = True
    record: tuple = ()                    # "component.variable" names recorded by default

    def __post_init__(self):
        if not self.record:
            object.__setattr__(self, "record", tuple(f"{c}.{v}" for c, v in DEFAULT_RECORD))


SCENARIOS = {
    "paper-slew-50t": Scenario(
        "paper-slew-50t", "50 t payload, slew signal 1 (1.8 deg/s), no wind (paper Sect. 4.2)",
        "paper-slew-50t", 150.0, {"slew.rate.cmd": "paper1"}, slew_end=75.0,
        paper={"boom-head Z deflection at rest after slewing [mm]": (-1767.3, -1764.6),
               "peak swing, luffing plane [deg]": (2.31, 2.10),
               "peak swing, slewing plane [deg]": (2.60, 2.54)}),
    "paper-slew-10t": Scenario(
        "paper-slew-10t", "10 t payload, slew signal 2 (3 deg/s), no wind (paper Sect. 4.3)",
        "paper-slew-10t", 260.0, {"slew.rate.cmd": "paper2"}, slew_end=175.0,
        paper={"peak swing, luffing plane [deg]": (5.19, None),
               "peak swing, slewing plane [deg]": (4.29, None)}),
    "paper-wind-10t": Scenario(
        "paper-wind-10t", "10 t payload, slew signal 2, wind 9.35 m/s toward 30 deg from +x "
        "from 100 s (paper Sect. 4.3)",
        "paper-wind-10t", 260.0, {"slew.rate.cmd": "paper2"}, slew_end=175.0,
        baseline="paper-slew-10t",
        paper={"boom-head equilibrium shift under the mean wind [mm]": (-21.0, None),
               "increase of peak swing, luffing plane [deg]": (0.19, None),
               "increase of peak swing, slewing plane [deg]": (0.29, None),
               "static payload offset under the mean wind [mm]": (385.0, None),
               "largest change of payload position, wind vs no wind [mm]": (None, None)}),
}

def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}{suggest(name, SCENARIOS)}; valid: "
                       f"{sorted(SCENARIOS)}") from None
