"""The actuator block: the commanded body torque onto the motors, zero for agents whose actuators have
failed. Saturation is the plant's (its actuators' range). With reaction wheels the body torque goes
through the allocation block onto the wheel motors; the gravity gradient is a disturbance block on the
plant. One compiled implementation of each for both paths."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.kernels import JIT
from ..physics.hardware import GravityGradient, allocate_into, allocation_table, gravity_gradient_into, locked_inertia
from ..physics.plant import Plant


@numba.njit(**JIT)
def actuate_into(u_B: Array, alive: Array, impaired: bool, ctrl: Array) -> bool:
    """ctrl = u_B (N, P) (times each agent's live flag when impaired): a spacecraft's body torques on its three
    motors, a chain's joint torques on its joint motors; False, leaving ctrl as it was, when a commanded torque
    is not finite."""
    n, p = u_B.shape
    for i in range(n):
        for c in range(p):
            if not abs(u_B[i, c]) < math.inf:
                return False
    for i in range(n):
        live = alive[i] if impaired else 1.0
        for c in range(p):
            ctrl[i, c] = u_B[i, c] * live
    return True


@numba.njit(**JIT)
def actuate_wheels_into(u_B: Array, alive: Array, impaired: bool, wheel_speed: Array, table: Array, limits: Array,
                        body: Array, ctrl: Array, saturated_torque: Array, saturated_speed: Array, lost: Array,
                        saturated_periods: Array) -> bool:
    """The actuator block of a spacecraft with reaction wheels: body = u_B as ``actuate_into`` gives it (zero
    for failed agents), then the allocation block (``physics.hardware.allocate_into``, with limits = (max
    torque, max speed, 1.0 for ``clip``)) maps it onto the wheel motors ctrl (N, W); saturated_periods (3,)
    counts the periods in which some wheel was at its torque limit (the command scaled down, or a wheel
    clipped), in which some wheel was held at its speed limit, and in which some agent's delivered torque
    was not along its command. False, leaving ctrl as it was, when a commanded torque is not finite."""
    if not actuate_into(u_B, alive, impaired, body):
        return False
    allocate_into(body, wheel_speed, table, limits[0], limits[1], limits[2] != 0.0, ctrl, saturated_torque,
                  saturated_speed, lost)
    clipped = zeroed = turned = False
    for i in range(ctrl.shape[0]):
        turned = turned or lost[i] != 0
        for k in range(ctrl.shape[1]):
            clipped = clipped or saturated_torque[i, k] != 0
            zeroed = zeroed or saturated_speed[i, k] != 0
    saturated_periods[0] += clipped
    saturated_periods[1] += zeroed
    saturated_periods[2] += turned
    return True


@numba.njit(**JIT)
def disturb_into(quat: Array, J: Array, t: float, altitude_km: float, mu: float, R_earth: float, bus_ids: Array,
                 tau_B: Array, tau_W: Array, xfrc: Array) -> None:
    """The gravity-gradient disturbance block: the torque on each bus (``physics.hardware.
    gravity_gradient_into``) at this attitude, held in the world frame on mjData.xfrc_applied (N bodies'
    rows, torque part) until the next control instant; the controller never sees it."""
    gravity_gradient_into(quat, J, t, altitude_km, mu, R_earth, tau_B, tau_W)
    for i in range(bus_ids.shape[0]):
        b = bus_ids[i]
        xfrc[b, 3], xfrc[b, 4], xfrc[b, 5] = tau_W[i, 0], tau_W[i, 1], tau_W[i, 2]


@dataclass
class HardwareBlocks:
    """The tables of the wheel and gravity-gradient blocks for one plant, and their scratch buffers (both
    loop paths read these; the compiled path copies them into its loop buffer)."""

    wheels: int  # wheels per spacecraft (0: the bus torque motors, actuate_into)
    table: Array  # (W, 7) the allocation table (physics.hardware.allocation_table)
    limits: Array  # (3,) max torque, max speed, 1.0 for the clip allocation
    gravity: bool
    altitude_km: float
    J: Array  # (N, 3, 3) inertia the gravity gradient acts on
    bus_ids: Array  # (N,) body ids of the buses
    body: Array  # (N, 3) scratch: the body torque actuate_into gives, before allocation
    saturated_torque: Array  # (N, W) scratch: the last allocation's masks (1.0 = at the torque limit / held)
    saturated_speed: Array
    lost: Array  # (N,) scratch: 1.0 where the last delivered torque was not along the command
    saturated_periods: Array  # (3,) control periods with some wheel at its torque limit, held, direction lost
    tau_B: Array  # (N, 3) scratch: the last gravity-gradient torques, body and world frame
    tau_W: Array

    @classmethod
    def none(cls, n: int) -> HardwareBlocks:
        """No wheels and no gravity gradient: the blocks of a plant without them (a chain's)."""
        z = np.zeros
        return cls(0, z((0, 7)), z(3), False, 0.0, z((n, 3, 3)), z(n, dtype=np.int64), z((n, 3)), z((n, 0)),
                   z((n, 0)), z(n), z(3), z((n, 3)), z((n, 3)))

    @classmethod
    def of(cls, plant: Plant, J: Array, gravity: GravityGradient | None) -> HardwareBlocks:
        """The blocks of ``plant`` (true inertia J (3, 3), the gravity gradient or None)."""
        n, w, spec = plant.n, plant.n_wheels, plant.wheels
        table = np.zeros((0, 7)) if spec is None else allocation_table(spec.axes)
        limits = np.zeros(3) if spec is None else np.array([spec.max_torque, spec.max_speed,
                                                            float(spec.allocation == "clip")])
        J_all = np.ascontiguousarray(np.broadcast_to(locked_inertia(J, spec), (n, 3, 3)))
        return cls(w, table, limits, gravity is not None, 0.0 if gravity is None else gravity.altitude_km, J_all,
                   np.ascontiguousarray(plant.bus_ids, dtype=np.int64), np.zeros((n, 3)), np.zeros((n, w)),
                   np.zeros((n, w)), np.zeros(n), np.zeros(3), np.zeros((n, 3)), np.zeros((n, 3)))
