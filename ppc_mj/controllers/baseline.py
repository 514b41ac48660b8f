"""What the comparison controllers (chung2009, smc) share: the same sensors and neighbourhood error as
PPC, and the scenario's envelope as a yardstick that is computed and logged but never enforced (a
baseline leaving the envelope is a result, not an error)."""

from __future__ import annotations

import numpy as np

from ..attitude import Array, Z
from ..envelope import Envelope
from ..graph import Graph
from ..model import AttitudeModel
from ..network import Received
from .ppc import PPCController, neighbourhood_error, neighbourhood_rate


class BaselineController:
    """Common state of a baseline: e (eq. 3), rho and xi = e / rho of the scenario's envelope, tau, u and
    theta_hat, all (N, ...) across agents."""

    name = "baseline"
    measure = PPCController.measure  # the same sensors and continuous-MRP branch as PPC

    def __init__(self, graph: Graph, envelope: Envelope, model: AttitudeModel, theta_hat0: Array, dt: float,
                 x_init: Array) -> None:
        self.graph, self.envelope, self.model, self.dt = graph, envelope, model, dt
        self.theta_hat = np.array(theta_hat0, dtype=float).reshape(graph.n, -1)
        self.x = np.array(x_init, dtype=float)  # branch reference for continuous MRPs
        n = graph.n
        self.e, self.xi, self.rho, self.tau, self.u = (np.zeros((n, 3)) for _ in range(5))
        self.a0 = graph.a0.copy()

    def yardstick(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array,
                  x0_dot: Array) -> tuple[Array, Array]:
        """Eq. (3) e_i and its rate from own and received states; records rho(t) and xi = e / rho."""
        e = neighbourhood_error(x, rec, self.graph, x0, self.a0)
        e_dot = neighbourhood_rate(x_dot, rec, self.graph, x0_dot, self.a0)
        self.e, self.rho = e, self.envelope.rho(t)
        self.xi = e / self.rho
        return e, e_dot

    def body_torque(self, x: Array, tau: Array) -> Array:
        """u = Z^T tau (tau = Z^-T u of eq. 20): the body torque the actuators apply."""
        self.tau = tau
        self.u = np.einsum("nji,nj->ni", Z(x), tau)
        return self.u
