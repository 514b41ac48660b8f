"""What each agent receives from its neighbours: the relative-state exchange of Section 3.

The controller only ever reads its neighbours' broadcasts through a ``Received`` bundle, ordered by the
graph's edges (edge e carries agent ``src[e]``'s broadcast to agent ``dst[e]``). Communication faults
(link loss, delay) live here, outside the controller's maths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .attitude import Array
from .graph import Graph


@dataclass
class Received:
    """Neighbour broadcasts as seen by the receivers, one row per edge."""

    x: Array  # (E, 3) neighbour MRP
    x_dot: Array  # (E, 3) neighbour MRP rate
    theta_hat: Array  # (E, Q) neighbour estimate
    weight: Array  # (E,) a_ij (0 while the link is down)
    s: Array | None = None  # (E, 3) neighbour velocity error, set by Network.exchange_s (second round)


class Network:
    """Links that deliver agent src[e]'s broadcast over edge e, ``delay`` control periods late (the
    oldest broadcast until that many exist), with per-edge weights (0 while a link is down)."""

    def __init__(self, graph: Graph, delay: int = 0) -> None:
        self.graph, self.delay = graph, delay
        self.weight = np.ones(len(graph.src))
        self._sent: list[tuple] = []
        self._sent_s: list[Array] = []

    def _delayed(self, queue: list, sent: tuple[Array, ...]) -> tuple[Array, ...]:
        """The broadcast sent ``delay`` periods ago (the oldest until that many exist). Only a delayed
        link keeps copies: without delay the gather by ``src`` below copies anyway."""
        if not self.delay:
            return sent
        queue.append(tuple(a.copy() for a in sent))
        if len(queue) > self.delay + 1:
            queue.pop(0)
        return queue[0]

    def exchange(self, t: float, x: Array, x_dot: Array, theta_hat: Array,
                 weight: Array | None = None) -> Received:
        """Deliver each agent's broadcast (own MRP, rate, estimate) to the agents that listen to it."""
        src = self.graph.src
        x, x_dot, theta_hat = self._delayed(self._sent, (x, x_dot, theta_hat))
        w = self.weight if weight is None else weight
        return Received(x[src], x_dot[src], theta_hat[src], w)

    def exchange_s(self, s: Array) -> Array:
        """A second round within the same control period: each agent's velocity error s_i, computed
        from its own neighbourhood error, over the same links and with the same delay; (E, 3)."""
        return self._delayed(self._sent_s, (s,))[0][self.graph.src]
