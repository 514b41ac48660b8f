"""Distributed first-order sliding mode on the reference pair of the neighbourhood error: the second
baseline of the paper's comparative study (Section 4.1), reference backend.

The paper cites it as "Yang et al. 2013"; that reference could not be identified, so this module stands
in for it with the standard structure of sliding control for Lagrangian systems (Slotine & Li, Applied
Nonlinear Control, 1991, Chapter 7), distributed as consensus trackers are, through the reference pair
(q_dot_r,i, q_ddot_r,i) of ``BaselineController.received_reference`` that each agent forms from its
neighbours' references and, where it sees it, the leader:

    surface          s_i = x_dot_i - q_dot_r,i
                     (= x_dot_i - x0_dot + Lambda (x_i - x0 + c_i) at the pair's fixed point)
    equivalent ctrl  Y(x_i, x_dot_i, q_dot_r,i, q_ddot_r,i) theta_0,i = M_hat q_ddot_r,i + C_hat q_dot_r,i
    reaching law     - K s_i - eta sat(s_i / phi)
    tau_i = Y(x_i, x_dot_i, q_dot_r,i, q_ddot_r,i) theta_0,i - K s_i - eta sat(s_i / phi)

theta_0 is the initial estimate, fixed (no adaptation), so the equivalent control is the estimated one;
sat is the unit saturation, linear inside the boundary layer |s| < phi; phi = 0 gives the sign law, whose
chattering shows in the torque.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..maths.attitude import Array
from .base import GAIN, Command, Inbox, LeaderView, Measurement, register
from .baseline import BaselineController


@dataclass(frozen=True)
class SMCGains:
    """Lambda, K, the switching gain eta and the boundary-layer width phi (0 = sign law)."""

    lam: float = field(default=1.0, metadata={**GAIN, "doc": "Lambda of the reference q_dot_r of the surface"})
    k: float = field(default=10.0, metadata={**GAIN, "doc": "K, the linear feedback on s"})
    eta: float = field(default=0.5, metadata={**GAIN, "doc": "The switching gain"})
    phi: float = field(default=0.05, metadata={**GAIN, "doc": "Boundary-layer width (0: the sign law)"})


def sat(s: Array, phi: float) -> Array:
    """Boundary-layer switching function sat(s / phi) elementwise: s / phi inside |s| < phi, sign(s)
    outside; phi = 0 gives sign(s)."""
    if phi == 0.0:
        return np.sign(s)
    return np.clip(s / phi, -1.0, 1.0)


@register
class SlidingModeController(BaselineController):
    """The sliding-mode law above for all agents at once; theta_hat stays the initial estimate."""

    name = "smc"
    Gains = SMCGains
    search_ranges = {"lam": (0.1, 10.0), "k": (0.5, 50.0), "eta": (0.01, 5.0), "phi": (5e-3, 0.5)}

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, Array]:
        """Own x, x_dot and the last period's reference pair."""
        return self.broadcast_reference(meas)

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """Body torques from the reference pair on the neighbourhood error."""
        g = self.setup.gains
        y = self.yardstick(t, meas, inbox, leader)
        qr_dot, qr_ddot = self.received_reference(inbox, leader, y["e"], y["e_dot"], g.lam)
        s = meas.x_dot - qr_dot
        Y = self.setup.model.regressor(meas.x, meas.x_dot, qr_dot, qr_ddot)
        tau = np.einsum("nij,nj->ni", Y, self.theta_hat) - g.k * s - g.eta * sat(s, g.phi)
        return self.report(meas.x, tau, y, qr_dot, qr_ddot)
