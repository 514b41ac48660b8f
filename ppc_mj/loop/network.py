"""The network block: links that deliver each agent's broadcast to the agents that listen to it, a whole
number of control periods late, with per-edge weights (0 while a link is down). Edge k carries agent
``src[k]``'s broadcast to ``dst[k]``. A link that is down delivers nothing: its inbox row keeps the last
value delivered before the loss (zeros if none was) and its age, in control periods since that delivery,
grows (inf for a row never delivered). One compiled implementation for every controller and both paths."""

from __future__ import annotations

from collections.abc import Mapping

import numba
import numpy as np

from ..controllers.base import Inbox, read_only
from ..errors import ControllerError
from ..maths.attitude import Array
from ..maths.graph import Graph
from ..maths.kernels import JIT


@numba.njit(**JIT)
def deliver_into(history: Array, count: int, sent: Array, src: Array, weight: Array, inbox: Array,
                 age: Array) -> None:
    """Store period ``count``'s broadcast rows ``sent`` (N, W) in the ring ``history`` (D + 1, N, W) and
    gather, per edge that is up (weight != 0), the one sent D periods ago (the oldest until that many exist)
    into ``inbox`` (E, W), its ``age`` (E,) 0; a down edge's row stays as it was and its age grows by one."""
    slots, n, w = history.shape
    new, old = count % slots, max(0, count - (slots - 1)) % slots
    for i in range(n):  # element loops: a period copies a few hundred numbers, and slice assignment costs more
        for c in range(w):
            history[new, i, c] = sent[i, c]
    for k in range(src.shape[0]):
        if weight[k] == 0.0:
            age[k] += 1.0
            continue
        age[k] = 0.0
        for c in range(w):
            inbox[k, c] = history[old, src[k], c]


class Network:
    """The links of one formation: a ring of past broadcasts per exchange round."""

    def __init__(self, graph: Graph, delay: int = 0, name: str = "controller") -> None:
        self.graph, self.delay, self.name = graph, delay, name
        self.ones = read_only(np.ones(len(graph.src)))
        self._rings: dict[int, tuple[list[str], list[int], Array, Array, Array]] = {}
        self._count: dict[int, int] = {}
        self._sent: dict[int, Array] = {}  # each round's last broadcast rows (N, W)

    def exchange(self, round: int, sent: Mapping[str, Array], weight: Array | None, inbox: Inbox) -> Inbox:
        """Deliver round ``round``'s broadcasts over links of weights ``weight`` (None: all up); returns
        ``inbox`` (whose weights the caller hands out) with the delivered fields added, as the controller's
        own read-only copies, and their ages."""
        rows = list(self.rows(round, sent).values())
        if round not in self._rings:
            widths, ne = [r.shape[1] for r in rows], len(self.graph.src)
            history = np.zeros((self.delay + 1, self.graph.n, sum(widths)))
            self._rings[round] = (list(sent), widths, history, np.zeros((ne, sum(widths))), np.full(ne, np.inf))
            self._count[round] = 0
        names, widths, history, received, age = self._rings[round]
        if list(sent) != names or [r.shape[1] for r in rows] != widths:
            raise ControllerError(f"controller.type '{self.name}': broadcast round {round} sent "
                                  f"{ {k: list(r.shape) for k, r in zip(sent, rows, strict=True)} } after "
                                  f"{ {k: [self.graph.n, w] for k, w in zip(names, widths, strict=True)} }; an agent "
                                  "sends the same fields, of the same widths, every period")
        w_now = self.ones if weight is None else weight
        self._sent[round] = np.concatenate(rows, axis=1)
        deliver_into(history, self._count[round], self._sent[round], self.graph.src, w_now, received, age)
        self._count[round] += 1
        fields, c = dict(inbox.fields), 0
        for name, w in zip(names, widths, strict=True):
            fields[name] = read_only(received[:, c:c + w])
            c += w
        return Inbox(inbox.weight, fields, read_only(age))

    def nonfinite_senders(self) -> list[tuple[int, str]]:
        """The agents whose broadcast of the last exchange was not finite, each with the first such key (in
        round order): what a receiver's non-finite command is to be blamed on."""
        out: dict[int, str] = {}
        for r, sent in sorted(self._sent.items()):
            names, widths = self._rings[r][0], self._rings[r][1]
            c = 0
            for name, w in zip(names, widths, strict=True):
                block = sent[:, c:c + w]
                for i in np.flatnonzero(~np.isfinite(block).all(axis=1)):
                    out.setdefault(int(i), f"broadcast round {r} '{name}' is {block[i][~np.isfinite(block[i])][0]}")
                c += w
        return sorted(out.items())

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
