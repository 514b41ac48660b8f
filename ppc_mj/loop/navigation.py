"""The navigation block: each agent's gyro and star tracker read from the truth with the chunk's random
tables, a multiplicative extended Kalman filter per agent between them and the controller, and its
output as the controller's measurement (the estimated attitude as an MRP on its continuous branch, the
bias-corrected gyro rate). One compiled implementation for both loop paths; it replaces the sensor block
when the scenario has ``spacecraft.sensors``.

Latency. A star-tracker sample taken at control instant s arrives at s + d. The filter keeps its state
after every control period for the last d + 1 instants (a ring): on arrival, the sample updates the state
of its time of validity s, and the gyro readings kept beside it propagate the corrected state again to
the present, overwriting the ring. The estimate at instant k is then exactly the one a filter without
latency would hold had it seen the samples up to k - d only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..controllers.base import Measurement, read_only
from ..maths.attitude import Array
from ..maths.kernels import JIT, Z_entries, mrp_near, rotate_small
from ..maths.navigation import NX, mekf_propagate, mekf_update
from ..scenario.sensors import SensorTables

# The static values (SensorTables.params): gyro ARW and RRW variances, the control period, the star
# tracker's variances per body axis, the initial bias variance.
P_VAR_V, P_VAR_U, P_DT, P_VAR_N, P_VAR_B0 = 0, 1, 2, 3, 6
NP = 7
# A ring row: the filter's state (NX), then the gyro reading of that instant (3), whether a star-tracker
# sample was taken (1) and the sample (4, wxyz).
R_GYRO, R_TAKEN, R_SAMPLE = NX, NX + 3, NX + 4
RW = NX + 8
# A navigation log row per agent: the attitude error of the estimate (3, rotation vector of q^-1 q_hat in
# the body frame [rad]), its bias error (3, beta_hat - beta [rad/s]) and the filter's 3-sigma of both (6).
NAV_SERIES = {"nav_attitude_error": 3, "nav_bias_error": 3, "nav_3sigma": 6}
NW = sum(NAV_SERIES.values())
SCRATCH = 36 + 36 + 18  # phi, tmp (6 x 6) and the gain (6 x 3)


@numba.njit(**JIT)
def navigate_into(k: int, quat: Array, omega: Array, gyro_error: Array, bias: Array, star: Array, scale: Array,
                  init_error: Array, params: Array, ring: Array, scratch: Array, x: Array, x_dot: Array,
                  omega_B: Array, nav_row: Array) -> None:
    """Control instant k of every agent: the gyro reads (1 + scale) omega + error, the star tracker takes its
    sample (q (x) exp(noise / 2)) where ``star[:, 3]`` says so, the filter propagates on the gyro (at k = 0:
    starts from the truth with ``init_error``) and applies the sample arriving now (taken d = len(ring) - 1
    instants ago) at its time of validity; out go the estimate as an MRP nearest ``x`` (updated in place),
    x_dot = Z(x) omega_B with omega_B the bias-corrected rate, and the navigation log row (NAV_SERIES)."""
    d1 = ring.shape[0]
    slot = k % d1
    phi = scratch[0:36].reshape((6, 6))
    tmp = scratch[36:72].reshape((6, 6))
    gain = scratch[72:90].reshape((6, 3))
    dt, var_v, var_u = params[P_DT], params[P_VAR_V], params[P_VAR_U]
    var_n = params[P_VAR_N:P_VAR_N + 3]
    for i in range(quat.shape[0]):
        row = ring[slot, i]
        for c in range(3):
            row[R_GYRO + c] = scale[i, c] * omega[i, c] + gyro_error[i, c]
        row[R_TAKEN] = star[i, 3]
        if star[i, 3] > 0.0:
            qw, qx, qy, qz = rotate_small(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], star[i, 0], star[i, 1],
                                          star[i, 2])
            row[R_SAMPLE], row[R_SAMPLE + 1], row[R_SAMPLE + 2], row[R_SAMPLE + 3] = qw, qx, qy, qz
        if k == 0:
            row[4:NX] = 0.0
            row[0], row[1], row[2], row[3] = rotate_small(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3],
                                                          init_error[i, 0], init_error[i, 1], init_error[i, 2])
            for c in range(3):
                row[7 + 7 * c] = var_n[c]
                row[7 + 7 * (c + 3)] = params[P_VAR_B0]
        else:
            row[0:NX] = ring[(k - 1) % d1, i, 0:NX]
            mekf_propagate(row, row[R_GYRO:R_GYRO + 3], dt, var_v, var_u, phi, tmp)
        s = k - (d1 - 1)
        if s >= 0 and ring[s % d1, i, R_TAKEN] > 0.0:
            valid = ring[s % d1, i]
            mekf_update(valid, valid[R_SAMPLE:R_SAMPLE + 4], var_n, gain, tmp)
            for j in range(s + 1, k + 1):
                cur = ring[j % d1, i]
                cur[0:NX] = ring[(j - 1) % d1, i, 0:NX]
                mekf_propagate(cur, cur[R_GYRO:R_GYRO + 3], dt, var_v, var_u, phi, tmp)
        _output(row, quat[i], bias[i], x[i], x_dot[i], omega_B[i], nav_row[i])


@numba.njit(inline="always", **JIT)
def _output(row: Array, quat: Array, bias: Array, x: Array, x_dot: Array, omega_B: Array, nav_row: Array) -> None:
    """The measurement a controller receives from the filter row, and the navigation log row."""
    q0, q1, q2 = mrp_near(row[0], row[1], row[2], row[3], x[0], x[1], x[2])
    x[0], x[1], x[2] = q0, q1, q2
    for c in range(3):
        omega_B[c] = row[R_GYRO + c] - row[4 + c]
    z = Z_entries(q0, q1, q2)
    x_dot[0] = z[0] * omega_B[0] + z[1] * omega_B[1] + z[2] * omega_B[2]
    x_dot[1] = z[3] * omega_B[0] + z[4] * omega_B[1] + z[5] * omega_B[2]
    x_dot[2] = z[6] * omega_B[0] + z[7] * omega_B[1] + z[8] * omega_B[2]
    # q^-1 (x) q_hat as a rotation vector
    aw, ax, ay, az = quat[0], -quat[1], -quat[2], -quat[3]
    bw, bx, by, bz = row[0], row[1], row[2], row[3]
    ew = aw * bw - (ax * bx + ay * by + az * bz)
    ex = aw * bx + bw * ax + (ay * bz - az * by)
    ey = aw * by + bw * ay + (az * bx - ax * bz)
    ez = aw * bz + bw * az + (ax * by - ay * bx)
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    vn = math.sqrt(ex * ex + ey * ey + ez * ez)
    f = 2.0 * math.atan2(vn, ew) / vn if vn > 1e-300 else 2.0
    nav_row[0], nav_row[1], nav_row[2] = f * ex, f * ey, f * ez
    for c in range(3):
        nav_row[3 + c] = row[4 + c] - bias[c]
    for c in range(6):
        nav_row[6 + c] = 3.0 * math.sqrt(max(row[7 + 7 * c], 0.0))


class Navigator:
    """The navigation block of all agents on the Python path (its ring and scratch kept here)."""

    def __init__(self, tables: SensorTables, x_init: Array) -> None:
        nav = tables.nav
        n = tables.n
        self.tables = tables
        self.params = tables.params()
        self.ring = np.zeros((nav.latency_periods + 1, n, RW))
        self.scratch = np.zeros(SCRATCH)
        self.x = np.array(x_init, dtype=float)
        self.x_dot, self.omega_B = np.zeros_like(self.x), np.zeros_like(self.x)
        self.row = np.zeros((n, NW))

    def read(self, k: int, j: int, quat: Array, omega: Array) -> Measurement:
        """Control instant k (instant j of the chunk's tables): the measurement (read-only copies)."""
        t = self.tables
        navigate_into(k, quat, omega, t.gyro[j], t.bias[j], t.star[j], t.scale, t.init_error, self.params, self.ring,
                      self.scratch, self.x, self.x_dot, self.omega_B, self.row)
        return Measurement(read_only(self.x), read_only(self.x_dot), read_only(self.omega_B))
