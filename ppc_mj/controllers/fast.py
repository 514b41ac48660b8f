"""The distributed prescribed-performance controller of Theorem 1 (eqs. 3, 7a-7d), fast backend: the
control period of all agents (sensors, links, control law, estimator, actuators, log row) in one
compiled numba kernel called from MuJoCo's control callback.

The model terms are Pinocchio's: the body regressor R(omega, alpha) theta = J alpha + omega x J omega is
linear in alpha and quadratic in omega, so the tensors that ``AttitudeModel.regressor_tensors`` extracts
from Pinocchio on basis vectors reproduce it exactly; the kernel contracts them and never calls
Pinocchio. The formulas follow the reference backend (``controllers/ppc.py``) term by term, so the two
agree to round-off.

All state lives in preallocated buffers: one float64 buffer (integers in an int64 view of its head) for
the controller, one for the link history and the chunk's leader/impairment tables. A kernel call passes
a handful of arrays and allocates nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from ..attitude import Array
from ..envelope import Envelope
from ..errors import Diverged, EnvelopeBreach
from ..graph import Graph
from ..model import THETA_NAMES, AttitudeModel
from ..network import Received
from .ppc import PPCGains, reference_velocity

JIT = {"cache": True, "fastmath": False, "error_model": "numpy"}

# Integer header of the controller buffer F: sizes, flags, counters and offsets (O_* into F, T_* into the
# link/table buffer T). The kernels index F and T directly rather than through many array views (each
# costs reference counting on every call).
(H_N, H_E, H_D, H_ACTIVE, H_COUNT, H_AGENT, H_AXIS, O_PTR, O_SRC, O_IOTA, O_AGENTS, O_EDGES, O_PARAMS, O_TENSOR,
 T_HIST, T_X0, T_ATT, T_RATE, T_WEIGHT, T_ALIVE) = range(20)
HEADER = 20
# Columns of an agent's row: measured x, x_dot; x, x_dot handed to update(); e, rho, xi, tau, u;
# rho0 - rho_inf; c_i0; a_i0; v_d, v_d_dot; then theta_hat and theta_dot (Q each).
C_X, C_XD, C_XIN, C_XDIN, C_E, C_RHO, C_XI, C_TAU, C_U, C_SPAN, C_OFF0 = range(0, 33, 3)
C_A0, C_VD, C_TH = 33, 34, 40  # v_d and v_d_dot at C_VD
Q = len(THETA_NAMES)  # parameters per agent
C_TDOT = C_TH + Q
C_UPREV = C_TDOT + Q  # the previous period's u, for the torque's total variation
WIDTH = C_UPREV + 3
BW = 6 + Q  # a broadcast: x, x_dot, theta_hat
# Parameter block: scalars, unit edge weights (E), Gamma (Q).
(S_KP, S_KV, S_GAMMA, S_DT, S_DECAY, S_RHO_INF, S_MAX_XI, S_MAX_U, S_BREACH_XI, S_XI_NOW, S_MAX_NORM, S_EFFORT,
 S_TV) = range(13)  # running effort figures as runner.reference_step accumulates them
P_ONES = 13
# Return codes of the kernels.
OK, BREACH, NONFINITE = 0, 1, 2
# Features of the body regressor: alpha_l (3) and omega_l omega_m for l <= m (6).
PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def feature_tensor(L: Array, G: Array) -> Array:
    """(9, 18) matrix T with R(omega, alpha).ravel() = f(omega, alpha) @ T, f = [alpha, omega_l omega_m
    (l <= m)], from the Pinocchio tensors R = sum_l alpha_l L[l] + sum_lm omega_l omega_m G[l, m]."""
    rows = [L[k].ravel() for k in range(3)]
    rows += [(G[a, b] if a == b else G[a, b] + G[b, a]).ravel() for a, b in PAIRS]
    return np.ascontiguousarray(rows, dtype=float)


# --- compiled pieces ----------------------------------------------------------------------------------
@numba.njit(inline="always", **JIT)
def _Z(q0: float, q1: float, q2: float) -> tuple:
    """Z(q) of eq. (19), row-major entries."""
    d = (1.0 - (q0 * q0 + q1 * q1 + q2 * q2)) / 2.0
    return (0.5 * (d + q0 * q0), 0.5 * (q0 * q1 - q2), 0.5 * (q0 * q2 + q1),
            0.5 * (q1 * q0 + q2), 0.5 * (d + q1 * q1), 0.5 * (q1 * q2 - q0),
            0.5 * (q2 * q0 - q1), 0.5 * (q2 * q1 + q0), 0.5 * (d + q2 * q2))


@numba.njit(inline="always", **JIT)
def _measure_one(F: Array, a: int, qw: float, qx: float, qy: float, qz: float, wx: float, wy: float,
                 wz: float) -> None:
    """Quaternion (wxyz) -> MRP on the branch nearest the previous one (attitude.quat_to_mrp), and
    x_dot = Z(x) omega, into the agent row at F[a:]."""
    nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w = qw / nrm
    sign = 1.0 if w >= 0.0 else -1.0
    den = 1.0 + sign * w
    q0, q1, q2 = sign * (qx / nrm) / den, sign * (qy / nrm) / den, sign * (qz / nrm) / den
    qq = q0 * q0 + q1 * q1 + q2 * q2
    if qq != 0.0:  # the identity's shadow is at infinity
        o0, o1, o2 = -q0 / qq, -q1 / qq, -q2 / qq
        r0, r1, r2 = F[a + C_X], F[a + C_X + 1], F[a + C_X + 2]
        if (o0 - r0) ** 2 + (o1 - r1) ** 2 + (o2 - r2) ** 2 < (q0 - r0) ** 2 + (q1 - r1) ** 2 + (q2 - r2) ** 2:
            q0, q1, q2 = o0, o1, o2
    F[a + C_X], F[a + C_X + 1], F[a + C_X + 2] = q0, q1, q2
    z = _Z(q0, q1, q2)
    F[a + C_XD] = z[0] * wx + z[1] * wy + z[2] * wz
    F[a + C_XD + 1] = z[3] * wx + z[4] * wy + z[5] * wz
    F[a + C_XD + 2] = z[6] * wx + z[7] * wy + z[8] * wz


@numba.njit(inline="always", **JIT)
def _features(zi: tuple, q0: float, q1: float, q2: float, X0: float, X1: float, X2: float,
              A0: float, A1: float, A2: float) -> tuple:
    """f(omega, alpha) for MRP rate X and acceleration term A (model._coriolis_regressor):
    omega = Z^-1 X, alpha = Z^-1 (A - Z_dot(q, X) omega)."""
    w0 = zi[0] * X0 + zi[1] * X1 + zi[2] * X2
    w1 = zi[3] * X0 + zi[4] * X1 + zi[5] * X2
    w2 = zi[6] * X0 + zi[7] * X1 + zi[8] * X2
    # Z_dot(q, X) w = 1/2 (-(q.X) w + X x w + X (q.w) + q (X.w))
    qX, qw, Xw = q0 * X0 + q1 * X1 + q2 * X2, q0 * w0 + q1 * w1 + q2 * w2, X0 * w0 + X1 * w1 + X2 * w2
    b0 = A0 - 0.5 * (-qX * w0 + (X1 * w2 - X2 * w1) + X0 * qw + q0 * Xw)
    b1 = A1 - 0.5 * (-qX * w1 + (X2 * w0 - X0 * w2) + X1 * qw + q1 * Xw)
    b2 = A2 - 0.5 * (-qX * w2 + (X0 * w1 - X1 * w0) + X2 * qw + q2 * Xw)
    return (zi[0] * b0 + zi[1] * b1 + zi[2] * b2, zi[3] * b0 + zi[4] * b1 + zi[5] * b2,
            zi[6] * b0 + zi[7] * b1 + zi[8] * b2, w0 * w0, w0 * w1, w0 * w2, w1 * w1, w1 * w2, w2 * w2)


@numba.njit(inline="always", **JIT)
def _dot9(F: Array, o: int, g: tuple) -> float:
    """sum_k g[k] T[k, m] for the feature tensor T (9, 18) whose entry (0, m) is at F[o]."""
    return (g[0] * F[o] + g[1] * F[o + 18] + g[2] * F[o + 36] + g[3] * F[o + 54] + g[4] * F[o + 72]
            + g[5] * F[o + 90] + g[6] * F[o + 108] + g[7] * F[o + 126] + g[8] * F[o + 144])


@numba.njit(inline="always", **JIT)
def _row6(F: Array, o: int, g: tuple) -> tuple:
    return (_dot9(F, o, g), _dot9(F, o + 1, g), _dot9(F, o + 2, g), _dot9(F, o + 3, g), _dot9(F, o + 4, g),
            _dot9(F, o + 5, g))


@numba.njit(inline="always", **JIT)
def _dot6(a: tuple, b: tuple) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@numba.njit(inline="always", **JIT)
def _body_regressor(F: Array, ot: int, q0: float, q1: float, q2: float, d0: float, d1: float, d2: float,
                    v0: float, v1: float, v2: float, a0: float, a1: float, a2: float) -> tuple:
    """Property 1 by polarisation (model.regressor): the rows of Rb = (R(w+, a+) - R(w-, a-)) / 4 with the
    feature tensor at F[ot:], so that Y = Z^-T Rb; and the entries of Z^-1 and of Z."""
    z = _Z(q0, q1, q2)
    c = 16.0 / (1.0 + (q0 * q0 + q1 * q1 + q2 * q2)) ** 2  # Z^-1 = 16 Z^T / (1 + q.q)^2
    zi = (c * z[0], c * z[3], c * z[6], c * z[1], c * z[4], c * z[7], c * z[2], c * z[5], c * z[8])
    fp = _features(zi, q0, q1, q2, d0 + v0, d1 + v1, d2 + v2, 2.0 * a0, 2.0 * a1, 2.0 * a2)
    fm = _features(zi, q0, q1, q2, d0 - v0, d1 - v1, d2 - v2, -2.0 * a0, -2.0 * a1, -2.0 * a2)
    g = (0.25 * (fp[0] - fm[0]), 0.25 * (fp[1] - fm[1]), 0.25 * (fp[2] - fm[2]), 0.25 * (fp[3] - fm[3]),
         0.25 * (fp[4] - fm[4]), 0.25 * (fp[5] - fm[5]), 0.25 * (fp[6] - fm[6]), 0.25 * (fp[7] - fm[7]),
         0.25 * (fp[8] - fm[8]))
    return _row6(F, ot, g), _row6(F, ot + 6, g), _row6(F, ot + 12, g), zi, z


@numba.njit(**JIT)
def _regressor_kernel(F: Array, q: Array, q_dot: Array, v: Array, v_dot: Array) -> Array:
    """Y(q, q_dot, v, v_dot) (N, 3, 6) as the kernel evaluates it."""
    h = F.view(np.int64)
    out = np.zeros((q.shape[0], 3, 6))
    for i in range(q.shape[0]):
        r0, r1, r2, zi, _ = _body_regressor(F, h[O_TENSOR], q[i, 0], q[i, 1], q[i, 2], q_dot[i, 0], q_dot[i, 1],
                                            q_dot[i, 2], v[i, 0], v[i, 1], v[i, 2], v_dot[i, 0], v_dot[i, 1],
                                            v_dot[i, 2])
        for r in range(3):
            for c in range(6):
                out[i, r, c] = zi[r] * r0[c] + zi[3 + r] * r1[c] + zi[6 + r] * r2[c]
    return out


# Eq. (7a) v_d and its analytic derivative: the reference backend's own function, compiled for scalars.
_reference_velocity = numba.njit(inline="always", **JIT)(reference_velocity)


@numba.njit(**JIT)
def _law(F: Array, h: Array, B: Array, ob: int, rows: int, Wt: Array, ow: int, L: Array, ol: int, t: float,
         cx: int) -> int:
    """Eqs. (3), (7a)-(7d) for all agents from their own x, x_dot (columns cx, cx + 3 of their rows) and
    the neighbours' broadcasts: edge e reads row h[rows + e] of the [x, x_dot, theta_hat] table at B[ob:],
    with weight Wt[ow + e]; the leader's x0, x0_dot are L[ol:ol + 6]. Advances theta_hat one period.
    Returns BREACH or OK."""
    n = h[H_N]
    oa, oe, p, ptr = h[O_AGENTS], h[O_EDGES], h[O_PARAMS], h[O_PTR]
    og = p + P_ONES + h[H_E]  # Gamma
    kp, kv, gamma, dt = F[p + S_KP], F[p + S_KV], F[p + S_GAMMA], F[p + S_DT]
    decay, rho_inf = F[p + S_DECAY], F[p + S_RHO_INF]
    f = math.exp(-decay * t)
    A = F[oa:oa + n * WIDTH].reshape((n, WIDTH))  # agent rows (one view: views cost reference counting)
    # Pass 1: errors (eq. 3) and their rates, envelopes, xi and v_d (7a); the worst |xi| as np.argmax
    # finds it (first NaN wins). Where |xi| >= 1, v_d is NaN and never used: the period ends in a breach.
    best, worst, nan_seen = -1.0, 0, False
    for i in range(n):
        k0, k1 = h[ptr + i], h[ptr + i + 1]
        for c in range(3):
            acc = accd = 0.0
            for k in range(k0, k1):
                o = ob + h[rows + k] * BW + c
                acc += Wt[ow + k] * ((A[i, cx + c] - B[o]) + F[oe + 3 * k + c])
                accd += Wt[ow + k] * (A[i, cx + 3 + c] - B[o + 3])
            e = acc + A[i, C_A0] * ((A[i, cx + c] - L[ol + c]) + A[i, C_OFF0 + c])
            e_dot = accd + A[i, C_A0] * (A[i, cx + 3 + c] - L[ol + 3 + c])
            rho = A[i, C_SPAN + c] * f + rho_inf
            rho_dot = -decay * A[i, C_SPAN + c] * f
            xi, A[i, C_VD + c], A[i, C_VD + 3 + c] = _reference_velocity(e, e_dot, rho, rho_dot, kp)
            A[i, C_E + c], A[i, C_RHO + c], A[i, C_XI + c] = e, rho, xi
            mag = abs(xi)
            if not nan_seen:
                if mag != mag:
                    nan_seen, worst = True, 3 * i + c
                elif mag > best:
                    best, worst = mag, 3 * i + c
    xi = A[worst // 3, C_XI + worst % 3]
    if not abs(xi) < 1.0:
        h[H_AGENT], h[H_AXIS], F[p + S_BREACH_XI] = worst // 3, worst % 3, xi
        return BREACH
    # Pass 2: s (7b), torque (7c), estimator (7d).
    Gamma = (F[og], F[og + 1], F[og + 2], F[og + 3], F[og + 4], F[og + 5])
    for i in range(n):
        k0, k1 = h[ptr + i], h[ptr + i + 1]
        vd0, vd1, vd2 = A[i, C_VD], A[i, C_VD + 1], A[i, C_VD + 2]
        vdd0, vdd1, vdd2 = A[i, C_VD + 3], A[i, C_VD + 4], A[i, C_VD + 5]
        q0, q1, q2 = A[i, cx], A[i, cx + 1], A[i, cx + 2]
        d0, d1, d2 = A[i, cx + 3], A[i, cx + 4], A[i, cx + 5]
        r0, r1, r2, zi, z = _body_regressor(F, h[O_TENSOR], q0, q1, q2, d0, d1, d2, vd0, vd1, vd2, vdd0, vdd1,
                                            vdd2)
        s0, s1, s2 = d0 - vd0, d1 - vd1, d2 - vd2
        th = (A[i, C_TH], A[i, C_TH + 1], A[i, C_TH + 2], A[i, C_TH + 3], A[i, C_TH + 4], A[i, C_TH + 5])
        # Y theta_hat = Z^-T (Rb theta_hat); Y^T s = Rb^T (Z^-1 s)
        y0, y1, y2 = _dot6(r0, th), _dot6(r1, th), _dot6(r2, th)
        t0 = zi[0] * y0 + zi[3] * y1 + zi[6] * y2 - kv * s0
        t1 = zi[1] * y0 + zi[4] * y1 + zi[7] * y2 - kv * s1
        t2 = zi[2] * y0 + zi[5] * y1 + zi[8] * y2 - kv * s2
        A[i, C_TAU], A[i, C_TAU + 1], A[i, C_TAU + 2] = t0, t1, t2
        # tau = Z^-T u
        A[i, C_U] = z[0] * t0 + z[3] * t1 + z[6] * t2
        A[i, C_U + 1] = z[1] * t0 + z[4] * t1 + z[7] * t2
        A[i, C_U + 2] = z[2] * t0 + z[5] * t1 + z[8] * t2
        zs0 = zi[0] * s0 + zi[1] * s1 + zi[2] * s2
        zs1 = zi[3] * s0 + zi[4] * s1 + zi[5] * s2
        zs2 = zi[6] * s0 + zi[7] * s1 + zi[8] * s2
        c0 = c1 = c2 = c3 = c4 = c5 = 0.0
        for k in range(k0, k1):
            wk, o = Wt[ow + k], ob + h[rows + k] * BW + 6
            c0 += wk * (th[0] - B[o])
            c1 += wk * (th[1] - B[o + 1])
            c2 += wk * (th[2] - B[o + 2])
            c3 += wk * (th[3] - B[o + 3])
            c4 += wk * (th[4] - B[o + 4])
            c5 += wk * (th[5] - B[o + 5])
        cons = (c0, c1, c2, c3, c4, c5)
        for c in range(Q):
            yts = r0[c] * zs0 + r1[c] * zs1 + r2[c] * zs2
            A[i, C_TDOT + c] = -Gamma[c] * (yts + gamma * cons[c])
    # Explicit Euler at the control period, after every agent has read its neighbours' estimates.
    for i in range(n):
        for c in range(Q):
            A[i, C_TH + c] = A[i, C_TH + c] + dt * A[i, C_TDOT + c]
    F[p + S_XI_NOW] = best
    return OK


@numba.njit(**JIT)
def _measure_kernel(F: Array, quat: Array, omega: Array) -> None:
    h = F.view(np.int64)
    for i in range(h[H_N]):
        _measure_one(F, h[O_AGENTS] + i * WIDTH, quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], omega[i, 0],
                     omega[i, 1], omega[i, 2])


@numba.njit(**JIT)
def _update_kernel(F: Array, x: Array, x_dot: Array, nb: Array, w: Array, lead: Array, t: float) -> int:
    h = F.view(np.int64)
    for i in range(h[H_N]):
        a = h[O_AGENTS] + i * WIDTH
        for c in range(3):
            F[a + C_XIN + c], F[a + C_XDIN + c] = x[i, c], x_dot[i, c]
    return _law(F, h, nb, 0, h[O_IOTA], w, 0, lead, 0, t, C_XIN)


@numba.njit(**JIT)
def _period(F: Array, T: Array, quat: Array, omega: Array, torque: Array, j: int, t: float) -> int:
    """One control period: sensors (with impairments), delayed broadcasts, control law, actuators."""
    h = F.view(np.int64)
    n, ne, D, W, active = h[H_N], h[H_E], h[H_D], WIDTH, h[H_ACTIVE]
    oa, p = h[O_AGENTS], h[O_PARAMS]
    for i in range(n):
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        if active:
            o = h[T_ATT] + 3 * (n * j + i)  # quat * small_rotation(noise)
            r0, r1, r2 = T[o], T[o + 1], T[o + 2]
            angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            half = 0.5 * angle
            sc = math.sin(half) / angle if angle > 1e-12 else 0.5
            bw, b0, b1, b2 = math.cos(half), sc * r0, sc * r1, sc * r2
            qw, qx, qy, qz = (qw * bw - (qx * b0 + qy * b1 + qz * b2),
                              qw * b0 + bw * qx + (qy * b2 - qz * b1),
                              qw * b1 + bw * qy + (qz * b0 - qx * b2),
                              qw * b2 + bw * qz + (qx * b1 - qy * b0))
            o = h[T_RATE] + 3 * (n * j + i)
            wx, wy, wz = wx + T[o], wy + T[o + 1], wz + T[o + 2]
        _measure_one(F, oa + i * W, qw, qx, qy, qz, wx, wy, wz)
    # Broadcast [x, x_dot, theta_hat]; links deliver the one sent D periods ago (the oldest until then).
    c = h[H_COUNT]
    h[H_COUNT] = c + 1
    slot = h[T_HIST] + (c % (D + 1)) * n * BW
    for i in range(n):
        a = oa + i * W
        for k in range(6):
            T[slot + i * BW + k] = F[a + C_X + k]
        for k in range(Q):
            T[slot + i * BW + 6 + k] = F[a + C_TH + k]
    sent = h[T_HIST] + (max(0, c - D) % (D + 1)) * n * BW
    if active:
        code = _law(F, h, T, sent, h[O_SRC], T, h[T_WEIGHT] + ne * j, T, h[T_X0] + 6 * j, t, C_X)
    else:
        code = _law(F, h, T, sent, h[O_SRC], F, p + P_ONES, T, h[T_X0] + 6 * j, t, C_X)
    if code != OK:
        return code
    big = 0.0
    for i in range(n):
        for k in range(3):
            mag = abs(F[oa + i * W + C_U + k])
            if not mag < math.inf:
                return NONFINITE
            big = max(big, mag)
    for i in range(n):
        a = oa + i * W + C_U
        if active:
            live = T[h[T_ALIVE] + n * j + i]
            torque[i, 0], torque[i, 1], torque[i, 2] = F[a] * live, F[a + 1] * live, F[a + 2] * live
        else:
            torque[i, 0], torque[i, 1], torque[i, 2] = F[a], F[a + 1], F[a + 2]
    F[p + S_MAX_U] = max(F[p + S_MAX_U], big)
    F[p + S_MAX_XI] = max(F[p + S_MAX_XI], F[p + S_XI_NOW])
    for i in range(n):  # effort figures of the commanded torque, as in runner.reference_step
        a = oa + i * W
        u0, u1, u2 = F[a + C_U], F[a + C_U + 1], F[a + C_U + 2]
        norm2 = u0 * u0 + u1 * u1 + u2 * u2
        F[p + S_MAX_NORM] = max(F[p + S_MAX_NORM], math.sqrt(norm2))
        F[p + S_EFFORT] += norm2 * F[p + S_DT]
        if c:
            d0, d1, d2 = u0 - F[a + C_UPREV], u1 - F[a + C_UPREV + 1], u2 - F[a + C_UPREV + 2]
            F[p + S_TV] += math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        F[a + C_UPREV], F[a + C_UPREV + 1], F[a + C_UPREV + 2] = u0, u1, u2
    return OK


@numba.njit(**JIT)
def _period_logged(F: Array, T: Array, quat: Array, omega: Array, torque: Array, j: int, t: float, row: int,
                   log_t: Array, log_q_leader: Array, log_quat: Array, log_omega: Array, log_e: Array,
                   log_rho: Array, log_xi: Array, log_u: Array, log_tau: Array, log_theta_hat: Array) -> int:
    """_period, then the log row of runner.reference_step (true plant attitude and rates)."""
    code = _period(F, T, quat, omega, torque, j, t)
    if code != OK:
        return code
    h = F.view(np.int64)
    log_t[row] = t
    for c in range(3):
        log_q_leader[row, c] = T[h[T_X0] + 6 * j + c]
    log_quat[row] = quat
    log_omega[row] = omega
    for i in range(h[H_N]):
        a = h[O_AGENTS] + i * WIDTH
        for c in range(3):
            log_e[row, i, c], log_rho[row, i, c], log_xi[row, i, c] = F[a + C_E + c], F[a + C_RHO + c], F[a + C_XI + c]
            log_u[row, i, c], log_tau[row, i, c] = F[a + C_U + c], F[a + C_TAU + c]
        for c in range(Q):
            log_theta_hat[row, i, c] = F[a + C_TH + c]
    return OK


def _entry_point(dispatcher: Any, *args: Any) -> Callable[..., int]:
    """The compiled entry point of ``dispatcher`` for the types of ``args``. The loop's argument types
    never change, so calling it directly skips numba's per-call type dispatch."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


# --- the controller -----------------------------------------------------------------------------------
class FastPPCController:
    """Eqs. (7a)-(7d) for all agents in compiled code; same interface and results as PPCController.

    ``x`` (the MRP branch reference), ``x_dot``, ``e, rho, xi, tau, u, theta_hat`` and ``theta_dot``
    (eq. 7d) are live views of the kernel state: they change in place at every control period.
    """

    name = "ppc"

    def __init__(self, graph: Graph, envelope: Envelope, gains: PPCGains, model: AttitudeModel,
                 theta_hat0: Array, dt: float, x_init: Array) -> None:
        self.graph, self.envelope, self.gains, self.dt = graph, envelope, gains, dt
        theta_hat0 = np.array(theta_hat0, dtype=float).reshape(graph.n, -1)
        n, ne = graph.n, len(graph.src)
        if theta_hat0.shape[1] != Q:
            raise ValueError(f"theta_hat0: expected {Q} parameters {THETA_NAMES} per agent, got {theta_hat0.shape[1]}")
        tensor = feature_tensor(*model.regressor_tensors())
        sizes = {O_PTR: n + 1, O_SRC: ne, O_IOTA: ne, O_AGENTS: n * WIDTH, O_EDGES: 3 * ne, O_PARAMS: P_ONES + ne + Q,
                 O_TENSOR: tensor.size}
        F = self._F = np.zeros(HEADER + sum(sizes.values()))
        h = F.view(np.int64)
        h[[H_N, H_E]] = n, ne
        o = HEADER
        for slot, size in sizes.items():
            h[slot], o = o, o + size
        h[h[O_PTR]:h[O_PTR] + n + 1] = graph.ptr
        h[h[O_SRC]:h[O_SRC] + ne] = graph.src
        h[h[O_IOTA]:h[O_IOTA] + ne] = np.arange(ne)
        F[h[O_TENSOR]:h[O_TENSOR] + tensor.size] = tensor.ravel()
        A = F[h[O_AGENTS]:h[O_AGENTS] + n * WIDTH].reshape(n, WIDTH)
        self.x, self.x_dot, self.e, self.rho, self.xi, self.tau, self.u = (
            A[:, c:c + 3] for c in (C_X, C_XD, C_E, C_RHO, C_XI, C_TAU, C_U))
        self.theta_hat, self.theta_dot = A[:, C_TH:C_TH + Q], A[:, C_TDOT:C_TDOT + Q]
        self.x[:] = x_init
        self.theta_hat[:] = theta_hat0
        A[:, C_SPAN:C_SPAN + 3] = envelope.rho0 - envelope.rho_inf
        A[:, C_OFF0:C_OFF0 + 3] = graph.offsets0
        A[:, C_A0] = graph.a0
        F[h[O_EDGES]:h[O_EDGES] + 3 * ne] = graph.offsets.ravel()
        self.params = P = F[h[O_PARAMS]:h[O_PARAMS] + sizes[O_PARAMS]]
        P[[S_KP, S_KV, S_GAMMA, S_DT, S_DECAY, S_RHO_INF]] = (gains.kp, gains.kv, gains.gamma, dt, envelope.decay,
                                                            envelope.rho_inf)
        P[P_ONES:P_ONES + ne] = 1.0  # edge weights while no link is impaired
        P[P_ONES + ne:] = np.broadcast_to(np.asarray(gains.Gamma, dtype=float), (Q,))

    # --- one call at a time (same interface as PPCController) ---------------------------------------------
    def measure(self, quat: Array, omega: Array) -> tuple[Array, Array]:
        """Own attitude sensor (wxyz) and gyro to MRP x_i (continuous branch) and x_dot_i = Z omega."""
        _measure_kernel(self._F, _f64(quat), _f64(omega))
        return self.x.copy(), self.x_dot.copy()

    def update(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array, x0_dot: Array,
               x0_ddot: Array | None = None) -> Array:
        """One control period: body torques u (N, 3); advances theta_hat by one period. The leader's
        acceleration is not used by PPC."""
        nb = np.concatenate([_f64(rec.x), _f64(rec.x_dot), _f64(rec.theta_hat)], axis=1).ravel()
        lead = np.concatenate([np.ravel(x0), np.ravel(x0_dot)]).astype(float)
        code = _update_kernel(self._F, _f64(x), _f64(x_dot), nb, _f64(rec.weight), lead, float(t))
        if code == BREACH:
            raise self._breach(t)
        return self.u.copy()

    def regressor(self, q: Array, q_dot: Array, v: Array, v_dot: Array) -> Array:
        """Y(q, q_dot, v, v_dot) (N, 3, 6) of Property 1 as the kernel computes it from the Pinocchio tensors."""
        return _regressor_kernel(self._F, *(np.atleast_2d(_f64(a)) for a in (q, q_dot, v, v_dot)))

    def _breach(self, t: float) -> EnvelopeBreach:
        h = self._F.view(np.int64)
        return EnvelopeBreach(t, int(h[H_AGENT]), int(h[H_AXIS]), float(self.params[S_BREACH_XI]))

    # --- the fused control period of the runner -------------------------------------------------------------
    def fused_step(self, quat: Array, omega: Array, torque: Array, leader_chunk: dict[str, Array], log: Any,
                   state: Any, imp: Any) -> Callable[[int, int, float, bool], None]:
        """step(k, j, t, log_now) for runner.simulate: one compiled kernel call per control period, with
        the sensor and link impairments of ``imp`` and the log row at sample instants. The running maxima
        of |xi| and |u| reach ``state`` at log instants and on ``step.flush()``."""
        F, h, P = self._F, self._F.view(np.int64), self.params
        n = self.graph.n
        h[H_D], h[H_ACTIVE], h[H_COUNT], h[T_HIST] = imp.delay_controls, int(imp.active), 0, 0
        history = (imp.delay_controls + 1) * n * BW
        tables = [np.zeros(history), None]  # the link/table buffer T and the chunk it holds
        a = log.arrays
        log_arrays = (log.t, log.q_leader, a["quat"], a["omega"], a["e"], a["rho"], a["xi"], a["u"], a["tau"],
                      a["theta_hat"])
        period = _entry_point(_period, F, tables[0], quat, omega, torque, 0, 0.0)

        def load_chunk(x0: Array) -> None:
            """Copy the chunk's leader and impairment tables next to the link history."""
            parts = [(T_X0, np.concatenate([x0, leader_chunk["x0_dot"]], axis=1))]
            if imp.active:
                parts += [(T_ATT, imp.att_noise), (T_RATE, imp.rate_noise), (T_WEIGHT, imp.edge_weight),
                          (T_ALIVE, imp.alive)]
            need = history + sum(table.size for _, table in parts)
            if len(tables[0]) < need:  # a chunk longer than any before: grow, keeping the link history
                tables[0] = np.concatenate([tables[0][:history], np.zeros(need - history)])
            T, o = tables[0], history
            for slot, table in parts:
                h[slot] = o
                T[o:o + table.size] = table.ravel()
                o += table.size
            tables[1] = x0

        def flush() -> None:
            state.max_abs_xi = max(state.max_abs_xi, float(P[S_MAX_XI]))
            state.max_abs_torque = max(state.max_abs_torque, float(P[S_MAX_U]))
            state.max_torque_norm, state.effort, state.torque_variation = (
                float(P[S_MAX_NORM]), float(P[S_EFFORT]), float(P[S_TV]))

        def step(k: int, j: int, t: float, log_now: bool) -> None:
            x0 = leader_chunk["x0"]
            if x0 is not tables[1]:
                load_chunk(x0)
            if log_now:
                code = _period_logged(F, tables[0], quat, omega, torque, j, t, log.rows, *log_arrays)
                if code == OK:
                    log.rows += 1
                    flush()
            else:
                code = period(F, tables[0], quat, omega, torque, j, t)
            if code == BREACH:
                raise self._breach(t)
            if code == NONFINITE:
                raise Diverged(f"non-finite torque at t = {t:.6f} s")

        step.flush = flush
        return step


def _f64(a: Any) -> Array:
    return np.ascontiguousarray(a, dtype=float)
