"""Independent symbolic reference for the boom-hoisting equations of motion (test support only).

This module is an *independent test reference*: it re-derives the equations of motion of the
crawler-crane boom-hoisting model (docs/model.md sections 3-4) with sympy, directly from
the position vectors and the energies, by applying Lagrange's equation literally:

    E_i(q, qd, qdd) = d/dt (dL/dqd_i) - dL/dq_i,      L = T - V,   i = 0..8

No Jacobian projection (J^T m J, Newton-Euler, Kane) is used anywhere here, so the result can be
compared against the product's fast numerical model to catch, e.g., a wrong sign in a single
Coriolis/centrifugal term. It is never imported by the product at run time; only the tests use it.

Derivation
----------
q = [alpha, beta, ux, uy, uz, l, delta, tx, ty]; qd and qdd are independent symbols. The total time
derivative of any expression f(q, qd) is the chain rule

    df/dt = sum_j (df/dq_j) qd_j + (df/dqd_j) qdd_j,

applied both to the positions (giving the velocities) and to the momenta dL/dqd_i.

    R_alpha = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]
    R_beta  = [[cos b, 0, -sin b], [0, 1, 0], [sin b, 0, cos b]]
    r_r = R_alpha [R_beta (r_b + u) + r_a]                 r_b = [lb, 0, 0], r_a = [a, 0, 0]
    r_q = R_alpha [R_beta (r_b + u) + l_q + r_a]
        l_q = (l + delta)[sin tx cos ty, sin ty, -cos tx cos ty]
    T = 1/2 m_r |v_r|^2 + 1/2 m_q |v_q|^2
    V = m_r g z_r + m_q g z_q + 1/2 (kx ux^2 + ky uy^2 + kz uz^2) + 1/2 (EA / l) delta^2

Sign convention: E is "inertia + velocity products + dV/dq", i.e. the conservative residual
M(q) qdd + h(q, qd) + dV/dq. With damping and wind zero, E on a driven row (alpha, beta, l) is
the generalised drive force the drive must supply (slew torque, luffing torque, hoist force);
on a free row it must vanish along a physical motion.

Note: the full 9x9 mass matrix is only positive *semi*-definite (rank 6: two point masses have
six translational degrees of freedom; e.g. l and delta enter the kinetic energy only as l+delta).
The free block (ux, uy, uz, delta, tx, ty) is positive definite.

Parameters stay symbolic during the derivation and are substituted numerically at call time; the
compiled (lambdified, cse=True) functions are built lazily on first use and cached for the
process, see ``compiled()`` and ``DERIVATION_SECONDS``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping

import numpy as np
import sympy as sp

__all__ = [
    "Q_NAMES",
    "PARAM_KEYS",
    "residual",
    "mass_matrix",
    "bias",
    "energy",
    "compiled",
    "derive",
]

Q_NAMES = ("alpha", "beta", "ux", "uy", "uz", "l", "delta", "tx", "ty")
PARAM_KEYS = ("m_r", "m_q", "lb", "a", "kx", "ky", "kz", "EA", "g")

#: wall-clock seconds of the last derive+lambdify (None until first use)
DERIVATION_SECONDS: float | None = None

_lock = threading.Lock()
_compiled: dict | None = None


def derive():
    """Build the symbolic Lagrangian and the Lagrange residual.

    Returns a dict of sympy objects: symbols ``q, qd, qdd, p`` (tuples), ``T, V`` (scalars),
    ``E`` (9x1 Matrix, residual), ``M`` (9x9 Matrix, d^2T/dqd dqd), ``r_r, r_q`` (3x1 Matrix).
    """
    q = sp.symbols("alpha beta ux uy uz l delta tx ty", real=True)
    qd = sp.symbols("alpha_d beta_d ux_d uy_d uz_d l_d delta_d tx_d ty_d", real=True)
    qdd = sp.symbols("alpha_dd beta_dd ux_dd uy_dd uz_dd l_dd delta_dd tx_dd ty_dd", real=True)
    p = sp.symbols("m_r m_q lb a kx ky kz EA g", positive=True)
    m_r, m_q, lb, a, kx, ky, kz, EA, g = p
    alpha, beta, ux, uy, uz, l, delta, tx, ty = q

    def ddt(expr):
        """Total time derivative of expr(q, qd) by the chain rule."""
        out = 0
        for qi, qdi, qddi in zip(q, qd, qdd):
            out += sp.diff(expr, qi) * qdi
            out += sp.diff(expr, qdi) * qddi
        return out

    ca, sa = sp.cos(alpha), sp.sin(alpha)
    cb, sb = sp.cos(beta), sp.sin(beta)
    R_alpha = sp.Matrix([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    R_beta = sp.Matrix([[cb, 0, -sb], [0, 1, 0], [sb, 0, cb]])
    r_b = sp.Matrix([lb, 0, 0])
    r_a = sp.Matrix([a, 0, 0])
    u = sp.Matrix([ux, uy, uz])
    l_q = (l + delta) * sp.Matrix(
        [sp.sin(tx) * sp.cos(ty), sp.sin(ty), -sp.cos(tx) * sp.cos(ty)]
    )

    r_r = R_alpha * (R_beta * (r_b + u) + r_a)
    r_q = R_alpha * (R_beta * (r_b + u) + l_q + r_a)

    v_r = r_r.applyfunc(ddt)
    v_q = r_q.applyfunc(ddt)

    T = (sp.Rational(1, 2) * m_r * (v_r.T * v_r)[0, 0]
         + sp.Rational(1, 2) * m_q * (v_q.T * v_q)[0, 0])
    kg = EA / l
    V = (
        m_r * g * r_r[2]
        + m_q * g * r_q[2]
        + sp.Rational(1, 2) * (kx * ux**2 + ky * uy**2 + kz * uz**2)
        + sp.Rational(1, 2) * kg * delta**2
    )
    L = T - V

    E = sp.Matrix([ddt(sp.diff(L, qd[i])) - sp.diff(L, q[i]) for i in range(9)])
    dT = [sp.diff(T, qd[i]) for i in range(9)]
    M = sp.Matrix(9, 9, lambda i, j: sp.diff(dT[i], qd[j]))

    return {"q": q, "qd": qd, "qdd": qdd, "p": p, "T": T, "V": V, "E": E, "M": M,
            "r_r": r_r, "r_q": r_q}


def compiled() -> dict:
    """Derive and lambdify once per process (thread-safe, lazy); return the numeric functions."""
    global _compiled, DERIVATION_SECONDS
    if _compiled is not None:
        return _compiled
    with _lock:
        if _compiled is None:
            t0 = time.perf_counter()
            d = derive()
            q, qd, qdd, p = d["q"], d["qd"], d["qdd"], d["p"]
            fns = {
                "E": sp.lambdify([q, qd, qdd, p], d["E"], modules="numpy", cse=True),
                "M": sp.lambdify([q, p], d["M"], modules="numpy", cse=True),
                "TV": sp.lambdify([q, qd, p], [d["T"], d["V"]], modules="numpy", cse=True),
                "pos": sp.lambdify([q, p], [d["r_r"], d["r_q"]], modules="numpy", cse=True),
            }
            DERIVATION_SECONDS = time.perf_counter() - t0
            _compiled = fns
    return _compiled


def _pvec(params: Mapping) -> list[float]:
    missing = [k for k in PARAM_KEYS if k not in params]
    if missing:
        raise KeyError(f"missing parameter(s): {missing}; need {PARAM_KEYS}")
    return [float(params[k]) for k in PARAM_KEYS]


def _vec(x, name: str) -> list[float]:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (9,):
        raise ValueError(f"{name} must have 9 entries (order {Q_NAMES}), got shape {np.shape(x)}")
    return arr.tolist()


def residual(params: Mapping, q, qd, qdd) -> np.ndarray:
    """E_i = d/dt(dL/dqd_i) - dL/dq_i at (q, qd, qdd); shape (9,)."""
    f = compiled()["E"]
    out = f(_vec(q, "q"), _vec(qd, "qd"), _vec(qdd, "qdd"), _pvec(params))
    return np.asarray(out, dtype=float).reshape(9)


def mass_matrix(params: Mapping, q) -> np.ndarray:
    """M(q) = d^2 T / dqd dqd from the symbolic kinetic energy; shape (9, 9)."""
    f = compiled()["M"]
    return np.asarray(f(_vec(q, "q"), _pvec(params)), dtype=float).reshape(9, 9)


def bias(params: Mapping, q, qd) -> np.ndarray:
    """E with qdd = 0: velocity-product (Coriolis/centrifugal) terms plus dV/dq; shape (9,)."""
    return residual(params, q, qd, np.zeros(9))


def energy(params: Mapping, q, qd) -> tuple[float, float]:
    """(T, V): kinetic and potential energy in J."""
    f = compiled()["TV"]
    T, V = f(_vec(q, "q"), _vec(qd, "qd"), _pvec(params))
    return float(T), float(V)


def positions(params: Mapping, q) -> tuple[np.ndarray, np.ndarray]:
    """(r_r, r_q): global positions of the boom-head mass and the payload, shape (3,) each."""
    f = compiled()["pos"]
    r_r, r_q = f(_vec(q, "q"), _pvec(params))
    return np.asarray(r_r, dtype=float).reshape(3), np.asarray(r_q, dtype=float).reshape(3)


if __name__ == "__main__":  # pragma: no cover - manual timing aid
    compiled()
    print(f"derivation + lambdify: {DERIVATION_SECONDS:.2f} s")
