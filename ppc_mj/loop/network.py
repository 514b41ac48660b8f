"""The network block: links that deliver each agent's broadcast to the agents that listen to it, a whole
number of control periods late, with per-edge weights (0 while a link is down). Edge k carries agent
``src[k]``'s broadcast to ``dst[k]``. One compiled implementation for every controller and both paths."""

from __future__ import annotations

from collections.abc import Mapping

import numba
import numpy as np

from ..controllers.base import Inbox
from ..errors import ControllerError
from ..maths.attitude import Array
from ..maths.graph import Graph
from ..maths.kernels import JIT


@numba.njit(**JIT)
def deliver_into(history: Array, count: int, sent: Array, src: Array, inbox: Array) -> None:
    """Store period ``count``'s broadcast rows ``sent`` (N, W) in the ring ``history`` (D + 1, N, W) and
    gather, per edge, the one sent D periods ago (the oldest until that many exist) into ``inbox`` (E, W)."""
    slots, n, w = history.shape
    new, old = count % slots, max(0, count - (slots - 1)) % slots
    for i in range(n):  # element loops: a period copies a few hundred numbers, and slice assignment costs more
        for c in range(w):
            history[new, i, c] = sent[i, c]
    for k in range(src.shape[0]):
        for c in range(w):
            inbox[k, c] = history[old, src[k], c]


class Network:
    """The links of one formation: a ring of past broadcasts per exchange round."""

    def __init__(self, graph: Graph, delay: int = 0, name: str = "controller") -> None:
        self.graph, self.delay, self.name = graph, delay, name
        self.ones = np.ones(len(graph.src))
        self._rings: dict[int, tuple[list[str], list[int], Array, Array]] = {}
        self._count: dict[int, int] = {}

    def exchange(self, round: int, sent: Mapping[str, Array], weight: Array | None, inbox: Inbox) -> Inbox:
        """Deliver round ``round``'s broadcasts; returns ``inbox`` with the delivered fields added."""
        rows = list(self.rows(round, sent).values())
        if round not in self._rings:
            widths = [r.shape[1] for r in rows]
            history = np.zeros((self.delay + 1, self.graph.n, sum(widths)))
            self._rings[round] = (list(sent), widths, history, np.zeros((len(self.graph.src), sum(widths))))
            self._count[round] = 0
        names, widths, history, received = self._rings[round]
        if list(sent) != names or [r.shape[1] for r in rows] != widths:
            raise ControllerError(f"controller.type '{self.name}': broadcast round {round} sent "
                                  f"{ {k: list(r.shape) for k, r in zip(sent, rows, strict=True)} } after "
                                  f"{ {k: [self.graph.n, w] for k, w in zip(names, widths, strict=True)} }; an agent "
                                  "sends the same fields, of the same widths, every period")
        deliver_into(history, self._count[round], np.concatenate(rows, axis=1), self.graph.src, received)
        self._count[round] += 1
        fields, c = dict(inbox.fields), 0
        for name, w in zip(names, widths, strict=True):
            fields[name] = received[:, c:c + w].copy()
            c += w
        return Inbox(self.ones if weight is None else weight, fields)

    def rows(self, round: int, sent: Mapping[str, Array]) -> dict[str, Array]:
        """A round's broadcast as (N, k) floats per key: one row per agent, else a ControllerError naming the
        key and the shape expected."""
        n, who = self.graph.n, f"controller.type '{self.name}': broadcast round {round}"
        if not isinstance(sent, Mapping):
            raise ControllerError(f"{who} returned {type(sent).__name__}, not a mapping of name -> (N, k) array")
        out = {}
        for key, value in sent.items():
            try:
                a = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ControllerError(f"{who} key '{key}' is not an array of numbers ({exc})") from None
            if a.ndim not in (1, 2) or a.shape[0] != n or a.size == 0:
                raise ControllerError(f"{who} key '{key}' has shape {list(a.shape)}, expected [{n}, k] (one row "
                                      f"per agent) or [{n}]")
            out[key] = a.reshape(n, -1)
        return out
