"""Eqs. (7a)-(7d) of Theorem 1, written once and compiled: both PPC backends call these functions; they
differ only in where the model terms come from (Pinocchio in ``ppc.py``, Pinocchio's tensors contracted
in compiled code in ``ppc_fast.py``).

The regressor enters as its body-frame part: Y(x, x_dot, v, v_dot) = Z(x)^-T Rb with Rb (3, Q), so that
Y theta_hat = Z^-T (Rb theta_hat) and Y^T s = Rb^T (Z^-1 s).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.envelope import envelope_rho
from ..maths.kernels import JIT, Z_entries, Z_inv_entries


def reference_velocity(e: Array, e_dot: Array, rho: Array, rho_dot: Array, kp: float) -> tuple[Array, Array, Array]:
    """Eq. (7a) v_d and its analytic time derivative; returns (xi, v_d, v_d_dot)."""
    xi = e / rho
    r = 1.0 / (1.0 - xi * xi)
    eps = np.log((1.0 + xi) / (1.0 - xi))  # eq. (11)
    g = eps * r
    v_d = -2.0 * kp * g / rho
    xi_dot = (e_dot - rho_dot * xi) / rho
    g_dot = (2.0 + 2.0 * xi * eps) * r * r * xi_dot
    v_d_dot = -2.0 * kp * (g_dot / rho - g * rho_dot / (rho * rho))
    return xi, v_d, v_d_dot


_reference_velocity = numba.njit(inline="always", **JIT)(reference_velocity)  # the same function, for scalars
_envelope_rho = numba.njit(inline="always", **JIT)(envelope_rho)


@numba.njit(**JIT)
def envelope_velocity_into(e: Array, e_dot: Array, span: Array, rho_inf: float, decay: float, t: float, kp: float,
                           rho: Array, xi: Array, v_d: Array, v_d_dot: Array) -> tuple:
    """rho(t) = span exp(-l t) + rho_inf, xi = e / rho and eq. (7a) for all agents and axes. Returns
    (flat index of the worst |xi| as np.argmax finds it (first NaN wins), that xi, max |xi|). Where
    |xi| >= 1, v_d is NaN and unused: the period ends in a breach."""
    f = math.exp(-decay * t)
    best, worst, nan_seen = -1.0, 0, False
    for i in range(e.shape[0]):
        for c in range(3):
            r = _envelope_rho(span[i, c], rho_inf, f)
            r_dot = -decay * span[i, c] * f
            x, v_d[i, c], v_d_dot[i, c] = _reference_velocity(e[i, c], e_dot[i, c], r, r_dot, kp)
            rho[i, c], xi[i, c] = r, x
            mag = abs(x)
            if not nan_seen:
                if mag != mag:
                    nan_seen, worst = True, 3 * i + c
                elif mag > best:
                    best, worst = mag, 3 * i + c
    return worst, xi[worst // 3, worst % 3], best


@numba.njit(**JIT)
def torque_and_estimator_into(Rb: Array, x: Array, x_dot: Array, v_d: Array, theta_hat: Array, nb_theta_hat: Array,
                              weight: Array, ptr: Array, kv: float, gamma: float, Gamma: Array, dt: float, tau: Array,
                              u_B: Array, theta_dot: Array) -> None:
    """Eqs. (7b) s = x_dot - v_d, (7c) tau = Y theta_hat - K_v s, (7d) theta_hat_dot = -Gamma (Y^T s +
    gamma sum_j a_ij (theta_hat_i - theta_hat_j)); u_B = Z^T tau (tau = Z^-T u_B). theta_hat advances one
    explicit-Euler period after every agent's rate is formed."""
    n, q = theta_hat.shape
    for i in range(n):
        z = Z_entries(x[i, 0], x[i, 1], x[i, 2])
        zi = Z_inv_entries(z, x[i, 0], x[i, 1], x[i, 2])
        s0, s1, s2 = x_dot[i, 0] - v_d[i, 0], x_dot[i, 1] - v_d[i, 1], x_dot[i, 2] - v_d[i, 2]
        y0 = y1 = y2 = 0.0
        for m in range(q):
            y0 += Rb[i, 0, m] * theta_hat[i, m]
            y1 += Rb[i, 1, m] * theta_hat[i, m]
            y2 += Rb[i, 2, m] * theta_hat[i, m]
        t0 = zi[0] * y0 + zi[3] * y1 + zi[6] * y2 - kv * s0
        t1 = zi[1] * y0 + zi[4] * y1 + zi[7] * y2 - kv * s1
        t2 = zi[2] * y0 + zi[5] * y1 + zi[8] * y2 - kv * s2
        tau[i, 0], tau[i, 1], tau[i, 2] = t0, t1, t2
        u_B[i, 0] = z[0] * t0 + z[3] * t1 + z[6] * t2
        u_B[i, 1] = z[1] * t0 + z[4] * t1 + z[7] * t2
        u_B[i, 2] = z[2] * t0 + z[5] * t1 + z[8] * t2
        zs0 = zi[0] * s0 + zi[1] * s1 + zi[2] * s2
        zs1 = zi[3] * s0 + zi[4] * s1 + zi[5] * s2
        zs2 = zi[6] * s0 + zi[7] * s1 + zi[8] * s2
        for m in range(q):
            cons = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                cons += weight[k] * (theta_hat[i, m] - nb_theta_hat[k, m])
            yts = Rb[i, 0, m] * zs0 + Rb[i, 1, m] * zs1 + Rb[i, 2, m] * zs2
            theta_dot[i, m] = -Gamma[m] * (yts + gamma * cons)
    for i in range(n):
        for m in range(q):
            theta_hat[i, m] = theta_hat[i, m] + dt * theta_dot[i, m]
