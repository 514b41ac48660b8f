"""A controller with a weakness confined to a small region of a 9-dimensional box of initial conditions,
for the falsification tests (``ppc-mj falsify``).

Three agents start near the identity. Each computes, from its own initial MRP x_i(0), its squared distance
d_i^2 = |x_i(0) - p_i|^2 from a hidden attitude p_i, and broadcasts it. Agent 1, which hears agents 2 and 3,
commands a constant body torque A / (1 + D^2 / w^2) about x, D^2 = d_1^2 + d_2^2 + d_3^2 the distance of the
9-dimensional initial state from the hidden point; the others command none. Only local information is used
(its own sensors, its in-neighbours' broadcasts). The envelope (1 everywhere) is left only within
D < 0.55 w of the point, a ball of about 1e-7 of the box, and the robustness 1 - max |xi| falls smoothly
towards it from anywhere in the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppc_mj import Command, Controller

HALF_SIDE = 0.001  # the box: every component of every x_i(0) in [-HALF_SIDE, HALF_SIDE]
SPOT = np.array([[0.6, -0.5, 0.4], [-0.3, 0.7, 0.5], [0.4, 0.3, -0.6]]) * HALF_SIDE  # p_i, inside the box
WIDTH = 0.5 * HALF_SIDE
KICKER = np.array([1.0, 0.0, 0.0])  # agent 1


@dataclass(frozen=True)
class WeakGains:
    """The kick's size A [N m]."""

    kick: float = 1400.0


class WeakSpot(Controller):
    """Zero torque, but for agent 1's kick of size kick / (1 + D^2 / w^2) about body x."""

    Gains = WeakGains

    def __init__(self, setup):
        super().__init__(setup)
        self.bump = None

    def reset(self) -> None:
        self.bump = None

    def broadcast(self, round, t, meas, inbox, leader):
        if self.bump is None:  # each agent's own initial attitude
            self.bump = np.sum((meas.x - SPOT) ** 2, axis=1)
        return {"d2": self.bump[:, None]}

    def command(self, t, meas, inbox, leader):
        ptr, heard = self.setup.graph.ptr, inbox["d2"][:, 0]
        d2 = np.array([self.bump[i] + np.sum(heard[ptr[i]:ptr[i + 1]]) for i in range(len(self.bump))])
        u_B = np.zeros_like(meas.x)
        u_B[:, 0] = self.setup.gains.kick * KICKER / (1.0 + d2 / WIDTH**2)
        return Command(u_B, {})


def box(prefix: str = "spacecraft.initial_attitude.mrp") -> list[str]:
    """The nine --vary texts of the box."""
    return [f"{prefix}.{i}.{j}=uniform({-HALF_SIDE}, {HALF_SIDE})" for i in range(3) for j in range(3)]


def scenario(duration: float = 0.1) -> dict:
    """Three agents, a constant envelope of 1 and a constant leader at the identity."""
    return {
        "name": "weak_spot", "duration": duration, "timestep": 0.001, "integrator": "RK4", "control_rate": 1000,
        "log_rate": 100,
        "spacecraft": {"count": 3, "inertia": {"xx": 4.0, "yy": 3.5, "zz": 4.5, "xy": 0.5, "xz": 0.25, "yz": 0.35},
                       "initial_attitude": {"mrp": [[0.0, 0.0, 0.0] for _ in range(3)]},  # three lists, not one
                       "initial_rate": {"zeros": True}},
        "leader": {"type": "constant"},
        "graph": {"neighbors": {1: [0, 2, 3], 2: [1, 3], 3: [1, 2]}},
        # In the testbed's process: a search runs hundreds of these 0.1 s runs, and a worker process per run
        # would double their cost (the process boundary has tests of its own).
        "controller": {"type": f"{__file__}:WeakSpot", "isolation": "none",
                       "performance": {"rho0": 1.0, "rho_inf": 1.0, "decay": 0.0}},
    }


class Raising(WeakSpot):
    """Fails in its first command: an evaluation that errors (a violation of nothing)."""

    def command(self, t, meas, inbox, leader):
        raise RuntimeError("this controller always fails")


class Quitter(WeakSpot):
    """Stops its run by raising KeyboardInterrupt once t > 0.02 s: it must count as an error, not as the
    user's Ctrl-C."""

    def command(self, t, meas, inbox, leader):
        if t > 0.02:
            raise KeyboardInterrupt
        return super().command(t, meas, inbox, leader)


class Fussy(WeakSpot):
    """A gain search's controller that fails in its first command when its kick exceeds 100 N m (the
    defaults' 1400 among them): ``tune`` must keep those samples as rows that did not keep the envelope."""

    search_ranges = {"kick": (1.0, 1e4)}

    def command(self, t, meas, inbox, leader):
        if self.setup.gains.kick > 100.0:
            raise RuntimeError("this kick is too large to command")
        return super().command(t, meas, inbox, leader)
