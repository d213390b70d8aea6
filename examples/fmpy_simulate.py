"""fmpy's ``simulate_fmu`` on Crane.fmu and Wind.fmu, each on its own.

    python examples/fmpy_simulate.py [BUILD_DIR]      # default: build/ (python build_fmus.py)

Crane.fmu: the 10 t payload, a slew of 1.8 deg/s from 10 s to 70 s (a piecewise-linear input
table; fmpy applies a row at the start of a step), 120 s at 10 ms; prints the peak swings
and the boom-head sag. Wind.fmu: 12 m/s mean wind from t = 0, 60 s; prints the mean and
standard deviation of the wind speed at the boom head (turbulence intensity 0.12).
"""

import sys
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

build = Path(sys.argv[1] if len(sys.argv) > 1 else "build")

# Crane.fmu: the drive commands are an input table (time, slew.rate.cmd in rad/s)
cmd = np.array([(0, 0.0), (10, 0.0), (12, 0.0314), (70, 0.0314), (72, 0.0)],
               dtype=[("time", float), ("slew.rate.cmd", float)])
crane = simulate_fmu(str(build / "Crane.fmu"), stop_time=120, step_size=0.01, input=cmd,
                     start_values={"payload.mass": 10e3},
                     output=["payload.swing.x", "payload.swing.y", "boom.head.deflection.z"])
peak_x, peak_y = (np.degrees(abs(crane[f"payload.swing.{a}"]).max()) for a in "xy")
print(f"Crane.fmu: {len(crane)} rows; peak swing x {peak_x:.2f} deg, y {peak_y:.2f} deg; "
      f"boom-head deflection z at the start {1e3 * crane['boom.head.deflection.z'][0]:.1f} mm")

# Wind.fmu: parameters as start values, the probe heights are inputs (held at their starts)
wind = simulate_fmu(str(build / "Wind.fmu"), stop_time=60, step_size=0.05,
                    start_values={"mean.speed": 12.0, "onset.time": 0.0, "seed": 7},
                    output=["head.speed", "payload.speed"])
v = wind["head.speed"]
print(f"Wind.fmu: {len(wind)} rows; head speed mean {v.mean():.2f} m/s, std {v.std():.2f} m/s")
assert len(crane) > 100 and crane["time"][-1] == 120 and peak_y > 0.1
assert len(wind) > 100 and wind["time"][-1] == 60 and v.std() > 0
