"""Adaptive synchronisation after Chung, Ahsun & Slotine (2009), "Application of synchronization to
formation flying spacecraft: Lagrangian approach", J. Guid. Control Dyn. 32(2), 512-526: the baseline of
the paper's comparative study (Section 4.1), reference backend.

With the neighbourhood error e_i of eq. (3) (so that a follower sees the leader only where the graph says
so, as PPC does):

    q_dot_r,i = -Lambda e_i,   q_ddot_r,i = -Lambda e_dot_i,   s_i = q_dot_i - q_dot_r,i
    tau_i = Y(q_i, q_dot_i, q_dot_r,i, q_ddot_r,i) theta_hat_i - K1 s_i - K2 sum_j a_ij (s_i - s_j)
    theta_hat_dot_i = -Gamma Y^T s_i   (independent estimators, no consensus)

The coupling needs the neighbours' current s_j: each agent computes s_i from its own neighbourhood error
(``velocity_error``), broadcasts it in a second exchange round of the same control period, then computes
its torque (``update``). ``leader_knowledge: all`` is the published variant in which every follower knows
the leader's q_d, q_dot_d, q_ddot_d: q_dot_r,i = q_dot_d - Lambda (q_i - q_d,i),
q_ddot_r,i = q_ddot_d - Lambda (q_dot_i - q_dot_d), with q_d,i = x0 - c_i the agent's place in the
formation (eq. 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..attitude import Array
from ..envelope import Envelope
from ..graph import Graph
from ..model import AttitudeModel
from ..network import Received
from .baseline import BaselineController
from .ppc import segment_sum

LEADER_KNOWLEDGE = ("neighbours", "all")  # what a follower knows of the leader


@dataclass(frozen=True)
class Chung2009Gains:
    """Lambda, K1, K2 (scalars) and Gamma (scalar or one per parameter)."""

    lam: float = 1.0
    k1: float = 10.0
    k2: float = 1.0
    Gamma: float | tuple[float, ...] = 0.06


class Chung2009Controller(BaselineController):
    """The adaptive synchronisation law above for all agents at once; theta_hat integrated by explicit
    Euler at the control period, as in PPC."""

    name = "chung2009"

    def __init__(self, graph: Graph, envelope: Envelope, gains: Chung2009Gains, model: AttitudeModel,
                 theta_hat0: Array, dt: float, x_init: Array, leader_knowledge: str = "neighbours") -> None:
        super().__init__(graph, envelope, model, theta_hat0, dt, x_init)
        if leader_knowledge not in LEADER_KNOWLEDGE:
            raise ValueError(f"leader_knowledge must be one of {LEADER_KNOWLEDGE}, got {leader_knowledge!r}")
        self.gains, self.leader_knowledge = gains, leader_knowledge
        self.Gamma = np.broadcast_to(np.asarray(gains.Gamma, dtype=float), (self.theta_hat.shape[1],))
        self.c = graph.formation_offsets()  # c_i: agent i's desired attitude is x0 - c_i
        self.s = np.zeros((graph.n, 3))
        self._reference: tuple[float, Array, Array] | None = None  # (t, q_dot_r, q_ddot_r) of this period

    def velocity_error(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array, x0_dot: Array,
                       x0_ddot: Array) -> Array:
        """First round of a period: s_i = q_dot_i - q_dot_r,i (N, 3), to be broadcast to the neighbours."""
        e, e_dot = self.yardstick(t, x, x_dot, rec, x0, x0_dot)
        lam = self.gains.lam
        if self.leader_knowledge == "all":
            qr_dot = x0_dot - lam * (x - (x0 - self.c))
            qr_ddot = x0_ddot - lam * (x_dot - x0_dot)
        else:
            qr_dot, qr_ddot = -lam * e, -lam * e_dot
        self._reference = (t, qr_dot, qr_ddot)
        self.s = x_dot - qr_dot
        return self.s

    def update(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array, x0_dot: Array,
               x0_ddot: Array) -> Array:
        """Second round: body torques u (N, 3) from own s_i and the received s_j; advances theta_hat."""
        if self._reference is None or self._reference[0] != t or rec.s is None:
            raise RuntimeError("chung2009 needs this period's s_i and its neighbours' s_j: call "
                               "velocity_error() and deliver the broadcast as rec.s (Network.exchange_s) first")
        g, graph, s = self.gains, self.graph, self.s
        _, qr_dot, qr_ddot = self._reference
        Y = self.model.regressor(x, x_dot, qr_dot, qr_ddot)
        coupling = segment_sum(rec.weight[:, None] * (s[graph.dst] - rec.s), graph)
        tau = np.einsum("nij,nj->ni", Y, self.theta_hat) - g.k1 * s - g.k2 * coupling
        self.theta_hat = self.theta_hat - self.dt * self.Gamma * np.einsum("nij,ni->nj", Y, s)
        return self.body_torque(x, tau)
