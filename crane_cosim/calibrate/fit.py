"""The fit: bounded nonlinear least squares over co-simulations of the SSP.

Parameter space. Each free parameter p with start p0 is fitted as a scaled coordinate z:
``z = (p - p0) / S`` (``S = |p0|``, or the bounds' width when p0 = 0), or with ``log = true``
``z = ln(p / p0)``; so every coordinate moves by about 1 when its parameter changes by its
own size, and the trust region treats them alike.

Optimiser: ``scipy.optimize.least_squares(method="trf")`` (trust-region reflective, the
bounds mapped to z) with our own Jacobian: forward differences with a relative step
(``rel_step`` of |p|, or of ln p on a log scale; backward at an upper bound, or when the
forward point is refused), whose n perturbed points -- each one co-simulation per distinct
run of the targets -- go to the ensemble's :class:`~crane_cosim.ensemble.pool.Pool` as one
batch, in parallel. A point whose run the model refuses (a
:class:`~crane_cosim.engine.SlaveError` mid-run) has non-finite residuals, which makes the
trust region shrink.

Statistics at the solution (J the Jacobian of the weighted residuals in z, m residuals, n
parameters): ``s^2 = sum r^2 / (m - n)``, ``cov_z = s^2 (J^T J)^-1``, approximate 95 %
intervals ``z +- t_{0.975, m-n} sigma_z`` mapped back to p (asymmetric on a log scale),
and the correlation matrix of z; |r| > 0.95 flags parameters the targets cannot tell apart.
With m <= n there is no residual variance left to estimate: no intervals.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..ensemble.pool import Pool
from ..ensemble.samples import sample_id
from .spec import Spec, SpecError, Target, profile_parameter, run_drive_word

__all__ = ["Problem", "FitResult", "calibrate", "target_values", "CORRELATION_LIMIT"]

#: |correlation| above which two parameters are reported as not separately identifiable
CORRELATION_LIMIT = 0.95


def target_values(t: Target, data: dict) -> dict[str, np.ndarray]:
    """The model's side of target ``t`` from a run's recorded ``data`` (SI), in the target's
    unit: ``{signal: array}`` at the CSV's times for a series, ``{signal: array([v])}`` for a
    feature."""
    time_ = np.asarray(data["time"], dtype=float)
    out = {}
    for s in t.signals:
        y = np.asarray(data[s], dtype=float) / t.factor(s)
        if t.kind == "series":
            out[s] = np.interp(t.data["time"], time_, y)
            continue
        if t.kind == "value_at":
            out[s] = np.array([np.interp(t.time, time_, y)])
            continue
        lo, hi = t.window if t.window is not None else (-math.inf, math.inf)
        sel = (time_ >= lo - 1e-9) & (time_ <= hi + 1e-9)
        v = y[sel]
        if not len(v):
            out[s] = np.array([math.nan])
        elif t.kind == "peak":
            out[s] = np.array([float(np.max(np.abs(v)))])
        else:
            out[s] = np.array([float(np.mean(v))])
    return out


def measured_values(t: Target) -> dict[str, np.ndarray]:
    if t.kind == "series":
        return {s: t.data[s] for s in t.signals}
    return {t.signals[0]: np.array([t.value])}


def profile_drives(run, values: dict) -> dict:
    """``{drive input: profile word}`` of ``run`` with the drive-profile parameters among
    ``values`` (``slew.profile.decel_time`` ...) applied to every drive of ``run`` that is a
    paper signal they name: ``paper1`` -> ``paper1:accel=A,decel=D``
    (:func:`crane_cosim.app.profiles.paper_slew_ramps`; a ramp not freed keeps the word's,
    else the signal's default duration). Empty when no profile parameter applies."""
    from ..app.profiles import PAPER_SIGNALS, paper_word, parse_paper_word
    from ..app.scenarios import SCENARIOS

    out = {}
    for key, v in values.items():
        pp = profile_parameter(key)
        if pp is None:
            continue
        drive, signal, fld = pp
        word = out.get(drive) or run_drive_word(run, drive, SCENARIOS)
        head = (word or "").strip().lower().partition(":")[0]
        if head not in ("paper1", "paper2") or (signal is not None and signal != head):
            continue
        number = int(head[-1])
        if ":" in word:
            _, accel, decel = parse_paper_word(word)
        else:
            _, _, accel, _, decel = PAPER_SIGNALS[number]
        if fld == "accel_time":
            accel = float(v)
        else:
            decel = float(v)
        out[drive] = paper_word(number, accel, decel)
    return out


@dataclass
class Point:
    """One evaluated parameter vector."""
    z: np.ndarray
    values: dict                        # parameter key -> value
    residuals: np.ndarray               # weighted, the fitted targets only (NaN: refused)
    model: dict                         # target name -> {signal: array} (unit of the target)
    signals: dict                       # run key -> recorded data (None: refused)
    refused: dict                       # run key -> reason ("" if it ran)

    @property
    def cost(self) -> float:
        return 0.5 * float(np.sum(self.residuals ** 2))


class Problem:
    """The spec's parameters and targets on a :class:`~crane_cosim.ensemble.pool.Pool`:
    ``points(zs)`` evaluates a batch of parameter vectors (all their runs in one batch)."""

    def __init__(self, spec: Spec, system, fmus: dict, pool: Pool, stop=None, log=None):
        self.spec, self.system, self.fmus, self.pool = spec, system, fmus, pool
        self.stop = stop
        self.log = log or (lambda msg: None)
        self.params = spec.parameters
        self.runs = {}                                  # key -> RunDef
        self.record = {}                                # key -> signals to record
        for t in spec.targets:
            for run in (t.run, t.baseline):
                if run is None:
                    continue
                k = run.key()
                self.runs.setdefault(k, run)
                rec = self.record.setdefault(k, [])
                rec.extend(s for s in t.signals if s not in rec)
        self.n_runs = 0
        self.n_points = 0
        self.wall_runs = 0.0
        self.history: list[tuple[int, float]] = []      # (point number, cost) of fun calls

    # --- the parameter transform -------------------------------------------------------
    def scale(self, p) -> float:
        return abs(p.start) if p.start != 0 else (p.high - p.low)

    def to_z(self, values) -> np.ndarray:
        return np.array([math.log(v / p.start) if p.log else (v - p.start) / self.scale(p)
                         for p, v in zip(self.params, values)])

    def from_z(self, z) -> list[float]:
        out = []
        for p, zi in zip(self.params, z):
            v = p.start * math.exp(zi) if p.log else p.start + self.scale(p) * zi
            out.append(min(max(v, p.low), p.high))      # round-off at the bounds
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.to_z([p.low for p in self.params]),
                self.to_z([p.high for p in self.params]))

    def fd_step(self, z) -> np.ndarray:
        rel = self.spec.fit["rel_step"]
        vals = self.from_z(z)
        h = []
        for p, v in zip(self.params, vals):
            if p.log:
                h.append(rel)
            else:
                h.append(rel * (abs(v) if v != 0 else self.scale(p)) / self.scale(p))
        return np.array(h)

    # --- evaluation ----------------------------------------------------------------------
    def sample(self, key: str, values: dict) -> dict:
        run = self.runs[key]
        from ..app.scenarios import SCENARIOS

        pset = run.parameter_set or SCENARIOS[run.scenario].parameter_set
        params = {c: dict(v) for c, v in self.system.parameters(pset).items()}
        fmu_values = {k: v for k, v in values.items() if not profile_parameter(k)}
        over = {**run.overrides, **fmu_values}
        for k, v in over.items():
            comp, _, var = k.partition(".")
            params.setdefault(comp, {})[var] = v
        run_drives = {**run.drives, **profile_drives(run, values)}
        drives = dict(run_drives)
        if run.scenario:
            sc = SCENARIOS[run.scenario]
            drives = {**{f"{sc.driven}.{k}": str(v) for k, v in sc.drives.items()}, **drives}
        sid = sample_id(params, {**drives, "record": ",".join(self.record[key]),
                                 "output_interval": repr(self.spec.output_interval)},
                        run.stop, run.step, self.fmus)
        return {"id": sid, "values": dict(values), "seed": None, "overrides": over,
                "scenario": run.scenario, "parameter_set": run.parameter_set,
                "drives": run_drives, "stop": run.stop, "step": run.step,
                "record": list(self.record[key]),
                "output_interval": self.spec.output_interval}

    def points(self, zs: list[np.ndarray]) -> list[Point]:
        keys = list(self.runs)
        batch, meta = [], []
        for z in zs:
            values = dict(zip([p.key for p in self.params], self.from_z(z)))
            for k in keys:
                batch.append(self.sample(k, values))
                meta.append((len(meta) // len(keys), k))
        t0 = time.perf_counter()
        rows = self.pool.evaluate(batch, stop=self.stop)
        self.wall_runs += time.perf_counter() - t0
        self.n_runs += len(rows)
        out = []
        for i, z in enumerate(zs):
            values = dict(zip([p.key for p in self.params], self.from_z(z)))
            signals, refused = {}, {}
            for (j, k), row in zip(meta, rows):
                if j != i:
                    continue
                refused[k] = row["reason"] if row["refused"] else ""
                signals[k] = None if row["refused"] else row["signals"]
            model, res = {}, []
            for t in self.spec.targets:
                k = t.run.key()
                kb = t.baseline.key() if t.baseline is not None else None
                if signals[k] is None or (kb is not None and signals[kb] is None):
                    mv = {s: np.full(len(measured_values(t)[s]), math.nan) for s in t.signals}
                else:
                    mv = target_values(t, signals[k])
                    if kb is not None:
                        mb = target_values(t, signals[kb])
                        mv = {s: mv[s] - mb[s] for s in t.signals}
                model[t.name] = mv
                meas = measured_values(t)
                for s in t.signals:
                    w = t.weight[s]
                    if w > 0:
                        r = w * (mv[s] - meas[s])
                        res.append(np.where(np.isfinite(r), r, math.nan))
            r = np.concatenate(res) if res else np.zeros(0)
            out.append(Point(np.array(z, dtype=float), values, r, model, signals, refused))
        return out


@dataclass
class FitResult:
    spec: Spec
    start: Point
    best: Point
    names: list[str]
    values: list[float]
    intervals: list[tuple[float, float] | None]
    sigma_z: list[float] | None
    correlation: np.ndarray | None
    warnings: list[str]
    status: int
    message: str
    n_points: int
    n_jacobians: int
    n_runs: int
    runs_per_point: int
    wall_s: float
    history: list[tuple[int, float]]
    dof: int
    s2: float | None
    jacobian: np.ndarray
    at_bound: list[bool] = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.status > 0


def calibrate(spec: Spec, system, fmus: dict, pool: Pool, *, stop=None, log=None) -> FitResult:
    """Fit ``spec`` (validated against ``system``) on ``pool``; see the module docstring.
    A run refused at the start parameters is a :class:`SpecError` naming the target."""
    from scipy.optimize import least_squares

    log = log or (lambda msg: None)
    t_start = time.perf_counter()
    prob = Problem(spec, system, fmus, pool, stop=stop, log=log)
    z0 = prob.to_z([p.start for p in spec.parameters])
    start = prob.points([z0])[0]
    for k, reason in start.refused.items():
        if reason:
            t = next(t for t in spec.targets if t.run.key() == k
                     or (t.baseline is not None and t.baseline.key() == k))
            raise SpecError(f"{spec.where()}: [targets.{t.name}]: its run is refused by the "
                            f"model at the start parameters: {' '.join(reason.split())}")
    m = len(start.residuals)
    if m == 0:
        raise SpecError(f"{spec.where()}: [targets]: every target has weight 0: nothing to fit")
    cache = {z0.tobytes(): start}
    history = [(1, start.cost)]
    prob.n_points = 1
    log(f"start: cost {start.cost:.6g} ({prob.n_runs} runs)")
    n_jac = [0]
    lo, hi = prob.bounds()

    def point(z) -> Point:
        key = np.asarray(z, dtype=float).tobytes()
        if key not in cache:
            pt = prob.points([np.asarray(z, dtype=float)])[0]
            cache[key] = pt
            prob.n_points += 1
            history.append((prob.n_points, pt.cost))
            log(f"point {prob.n_points}: cost {pt.cost:.6g} at "
                + ", ".join(f"{k}={v:.6g}" for k, v in pt.values.items()))
        return cache[key]

    def fun(z):
        r = point(z).residuals
        return np.where(np.isfinite(r), r, np.inf) if not np.all(np.isfinite(r)) else r

    def jac(z):
        base = point(z)
        h = prob.fd_step(z)
        n = len(z)
        # forward, backward where the forward point would leave the bounds
        sign = np.where(z + h > hi, -1.0, 1.0)
        zs = []
        for i in range(n):
            zi = np.array(z, dtype=float)
            zi[i] += sign[i] * h[i]
            zs.append(zi)
        pts = prob.points(zs)
        retry = [i for i, p in enumerate(pts) if not np.all(np.isfinite(p.residuals))]
        if retry:
            zs2 = []
            for i in retry:
                zi = np.array(z, dtype=float)
                zi[i] -= sign[i] * h[i]
                zs2.append(zi)
            for i, p in zip(retry, prob.points(zs2)):
                pts[i] = p
                sign[i] = -sign[i]
        J = np.zeros((len(base.residuals), n))
        for i, p in enumerate(pts):
            d = (p.residuals - base.residuals) / (sign[i] * h[i])
            J[:, i] = np.where(np.isfinite(d), d, 0.0)
        n_jac[0] += 1
        log(f"jacobian {n_jac[0]}: {len(zs) + len(retry)} points, {prob.n_runs} runs so far")
        return J

    res = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0,
                        ftol=spec.fit["ftol"], xtol=spec.fit["xtol"], gtol=spec.fit["gtol"],
                        max_nfev=spec.fit["max_evaluations"])
    best = point(res.x)
    J = np.asarray(res.jac, dtype=float)
    n = len(z0)
    dof = m - n
    warnings = []
    names = [p.key for p in spec.parameters]
    values = prob.from_z(res.x)
    at_bound = [bool(a) for a in res.active_mask]
    for nm, a in zip(names, at_bound):
        if a:
            warnings.append(f"{nm} ended at a bound: its interval is not meaningful; widen the "
                            "bounds or fix it")
    intervals: list = [None] * n
    sigma_z = corr = s2 = None
    JtJ = J.T @ J
    rank = np.linalg.matrix_rank(J) if J.size else 0
    if rank < n:
        warnings.append(f"the Jacobian has rank {rank} < {n} parameters: some parameters do "
                        "not change any target (or only together)")
    if dof > 0:
        from scipy.stats import t as student

        s2 = float(np.sum(best.residuals ** 2) / dof)
        cov = s2 * np.linalg.pinv(JtJ)
        sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        sigma_z = [float(s) for s in sigma]
        q = float(student.ppf(0.975, dof))
        for i, p in enumerate(spec.parameters):
            zi = res.x[i]
            if p.log:
                intervals[i] = (p.start * math.exp(zi - q * sigma[i]),
                                p.start * math.exp(zi + q * sigma[i]))
            else:
                v = p.start + prob.scale(p) * zi
                intervals[i] = (v - q * prob.scale(p) * sigma[i], v + q * prob.scale(p) * sigma[i])
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(sigma, sigma)
        corr = np.where(np.isfinite(corr), corr, math.nan)
        for i in range(n):
            for j in range(i + 1, n):
                if abs(corr[i, j]) > CORRELATION_LIMIT:
                    warnings.append(f"{names[i]} and {names[j]} are not separately identifiable "
                                    f"from these targets (correlation {corr[i, j]:+.3f})")
    else:
        warnings.append(f"{m} fitted residuals for {n} parameters: no degrees of freedom left "
                        "to estimate the residual variance, so no intervals")
    if res.status == 0:
        warnings.append(f"stopped after {spec.fit['max_evaluations']} evaluations "
                        "([fit] max_evaluations) before the tolerances were met")
    return FitResult(spec, start, best, names, values, intervals, sigma_z, corr, warnings,
                     int(res.status), str(res.message), prob.n_points, n_jac[0], prob.n_runs,
                     len(prob.runs), time.perf_counter() - t_start, history, dof, s2, J,
                     at_bound)
