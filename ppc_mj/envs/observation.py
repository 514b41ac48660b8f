"""What one agent observes: the controller interface's view of that agent and nothing more, as one flat row.

Row i is agent i's own measurement (a spacecraft's x, x_dot and gyro rate; a chain's joint angles and
rates), the inbox rows of its in-edges (padded to the largest in-degree, a mask telling real slots from
padding), the leader where the scenario grants it (else zeros and a mask of 0) and its envelope rho_i(t).
One compiled function builds every agent's row (``rows_into``): the environment calls it on the compiled
loop's buffers (a chain's environment, through ``Layout.build``, on what the loop's Python period senses),
``PolicyController`` (through ``Layout.build``) on the arguments a controller's ``command`` receives, so a
policy sees in a run exactly what it saw in training.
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

OWN = ("x", "x_dot", "omega_B")  # a spacecraft's 3 each: MRP, MRP rate, gyro rate (a chain: P, P and no gyro)
# Per in-edge slot: the neighbour's broadcast x and x_dot, the link weight a_ij (0 while down), the
# formation offset c_ij, and 1 for a real edge (0 for padding). The widths are a spacecraft's (P = 3); a
# chain's rows have the same entries with P where 3 is (``Layout.p``).
SLOT = (("x", 3), ("x_dot", 3), ("a", 1), ("c", 3), ("mask", 1))
# The leader: x0, x0_dot, x0_ddot, a_i0, c_i0, and 1 where the agent sees it.
LEADER = (("x0", 3), ("x0_dot", 3), ("x0_ddot", 3), ("a0", 1), ("c0", 3), ("mask", 1))
TAIL = (("rho", 3), ("t", 1))  # the envelope rho_i(t) per axis, and the time [s]
SLOT_WIDTH = sum(w for _, w in SLOT)
LEADER_WIDTH = sum(w for _, w in LEADER)
_envelope_rho = numba.njit(inline="always", **JIT)(envelope_rho)  # the same function, for scalars


def widths(p: int) -> tuple[tuple[tuple[str, int], ...], ...]:
    """SLOT, LEADER and TAIL with x of width ``p`` (a spacecraft's 3, a chain's number of joints)."""
    wide = lambda parts: tuple((name, p if w == 3 else w) for name, w in parts)  # noqa: E731
    return wide(SLOT), wide(LEADER), wide(TAIL)


@numba.njit(**JIT)
def rows_into(t: float, x: Array, x_dot: Array, omega_B: Array, nb_x: Array, nb_x_dot: Array, weight: Array,
              lead: Array, sees: Array, edge: Array, mask: Array, offsets: Array, a0: Array, offsets0: Array,
              span: Array, rho_inf: float, decay: float, out: Array) -> None:
    """Every agent's row into out (N, size): its measurement (x, x_dot (N, P), omega_B (N, 3), a chain's
    (N, 0)), the delivered broadcasts of its in-edges (nb_x, nb_x_dot (E, P), weight (E,)) in its slots
    (``Layout``: edge, mask, offsets), the leader (lead: x0, x0_dot, x0_ddot) where it sees it (sees (N,),
    a0, offsets0), rho_i(t) of the envelope (span = rho0 - rho_inf (N, P), rho_inf, decay) and t. Padding is
    zeros. The spacecraft's widths (3, 3) are compiled as constants (its loops unrolled)."""
    p, g = x.shape[1], omega_B.shape[1]
    if p == 3 and g == 3:
        _rows(t, x, x_dot, omega_B, nb_x, nb_x_dot, weight, lead, sees, edge, mask, offsets, a0, offsets0, span,
              rho_inf, decay, out, 3, 3)
    else:
        _rows(t, x, x_dot, omega_B, nb_x, nb_x_dot, weight, lead, sees, edge, mask, offsets, a0, offsets0, span,
              rho_inf, decay, out, p, g)


@numba.njit(inline="always", **JIT)
def _rows(t: float, x: Array, x_dot: Array, omega_B: Array, nb_x: Array, nb_x_dot: Array, weight: Array,
          lead: Array, sees: Array, edge: Array, mask: Array, offsets: Array, a0: Array, offsets0: Array,
          span: Array, rho_inf: float, decay: float, out: Array, p: int, g: int) -> None:
    """``rows_into`` for x of width p and a gyro of width g."""
    n, d = out.shape[0], edge.shape[1]
    f = math.exp(-decay * t)
    own, slot, leader = 2 * p + g, 3 * p + 2, 4 * p + 2
    lw = own + d * slot
    for i in range(n):
        row = out[i]
        for c in range(p):
            row[c], row[p + c] = x[i, c], x_dot[i, c]
        for c in range(g):
            row[2 * p + c] = omega_B[i, c]
        for s in range(d):
            o = own + s * slot
            real = mask[i, s] > 0.0
            k = edge[i, s]
            for c in range(p):
                row[o + c] = nb_x[k, c] if real else 0.0
                row[o + p + c] = nb_x_dot[k, c] if real else 0.0
                row[o + 2 * p + 1 + c] = offsets[i, s, c] if real else 0.0
            row[o + 2 * p] = weight[k] if real else 0.0
            row[o + 3 * p + 1] = 1.0 if real else 0.0
        seen = sees[i] > 0.0
        for c in range(3 * p):
            row[lw + c] = lead[c] if seen else 0.0
        row[lw + 3 * p] = a0[i] if seen else 0.0
        for c in range(p):
            row[lw + 3 * p + 1 + c] = offsets0[i, c] if seen else 0.0
            row[lw + leader + c] = _envelope_rho(span[i, c], rho_inf, f)
        row[lw + 4 * p + 1] = 1.0 if seen else 0.0
        row[lw + leader + p] = t


@dataclass(frozen=True)
class Layout:
    """Where each agent's in-edges sit in its row: edge numbers (N, D), D the largest in-degree, and a mask."""

    n: int
    slots: int  # D
    edge: Array  # (N, D) int: graph edge of each slot (0 where padded)
    mask: Array  # (N, D) float: 1 for a real edge
    offsets: Array  # (N, D, 3): c_ij per slot
    a0: Array  # (N,)
    offsets0: Array  # (N, P)
    p: int = 3  # width of x: a spacecraft's 3, a chain's number of joints
    gyro: int = 3  # width of the gyro's omega_B: a spacecraft's 3, a chain's 0

    @classmethod
    def of(cls, graph: Graph, gyro: int = 3) -> Layout:
        """The layout of ``graph``'s in-edges (CSR by receiving agent); x as wide as its formation offsets,
        ``gyro`` the width of the measurement's omega_B (a chain's 0)."""
        degree = np.diff(graph.ptr)
        d = int(degree.max()) if graph.n else 0
        col = np.arange(d)
        mask = col[None, :] < degree[:, None]
        edge = np.where(mask, graph.ptr[:-1, None] + col[None, :], 0).astype(np.int64)
        offsets = np.where(mask[..., None], graph.offsets[edge] if len(graph.src) else 0.0, 0.0)
        return cls(graph.n, d, edge, mask.astype(float), offsets, np.asarray(graph.a0, dtype=float),
                   np.asarray(graph.offsets0, dtype=float), int(np.shape(graph.offsets0)[1]), gyro)

    @property
    def size(self) -> int:
        """Length of one agent's row."""
        slot, leader, tail = (sum(w for _, w in part) for part in widths(self.p))
        return 2 * self.p + self.gyro + self.slots * slot + leader + tail

    def names(self) -> list[str]:
        """The name of every entry of a row, in order (e.g. ``in2.x_dot[1]``, ``leader.mask``)."""
        def expand(prefix: str, parts: tuple[tuple[str, int], ...]) -> list[str]:
            return [f"{prefix}{p}" if w == 1 else f"{prefix}{p}[{c}]" for p, w in parts for c in range(w)]
        slot, leader, tail = widths(self.p)
        out = expand("", tuple((name, w) for name, w in zip(OWN, (self.p, self.p, self.gyro), strict=True) if w))
        for s in range(self.slots):
            out += expand(f"in{s}.", slot)
        return out + expand("leader.", leader) + expand("", tail)

    def build(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView, envelope: Envelope) -> Array:
        """Every agent's row (N, size) from what ``command`` receives (the default broadcast's x and x_dot)."""
        sees = np.asarray(leader.sees, dtype=float)
        seen = np.flatnonzero(sees)  # every agent that sees the leader sees the same row of it
        lead = (np.concatenate([leader.x0[seen[0]], leader.x0_dot[seen[0]], leader.x0_ddot[seen[0]]]) if len(seen)
                else np.zeros(3 * self.p))
        out = np.empty((self.n, self.size))
        nb_x, nb_x_dot = (np.ascontiguousarray(inbox[k], dtype=float) for k in ("x", "x_dot"))
        rows_into(float(t), *(np.ascontiguousarray(a, dtype=float) for a in (meas.x, meas.x_dot, meas.omega_B)),
                  nb_x, nb_x_dot, np.ascontiguousarray(inbox.weight, dtype=float), lead, sees, self.edge, self.mask,
                  self.offsets, self.a0, self.offsets0, np.asarray(envelope.rho0 - envelope.rho_inf, dtype=float),
                  float(envelope.rho_inf), float(envelope.decay), out)
        return out
