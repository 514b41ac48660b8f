"""Adaptive synchronisation after Chung, Ahsun & Slotine (2009), "Application of synchronization to
formation flying spacecraft: Lagrangian approach", J. Guid. Control Dyn. 32(2), 512-526, and Chung &
Slotine (2009), "Cooperative robot control and concurrent synchronization of Lagrangian systems", IEEE
Trans. Robotics 25(3), 686-700: the baseline of the paper's comparative study (Section 4.1), reference
backend.

With the neighbourhood error e_i of eq. (3) (so that a follower sees the leader only where the graph says
so, as PPC does) and the reference velocity q_dot_r,i below:

    s_i = q_dot_i - q_dot_r,i
    tau_i = Y(q_i, q_dot_i, q_dot_r,i, q_ddot_r,i) theta_hat_i - K1 s_i - K2 sum_j a_ij (s_i - s_j)
    theta_hat_dot_i = -Gamma Y^T s_i   (independent estimators, no consensus)

The coupling needs the neighbours' current s_j: each agent computes s_i from its own neighbourhood error
(``velocity_error``), broadcasts it in a second exchange round of the same control period, then computes
its torque (``update``).

``velocity_feedforward: received`` (the default) is the velocity feed-forward of what the agent
receives, formed as PPC's e_dot_i is (``BaselineController.received_reference``):

    q_dot_r,i = (sum_j a_ij x_dot_j + a_i0 x0_dot - Lambda e_i) / d_i,
    q_ddot_r,i = (sum_j a_ij q_ddot_r,j + a_i0 x0_ddot - Lambda e_dot_i) / d_i,   d_i = sum_j a_ij + a_i0,

(Ren 2007's consensus tracking with a time-varying reference as the reference rate; the neighbours' last
q_ddot_r,j, broadcast with their states, stand in for their accelerations), so s_i = (e_dot_i + Lambda e_i)
/ d_i; for an agent whose only neighbour is the leader this is the published leader-tracking law below.
``velocity_feedforward: none`` keeps the law without feed-forward, q_dot_r,i = -Lambda e_i,
q_ddot_r,i = -Lambda e_dot_i, which makes a follower lag a moving leader by about |x0_dot| / Lambda
whatever the gains. ``leader_knowledge: all`` (which takes precedence) is the published variant in which
every follower knows the leader's q_d, q_dot_d, q_ddot_d: q_dot_r,i = q_dot_d - Lambda (q_i - q_d,i),
q_ddot_r,i = q_ddot_d - Lambda (q_dot_i - q_dot_d), with q_d,i = x0 - c_i the agent's place in the
formation (eq. 5).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..maths.attitude import Array
from ..maths.formation import segment_sum
from .base import GAIN, Command, ControllerSetup, Inbox, LeaderView, Measurement, register
from .baseline import BaselineController

LEADER_KNOWLEDGE = ("neighbours", "all")  # what a follower knows of the leader
VELOCITY_FEEDFORWARD = ("received", "none")  # of the distributed variant (leader_knowledge: neighbours); default first


@dataclass(frozen=True)
class Chung2009Gains:
    """Lambda, K1, K2 (scalars) and Gamma (scalar or one per parameter)."""

    lam: float = field(default=1.0, metadata={**GAIN, "doc": "Lambda of the reference velocity q_dot_r"})
    k1: float = field(default=10.0, metadata={**GAIN, "doc": "K1, the damping of s_i"})
    k2: float = field(default=1.0, metadata={**GAIN, "doc": "K2, the coupling with the neighbours' s_j"})
    Gamma: float | tuple[float, ...] = field(default=0.06, metadata={
        **GAIN, "doc": "Adaptation gain: one number, or one per inertia parameter"})


@register
class Chung2009Controller(BaselineController):
    """The adaptive synchronisation law above for all agents at once; theta_hat integrated by explicit
    Euler at the control period, as in PPC. Two exchange rounds: the states, then s_i."""

    name = "chung2009"
    Gains = Chung2009Gains
    options = {"leader_knowledge": LEADER_KNOWLEDGE, "velocity_feedforward": VELOCITY_FEEDFORWARD}
    search_ranges = {"lam": (0.1, 10.0), "k1": (0.5, 50.0), "k2": (0.05, 20.0), "Gamma": (1e-3, 1.0)}
    rounds = 2

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        self.gains = setup.gains
        self.leader_knowledge = self.option("leader_knowledge")
        # The received feed-forward needs the neighbours' q_ddot_r; a follower that knows the leader does not.
        self.received = self.option("velocity_feedforward") == "received" and self.leader_knowledge != "all"
        self.Gamma = np.broadcast_to(np.asarray(self.gains.Gamma, dtype=float), (self.theta_hat.shape[1],))
        self.c = setup.graph.formation_offsets()  # c_i: agent i's desired attitude is x0 - c_i
        self._period: dict[str, Any] = {}

    @classmethod
    def leader_access(cls, options: Mapping[str, Any]) -> str:
        """``leader_knowledge: all`` is the published variant in which every follower knows the leader."""
        return "all" if options.get("leader_knowledge") == "all" else "graph"

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, Array]:
        """Round 0: own x, x_dot. Round 1: s_i = q_dot_i - q_dot_r,i from the agent's neighbourhood error."""
        if round == 0:
            return (self.broadcast_accel(meas) if self.received
                    else super().broadcast(round, t, meas, inbox, leader))
        y = self.yardstick(t, meas, inbox, leader)
        lam, x, x_dot = self.gains.lam, meas.x, meas.x_dot
        if self.leader_knowledge == "all":
            qr_dot = leader.x0_dot - lam * (x - (leader.x0 - self.c))
            qr_ddot = leader.x0_ddot - lam * (x_dot - leader.x0_dot)
        elif self.received:
            qr_dot, qr_ddot = self.received_reference(inbox, leader, y["e"], y["e_dot"], lam)
        else:
            qr_dot, qr_ddot = -lam * y["e"], -lam * y["e_dot"]
        s = x_dot - qr_dot
        self._period = {"t": t, "qr_dot": qr_dot, "qr_ddot": qr_ddot, "s": s, **y}
        return {"s": s}

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """Body torques from own s_i and the received s_j; advances theta_hat."""
        p, g, graph = self._period, self.gains, self.setup.graph
        x, x_dot, s = meas.x, meas.x_dot, p["s"]
        Y = self.setup.model.regressor(x, x_dot, p["qr_dot"], p["qr_ddot"])
        coupling = segment_sum(inbox.weight[:, None] * (s[graph.dst] - inbox["s"]), graph)
        tau = np.einsum("nij,nj->ni", Y, self.theta_hat) - g.k1 * s - g.k2 * coupling
        self.theta_hat = self.theta_hat - self.setup.control_period * self.Gamma * np.einsum("nij,ni->nj", Y, s)
        self.qr_ddot = p["qr_ddot"]
        return Command(self.body_torque(x, tau), {"e": p["e"], "rho": p["rho"], "xi": p["xi"], "tau": tau,
                                                  "theta_hat": self.theta_hat})
