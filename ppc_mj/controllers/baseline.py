"""What the comparison controllers (chung2009, smc) share: the same sensors and neighbourhood error as
PPC, and the scenario's envelope as a yardstick that is computed and logged but never enforced (a
baseline leaving the envelope is a result, not an error)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..maths.attitude import Array, Z
from ..maths.formation import neighbourhood_error, segment_sum
from .base import Controller, ControllerSetup, Inbox, LeaderView, Measurement


class BaselineController(Controller):
    """Common state of a baseline: theta_hat (N, Q) and the yardstick e (eq. 3), rho, xi = e / rho."""

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.theta_hat = np.array(setup.theta_hat0, dtype=float).reshape(setup.n, -1)
        self.qr_ddot = np.zeros((setup.n, 3))  # the last period's reference acceleration (received_reference)

    def yardstick(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> dict[str, Array]:
        """Eq. (3) e_i and its rate from own and received states, rho(t) and xi = e / rho."""
        e, e_dot = neighbourhood_error(self.setup.graph, meas.x, meas.x_dot, inbox["x"], inbox["x_dot"],
                                       inbox.weight, leader.x0, leader.x0_dot)
        rho = self.setup.envelope.rho(t)
        return {"e": e, "e_dot": e_dot, "rho": rho, "xi": e / rho}

    def broadcast_accel(self, meas: Measurement) -> Mapping[str, Array]:
        """Round 0 with the reference acceleration of the last period: x, x_dot and q_ddot_r (0 at first)."""
        return {"x": meas.x, "x_dot": meas.x_dot, "qr_ddot": self.qr_ddot}

    def received_reference(self, inbox: Inbox, leader: LeaderView, e: Array, e_dot: Array,
                           lam: float) -> tuple[Array, Array]:
        """The reference that zeroes e_dot_i + Lambda e_i from what agent i receives, Ren's consensus
        tracking with a time-varying reference as the reference rate: q_dot_r,i = (sum_j a_ij x_dot_j +
        a_i0 x0_dot - Lambda e_i) / d_i and its rate q_ddot_r,i = (sum_j a_ij q_ddot_r,j + a_i0 x0_ddot -
        Lambda e_dot_i) / d_i, d_i = sum_j a_ij + a_i0 (links that are down count 0), with the neighbours'
        q_ddot_r,j of their last period standing in for their accelerations. Where the leader is agent i's
        only neighbour it is q_dot_d - Lambda (x_i - q_d,i) and q_ddot_d - Lambda (x_dot_i - q_dot_d)."""
        graph, w = self.setup.graph, inbox.weight
        d = segment_sum(w, graph) + graph.a0
        inv = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)[:, None]
        a0, sees = graph.a0[:, None], graph.a0[:, None] > 0  # rows without leader access are not read
        rates = segment_sum(w[:, None] * inbox["x_dot"], graph) + np.where(sees, a0 * leader.x0_dot, 0.0)
        accels = segment_sum(w[:, None] * inbox["qr_ddot"], graph) + np.where(sees, a0 * leader.x0_ddot, 0.0)
        return inv * (rates - lam * e), inv * (accels - lam * e_dot)

    @staticmethod
    def body_torque(x: Array, tau: Array) -> Array:
        """u_B = Z^T tau (tau = Z^-T u_B of eq. 20): the body torque the actuators apply."""
        return np.einsum("nji,nj->ni", Z(x), tau)
