"""Whole runs of the crane model for library users and tests: numpy and scipy (no FMU
imports this module).

:func:`simulate_fixed` drives :class:`~crane_fmu.integrate.FixedStepRK4` from an integer
communication-step count, as a co-simulation master does; :func:`simulate_reference` is the
monolithic reference, scipy's ``solve_ivp`` (DOP853) at tight tolerance, restarted at the
inputs' breakpoints so that jerk discontinuities of the drive profiles do not cost accuracy.
(Both were in :mod:`crane_fmu.integrate`, which the FMU imports and which therefore imports
no numpy; ``crane_fmu.simulate_fixed`` and ``crane_fmu.simulate_reference`` are unchanged.)
"""

from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np

from .integrate import FixedStepRK4, Inputs
from .model import Constants, evaluate

__all__ = ["simulate_fixed", "simulate_reference"]


def simulate_fixed(consts: Constants, x0: Sequence[float], inputs: Inputs, t_end: float,
                   step: float, max_step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-step run from 0 to ``t_end`` at communication step ``step``; returns ``(t, X)``
    with ``t[k] = k * step`` and ``X[k]`` the state there."""
    n = int(round(t_end / step))
    if abs(n * step - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"t_end = {t_end} is not a whole number of steps of {step}")
    rk = FixedStepRK4(consts, step if max_step is None else max_step)
    X = np.empty((n + 1, len(x0)))
    x = list(x0)
    X[0] = x
    for k in range(n):
        x = rk.advance(x, k * step, step, inputs)
        X[k + 1] = x
    return np.arange(n + 1) * step, X


def simulate_reference(consts: Constants, x0: Sequence[float], inputs: Inputs,
                       t_span: tuple[float, float], t_eval: Sequence[float] | None = None,
                       breakpoints: Iterable[float] = (), rtol: float = 1e-10,
                       atol: float = 1e-12, method: str = "DOP853",
                       extra: Callable | None = None):
    """Monolithic reference solution with ``solve_ivp``.

    Integrates segment by segment between ``breakpoints`` (e.g. the drive profiles' ramp
    starts and ends). ``extra(t, x, u) -> list`` optionally appends quadratures to the state
    (e.g. the drives' work), integrated with it. Returns ``(t, X)`` at ``t_eval`` (or at the
    solver's own steps when ``t_eval`` is None); ``X`` has one row per time.
    """
    from scipy.integrate import solve_ivp  # type: ignore[import-untyped]  # (FMUs never load scipy)

    c = consts
    t0, t1 = float(t_span[0]), float(t_span[1])
    cuts = sorted({t0, t1} | {float(b) for b in breakpoints if t0 < b < t1})
    n_x = len(x0)

    def fun(t, y):
        yl = y.tolist()
        u = inputs(t)
        dx = evaluate(yl[:n_x], u, c, False)
        if extra is not None:
            dx = dx + list(extra(t, yl[:n_x], u))
        return dx

    y = list(x0)
    if extra is not None:
        y = y + [0.0] * len(extra(t0, list(x0), inputs(t0)))
    te = None if t_eval is None else np.asarray(t_eval, dtype=float)
    ts, ys = [], []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        last = k == len(cuts) - 2
        if te is None:
            sel = None
        else:
            want = te[(te >= a) & ((te <= b) if last else (te < b))]
            sel = np.union1d(want, [b])          # always end the segment exactly at b
        sol = solve_ivp(fun, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=sel)
        if sol.status != 0:
            raise RuntimeError(f"reference solver failed on [{a}, {b}]: {sol.message}")
        if te is None:
            keep = slice(None) if k == 0 else slice(1, None)
            ts.append(sol.t[keep]); ys.append(sol.y[:, keep])
        else:
            mask = np.isin(sol.t, want)
            ts.append(sol.t[mask]); ys.append(sol.y[:, mask])
        y = sol.y[:, -1].tolist()
    return np.concatenate(ts), np.concatenate(ys, axis=1).T
