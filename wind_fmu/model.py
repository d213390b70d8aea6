r"""Mean wind plus Gauss-Markov turbulence at two probe points (docs/model.md section 9).

Frames, signs and units
=======================
Global frame o-xyz of docs/model.md section 2: origin at the turntable centre, z up.
Everything is SI: m, s, m/s, rad.  The wind is horizontal.  Its direction
``theta`` (``mean_direction``) is the angle from global +x, counter-clockwise
seen from above (about +z), of the direction **toward which the air moves**::

            y
            ^        wind velocity (vx, vy) = U (cos theta, sin theta)
            |       /
            |      /  U = along-wind speed at the probe
            |     /
            |    /  theta (counter-clockwise from +x)
            |   /  )
            o-----------------> x
      turntable centre, z out of the page

The paper's 30 deg (Sect. 4.3, "blowing from y to x+") is ``theta = pi/6``:
the air moves toward +x and +y, ``(vx, vy) = U (0.866, 0.5)``.

Wind at a probe
===============
Two probes: the boom head (height ``z_h``) and the payload (``z_p``), both
inputs in metres.  At each probe, with r(t) the onset factor::

    v_mean(z) = v_ref (z / z_ref)**a            power-law profile (a = 0: uniform)
    sigma(z)  = I v_mean(z)                      stationary std of v_turb
    T_v(z)    = 10.5 z / v_mean(z)               paper Eq. 13, time constant [s]
    U(t)      = r(t) (v_mean(z) + sigma(z) Y(t))  along-wind speed [m/s]
    (vx, vy)  = U (cos theta, sin theta),  speed = |U|

``Y`` is the probe's standardised Ornstein-Uhlenbeck process
(``dY = -Y/T_v dt + sqrt(2/T_v) dW``, unit stationary variance), so
``v_turb = sigma Y`` obeys the paper's Eq. 13 with its sign fixed.  The
turbulence is longitudinal only (along theta): the paper's wind is one scalar
speed in a fixed direction, and its load model (GB/T 3811, Eq. 12) uses that
speed.  ``U`` is not clipped: it is negative (reversed flow) only if
``Y < -1/I``, an 8-sigma event at the default I = 0.12; ``speed`` is ``|U|``.

Onset (paper: wind applied at 100 s): ``r(t) = 0`` for ``t < t_on``; a
raised-cosine ramp ``r = (1 - cos(pi (t - t_on)/t_ramp))/2`` over ``t_ramp``;
``r = 1`` from ``t_on + t_ramp`` on (with ``t_ramp = 0``, a step at ``t_on``).
The ramp scales the whole wind (mean and turbulence); T_v and sigma use the
full mean, and the turbulence runs from t = 0 whatever the onset, so changing
the onset scales the same sample path, it does not change it.

Reproducible whatever the stepping
==================================
The turbulence lives on a fixed internal grid ``t_m = m * dt`` (``grid_step``,
0.05 s), anchored at t = 0::

    Y_0     = xi_0                                   (stationary start)
    Y_{m+1} = phi Y_m + c xi_{m+1},  phi = exp(-dt/T_v),  c = sqrt(1 - phi**2)

which is the exact OU update (``v(t+h) = v(t) e^{-h/T_v} + sigma
sqrt(1 - e^{-2h/T_v}) N(0,1)`` with ``h = dt``).  The normals ``xi_m`` come
from a counter-based generator (:mod:`wind_fmu.noise`): block ``m // 4096`` is
a pure function of (seed, block), regenerated on demand.  Between grid points
``Y(t)`` is the linear interpolation of ``Y_m`` and ``Y_{m+1}``.  Hence with
constant heights ``Y(t)`` is a function of (seed, t) alone: the same seed gives
the same history, bit for bit at equal ``t``, for any communication step,
variable steps, a re-run or a restored state.  Interpolation lowers the
variance between grid points by at most ``dt / (2 T_v)`` (1.8e-4 at the head in
the paper case; 3.4e-4 at the payload).

Evaluating at a time ``t`` requires ``Y_{m+1}`` with ``m = floor(t/dt)``.
Within the OU's memory the grid is propagated point by point (about 0.3 us per
grid point).  A first evaluation, or a jump, further ahead than the memory
window ``W = min(ceil(40 T_v / dt), 2**22)`` grid points (``T_v`` the longer of
the two probes') starts the grid afresh: ``Y`` is drawn stationary at grid point
``m - W`` (from that point's own normals, as ``Y_0 = xi_0`` at t = 0) and
propagated exactly to ``m`` with the same recursion, whatever ``t`` is (W grid
points: about 0.1 s with the compiled noise, 0.35 s in pure Python, for the
paper case's W = 112000, at any start time up to 1e9 s).  The result is still a
pure function of (seed, t) (and the heights); it differs from propagating all
the way from t = 0 by the OU's forgotten memory ``exp(-W dt / T_v)``
(``e**-40 = 4e-18``, below double precision, whenever ``T_v <= 2**22 dt / 40``,
5243 s on the default grid), and in the last bits by rounding.  Runs with the
same start time and seed are bitwise identical as stated above.  Time may not go
back before the grid point ``t_m`` last reached: use :meth:`WindModel.set_state`
or :meth:`WindModel.reset`.

Correlation of the two probes
=============================
The head is driven by ``xi``; the payload by ``zeta_m = rho xi_m +
sqrt(1 - rho**2) eta_m`` with an independent stream ``eta`` and
``rho = probe_correlation`` (default 1: one common noise).  With two time
constants T1, T2 the stationary probe correlation is then
``rho c1 c2 / (1 - phi1 phi2) ~ rho 2 sqrt(T1 T2)/(T1 + T2)``: 0.95 for the
paper's heights (T_v = 140 s at 125 m, 73 s at 65 m).  Justification: the
payload hangs below the boom head (horizontal offset a few metres, vertical
~60 m); Davenport's coherence ``exp(-C f dz / U)`` with C ~ 10 is 0.88-0.93 at
the OU corner frequencies ``1/(2 pi T_v)``, where the OU has its energy.  The
payload's initial value is drawn with that stationary cross-correlation, so
the pair is stationary from t = 0.

Heights that change
===================
Heights are inputs and may change every step (:meth:`WindModel.set_heights`).
``v_mean``, ``sigma`` use the heights last set, at every evaluation.  The grid
transition ``Y_m -> Y_{m+1}`` uses the T_v of the heights last set when it is
computed, i.e. at the first evaluation at a time ``t >= t_{m-1}``.  The result
is deterministic for a given input history, but with moving heights it depends
on the times at which heights were set (the communication step) at the level
of the change of T_v over one step.  Constant heights give exact
step-independence.

Rules for edge values
=====================
* mean speed 0 (the FMU default): the wind is exactly 0; T_v is infinite, the
  grid update is computed as ``phi = exp(-lambda)``, ``c = sqrt(-expm1(-2
  lambda))`` with ``lambda = dt v_mean / (10.5 z) = 0``, so Y is frozen and
  sigma = 0; no division by zero anywhere.
* a height below ``min_height`` (1 m; 0 or negative included, e.g. a payload on
  the ground) is raised to ``min_height`` for the profile and T_v;
* a NaN or infinite height or time, a time before the grid point last reached,
  and invalid parameters are refused with ``ValueError`` naming the value.

No FMI import here: the FMU slave (:mod:`wind_fmu.wind_slave`) wraps this module.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Iterable, NamedTuple, Sequence

from crane_cosim_fmi.component import Refusal

from .noise import BLOCK_BITS, STREAM_COMMON, STREAM_PAYLOAD, normal_block, stream_key
from .parameters import WindParameters

if TYPE_CHECKING:                       # numpy only for the library's array helpers
    import numpy as np

__all__ = [
    "WindModel",
    "WindState",
    "OUTPUT_NAMES",
    "DEFAULT_HEAD_HEIGHT",
    "DEFAULT_PAYLOAD_HEIGHT",
    "TIME_CONSTANT_FACTOR",
    "GBT3811_AIR_DENSITY",
    "profile_speed",
    "time_constant",
    "ramp_factor",
    "wind_pressure",
]

#: Output order of :meth:`WindModel.advance` (FMU output names).
OUTPUT_NAMES = ("head.vel.x", "head.vel.y", "payload.vel.x", "payload.vel.y",
                "head.speed", "payload.speed")
#: Boom-head height of the paper's crane: 130 m boom at 75 deg, 130 sin 75 ~ 125 m.
DEFAULT_HEAD_HEIGHT = 125.0
#: Payload height (assumed: ~60 m of rope below the head).
DEFAULT_PAYLOAD_HEIGHT = 65.0
#: Paper Eq. 13: T_v = 10.5 z / v_mean [s per (m / (m/s))].
TIME_CONSTANT_FACTOR = 10.5
#: GB/T 3811-2008: p = 0.625 v^2, i.e. 1/2 rho v^2 with rho = 1.25 kg/m^3.
GBT3811_AIR_DENSITY = 1.25

_INF = math.inf
#: the largest grid index (t / grid_step) the model takes: 2**53, beyond which the index of a
#: float time is no longer exact; a later time is refused (``_refuse_time``)
_U_MAX = 2.0 ** 53
_ZEROS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_MASK = (1 << BLOCK_BITS) - 1
_CACHE_BLOCKS = 2
#: e-folds of OU memory kept when the grid starts afresh ahead (e**-40 = 4e-18)
MEMORY_E_FOLDS = 40.0
#: longest memory window in grid points (bounds the work of a start or jump)
MEMORY_WINDOW_MAX = 1 << 22


# ---------------------------------------------------------------- pure formulas
def _finite(name: str, value, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} {unit} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {v!r} {unit} is not a finite number")
    return v


def profile_speed(z: float, v_ref: float, z_ref: float, exponent: float) -> float:
    """Power-law mean speed ``v_ref (z / z_ref)**exponent`` [m/s] at height z [m].

    Refuses ``z <= 0``, ``z_ref <= 0``, ``v_ref < 0``, ``exponent < 0`` and NaN.
    With ``exponent == 0`` returns ``v_ref`` exactly.
    """
    z = _finite("height z", z, "m")
    v_ref = _finite("mean speed v_ref", v_ref, "m/s")
    z_ref = _finite("reference height z_ref", z_ref, "m")
    exponent = _finite("profile exponent", exponent, "")
    if z <= 0.0:
        raise ValueError(f"height z = {z!r} m must be > 0 for the power-law profile")
    if z_ref <= 0.0:
        raise ValueError(f"reference height z_ref = {z_ref!r} m must be > 0")
    if v_ref < 0.0:
        raise ValueError(f"mean speed v_ref = {v_ref!r} m/s must be >= 0")
    if exponent < 0.0:
        raise ValueError(f"profile exponent = {exponent!r} must be >= 0")
    return v_ref if exponent == 0.0 else v_ref * (z / z_ref) ** exponent


def time_constant(z: float, v_mean: float) -> float:
    """Paper Eq. 13: ``T_v = 10.5 z / v_mean`` [s]; ``inf`` when ``v_mean == 0``.

    Refuses ``z <= 0`` (T_v undefined), ``v_mean < 0`` and NaN.
    """
    z = _finite("height z", z, "m")
    v_mean = _finite("mean speed v_mean", v_mean, "m/s")
    if z <= 0.0:
        raise ValueError(f"height z = {z!r} m must be > 0: T_v = 10.5 z / v_mean "
                         f"is undefined")
    if v_mean < 0.0:
        raise ValueError(f"mean speed v_mean = {v_mean!r} m/s must be >= 0")
    return _INF if v_mean == 0.0 else TIME_CONSTANT_FACTOR * z / v_mean


def ramp_factor(t: float, onset_time: float, onset_ramp: float) -> float:
    """Onset factor r(t) in [0, 1]: 0 before onset, raised cosine, 1 after."""
    if t < onset_time:
        return 0.0
    if t >= onset_time + onset_ramp:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * (t - onset_time) / onset_ramp)


def wind_pressure(speed, air_density: float = GBT3811_AIR_DENSITY):
    """GB/T 3811-2008 wind pressure ``p = 1/2 rho v^2`` [Pa] (paper Eq. 12).

    ``speed`` [m/s] is a float or an array (its sign is irrelevant; arrays need numpy,
    imported only then);
    ``air_density`` [kg/m^3] defaults to 1.25 (the code's p = 0.625 v^2).
    The load on a body is then ``P = C p A``.  NaN/inf speeds and a negative or
    non-finite density are refused.
    """
    rho = _finite("air density", air_density, "kg/m^3")
    if rho < 0.0:
        raise ValueError(f"air density = {rho!r} kg/m^3 must be >= 0")
    if (isinstance(speed, (int, float, str, bytes)) or not hasattr(speed, "__len__")
            or getattr(speed, "ndim", None) == 0):
        v = _finite("wind speed", speed, "m/s")
        return 0.5 * rho * v * v
    import numpy as np

    arr = np.asarray(speed, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"wind speed = {float(arr[bad][0])!r} m/s (at index "
                         f"{tuple(int(i) for i in np.argwhere(bad)[0])}) is not a "
                         f"finite number")
    return 0.5 * rho * arr * arr


# ------------------------------------------------------------------------ state
class WindState(NamedTuple):
    """Everything that evolves in a :class:`WindModel`: a plain tuple of numbers (the
    project's component contract; the FMU packs it as JSON, bit for bit).

    ``grid_index`` is the grid point m reached (-1: not started); ``head_y0``,
    ``head_y1`` (``payload_...``) are the standardised OU values at t_m and
    t_{m+1}; heights are the raw inputs last set [m]; ``time`` is the last
    evaluation time [s].  The noise is regenerated from ``seed``; parameters
    are not part of the state (restore into a model with the same parameters).
    """

    seed: int
    grid_index: int
    head_y0: float
    head_y1: float
    payload_y0: float
    payload_y1: float
    head_height: float
    payload_height: float
    time: float


# ------------------------------------------------------------------------ model
class WindModel:
    """Wind velocity at the boom head and the payload; see the module docstring.

    Usage per communication step (``t = k * h`` from an integer step count)::

        model = WindModel(WindParameters.paper_case())
        model.set_heights(head_z, payload_z)       # inputs [m]
        hvx, hvy, pvx, pvy, hspeed, pspeed = model.advance(t)   # [m/s]

    ``advance`` and ``set_heights`` take plain Python floats (numpy scalars work
    but are slower).  Outputs are in :data:`OUTPUT_NAMES` order and also kept in
    ``model.outputs``.
    """

    # grid state, set by reset() and set_state() (declared for mypy, which type-checks this
    # module when mypyc compiles wind_fmu.noise for Wind.fmu)
    _n: int
    _lo: float
    _yh0: float
    _yh1: float
    _yp0: float
    _yp1: float
    _t: float

    def __init__(self, params: WindParameters | None = None,
                 head_height: float = DEFAULT_HEAD_HEIGHT,
                 payload_height: float = DEFAULT_PAYLOAD_HEIGHT) -> None:
        p = (WindParameters() if params is None else params).check()
        self.params = p
        self._seed = int(p.seed)
        self._dt = float(p.grid_step)
        self._vref = float(p.mean_speed)
        self._zref = float(p.reference_height)
        self._a = float(p.profile_exponent)
        self._intensity = float(p.turbulence_intensity)
        self._zmin = float(p.min_height)
        self._rho = float(p.probe_correlation)
        self._rc = math.sqrt(max(0.0, 1.0 - self._rho * self._rho))
        theta = float(p.mean_direction)
        self._cos = math.cos(theta)
        self._sin = math.sin(theta)
        self._t_on = float(p.onset_time)
        self._ramp = float(p.onset_ramp)
        self._t_full = self._t_on + self._ramp
        self._keys = (stream_key(self._seed, STREAM_COMMON),
                      stream_key(self._seed, STREAM_PAYLOAD))
        self._cache: dict[int, tuple[list, list]] = {}
        self._block = -1
        self._xi: list = []
        self._eta: list = []
        self._zh_in = self._zp_in = math.nan     # never equal: forces the slow path
        self._set_heights(head_height, payload_height)
        self.reset()

    # ------------------------------------------------------------- inputs
    def set_heights(self, head_height: float, payload_height: float) -> None:
        """Set the probe heights [m] (global z of the boom head and the payload).

        Heights below ``min_height`` are raised to it; NaN/inf is refused.
        Cheap when the values did not change.
        """
        if head_height == self._zh_in and payload_height == self._zp_in:
            return
        self._set_heights(head_height, payload_height)

    def _set_heights(self, head_height, payload_height) -> None:
        problems, values = [], []
        for name, value in (("head.height", head_height),
                            ("payload.height", payload_height)):
            try:
                values.append(_finite(name, value, "m"))
            except ValueError as exc:
                problems.append(str(exc))
        if problems:
            raise Refusal("invalid wind probe height: " + "; ".join(problems))
        zh_in, zp_in = values
        zh, zp = max(zh_in, self._zmin), max(zp_in, self._zmin)
        mh, mp = self._mean_at(zh), self._mean_at(zp)
        self._zh_in, self._zp_in = zh_in, zp_in
        self._zh, self._zp = zh, zp
        self._mh, self._mp = mh, mp
        self._sh, self._sp = self._intensity * mh, self._intensity * mp
        self._dirty = True

    def _mean_at(self, z: float) -> float:
        a = self._a
        return self._vref if a == 0.0 else self._vref * (z / self._zref) ** a

    def _update_transition(self) -> None:
        dt = self._dt
        lh = dt * self._mh / (TIME_CONSTANT_FACTOR * self._zh)   # dt / T_v, >= 0
        lp = dt * self._mp / (TIME_CONSTANT_FACTOR * self._zp)
        self._lh, self._lp = lh, lp
        self._ph, self._ch = math.exp(-lh), math.sqrt(-math.expm1(-2.0 * lh))
        self._pp, self._cp = math.exp(-lp), math.sqrt(-math.expm1(-2.0 * lp))
        lam = min(lh, lp)
        self._window = (MEMORY_WINDOW_MAX if lam <= 0.0 else
                        min(MEMORY_WINDOW_MAX, math.ceil(MEMORY_E_FOLDS / lam)))
        self._dirty = False

    # ------------------------------------------------------------- noise
    def _noise(self, block: int) -> tuple[list, list]:
        got = self._cache.get(block)
        if got is None:
            got = (normal_block(self._keys[0], block), normal_block(self._keys[1], block))
            if len(self._cache) >= _CACHE_BLOCKS:
                self._cache.pop(next(iter(self._cache)))
            self._cache[block] = got
        self._block = block
        self._xi, self._eta = got
        return got

    # ------------------------------------------------------------- grid
    def _advance_grid(self, target: int) -> None:
        """Propagate the grid until ``(Y_target, Y_target+1)`` are held."""
        if self._dirty:
            self._update_transition()
        if target - self._n > self._window:        # beyond the OU's memory: start afresh
            self._start_ahead(target)
            return
        ph, ch, pp, cp = self._ph, self._ch, self._pp, self._cp
        rho, rc = self._rho, self._rc
        n = self._n
        if n < 0:                                   # stationary start at t = 0
            xi, eta = self._noise(0)
            den = -math.expm1(-(self._lh + self._lp))          # 1 - phi_h phi_p
            kappa = min(1.0, rho * ch * cp / den) if den > 0.0 else rho
            yh1 = xi[0]
            yp1 = kappa * xi[0] + math.sqrt(max(0.0, 1.0 - kappa * kappa)) * eta[0]
            yh0, yp0 = yh1, yp1
            yh1 = ph * yh1 + ch * xi[1]
            yp1 = pp * yp1 + cp * (rho * xi[1] + rc * eta[1])
            n = 0
        else:
            yh0, yh1, yp0, yp1 = self._yh0, self._yh1, self._yp0, self._yp1
        block, xi, eta = self._block, self._xi, self._eta
        while n < target:
            k = n + 2
            b = k >> BLOCK_BITS
            if b != block:
                xi, eta = self._noise(b)
                block = b
            i = k & _MASK
            x = xi[i]
            yh0, yp0 = yh1, yp1
            yh1 = ph * yh1 + ch * x
            yp1 = pp * yp1 + cp * (rho * x + rc * eta[i])
            n += 1
        self._yh0, self._yh1, self._yp0, self._yp1 = yh0, yh1, yp0, yp1
        self._n = n
        self._lo = float(n)

    def _stationary_kappa(self) -> float:
        den = -math.expm1(-(self._lh + self._lp))          # 1 - phi_h phi_p
        return min(1.0, self._rho * self._ch * self._cp / den) if den > 0.0 else self._rho

    def _start_ahead(self, target: int) -> None:
        """Hold ``(Y_target, Y_target+1)`` from a stationary start at grid point
        ``s = target - window`` propagated exactly, a block of normals at a time
        (the module docstring's "memory window"), point by point with the grid's own
        recursion."""
        ph, ch, pp, cp = self._ph, self._ch, self._pp, self._cp
        rho, rc = self._rho, self._rc
        s = target - self._window
        xi, eta = self._noise(s >> BLOCK_BITS)
        i = s & _MASK
        kappa = self._stationary_kappa()
        yh = xi[i]
        yp = kappa * xi[i] + math.sqrt(max(0.0, 1.0 - kappa * kappa)) * eta[i]
        j = s + 1                                   # next grid point to reach
        if ch > 0.0 or cp > 0.0:                    # (no wind: Y is frozen)
            while j <= target:
                b = j >> BLOCK_BITS
                lo = j & _MASK
                hi = min(1 << BLOCK_BITS, lo + target + 1 - j)
                xi, eta = self._noise(b)
                for m in range(lo, hi):
                    x = xi[m]
                    yh = ph * yh + ch * x
                    yp = pp * yp + cp * (rho * x + rc * eta[m])
                j += hi - lo
        k = target + 1
        xi, eta = self._noise(k >> BLOCK_BITS)
        i = k & _MASK
        self._yh0, self._yp0 = yh, yp
        self._yh1 = self._ph * yh + ch * xi[i]
        self._yp1 = self._pp * yp + cp * (rho * xi[i] + rc * eta[i])
        self._n = target
        self._lo = float(target)

    # ------------------------------------------------------------- stepping
    def advance(self, t: float) -> tuple[float, float, float, float, float, float]:
        """Wind at time t [s] (>= 0, not before the grid point last reached).

        Returns ``(head vx, head vy, payload vx, payload vy, head speed,
        payload speed)`` [m/s] in the global frame, using the heights last set.
        """
        u = t / self._dt
        if not (self._lo <= u < _U_MAX):
            self._refuse_time(t)
        n = self._n
        if u >= n + 1:
            self._advance_grid(int(u))
            n = self._n
        self._t = t
        if t < self._t_on:
            self.outputs = _ZEROS
            return _ZEROS
        if t >= self._t_full:
            r = 1.0
        else:
            r = 0.5 - 0.5 * math.cos(math.pi * (t - self._t_on) / self._ramp)
        w = u - n
        yh0 = self._yh0
        yp0 = self._yp0
        uh = r * (self._mh + self._sh * (yh0 + w * (self._yh1 - yh0)))
        up = r * (self._mp + self._sp * (yp0 + w * (self._yp1 - yp0)))
        c = self._cos
        s = self._sin
        out = (uh * c, uh * s, up * c, up * s, abs(uh), abs(up))
        self.outputs = out
        return out

    def _refuse_time(self, t) -> None:
        try:
            tf = float(t)
        except (TypeError, ValueError):
            raise Refusal(f"time t = {t!r} s is not a number") from None
        if not math.isfinite(tf):
            raise Refusal(f"time t = {tf!r} s is not a finite number")
        if tf < 0.0:
            raise Refusal(f"time t = {tf!r} s must be >= 0 (the turbulence grid "
                             f"starts at t = 0)")
        if tf / self._dt >= _U_MAX:
            raise Refusal(f"time t = {tf!r} s is past the supported range 0 <= t < "
                          f"{_U_MAX * self._dt:.6g} s (2**53 grid steps of {self._dt:g} s: "
                          "beyond, the grid index is no longer exact)")
        raise Refusal(f"time t = {tf!r} s is before the grid point t = "
                         f"{self._n * self._dt!r} s already reached; the wind cannot "
                         f"go back in time: restore a saved state or reset()")

    def sample(self, times: Iterable[float], head_heights: Sequence[float] | None = None,
               payload_heights: Sequence[float] | None = None) -> np.ndarray:
        """Advance through increasing ``times``; returns an (N, 6) array of outputs.

        Optional per-time heights are set before each evaluation.  A library helper: it
        imports numpy (the FMU does not call it).
        """
        import numpy as np

        rows = []
        advance, set_heights = self.advance, self.set_heights
        if head_heights is None and payload_heights is None:
            for t in times:
                rows.append(advance(float(t)))
        else:
            times = list(times)
            hh = [self._zh_in] * len(times) if head_heights is None else head_heights
            ph = [self._zp_in] * len(times) if payload_heights is None else payload_heights
            for t, zh, zp in zip(times, hh, ph, strict=True):
                set_heights(float(zh), float(zp))
                rows.append(advance(float(t)))
        return np.array(rows, dtype=np.float64).reshape(-1, 6)

    # ------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to t = 0 (grid not started, outputs zero); heights are kept."""
        self._n = -1
        self._lo = 0.0
        self._yh0 = self._yh1 = self._yp0 = self._yp1 = 0.0
        self._t = 0.0
        self.outputs = _ZEROS

    def get_state(self) -> WindState:
        return WindState(self._seed, self._n, self._yh0, self._yh1, self._yp0,
                         self._yp1, self._zh_in, self._zp_in, self._t)

    def set_state(self, state: Sequence) -> None:
        """Restore a state from :meth:`get_state` (or the same nine numbers, e.g. read back
        from JSON); later outputs are bitwise equal."""
        try:
            state = WindState(*state)
        except TypeError:
            raise ValueError(f"a wind state is {len(WindState._fields)} numbers "
                             f"{WindState._fields}, got {state!r}") from None
        if state.seed != self._seed:
            raise ValueError(f"wind state of seed {state.seed} cannot be restored into "
                             f"a model of seed {self._seed}")
        if not (isinstance(state.grid_index, int) and state.grid_index >= -1):
            raise ValueError(f"wind state grid_index = {state.grid_index!r} must be an "
                             f"integer >= -1")
        values = (state.head_y0, state.head_y1, state.payload_y0, state.payload_y1,
                  state.time)
        if not all(math.isfinite(v) for v in values) or state.time < 0.0:
            raise ValueError(f"wind state has a non-finite or negative value: {state!r}")
        self._set_heights(state.head_height, state.payload_height)
        self._n = state.grid_index
        self._lo = 0.0 if state.grid_index < 0 else float(state.grid_index)
        self._yh0, self._yh1 = state.head_y0, state.head_y1
        self._yp0, self._yp1 = state.payload_y0, state.payload_y1
        self._t = state.time
        if state.grid_index < 0:
            self.outputs = _ZEROS
        else:
            u = state.time / self._dt
            if not (self._lo <= u < self._lo + 1.0):
                raise ValueError(f"wind state time {state.time!r} s is not in the grid "
                                 f"interval of grid_index {state.grid_index}")
            self.advance(state.time)

    # ------------------------------------------------------------- diagnostics
    @property
    def time(self) -> float:
        """Last evaluation time [s]."""
        return self._t

    @property
    def heights(self) -> tuple[float, float]:
        """Effective (head, payload) heights [m], after the min_height rule."""
        return self._zh, self._zp

    @property
    def mean_speeds(self) -> tuple[float, float]:
        """Full mean speeds v_mean(z) at (head, payload) [m/s], before onset."""
        return self._mh, self._mp

    @property
    def sigmas(self) -> tuple[float, float]:
        """Stationary std of v_turb at (head, payload) [m/s]."""
        return self._sh, self._sp

    @property
    def time_constants(self) -> tuple[float, float]:
        """T_v at (head, payload) [s]; ``inf`` when the mean speed is 0."""
        return (time_constant(self._zh, self._mh), time_constant(self._zp, self._mp))

    @property
    def probe_correlation(self) -> float:
        """Stationary correlation of the head and payload turbulence on the grid."""
        if self._dirty:
            self._update_transition()
        den = -math.expm1(-(self._lh + self._lp))
        return min(1.0, self._rho * self._ch * self._cp / den) if den > 0.0 else self._rho
