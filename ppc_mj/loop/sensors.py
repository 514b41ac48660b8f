"""The sensor block: each spacecraft's attitude sensor and gyro, with their noise, delivering the MRP on the
continuous branch and its rate (one compiled implementation for every controller and both loop paths); and a
chain's joint encoders and rate sensors (``JointSensors``), with the same noise fault: the encoder's error
std is ``faults.sensor_noise.attitude`` per joint, the rate sensor's ``faults.sensor_noise.rate``."""

from __future__ import annotations

import numba
import numpy as np

from ..controllers.base import Measurement, read_only
from ..maths.attitude import Array
from ..maths.kernels import JIT, Z_entries, mrp_near, rotate_small


@numba.njit(**JIT)
def sense_into(quat: Array, omega: Array, att_noise: Array, rate_noise: Array, noisy: bool, x: Array, x_dot: Array,
               omega_B: Array) -> None:
    """Measured attitude (quat (N, 4) wxyz rotated by the noise rotation vector) as an MRP nearest the
    previous measurement ``x`` (updated in place), x_dot = Z(x) omega_B and the gyro rate with its noise."""
    for i in range(quat.shape[0]):
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        if noisy:
            qw, qx, qy, qz = rotate_small(qw, qx, qy, qz, att_noise[i, 0], att_noise[i, 1], att_noise[i, 2])
            wx, wy, wz = wx + rate_noise[i, 0], wy + rate_noise[i, 1], wz + rate_noise[i, 2]
        q0, q1, q2 = mrp_near(qw, qx, qy, qz, x[i, 0], x[i, 1], x[i, 2])
        x[i, 0], x[i, 1], x[i, 2] = q0, q1, q2
        z = Z_entries(q0, q1, q2)
        x_dot[i, 0] = z[0] * wx + z[1] * wy + z[2] * wz
        x_dot[i, 1] = z[3] * wx + z[4] * wy + z[5] * wz
        x_dot[i, 2] = z[6] * wx + z[7] * wy + z[8] * wz
        omega_B[i, 0], omega_B[i, 1], omega_B[i, 2] = wx, wy, wz


class Sensors:
    """The sensors of all agents, keeping each one's MRP branch from its previous reading."""

    def __init__(self, x_init: Array) -> None:
        self.x = np.array(x_init, dtype=float)
        self.x_dot, self.omega_B = np.zeros_like(self.x), np.zeros_like(self.x)
        self._none = np.zeros((0, 3))

    def read(self, quat: Array, omega: Array, att_noise: Array | None = None,
             rate_noise: Array | None = None) -> Measurement:
        """This period's measurement of every agent (read-only copies: a controller may keep them)."""
        noisy = att_noise is not None
        sense_into(quat, omega, att_noise if noisy else self._none, rate_noise if noisy else self._none, noisy,
                   self.x, self.x_dot, self.omega_B)
        return Measurement(read_only(self.x), read_only(self.x_dot), read_only(self.omega_B))


class JointSensors:
    """A chain's joint encoders and rate sensors: each joint's position and velocity, with the sensor-noise
    fault's white noise added (position noise [rad] from its ``attitude`` std, rate noise from its ``rate``)."""

    def __init__(self, n: int) -> None:
        self.omega_B = read_only(np.zeros((n, 0)))  # a chain has no gyro

    def read(self, x: Array, x_dot: Array, position_noise: Array | None = None,
             rate_noise: Array | None = None) -> Measurement:
        """This period's measurement of every agent (read-only copies) from the true joint state (N, P)."""
        if position_noise is None:
            return Measurement(read_only(x), read_only(x_dot), self.omega_B)
        return Measurement(read_only(x + position_noise), read_only(x_dot + rate_noise), self.omega_B)
