"""Non-idealities of a formation, applied in the plant, sensor and link paths (never inside a
controller's maths): actuator saturation (MuJoCo ctrlrange, see ``plant``), sensor noise, link loss,
communication delay and agent failure. All are off by default.

The runner asks for the impairments of each chunk of control instants at once, so that both the
NumPy and the compiled control paths read the same arrays.
"""

from __future__ import annotations

import numpy as np

from .attitude import Array
from .graph import Graph
from .scenario import Faults, Scenario


class Impairments:
    """Per-control-instant impairments for a chunk: noise, live links and live actuators."""

    def __init__(self, faults: Faults, graph: Graph, n: int, control_period: float, seed: int) -> None:
        self.faults, self.graph, self.n, self.dt = faults, graph, n, control_period
        # A stream of its own, so switching noise on does not change the initial conditions.
        self.rng = np.random.default_rng([seed, 0x5E45])
        self.delay_controls = int(round(faults.delay / control_period))
        self._edge_index = {(int(d) + 1, int(s) + 1): k for k, (d, s) in enumerate(zip(graph.dst, graph.src,
                                                                                       strict=True))}
        self.active = bool(faults.attitude_noise or faults.rate_noise or faults.link_loss
                           or faults.agent_failure or self.delay_controls)
        self.att_noise = self.rate_noise = np.zeros((0, n, 3))
        self.edge_weight = np.ones((0, len(graph.src)))
        self.alive = np.ones((0, n))

    def chunk(self, t: Array) -> None:
        """Draw/evaluate the impairments at the control instants ``t`` of the next chunk (nothing to do
        when no fault is on: the control paths read these tables only while ``active``)."""
        if not self.active:
            return
        f, count = self.faults, len(t)
        self.att_noise = (self.rng.normal(scale=f.attitude_noise, size=(count, self.n, 3))
                          if f.attitude_noise else np.zeros((count, self.n, 3)))
        self.rate_noise = (self.rng.normal(scale=f.rate_noise, size=(count, self.n, 3))
                           if f.rate_noise else np.zeros((count, self.n, 3)))
        w = np.ones((count, len(self.graph.src)))
        for start, end, links in f.link_loss:
            down = (t >= start) & (t < end)
            for link in links:
                w[down, self._edge_index[link]] = 0.0
        self.edge_weight = w
        alive = np.ones((count, self.n))
        for agent, when in f.agent_failure:
            alive[t >= when, agent - 1] = 0.0
        self.alive = alive

    def assumption_a_during_loss(self) -> list[dict]:
        """For each link-loss window: whether Assumption A still held with those links down."""
        out = []
        for start, end, links in self.faults.link_loss:
            w = np.ones(len(self.graph.src))
            for link in links:
                w[self._edge_index[link]] = 0.0
            problem = self.graph.assumption_a_problem(w)
            out.append({"start": start, "end": end, "links": [f"{i},{j}" for i, j in links],
                        "assumption_a_holds": problem is None, "problem": problem})
        return out

    def report(self) -> dict:
        """The run's faults for metrics.json, with whether Assumption A held in each link-loss window."""
        f = self.faults
        return {"torque_limit": f.torque_limit,
                "sensor_noise": {"attitude": f.attitude_noise, "rate": f.rate_noise},
                "link_loss": self.assumption_a_during_loss(),
                "delay": f.delay, "delay_control_periods": self.delay_controls,
                "agent_failure": [{"agent": agent, "time": when} for agent, when in f.agent_failure]}


def link_loss_warnings(scn: Scenario) -> list[str]:
    """One line per link-loss window during which Assumption A fails (the guarantee does not hold)."""
    imp = Impairments(scn.faults, scn.graph, scn.n, scn.control_period, scn.seed)
    return [f"warning: faults.link_loss {w['start']:g}-{w['end']:g} s: Assumption A fails while "
            f"{', '.join(w['links'])} are down ({w['problem']})"
            for w in imp.assumption_a_during_loss() if not w["assumption_a_holds"]]
