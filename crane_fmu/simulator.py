"""The crane as a co-simulation component: drives, stepping, validity, outputs, state.

:class:`CraneSimulator` is what the FMU slave wraps (and what a pure-Python master can step
directly). It owns the 12-value state of the free coordinates and the drive state, and
advances both over a communication step ``[t, t + H]``:

Drive model (docs/model.md section 6). The inputs are rate commands. Over a step the drive ramps
its rate linearly from the rate it had at ``t`` to the command read at ``t``, reaching it at
``t + H``: a constant drive acceleration ``(cmd - rate) / H`` inside the step, so the drive's
inertial excitation is kept, positions are exact quadratics, the reactions stay finite (no
impulses) and RK4 keeps its order. The drive follows a command with a lag of one step,
which vanishes as the step shrinks. Wind inputs are held over the step.

Validity. A step is refused (:class:`~crane_cosim_fmi.component.Refusal` is raised with the
reason, the state is left as it was before the step) when an input is not finite, a drive
leaves its range (luffing angle outside (0, 90) deg, rope shorter than
:data:`ROPE_LENGTH_MIN`: the hook block would hit the sheaves), the state leaves the model's
validity (:func:`crane_fmu.model.state_problem`), or the rope stays slack for longer than
``slack_time_limit``.
"""

from __future__ import annotations

import math
from typing import Sequence

from crane_cosim_fmi.component import ParameterError, Refusal

from .equilibrium import static_equilibrium
from .integrate import FixedStepRK4
from .model import Constants, derive, outputs, state_problem
from .parameters import PAPER, CraneParameters

__all__ = ["CraneSimulator", "ROPE_LENGTH_MIN", "STEP_INPUT_NAMES", "OUTPUT_NAMES",
           "MAX_STEP_RANGE", "SLACK_TIME_LIMIT_RANGE", "MAX_SUBSTEPS", "RK4_OMEGA_H_MAX",
           "MAX_STEP_DEFAULT", "SLACK_TIME_LIMIT_DEFAULT", "Refusal"]

#: Shortest rope length (m) the hoist may reach: below it the hook block meets the sheaves.
ROPE_LENGTH_MIN = 1.0

#: Valid ``max_step`` (s). Below 1e-5 s a 10 ms communication step would take over 1000
#: RK4 sub-steps (milliseconds of work) for nothing but round-off; above 1 s RK4 cannot
#: follow the swing (a 15 s period at 60 m of rope) nor any boom mode.
MAX_STEP_RANGE = (1.0e-5, 1.0)
#: Valid ``slack_time_limit`` (s): positive; an hour of slack rope is no lift any more.
SLACK_TIME_LIMIT_RANGE = (0.0, 3600.0)
#: Most RK4 sub-steps one communication step may take (bounded work per fmi2DoStep:
#: about 0.1-0.4 s); a longer step is refused with a message.
MAX_SUBSTEPS = 100_000
#: Fixed-step RK4 is stable for omega * h < 2.83 on the imaginary axis; the stiffest mode
#: of a parameter set must keep omega * max_step within this margin.
RK4_OMEGA_H_MAX = 2.0

#: the inputs of a step, in order: the three drive rate commands, then the air velocities
STEP_INPUT_NAMES = ("slew.rate.cmd", "luff.rate.cmd", "hoist.rate.cmd", "wind.head.vel.x",
                    "wind.head.vel.y", "wind.payload.vel.x", "wind.payload.vel.y")
#: the solver settings' defaults (s): RK4 sub-step, and how long the rope may stay slack
MAX_STEP_DEFAULT = 0.01
SLACK_TIME_LIMIT_DEFAULT = 1.0

#: Order of :meth:`CraneSimulator.output_values`.
OUTPUT_NAMES = (
    "slew.angle", "slew.rate", "luff.angle", "luff.rate", "rope.length", "rope.rate",
    "boom.head.deflection.x", "boom.head.deflection.y", "boom.head.deflection.z",
    "boom.head.pos.x", "boom.head.pos.y", "boom.head.pos.z",
    "rope.stretch", "rope.tension",
    "payload.pos.x", "payload.pos.y", "payload.pos.z",
    "payload.swing.x", "payload.swing.y", "payload.swing.rate.x", "payload.swing.rate.y",
    "payload.offset", "slew.torque", "luff.torque", "hoist.force", "rope.slack",
)


class CraneSimulator:
    """Step the crane model over communication steps.

    Parameters
    ----------
    params : the physical parameter set (validated in :meth:`initialize`).
    max_step : longest RK4 sub-step inside a communication step, s.
    slack_time_limit : how long the rope may stay slack (s) before a step is refused.
    """

    def __init__(self, params: CraneParameters = PAPER, max_step: float = MAX_STEP_DEFAULT,
                 slack_time_limit: float = SLACK_TIME_LIMIT_DEFAULT):
        self.params = params
        self.max_step = max_step
        self.slack_time_limit = slack_time_limit
        self.c: Constants              # set by configure()
        self._rk: FixedStepRK4
        self.x: list[float] = [0.0] * 12
        self.drive = [0.0] * 6          # alpha, alpha', beta, beta', l, l'
        self.wind = [0.0] * 4
        self.slack_time = 0.0
        self.time = 0.0
        self._out: list = [0.0] * len(OUTPUT_NAMES)
        self._h_max = MAX_SUBSTEPS * max_step

    # -- set-up -------------------------------------------------------------------------
    def problems(self) -> list[str]:
        """Every problem of the parameter and solver settings (empty when valid)."""
        probs = self.params.problems()
        for name, v, (lo, hi) in (("solver.max_step", self.max_step, MAX_STEP_RANGE),
                                  ("rope.slack.time_limit", self.slack_time_limit,
                                   SLACK_TIME_LIMIT_RANGE)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                probs.append(f"{name} = {v!r} [s]: must be a finite number")
            elif not (v > lo if lo == 0.0 else v >= lo) or v > hi:
                probs.append(f"{name} = {v!r} [s]: must be in {'(' if lo == 0.0 else '['}"
                             f"{lo:g}, {hi:g}] s")
        if probs:
            return probs
        p = self.params
        if p.rope_length_start < ROPE_LENGTH_MIN:
            probs.append(f"rope_length_start (rope.length.start) = {p.rope_length_start}"
                         f" [m]: must be >= {ROPE_LENGTH_MIN} (hook block at the sheaves)")
        # the stiffest mode at the start: the boom head's springs, and the rope's stretch
        # between payload and boom head
        modes = [(math.sqrt(k / p.boom_head_mass), f"boom.head.stiffness.{axis} / boom.head.mass")
                 for axis, k in (("x", p.boom_stiffness_x), ("y", p.boom_stiffness_y),
                                 ("z", p.boom_stiffness_z))]
        modes.append((math.sqrt(p.rope_stiffness * (1.0 / p.payload_mass
                                                    + 1.0 / p.boom_head_mass)),
                      "rope.stiffness / (payload.mass, boom.head.mass)"))
        omega, source = max(modes)
        if omega * self.max_step > RK4_OMEGA_H_MAX:
            probs.append(f"solver.max_step = {self.max_step!r} [s] is too long for the stiffest "
                         f"mode of these parameters (omega = {omega:.4g} rad/s from {source}):"
                         f" fixed-step RK4 needs omega * max_step <= {RK4_OMEGA_H_MAX:g}; set "
                         f"solver.max_step <= {RK4_OMEGA_H_MAX / omega:.3g} s")
        return probs

    def configure(self):
        """Validate the settings and derive the constants (the state is left alone).
        Raises :class:`ParameterError` (a ValueError) listing every problem."""
        probs = self.problems()
        if probs:
            raise ParameterError(probs, "crane")
        self.c = derive(self.params)
        self._rk = FixedStepRK4(self.c, self.max_step)
        self._h_max = MAX_SUBSTEPS * self.max_step

    def initialize(self, wind: Sequence[float] = (0.0, 0.0, 0.0, 0.0), time: float = 0.0):
        """:meth:`configure`, then start at the static equilibrium of the parameters under
        the steady ``wind`` (head x, y, payload x, y; m/s, global) at ``time``."""
        self.configure()
        p = self.params
        self.wind = [float(w) for w in wind]
        self.drive = [p.slew_angle_start, 0.0, p.luff_angle_start, 0.0,
                      p.rope_length_start, 0.0]
        self.x = static_equilibrium(p, wind=self.wind)
        self.slack_time = 0.0
        self.time = float(time)
        self._update_outputs()

    # -- stepping ------------------------------------------------------------------------
    def step(self, t: float, H: float, cmd: Sequence[float], wind: Sequence[float]) -> None:
        """Advance from ``t`` to ``t + H`` with rate commands ``cmd = (slew rate [rad/s], luff
        rate [rad/s], hoist rate [m/s, positive pays out])`` and the air velocities ``wind``.
        Raises :class:`Refusal` saying why the step was refused (state unchanged)."""
        if not (H > 0.0 and math.isfinite(H)):
            raise Refusal(f"communication step size {H!r} s must be > 0")
        if H > self._h_max:
            raise Refusal(f"a communication step of {H:g} s needs {self._rk.substeps(H):.4g} "
                          f"RK4 sub-steps of at most solver.max_step = {self.max_step:g} s, "
                          f"more than the {MAX_SUBSTEPS} allowed in one step: use steps <= "
                          f"{self._h_max:g} s")
        c0, c1, c2 = cmd
        if not math.isfinite(c0 + c1 + c2 + sum(wind, 0.0)):    # one test on the hot path
            for name, v in zip(STEP_INPUT_NAMES, (*cmd, *wind)):
                if not math.isfinite(v):
                    raise Refusal(f"input {name} = {v!r} at t = {t:.6g} s is not finite")
        al, w, be, bd, l, ld = self.drive
        # constant drive accelerations over the step: the rates reach the commands at t + H
        aa, ab, al_ = (c0 - w) / H, (c1 - bd) / H, (c2 - ld) / H
        al1 = al + (w + 0.5 * aa * H) * H
        be1 = be + (bd + 0.5 * ab * H) * H
        l1 = l + (ld + 0.5 * al_ * H) * H
        if not 0.0 < be1 < 0.5 * math.pi:
            raise Refusal(f"luffing angle would reach {math.degrees(be1):.3f} deg at "
                          f"t = {t + H:.6g} s, outside (0, 90) deg")
        if l1 < ROPE_LENGTH_MIN:
            raise Refusal(f"rope length would reach {l1:.4g} m at t = {t + H:.6g} s, below "
                          f"{ROPE_LENGTH_MIN} m (hook block at the sheaves)")
        wx, wy, px, py = wind

        def inputs(tt):       # the drives as exact quadratics in time, the wind held
            s = tt - t
            return [al + (w + 0.5 * aa * s) * s, w + aa * s, aa,
                    be + (bd + 0.5 * ab * s) * s, bd + ab * s, ab,
                    l + (ld + 0.5 * al_ * s) * s, ld + al_ * s, al_, wx, wy, px, py]

        u_end = [al1, c0, aa, be1, c1, ab, l1, c2, al_, wx, wy, px, py]   # rates: the commands
        try:
            x = self._rk.advance(self.x, t, H, inputs)
            problem = state_problem(x, u_end, self.c)
            o = None if problem else outputs(x, u_end, self.c)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise Refusal(f"from t = {t:.6g} s the state left what the model can compute "
                          f"({exc}): the motion is unstable or outside the model's "
                          "validity") from None
        if problem or o is None:
            raise Refusal(f"at t = {t + H:.6g} s: {problem}")
        slack_time = self.slack_time + H if o.slack else 0.0
        if slack_time > self.slack_time_limit:
            raise Refusal(f"rope slack for {slack_time:.3g} s at t = {t + H:.6g} s (limit "
                          f"{self.slack_time_limit:g} s): the payload is falling or bouncing, "
                          "outside the model's validity")
        self.x = x
        self.drive = [al1, c0, be1, c1, l1, c2]
        self.wind = [wx, wy, px, py]
        self.slack_time = slack_time
        self.time = t + H
        self._update_outputs(u_end, o)

    # -- outputs -------------------------------------------------------------------------
    def _inputs_now(self) -> list[float]:
        al, w, be, bd, l, ld = self.drive
        return [al, w, 0.0, be, bd, 0.0, l, ld, 0.0, *self.wind]

    def _update_outputs(self, u=None, o=None):
        u = self._inputs_now() if u is None else u
        x = self.x
        o = outputs(x, u, self.c) if o is None else o
        self._out = [u[0], u[1], u[3], u[4], u[6], u[7], x[0], x[1], x[2], *o.head_pos,
                     x[3], o.tension, *o.payload_pos, x[4], x[5], x[10], x[11],
                     o.payload_offset, o.slew_torque, o.luff_torque, o.hoist_force,
                     bool(o.slack)]

    def output_values(self) -> list:
        """The outputs in :data:`OUTPUT_NAMES` order."""
        return self._out

    def output_dict(self) -> dict:
        return dict(zip(OUTPUT_NAMES, self._out))

    # -- state ---------------------------------------------------------------------------
    def get_state(self) -> tuple:
        """An immutable snapshot of everything that evolves (not the parameters)."""
        return (tuple(self.x), tuple(self.drive), tuple(self.wind), self.slack_time,
                self.time, tuple(self._out))

    def set_state(self, state: Sequence) -> None:
        """Restore a :meth:`get_state` snapshot (tuples or, after a JSON round trip, lists)."""
        x, drive, wind, slack_time, time, out = state
        self.x, self.drive, self.wind = list(x), list(drive), list(wind)
        self.slack_time, self.time, self._out = float(slack_time), float(time), list(out)
