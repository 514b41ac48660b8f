"""What the comparison controllers (chung2009, smc) share: the same sensors and neighbourhood error as
PPC, the scenario's envelope as a yardstick that is computed and logged but never enforced (a baseline
leaving the envelope is a result, not an error), and the distributed reference pair (q_dot_r, q_ddot_r)
that both laws are written on.

The reference pair must be a derivative pair, q_ddot_r,i = d/dt q_dot_r,i: the energy argument of both
laws (E = 1/2 sum_i s_i^T M s_i + 1/2 sum_i theta_tilde_i^T Gamma^-1 theta_tilde_i with s_i = x_dot_i -
q_dot_r,i) rests on Y(x_i, x_dot_i, q_dot_r,i, q_ddot_r,i) theta = M q_ddot_r,i + C q_dot_r,i being the
feed-forward of the motion x_dot_i = q_dot_r,i. So each agent forms both from its neighbours'
*references* (``received_reference``), never the rate from their measured x_dot_j and the acceleration
from their references: that pair differs from a derivative pair by sum_j a_ij (x_ddot_j - q_ddot_r,j) / d_i,
which injects energy and lets the loop diverge.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np

from ..maths.attitude import Array, Z
from ..maths.formation import neighbourhood_error, segment_sum
from .base import Command, Controller, ControllerSetup, Inbox, LeaderView, Measurement, command_for


class BaselineController(Controller):
    """Common state of a baseline: theta_hat (N, Q), the last period's reference pair q_dot_r, q_ddot_r
    (N, P) each, and the yardstick e (eq. 3), rho, xi = e / rho. The laws are Lagrangian: they serve any kind of
    agent (a chain's regressor has its gravity and joint friction in it)."""

    diagnostics: ClassVar[Mapping[str, int | str]] = {"qr_dot": "P", "qr_ddot": "P"}  # logged beside e, rho, xi, ...

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.theta_hat = np.array(setup.theta_hat0, dtype=float).reshape(setup.n, -1)
        # What the agents broadcast before their first period: the reference of an agent at rest.
        self.qr_dot = np.zeros((setup.n, setup.model.P))
        self.qr_ddot = np.zeros((setup.n, setup.model.P))

    def yardstick(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> dict[str, Array]:
        """Eq. (3) e_i and its rate from own and received states, rho(t) and xi = e / rho."""
        e, e_dot = neighbourhood_error(self.setup.graph, meas.x, meas.x_dot, inbox["x"], inbox["x_dot"],
                                       inbox.weight, leader.x0, leader.x0_dot)
        rho = self.setup.envelope.rho(t)
        return {"e": e, "e_dot": e_dot, "rho": rho, "xi": e / rho}

    def broadcast_reference(self, meas: Measurement) -> Mapping[str, Array]:
        """Round 0: own x, x_dot and the last period's q_dot_r, q_ddot_r (0 before the first period)."""
        return {"x": meas.x, "x_dot": meas.x_dot, "qr_dot": self.qr_dot, "qr_ddot": self.qr_ddot}

    def received_reference(self, inbox: Inbox, leader: LeaderView, e: Array, e_dot: Array,
                           lam: float) -> tuple[Array, Array]:
        """The distributed reference pair from the neighbours' references: q_dot_r,i = (sum_j a_ij
        q_dot_r,j + a_i0 x0_dot - Lambda e_i) / d_i and q_ddot_r,i = (sum_j a_ij q_ddot_r,j + a_i0 x0_ddot -
        Lambda e_dot_i) / d_i, d_i = sum_j a_ij + a_i0 (links that are down count 0), with the neighbours'
        pair of their last period. Its fixed point is the leader-tracking reference q_dot_0 - Lambda (x_i -
        x0 + c_i) of every agent, reached without the followers knowing the leader."""
        graph, w = self.setup.graph, inbox.weight
        d = segment_sum(w, graph) + graph.a0
        inv = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)[:, None]
        a0 = graph.a0[:, None]
        sees = a0 > 0  # the other agents' leader rows are NaN
        rates = segment_sum(w[:, None] * inbox["qr_dot"], graph) + np.where(sees, a0 * leader.x0_dot, 0.0)
        accels = segment_sum(w[:, None] * inbox["qr_ddot"], graph) + np.where(sees, a0 * leader.x0_ddot, 0.0)
        return inv * (rates - lam * e), inv * (accels - lam * e_dot)

    def report(self, x: Array, tau: Array, y: Mapping[str, Array], qr_dot: Array, qr_ddot: Array) -> Command:
        """The period's command (a spacecraft's u_B = Z^T tau, a chain's joint torques tau), with the yardstick,
        tau, theta_hat and the reference pair (kept as the one the agent broadcasts next period) as diagnostics."""
        self.qr_dot, self.qr_ddot = qr_dot, qr_ddot
        diagnostics = {"e": y["e"], "rho": y["rho"], "xi": y["xi"], "tau": tau, "theta_hat": self.theta_hat,
                       "qr_dot": qr_dot, "qr_ddot": qr_ddot}
        if self.setup.kind == "spacecraft":
            return Command(self.body_torque(x, tau), diagnostics)
        return command_for(self.setup.kind, x, tau, diagnostics)

    @staticmethod
    def body_torque(x: Array, tau: Array) -> Array:
        """u_B = Z^T tau (tau = Z^-T u_B of eq. 20): the body torque the actuators apply."""
        return np.einsum("nji,nj->ni", Z(x), tau)
