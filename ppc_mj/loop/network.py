"""The network block: links that deliver each agent's broadcast to the agents that listen to it, a whole
number of control periods late, with per-edge weights (0 while a link is down). Edge k carries agent
``src[k]``'s broadcast to ``dst[k]``. One compiled implementation for every controller and both paths."""

from __future__ import annotations

from collections.abc import Mapping

import numba
import numpy as np

from ..controllers.base import Inbox
from ..maths.attitude import Array
from ..maths.graph import Graph
from ..maths.kernels import JIT


@numba.njit(**JIT)
def deliver_into(history: Array, count: int, sent: Array, src: Array, inbox: Array) -> None:
    """Store period ``count``'s broadcast rows ``sent`` (N, W) in the ring ``history`` (D + 1, N, W) and
    gather, per edge, the one sent D periods ago (the oldest until that many exist) into ``inbox`` (E, W)."""
    slots = history.shape[0]
    history[count % slots] = sent
    old = history[max(0, count - (slots - 1)) % slots]
    for k in range(src.shape[0]):
        inbox[k] = old[src[k]]


class Network:
    """The links of one formation: a ring of past broadcasts per exchange round."""

    def __init__(self, graph: Graph, delay: int = 0) -> None:
        self.graph, self.delay = graph, delay
        self.ones = np.ones(len(graph.src))
        self._rings: dict[int, tuple[list[str], list[int], Array, Array]] = {}
        self._count: dict[int, int] = {}

    def exchange(self, round: int, sent: Mapping[str, Array], weight: Array | None, inbox: Inbox) -> Inbox:
        """Deliver round ``round``'s broadcasts; returns ``inbox`` with the delivered fields added."""
        rows = [np.asarray(v, dtype=float).reshape(self.graph.n, -1) for v in sent.values()]
        if round not in self._rings:
            widths = [r.shape[1] for r in rows]
            history = np.zeros((self.delay + 1, self.graph.n, sum(widths)))
            self._rings[round] = (list(sent), widths, history, np.zeros((len(self.graph.src), sum(widths))))
            self._count[round] = 0
        names, widths, history, received = self._rings[round]
        if list(sent) != names or [r.shape[1] for r in rows] != widths:
            raise ValueError(f"broadcast round {round}: sent {list(sent)} after {names}; an agent sends the same "
                             "fields every period")
        deliver_into(history, self._count[round], np.concatenate(rows, axis=1), self.graph.src, received)
        self._count[round] += 1
        fields, c = dict(inbox.fields), 0
        for name, w in zip(names, widths, strict=True):
            fields[name] = received[:, c:c + w].copy()
            c += w
        return Inbox(self.ones if weight is None else weight, fields)
