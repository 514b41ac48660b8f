"""The navigation block: each agent's gyro and star tracker read from the truth with the chunk's random
tables, a multiplicative extended Kalman filter per agent between them and the controller
(``maths.navigation.mekf_step``: attitude, gyro bias and scale factor), and its output as the controller's
measurement (the estimated attitude as an MRP on its continuous branch, the bias- and scale-corrected gyro
rate). One compiled implementation for both loop paths; it replaces the sensor block when the scenario has
``spacecraft.sensors``.

The gyro reports, over each control period, the angle it integrated (its mean rate: the rotation vector of
the attitude increment over the period, divided by the period), scaled by its scale factor, plus its error;
the first reading, at t = 0, is the rate then. A noise-free gyro so propagates the estimate exactly.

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
from ..maths.kernels import JIT, Z_entries, mrp_near, rotate_small, rotation_between
from ..maths.navigation import (
    FW,
    NP,
    NS,
    NX,
    P_DT,
    R_GYRO,
    R_SAMPLE,
    R_TAKEN,
    SCRATCH,
    gyro_mean_rate,
    mekf_step,
    nees,
)
from ..scenario.sensors import SensorTables

# A ring row: the filter's (maths.navigation FW: state, gyro reading, sample flag, sample), then the true
# attitude of that instant (4, wxyz), from which the next reading integrates.
R_TRUE = FW
RW = FW + 4
# A navigation log row per agent: the attitude error of the estimate (3, rotation vector of q^-1 q_hat in
# the body frame [rad]), its bias error (3, beta_hat - beta [rad/s]), its scale-factor error (3, s_hat - s),
# the filter's 3-sigma of all three (9), and the normalised estimation error squared (NEES) of the nine with
# the filter's full covariance.
NAV_SERIES = {"nav_attitude_error": 3, "nav_bias_error": 3, "nav_scale_error": 3, "nav_3sigma": 9, "nav_nees": 1}
NW = sum(NAV_SERIES.values())
__all__ = ["NAV_SERIES", "NP", "NW", "RW", "SCRATCH", "Navigator", "navigate_into"]


@numba.njit(**JIT)
def navigate_into(k: int, quat: Array, omega: Array, gyro_error: Array, bias: Array, star: Array, scale: Array,
                  init_error: Array, params: Array, ring: Array, scratch: Array, x: Array, x_dot: Array,
                  omega_B: Array, nav_row: Array) -> None:
    """Control instant k of every agent: the gyro reads ``scale`` times its mean rate since the last instant
    (at k = 0: the rate ``omega``) plus ``gyro_error``, the star tracker takes its sample (q (x) exp(noise /
    2)) where ``star[:, 3]`` says so, the filter steps (``mekf_step``; at k = 0 from the truth with
    ``init_error``); out go the estimate as an MRP nearest ``x`` (updated in place), x_dot = Z(x) omega_B
    with omega_B the bias- and scale-corrected rate, and the navigation log row (NAV_SERIES)."""
    d1 = ring.shape[0]
    slot = k % d1
    dt = params[P_DT]
    q0 = scratch[SCRATCH - NS:SCRATCH - NS + 4]  # the first estimate (the step's own scratch ends before)
    for i in range(quat.shape[0]):
        row = ring[slot, i]
        if k == 0:
            w0, w1, w2 = omega[i, 0], omega[i, 1], omega[i, 2]
        else:  # read the last instant's attitude before this one overwrites it (a ring of one row)
            w0, w1, w2 = gyro_mean_rate(ring[(k - 1) % d1, i, R_TRUE:R_TRUE + 4], quat[i], dt)
        row[R_GYRO] = scale[i, 0] * w0 + gyro_error[i, 0]
        row[R_GYRO + 1] = scale[i, 1] * w1 + gyro_error[i, 1]
        row[R_GYRO + 2] = scale[i, 2] * w2 + gyro_error[i, 2]
        row[R_TRUE:R_TRUE + 4] = quat[i]
        row[R_TAKEN] = star[i, 3]
        if star[i, 3] > 0.0:
            qw, qx, qy, qz = rotate_small(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], star[i, 0], star[i, 1],
                                          star[i, 2])
            row[R_SAMPLE], row[R_SAMPLE + 1], row[R_SAMPLE + 2], row[R_SAMPLE + 3] = qw, qx, qy, qz
        if k == 0:
            q0[0], q0[1], q0[2], q0[3] = rotate_small(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3],
                                                      init_error[i, 0], init_error[i, 1], init_error[i, 2])
        mekf_step(k, ring, i, q0, params, scratch)
        _output(row, quat[i], bias[i], scale[i], x[i], x_dot[i], omega_B[i], nav_row[i], scratch)


@numba.njit(**JIT)
def _output(row: Array, quat: Array, bias: Array, scale: Array, x: Array, x_dot: Array, omega_B: Array,
            nav_row: Array, scratch: Array) -> None:
    """The measurement a controller receives from the filter row, and the navigation log row."""
    q0, q1, q2 = mrp_near(row[0], row[1], row[2], row[3], x[0], x[1], x[2])
    x[0], x[1], x[2] = q0, q1, q2
    for c in range(3):
        omega_B[c] = (row[R_GYRO + c] - row[4 + c]) / (1.0 + row[7 + c])
    z = Z_entries(q0, q1, q2)
    x_dot[0] = z[0] * omega_B[0] + z[1] * omega_B[1] + z[2] * omega_B[2]
    x_dot[1] = z[3] * omega_B[0] + z[4] * omega_B[1] + z[5] * omega_B[2]
    x_dot[2] = z[6] * omega_B[0] + z[7] * omega_B[1] + z[8] * omega_B[2]
    nav_row[0], nav_row[1], nav_row[2] = rotation_between(quat[0], quat[1], quat[2], quat[3], row[0], row[1],
                                                          row[2], row[3])
    for c in range(3):
        nav_row[3 + c] = row[4 + c] - bias[c]
        nav_row[6 + c] = row[7 + c] - (scale[c] - 1.0)
    for c in range(NS):
        nav_row[9 + c] = 3.0 * math.sqrt(max(row[10 + (NS + 1) * c], 0.0))
    nav_row[18] = nees(row[10:NX], nav_row[0:NS], scratch)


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
