"""Distributed first-order sliding mode on the neighbourhood error: the second baseline of the paper's
comparative study (Section 4.1), reference backend.

The paper cites it as "Yang et al. 2013"; that reference could not be identified, so this module
implements the standard structure such a controller has: a linear sliding surface with a boundary-layer
switching term (Slotine & Li, Applied Nonlinear Control, 1991, Sections 7.1-7.2), written on the
neighbourhood error e_i of eq. (3), as distributed sliding-mode consensus trackers do (e.g. Khoo, Xie &
Man 2009, IEEE/ASME Trans. Mechatronics 14(2), with a terminal rather than a linear surface):

    s_i = e_dot_i + Lambda e_i
    tau_i = Y(q_i, q_dot_i, -Lambda e_i, -Lambda e_dot_i) theta_0,i - K s_i - eta sat(s_i / phi)

theta_0 is the initial estimate, fixed (no adaptation); sat is the unit saturation, linear inside the
boundary layer |s| < phi; phi = 0 gives the sign law, whose chattering shows in the torque.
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


@dataclass(frozen=True)
class SMCGains:
    """Lambda, K, the switching gain eta and the boundary-layer width phi (0 = sign law)."""

    lam: float = 1.0
    k: float = 10.0
    eta: float = 0.5
    phi: float = 0.05


def sat(s: Array, phi: float) -> Array:
    """Boundary-layer switching function sat(s / phi) elementwise: s / phi inside |s| < phi, sign(s)
    outside; phi = 0 gives sign(s)."""
    if phi == 0.0:
        return np.sign(s)
    return np.clip(s / phi, -1.0, 1.0)


class SlidingModeController(BaselineController):
    """The sliding-mode law above for all agents at once; theta_hat stays the initial estimate."""

    name = "smc"

    def __init__(self, graph: Graph, envelope: Envelope, gains: SMCGains, model: AttitudeModel,
                 theta_hat0: Array, dt: float, x_init: Array) -> None:
        super().__init__(graph, envelope, model, theta_hat0, dt, x_init)
        self.gains = gains
        self.s = np.zeros((graph.n, 3))

    def update(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array, x0_dot: Array,
               x0_ddot: Array | None = None) -> Array:
        """One control period: body torques u (N, 3). Uses only the neighbourhood error and its rate."""
        g = self.gains
        e, e_dot = self.yardstick(t, x, x_dot, rec, x0, x0_dot)
        self.s = e_dot + g.lam * e
        Y = self.model.regressor(x, x_dot, -g.lam * e, -g.lam * e_dot)
        tau = np.einsum("nij,nj->ni", Y, self.theta_hat) - g.k * self.s - g.eta * sat(self.s, g.phi)
        return self.body_torque(x, tau)
