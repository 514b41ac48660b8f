"""Eqs. (7a)-(7d) of Theorem 1 for agents with x in R^P, written once and compiled: both spacecraft PPC backends
call these functions; they differ only in where the model terms come from (Pinocchio in ``ppc.py``, Pinocchio's
tensors contracted in compiled code in ``ppc_fast.py``), and any other kind of agent (``ppc_mj.agents``) calls
the same ones.

The regressor enters factored, Y(x, x_dot, v, v_dot) = A^T Rb with A (P, P) per agent, so that
Y theta_hat = A^T (Rb theta_hat) and Y^T s = Rb^T (A s): for the spacecraft A = Z(x)^-1 and Rb (3, Q) the
body-frame part of the regressor (``agents.spacecraft.coordinate_map_into``), for a chain A = I and Rb = Y.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.envelope import envelope_rho
from ..maths.kernels import JIT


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


@numba.njit(inline="always", **JIT)
def _agent_envelope(e: Array, e_dot: Array, span: Array, rho_inf: float, decay: float, f: float, kp: float, rho: Array,
                    xi: Array, v_d: Array, v_d_dot: Array, i: int, p: int, best: float, worst: int,
                    nan_seen: bool) -> tuple:
    """rho, xi and eq. (7a) for agent i; the running (best, worst, nan_seen) of ``envelope_velocity_into``."""
    for c in range(p):
        r = _envelope_rho(span[i, c], rho_inf, f)
        r_dot = -decay * span[i, c] * f
        x, v_d[i, c], v_d_dot[i, c] = _reference_velocity(e[i, c], e_dot[i, c], r, r_dot, kp)
        rho[i, c], xi[i, c] = r, x
        mag = abs(x)
        if not nan_seen:
            if mag != mag:
                nan_seen, worst = True, p * i + c
            elif mag > best:
                best, worst = mag, p * i + c
    return best, worst, nan_seen


@numba.njit(**JIT)
def envelope_velocity_into(e: Array, e_dot: Array, span: Array, rho_inf: float, decay: float, t: float, kp: float,
                           rho: Array, xi: Array, v_d: Array, v_d_dot: Array) -> tuple:
    """rho(t) = span exp(-l t) + rho_inf, xi = e / rho and eq. (7a) for all agents and coordinates, each (N, P).
    Returns (flat index P i + j of the worst |xi| as np.argmax finds it (first NaN wins), that xi, max |xi|).
    Where |xi| >= 1, v_d is NaN and unused: the period ends in a breach. The spacecraft's width P = 3 is compiled
    as a constant (its loop unrolled)."""
    f = math.exp(-decay * t)
    p = e.shape[1]
    best, worst, nan_seen = -1.0, 0, False
    for i in range(e.shape[0]):
        if p == 3:
            best, worst, nan_seen = _agent_envelope(e, e_dot, span, rho_inf, decay, f, kp, rho, xi, v_d, v_d_dot, i, 3,
                                                    best, worst, nan_seen)
        else:
            best, worst, nan_seen = _agent_envelope(e, e_dot, span, rho_inf, decay, f, kp, rho, xi, v_d, v_d_dot, i, p,
                                                    best, worst, nan_seen)
    return worst, xi[worst // p, worst % p], best


@numba.njit(inline="always", **JIT)
def _agent_law(Rb: Array, A: Array, x_dot: Array, v_d: Array, theta_hat: Array, nb_theta_hat: Array, weight: Array,
               ptr: Array, kv: float, gamma: float, Gamma: Array, tau: Array, theta_dot: Array, work: Array, i: int,
               p: int) -> None:
    """(7b)-(7d) for agent i: tau_i and theta_hat_dot_i, with work[:p] = Rb theta_hat and work[p:2p] = A s."""
    q = theta_hat.shape[1]
    for r in range(p):
        work[r] = 0.0
    for m in range(q):
        th = theta_hat[i, m]
        for r in range(p):
            work[r] += Rb[i, r, m] * th
    for r in range(p):
        acc = A[i, r, 0] * (x_dot[i, 0] - v_d[i, 0])
        for c in range(1, p):
            acc += A[i, r, c] * (x_dot[i, c] - v_d[i, c])
        work[p + r] = acc
    for c in range(p):  # (7c): tau = A^T (Rb theta_hat) - K_v s
        acc = A[i, 0, c] * work[0]
        for r in range(1, p):
            acc += A[i, r, c] * work[r]
        tau[i, c] = acc - kv * (x_dot[i, c] - v_d[i, c])
    for m in range(q):  # (7d) with Y^T s = Rb^T (A s)
        cons = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            cons += weight[k] * (theta_hat[i, m] - nb_theta_hat[k, m])
        yts = Rb[i, 0, m] * work[p]
        for r in range(1, p):
            yts += Rb[i, r, m] * work[p + r]
        theta_dot[i, m] = -Gamma[m] * (yts + gamma * cons)


@numba.njit(**JIT)
def torque_and_estimator_into(Rb: Array, A: Array, x_dot: Array, v_d: Array, theta_hat: Array, nb_theta_hat: Array,
                              weight: Array, ptr: Array, kv: float, gamma: float, Gamma: Array, dt: float, tau: Array,
                              theta_dot: Array, work: Array) -> None:
    """Eqs. (7b) s = x_dot - v_d, (7c) tau = Y theta_hat - K_v s, (7d) theta_hat_dot = -Gamma (Y^T s +
    gamma sum_j a_ij (theta_hat_i - theta_hat_j)) with Y = A^T Rb (module docstring): Rb (N, P, Q), A (N, P, P),
    tau (N, P), ``work`` a scratch of at least 2P. theta_hat advances one explicit-Euler period after every
    agent's rate is formed. The spacecraft's width P = 3 is compiled as a constant (its loops unrolled)."""
    n, q = theta_hat.shape
    p = x_dot.shape[1]
    for i in range(n):
        if p == 3:
            _agent_law(Rb, A, x_dot, v_d, theta_hat, nb_theta_hat, weight, ptr, kv, gamma, Gamma, tau, theta_dot, work,
                       i, 3)
        else:
            _agent_law(Rb, A, x_dot, v_d, theta_hat, nb_theta_hat, weight, ptr, kv, gamma, Gamma, tau, theta_dot, work,
                       i, p)
    for i in range(n):
        for m in range(q):
            theta_hat[i, m] = theta_hat[i, m] + dt * theta_dot[i, m]
