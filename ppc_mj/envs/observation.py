"""What one agent observes: the controller interface's view of that agent and nothing more, as one flat row.

Row i is agent i's own measurement, the inbox rows of its in-edges (padded to the largest in-degree, a
mask telling real slots from padding), the leader where the scenario grants it (else zeros and a mask of
0) and its envelope rho_i(t). One compiled function builds every agent's row (``rows_into``): the
environment calls it on the compiled loop's buffers, ``PolicyController`` (through ``Layout.build``) on the
arguments a controller's ``command`` receives, so a policy sees in a run exactly what it saw in training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..controllers.base import Inbox, LeaderView, Measurement
from ..maths.attitude import Array
from ..maths.envelope import Envelope, envelope_rho
from ..maths.graph import Graph
from ..maths.kernels import JIT

OWN = ("x", "x_dot", "omega_B")  # 3 each: MRP, MRP rate, gyro rate
# Per in-edge slot: the neighbour's broadcast x and x_dot, the link weight a_ij (0 while down), the
# formation offset c_ij, and 1 for a real edge (0 for padding).
SLOT = (("x", 3), ("x_dot", 3), ("a", 1), ("c", 3), ("mask", 1))
# The leader: x0, x0_dot, x0_ddot, a_i0, c_i0, and 1 where the agent sees it.
LEADER = (("x0", 3), ("x0_dot", 3), ("x0_ddot", 3), ("a0", 1), ("c0", 3), ("mask", 1))
TAIL = (("rho", 3), ("t", 1))  # the envelope rho_i(t) per axis, and the time [s]
SLOT_WIDTH = sum(w for _, w in SLOT)
LEADER_WIDTH = sum(w for _, w in LEADER)
OWN_WIDTH = 3 * len(OWN)
_envelope_rho = numba.njit(inline="always", **JIT)(envelope_rho)  # the same function, for scalars


@numba.njit(**JIT)
def rows_into(t: float, x: Array, x_dot: Array, omega_B: Array, nb_x: Array, nb_x_dot: Array, weight: Array,
              lead: Array, sees: Array, edge: Array, mask: Array, offsets: Array, a0: Array, offsets0: Array,
              span: Array, rho_inf: float, decay: float, out: Array) -> None:
    """Every agent's row into out (N, size): its measurement (x, x_dot, omega_B (N, 3)), the delivered
    broadcasts of its in-edges (nb_x, nb_x_dot (E, 3), weight (E,)) in its slots (``Layout``: edge, mask,
    offsets), the leader (lead: x0, x0_dot, x0_ddot) where it sees it (sees (N,), a0, offsets0), rho_i(t)
    of the envelope (span = rho0 - rho_inf (N, 3), rho_inf, decay) and t. Padding is zeros."""
    n, d = out.shape[0], edge.shape[1]
    f = math.exp(-decay * t)
    lw = OWN_WIDTH + d * SLOT_WIDTH
    for i in range(n):
        row = out[i]
        for c in range(3):
            row[c], row[3 + c], row[6 + c] = x[i, c], x_dot[i, c], omega_B[i, c]
        for s in range(d):
            o = OWN_WIDTH + s * SLOT_WIDTH
            real = mask[i, s] > 0.0
            k = edge[i, s]
            for c in range(3):
                row[o + c] = nb_x[k, c] if real else 0.0
                row[o + 3 + c] = nb_x_dot[k, c] if real else 0.0
                row[o + 7 + c] = offsets[i, s, c] if real else 0.0
            row[o + 6] = weight[k] if real else 0.0
            row[o + 10] = 1.0 if real else 0.0
        seen = sees[i] > 0.0
        for c in range(9):
            row[lw + c] = lead[c] if seen else 0.0
        row[lw + 9] = a0[i] if seen else 0.0
        for c in range(3):
            row[lw + 10 + c] = offsets0[i, c] if seen else 0.0
            row[lw + LEADER_WIDTH + c] = _envelope_rho(span[i, c], rho_inf, f)
        row[lw + 13] = 1.0 if seen else 0.0
        row[lw + LEADER_WIDTH + 3] = t


@dataclass(frozen=True)
class Layout:
    """Where each agent's in-edges sit in its row: edge numbers (N, D), D the largest in-degree, and a mask."""

    n: int
    slots: int  # D
    edge: Array  # (N, D) int: graph edge of each slot (0 where padded)
    mask: Array  # (N, D) float: 1 for a real edge
    offsets: Array  # (N, D, 3): c_ij per slot
    a0: Array  # (N,)
    offsets0: Array  # (N, 3)

    @classmethod
    def of(cls, graph: Graph) -> Layout:
        """The layout of ``graph``'s in-edges (CSR by receiving agent)."""
        degree = np.diff(graph.ptr)
        d = int(degree.max()) if graph.n else 0
        col = np.arange(d)
        mask = col[None, :] < degree[:, None]
        edge = np.where(mask, graph.ptr[:-1, None] + col[None, :], 0).astype(np.int64)
        offsets = np.where(mask[..., None], graph.offsets[edge] if len(graph.src) else 0.0, 0.0)
        return cls(graph.n, d, edge, mask.astype(float), offsets, np.asarray(graph.a0, dtype=float),
                   np.asarray(graph.offsets0, dtype=float))

    @property
    def size(self) -> int:
        """Length of one agent's row."""
        return OWN_WIDTH + self.slots * SLOT_WIDTH + LEADER_WIDTH + sum(w for _, w in TAIL)

    def names(self) -> list[str]:
        """The name of every entry of a row, in order (e.g. ``in2.x_dot[1]``, ``leader.mask``)."""
        def expand(prefix: str, parts: tuple[tuple[str, int], ...]) -> list[str]:
            return [f"{prefix}{p}" if w == 1 else f"{prefix}{p}[{c}]" for p, w in parts for c in range(w)]
        out = expand("", tuple((p, 3) for p in OWN))
        for s in range(self.slots):
            out += expand(f"in{s}.", SLOT)
        return out + expand("leader.", LEADER) + expand("", TAIL)

    def build(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView, envelope: Envelope) -> Array:
        """Every agent's row (N, size) from what ``command`` receives (the default broadcast's x and x_dot)."""
        sees = np.asarray(leader.sees, dtype=float)
        seen = np.flatnonzero(sees)  # every agent that sees the leader sees the same row of it
        lead = (np.concatenate([leader.x0[seen[0]], leader.x0_dot[seen[0]], leader.x0_ddot[seen[0]]]) if len(seen)
                else np.zeros(9))
        out = np.empty((self.n, self.size))
        nb_x, nb_x_dot = (np.ascontiguousarray(inbox[k], dtype=float) for k in ("x", "x_dot"))
        rows_into(float(t), *(np.ascontiguousarray(a, dtype=float) for a in (meas.x, meas.x_dot, meas.omega_B)),
                  nb_x, nb_x_dot, np.ascontiguousarray(inbox.weight, dtype=float), lead, sees, self.edge, self.mask,
                  self.offsets, self.a0, self.offsets0, np.asarray(envelope.rho0 - envelope.rho_inf, dtype=float),
                  float(envelope.rho_inf), float(envelope.decay), out)
        return out
