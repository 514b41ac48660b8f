"""Attitude estimation maths: the multiplicative extended Kalman filter (MEKF) of a gyro-propagated,
star-tracker-updated attitude with gyro bias and scale-factor states (Crassidis & Junkins, "Optimal
Estimation of Dynamic Systems", 2nd ed., Sec. 7.2, Table 7.1, with the scale factor as flight filters carry
it), one step of it with the star tracker's latency, Farrenkopf's steady-state accuracy of the attitude and
bias part, and the noise floor the filter's covariance puts under a prescribed-performance envelope.

Conventions. Quaternions are MuJoCo's, scalar first (w, x, y, z), body to world. The attitude error is in
the body frame: q = q_hat (x) dq(dalpha), dq(dalpha) ~ [1, dalpha/2]; the bias and scale-factor errors are
dbeta = beta - beta_hat, ds = s - s_hat. The gyro measures omega_m = (I + diag(s)) omega + beta + eta_v with
beta_dot = eta_u (angle random walk sigma_v [rad/s^1/2], rate random walk sigma_u [rad/s^3/2]) and a constant
scale-factor error s per axis; the filter's rate is omega_hat = D (omega_m - beta_hat), D = (I + diag(s_hat))^-1,
and the error state [dalpha, dbeta, ds] obeys dalpha_dot = -[omega_hat x] dalpha - D (dbeta + diag(omega_hat) ds
+ eta_v), dbeta_dot = eta_u, ds_dot = 0. The star tracker measures q_m = q (x) dq(v), v ~ N(0, diag(sigma_n^2))
about the body axes, so the residual 2 vec(q_hat^-1 (x) q_m) is dalpha + v and H = [I 0 0]. With the scale
factor *considered* (a Schmidt filter) instead of estimated, s_hat stays 0 and the update leaves the
scale-factor rows alone while the covariance carries their effect.

A filter's state is one flat row: q_hat (4), beta_hat (3), s_hat (3), P (81, row-major). A ring row adds the
gyro reading of its instant (3), whether a star-tracker sample was taken then (1) and the sample (4).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .attitude import Array, Z
from .kernels import JIT, rotate_small, rotation_between

NOISE_FLOOR_SIGMAS = 3.0  # the noise floor leaves room for this many standard deviations of estimation error
NS = 9  # error states: attitude, bias, scale factor (3 each)
NX = 10 + NS * NS  # a filter's state row: q_hat (4), beta_hat (3), s_hat (3), P (9 x 9)
Q_HAT, BETA_HAT, SCALE_HAT, COV = slice(0, 4), slice(4, 7), slice(7, 10), slice(10, NX)
# A ring row: the filter's state (NX), then the gyro reading of that instant (3), whether a star-tracker sample
# was taken (1) and the sample (4, wxyz).
R_GYRO, R_TAKEN, R_SAMPLE = NX, NX + 3, NX + 4
FW = NX + 8
# The static values a filter reads (``SensorTables.params``): the gyro's ARW and RRW variances, the control
# period, the star tracker's variances per body axis, the initial bias and scale-factor variances, and 1.0
# where the scale factor is considered rather than estimated.
P_VAR_V, P_VAR_U, P_DT, P_VAR_N, P_VAR_B0, P_VAR_S0, P_CONSIDER = 0, 1, 2, 3, 6, 7, 8
NP = 9
SCALE_FACTOR_MODES = ("estimate", "consider")
SCRATCH = 27 + 27 + 27 + 81 + NS  # the step's (3 x 9) x 2, gain (9 x 3), work (9 x 9), a vector (9)


@numba.njit(inline="always", **JIT)
def _phi_coefficients(w0: float, w1: float, w2: float, dt: float) -> tuple:
    """sin(th)/|w|, (1 - cos th)/|w|^2, (th - sin th)/|w|^3 at th = |w| dt (series for a small angle)."""
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    th = wn * dt
    if th < 1e-4:
        t2 = th * th
        return dt * (1.0 - t2 / 6.0), dt * dt * (0.5 - t2 / 24.0), dt * dt * dt * (1.0 / 6.0 - t2 / 120.0)
    return math.sin(th) / wn, (1.0 - math.cos(th)) / (wn * wn), (th - math.sin(th)) / (wn * wn * wn)


@numba.njit(**JIT)
def mekf_propagate(s: Array, omega_m: Array, dt: float, var_v: float, var_u: float, m: Array, tmp: Array) -> None:
    """Propagate the filter row ``s`` over dt on the gyro reading omega_m (3,) (the step's mean rate):
    q_hat <- q_hat (x) exp(omega_hat dt / 2), P <- Phi P Phi^T + Q. Phi's attitude rows are the closed form of
    Crassidis & Junkins eqs. (7.45)-(7.46), [Phi11, Phi12 D, Phi12 D diag(omega_hat)]; its bias and scale rows
    are the identity, so only the attitude rows and columns of P change. Q is eq. (7.47) through D.
    ``m``, ``tmp``: (3, 9) scratch."""
    d0, d1, d2 = 1.0 / (1.0 + s[7]), 1.0 / (1.0 + s[8]), 1.0 / (1.0 + s[9])
    w0, w1, w2 = (omega_m[0] - s[4]) * d0, (omega_m[1] - s[5]) * d1, (omega_m[2] - s[6]) * d2
    qw, qx, qy, qz = rotate_small(s[0], s[1], s[2], s[3], w0 * dt, w1 * dt, w2 * dt)
    nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    s[0], s[1], s[2], s[3] = qw / nrm, qx / nrm, qy / nrm, qz / nrm
    a, b, c = _phi_coefficients(w0, w1, w2, dt)
    W = ((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0))  # [w x]
    ww = w0 * w0 + w1 * w1 + w2 * w2
    w, d = (w0, w1, w2), (d0, d1, d2)
    for r in range(3):
        for k in range(3):
            w2rk = w[r] * w[k] - (ww if r == k else 0.0)  # [w x]^2
            eye = 1.0 if r == k else 0.0
            m[r, k] = eye - a * W[r][k] + b * w2rk
            bias = (b * W[r][k] - eye * dt - c * w2rk) * d[k]
            m[r, 3 + k] = bias
            m[r, 6 + k] = bias * w[k]
    P = s[10:NX]
    for r in range(3):  # tmp = M P, M the attitude rows of Phi
        for k in range(NS):
            acc = 0.0
            for j in range(NS):
                acc += m[r, j] * P[NS * j + k]
            tmp[r, k] = acc
    q11 = var_v * dt + var_u * dt * dt * dt / 3.0
    q12 = -0.5 * var_u * dt * dt
    for r in range(3):
        for k in range(r, 3):  # the attitude block M P M^T + Q11
            acc = 0.0
            for j in range(NS):
                acc += tmp[r, j] * m[k, j]
            if r == k:
                acc += q11 * d[r] * d[r]
            P[NS * r + k] = acc
            P[NS * k + r] = acc
        for k in range(3, NS):  # attitude x (bias, scale): M P, + Q12 on the bias diagonal
            acc = tmp[r, k] + (q12 * d[r] if k == r + 3 else 0.0)
            P[NS * r + k] = acc
            P[NS * k + r] = acc
    for r in range(3, 6):
        P[NS * r + r] += var_u * dt


@numba.njit(**JIT)
def mekf_update(s: Array, q_m: Array, var_n: Array, consider: bool, gain: Array, work: Array) -> None:
    """Update the filter row ``s`` on a star-tracker quaternion q_m (4,) wxyz with per-axis noise
    variances var_n (3,): residual z = 2 vec(q_hat^-1 (x) q_m) (shortest rotation), K = P H^T (H P H^T +
    R)^-1 (its scale-factor rows zero when ``consider``), dx = K z, q_hat <- q_hat (x) dq(dx[:3]), beta_hat
    += dx[3:6], s_hat += dx[6:], and P <- (I - K H) P (I - K H)^T + K R K^T (Joseph's form: right for any K,
    so for the considered scale factor too). A filter certain of its attitude with a noise-free sensor
    (H P H^T + R singular) is left as it is. ``gain`` (9, 3) and ``work`` (9, 9) are scratch."""
    aw, ax, ay, az = s[0], -s[1], -s[2], -s[3]  # q_hat^-1
    bw, bx, by, bz = q_m[0], q_m[1], q_m[2], q_m[3]
    ew = aw * bw - (ax * bx + ay * by + az * bz)
    ex = aw * bx + bw * ax + (ay * bz - az * by)
    ey = aw * by + bw * ay + (az * bx - ax * bz)
    ez = aw * bz + bw * az + (ax * by - ay * bx)
    sign = 2.0 if ew >= 0.0 else -2.0
    z = (sign * ex, sign * ey, sign * ez)
    P = s[10:NX]
    # S = P11 + R and its inverse by the adjugate
    s00, s01, s02 = P[0] + var_n[0], P[1], P[2]
    s11, s12, s22 = P[NS + 1] + var_n[1], P[NS + 2], P[2 * NS + 2] + var_n[2]
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
    det = s00 * c00 + s01 * c01 + s02 * c02
    if not det > 0.0:
        return
    Si = ((c00 / det, c01 / det, c02 / det), (c01 / det, c11 / det, c12 / det), (c02 / det, c12 / det, c22 / det))
    rows = 6 if consider else NS  # a considered scale factor keeps its estimate (zero) and its variance
    for r in range(NS):  # K = P[:, :3] S^-1
        for k in range(3):
            gain[r, k] = P[NS * r] * Si[0][k] + P[NS * r + 1] * Si[1][k] + P[NS * r + 2] * Si[2][k] if r < rows else 0.0
    for r in range(NS):  # work = (I - K H) P
        for k in range(NS):
            work[r, k] = P[NS * r + k] - (gain[r, 0] * P[k] + gain[r, 1] * P[NS + k] + gain[r, 2] * P[2 * NS + k])
    for r in range(NS):  # P = work (I - K H)^T + K R K^T
        for k in range(r, NS):
            v = work[r, k]
            for c in range(3):
                v += gain[k, c] * (var_n[c] * gain[r, c] - work[r, c])
            P[NS * r + k] = v
            P[NS * k + r] = v
    dx0 = gain[0, 0] * z[0] + gain[0, 1] * z[1] + gain[0, 2] * z[2]
    dx1 = gain[1, 0] * z[0] + gain[1, 1] * z[1] + gain[1, 2] * z[2]
    dx2 = gain[2, 0] * z[0] + gain[2, 1] * z[1] + gain[2, 2] * z[2]
    qw, qx, qy, qz = rotate_small(s[0], s[1], s[2], s[3], dx0, dx1, dx2)
    nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    s[0], s[1], s[2], s[3] = qw / nrm, qx / nrm, qy / nrm, qz / nrm
    for r in range(3, NS):
        s[1 + r] += gain[r, 0] * z[0] + gain[r, 1] * z[1] + gain[r, 2] * z[2]


@numba.njit(**JIT)
def mekf_step(k: int, ring: Array, i: int, q0: Array, params: Array, scratch: Array) -> None:
    """Control instant k of agent i's filter, whose ring (d + 1, N, >= FW) keeps the agents' states after each
    of the last d + 1 instants (d: the star tracker's latency in control periods); the caller has written
    this instant's gyro reading, sample flag and sample into ring[k % (d + 1), i]. The filter propagates on the
    reading (at k = 0: starts at ``q0`` (4,) with zero bias and scale-factor estimates and P0 = diag(var_n,
    var_b0, var_s0)), and the sample taken d instants ago, if any, updates the state of its time of validity,
    which the kept readings then propagate again to the present. The estimate at k is so exactly that of a
    filter without latency that has seen the samples up to k - d."""
    d1 = ring.shape[0]
    m = scratch[0:27].reshape((3, NS))
    tmp = scratch[27:54].reshape((3, NS))
    gain = scratch[54:81].reshape((NS, 3))
    work = scratch[81:162].reshape((NS, NS))
    dt, var_v, var_u = params[P_DT], params[P_VAR_V], params[P_VAR_U]
    var_n = params[P_VAR_N:P_VAR_N + 3]
    row = ring[k % d1, i]
    if k == 0:
        row[4:NX] = 0.0
        row[0], row[1], row[2], row[3] = q0[0], q0[1], q0[2], q0[3]
        for c in range(3):
            row[10 + (NS + 1) * c] = var_n[c]
            row[10 + (NS + 1) * (c + 3)] = params[P_VAR_B0]
            row[10 + (NS + 1) * (c + 6)] = params[P_VAR_S0]
    else:
        row[0:NX] = ring[(k - 1) % d1, i, 0:NX]
        mekf_propagate(row, row[R_GYRO:R_GYRO + 3], dt, var_v, var_u, m, tmp)
    s = k - (d1 - 1)
    if s >= 0 and ring[s % d1, i, R_TAKEN] > 0.0:
        valid = ring[s % d1, i]
        mekf_update(valid, valid[R_SAMPLE:R_SAMPLE + 4], var_n, params[P_CONSIDER] > 0.0, gain, work)
        for j in range(s + 1, k + 1):
            cur = ring[j % d1, i]
            cur[0:NX] = ring[(j - 1) % d1, i, 0:NX]
            mekf_propagate(cur, cur[R_GYRO:R_GYRO + 3], dt, var_v, var_u, m, tmp)


@numba.njit(**JIT)
def nees(P: Array, err: Array, scratch: Array) -> float:
    """err^T P^-1 err over the error states with a positive variance (those with none, such as a scale
    factor of 0 ppm, are known exactly and left out), by Cholesky; NaN if P is not positive definite there.
    P: (81,) row-major, err: (9,), ``scratch``: >= 90."""
    L = scratch[0:NS * NS]
    y = scratch[NS * NS:NS * NS + NS]
    L[:] = 0.0
    acc = 0.0
    for j in range(NS):
        if not P[(NS + 1) * j] > 0.0:
            y[j] = 0.0
            continue
        v = P[(NS + 1) * j]
        for k in range(j):
            v -= L[NS * j + k] * L[NS * j + k]
        if not v > 0.0:
            return np.nan
        ljj = math.sqrt(v)
        L[NS * j + j] = ljj
        for i in range(j + 1, NS):
            if P[(NS + 1) * i] > 0.0:
                v = P[NS * i + j]
                for k in range(j):
                    v -= L[NS * i + k] * L[NS * j + k]
                L[NS * i + j] = v / ljj
        v = err[j]
        for k in range(j):
            v -= L[NS * j + k] * y[k]
        y[j] = v / ljj
        acc += y[j] * y[j]
    return acc


@numba.njit(**JIT)
def attitude_covariance_along(k0: int, quat: Array, taken: Array, params: Array, ring: Array, scratch: Array,
                              out: Array) -> None:
    """The filter's attitude covariance P_alpha along a given motion, as the filter will hold it: for control
    instants k0 .. k0 + C - 1 of agents moving through the attitudes ``quat`` (C + 1, N, 4) (the first row
    the instant before k0; at k0 = 0 repeated) with star-tracker sample flags ``taken`` (C, N), the steps of
    ``mekf_step`` on noise-free readings (``gyro_mean_rate`` between the attitudes) and samples, P_alpha into
    ``out`` (C, N, 3, 3). The covariance does not depend on the noise drawn, only on the rates and the
    sample times. ``ring`` (d + 1, N, FW) carries the filters from one call to the next."""
    dt = params[P_DT]
    for j in range(taken.shape[0]):
        k = k0 + j
        for i in range(taken.shape[1]):
            row = ring[k % ring.shape[0], i]
            q = quat[j + 1, i]
            row[R_GYRO], row[R_GYRO + 1], row[R_GYRO + 2] = gyro_mean_rate(quat[j, i], q, dt)
            row[R_TAKEN] = taken[j, i]
            row[R_SAMPLE:R_SAMPLE + 4] = q
            mekf_step(k, ring, i, q, params, scratch)
            for r in range(3):
                for c in range(3):
                    out[j, i, r, c] = row[10 + NS * r + c]


@numba.njit(inline="always", **JIT)
def gyro_mean_rate(q_prev: Array, q: Array, dt: float) -> tuple:
    """The body rate a rate-integrating gyro reports over a sample from attitude q_prev to q (wxyz): its
    integrated angle, the rotation vector of q_prev^-1 (x) q, over dt. Propagating by it, q_prev (x)
    exp(rate dt / 2) is q again: a noise-free gyro leaves no error to estimate."""
    r0, r1, r2 = rotation_between(q_prev[0], q_prev[1], q_prev[2], q_prev[3], q[0], q[1], q[2], q[3])
    return r0 / dt, r1 / dt, r2 / dt


def farrenkopf(sigma_n: float, sigma_v: float, sigma_u: float, dt: float) -> dict[str, float]:
    """Farrenkopf's steady state of the single-axis gyro + attitude-sensor filter (Crassidis & Junkins,
    Sec. 7.2), sampled every dt with sensor noise sigma_n [rad], ARW sigma_v [rad/s^1/2] and RRW sigma_u
    [rad/s^3/2]: the attitude and bias variances before and after an update, and their covariance after.

    With S_u = sigma_u dt^1.5 / sigma_n and S_v = sigma_v dt^0.5 / sigma_n, the pre-update attitude
    variance is sigma_n^2 (zeta^2 - 1) where zeta + 1/zeta = S_u / 2 + sqrt(4 + S_v^2 + S_u^2 / 12)."""
    su, sv = sigma_u * dt**1.5 / sigma_n, sigma_v * dt**0.5 / sigma_n
    w = 0.5 * su + math.sqrt(4.0 + sv * sv + su * su / 12.0)
    zeta = 0.5 * (w + math.sqrt(w * w - 4.0))
    n2, b2 = sigma_n**2, (sigma_n / dt) ** 2
    return {"attitude_pre": n2 * (zeta**2 - 1.0), "attitude_post": n2 * (1.0 - zeta**-2),
            "bias_pre": b2 * (su * (zeta - 1.0 / zeta) + 0.5 * su * su),
            "bias_post": b2 * (su * (zeta - 1.0 / zeta) - 0.5 * su * su),
            "cross_post": -sigma_n**2 / dt * su / zeta}


def attitude_variance_after(post: dict[str, float], sigma_v: float, sigma_u: float, tau: float) -> float:
    """The single-axis attitude variance tau after an update, from Farrenkopf's post-update covariance."""
    return (post["attitude_post"] - 2.0 * tau * post["cross_post"] + tau * tau * post["bias_post"]
            + sigma_v**2 * tau + sigma_u**2 * tau**3 / 3.0)


def steady_attitude_variance(sigma_n: Array, sigma_v: float, sigma_u: float, sample_period: float,
                             ages: Array) -> Array:
    """Per body axis (one per entry of sigma_n [rad]), the steady-state attitude variance [rad^2] averaged
    over the ``ages`` [s] an estimate has at the control instants: Farrenkopf's post-update covariance at the
    sample period, propagated to each age (d to d + m - 1 control periods after the last sample's time of
    validity, with d the latency and m the sample period in control periods). It assumes the scale factor
    known (an estimate of it converged)."""
    ages = np.atleast_1d(np.asarray(ages, dtype=float))
    out = []
    for sn in np.atleast_1d(sigma_n):
        post = farrenkopf(float(sn), sigma_v, sigma_u, sample_period)
        out.append(float(np.mean(attitude_variance_after(post, sigma_v, sigma_u, ages))))
    return np.array(out)


def mapped_variance(x: Array, P_alpha: Array) -> Array:
    """diag(Z(x) P_alpha Z(x)^T): the variance of each MRP component (..., 3) that an attitude error of
    covariance P_alpha (..., 3, 3) (body frame) leaves at the MRPs x (..., 3), since dx = Z(x) dalpha;
    |Z(x)| = (1 + |x|^2) / 4, so a quarter only at x = 0 and about a half where |x| ~ 1."""
    z = Z(x)
    return np.sum((z @ P_alpha) * z, axis=-1)


def estimation_floor(var_x: Array, a: Array, a0: Array, sigmas: float = NOISE_FLOOR_SIGMAS) -> Array:
    """``sigmas`` standard deviations of the neighbourhood error's estimation part per agent and component
    (..., N, 3), from each agent's MRP estimation variance var_x (..., N, 3): e_i = sum_j a_ij (x_i - x_j) +
    a_i0 (x_i - x0) adds the independent errors of i and its neighbours, var e_i = d_i^2 var x_i + sum_j
    a_ij^2 var x_j with d_i = sum_j a_ij + a_i0 (2 var x for one neighbour of weight one). ``a`` (N, N)
    weights, ``a0`` (N,)."""
    a, a0, var_x = np.asarray(a, dtype=float), np.asarray(a0, dtype=float), np.asarray(var_x, dtype=float)
    d = a.sum(axis=1) + a0
    return sigmas * np.sqrt(d[:, None] ** 2 * var_x + np.einsum("ij,...jc->...ic", a**2, var_x))
