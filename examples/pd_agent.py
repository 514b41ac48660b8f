"""A template for your own controller, written per agent: distributed PD-plus-consensus attitude control,
non-adaptive, local by construction.

Each agent drives its neighbourhood error e_i of eq. (3) (its attitude relative to the neighbours it hears
from, and to the leader if it sees it) to zero with a PD law in MRP coordinates,

    tau_i = -kp e_i - kd e_dot_i,        u_B,i = Z(x_i)^T tau_i.

The testbed builds one ``PDAgent`` per agent and calls each with that agent's own measurement, the inbox
rows of the edges into it and its leader view (None where the scenario grants it none): nothing it is given
holds another agent's state. Run it with

    ppc-mj run scenarios/scenario1_1khz.yaml --set controller.type=examples/pd_agent.py:PDAgent \
        --set "controller.gains={kp: 2, kd: 4}"

Copy this file, rename the class and write your law in ``command`` (see ``ppc_mj.controllers.agent`` for
the interface).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ppc_mj import AgentController, Command
from ppc_mj.controllers.base import GAIN
from ppc_mj.maths.attitude import Z


@dataclass(frozen=True)
class AgentGains:
    """The gains every agent's law uses (the scenario's controller.gains, checked against these fields)."""

    kp: float = field(default=2.0, metadata={**GAIN, "doc": "K_p on the neighbourhood error e_i"})
    kd: float = field(default=4.0, metadata={**GAIN, "doc": "K_d on its rate"})


class PDAgent(AgentController):
    """tau_i = -kp e_i - kd e_dot_i, u_B,i = Z(x_i)^T tau_i, for the one agent this instance is."""

    Gains = AgentGains
    search_ranges = {"kp": (0.1, 20.0), "kd": (0.1, 40.0)}  # log-uniform ranges for `ppc-mj tune`

    def command(self, t, meas, inbox, leader):
        gains = self.setup.gains
        # Eq. (3) from its own measurement, the x, x_dot its in-neighbours broadcast, and the leader if it sees it.
        e, e_dot = self.setup.neighbourhood_error(meas, inbox, leader)
        tau = -gains.kp * e - gains.kd * e_dot
        return Command(Z(meas.x).T @ tau, {"e": e, "tau": tau})  # tau = Z^-T u_B
