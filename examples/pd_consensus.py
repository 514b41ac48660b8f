"""A template for your own controller: distributed PD-plus-consensus attitude control, non-adaptive.

Each agent drives its neighbourhood error e_i of eq. (3) (its attitude relative to the neighbours it
hears from, and to the leader if it sees it) to zero with a PD law in MRP coordinates,

    tau_i = -kp e_i - kd e_dot_i,        u_B,i = Z(x_i)^T tau_i,

using only its own sensors and its in-neighbours' broadcasts. Run it with

    ppc-mj run scenarios/scenario1_1khz.yaml --set controller.type=examples/pd_consensus.py:PDConsensus \
        --set "controller.gains={kp: 2, kd: 4}"

Copy this file, rename the class and write your law in ``command``: everything it may use arrives as
arguments (see ``ppc_mj.controllers.base`` for the interface).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppc_mj import Command, Controller
from ppc_mj.maths.attitude import Z
from ppc_mj.maths.formation import neighbourhood_error


@dataclass(frozen=True)
class PDGains:
    """Proportional and derivative gains on the neighbourhood error."""

    kp: float = 2.0
    kd: float = 4.0


class PDConsensus(Controller):
    """tau_i = -kp e_i - kd e_dot_i for all agents at once."""

    Gains = PDGains
    search_ranges = {"kp": (0.1, 20.0), "kd": (0.1, 40.0)}  # for `ppc-mj tune`

    def command(self, t, meas, inbox, leader):
        g = self.setup.gains
        # Eq. (3) from own measurement, the neighbours' broadcast x, x_dot (the default broadcast), the leader.
        e, e_dot = neighbourhood_error(self.setup.graph, meas.x, meas.x_dot, inbox["x"], inbox["x_dot"],
                                       inbox.weight, leader.x0, leader.x0_dot)
        tau = -g.kp * e - g.kd * e_dot
        u_B = np.einsum("nji,nj->ni", Z(meas.x), tau)  # tau = Z^-T u_B
        return Command(u_B, {"e": e, "tau": tau})
