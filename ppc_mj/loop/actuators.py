"""The actuator block: the commanded body torque onto the motors, zero for agents whose actuators have
failed. Saturation is the plant's (its actuators' range). One compiled implementation for both paths."""

from __future__ import annotations

import math

import numba

from ..maths.attitude import Array
from ..maths.kernels import JIT


@numba.njit(**JIT)
def actuate_into(u_B: Array, alive: Array, impaired: bool, ctrl: Array) -> bool:
    """ctrl = u_B (times each agent's live flag when impaired); False, leaving ctrl as it was, when a
    commanded torque is not finite."""
    n = u_B.shape[0]
    for i in range(n):
        for c in range(3):
            if not abs(u_B[i, c]) < math.inf:
                return False
    for i in range(n):
        live = alive[i] if impaired else 1.0
        for c in range(3):
            ctrl[i, c] = u_B[i, c] * live
    return True
