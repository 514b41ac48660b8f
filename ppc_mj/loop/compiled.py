"""The compiled control period: the loop's own blocks (sensors, network, actuators, effort, log row) around
a controller's compiled kernels, in one call per period from MuJoCo's control callback.

A controller that offers ``kernels()`` (today the fast PPC backend) gives two compiled functions,
``broadcast(F, x, x_dot, out)`` and ``law(F, x, x_dot, inbox, weight, x0, x0_dot, t, u_B, diag) -> code``,
and its state buffer ``F``. The blocks are the same compiled functions the Python path calls; this module
only sequences them. Loop state lives in one float64 buffer ``L`` (integers in an int64 view of its head),
so that a call passes a handful of arrays and allocates nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.kernels import JIT
from ..scenario.faults import Impairments
from .actuators import actuate_into
from .log import DW, EFFORT, Log, accumulate_into, write_row_into
from .network import deliver_into
from .sensors import sense_into

# Integer header of L: sizes, flags, counters, and offsets of its regions.
(H_N, H_E, H_BW, H_D, H_IMPAIRED, H_COUNT, O_X, O_XD, O_W, O_SEND, O_HIST, O_INBOX, O_ONES, O_LX0,
 O_LX0D, O_SEES, O_U, O_UPREV, O_DIAG, O_ACC, O_SRC, T_LEAD, T_ATT, T_RATE, T_WEIGHT, T_ALIVE) = range(26)
HEADER = 26
NE = len(EFFORT)  # then the control period and the first time outside the envelope (-1: none)
OK, BREACH, NONFINITE = 0, 1, 2  # BREACH as the laws return it


@numba.njit(**JIT)
def _v2(L: Array, o: int, rows: int, cols: int) -> Array:
    return L[o:o + rows * cols].reshape((rows, cols))


# Not cached: numba cannot write a cache index whose signatures hold dispatcher types (the controller's
# kernels) once their objects are gone; these two sequence cached functions and compile in about a second.
NOCACHE = {**JIT, "cache": False}


@numba.njit(**NOCACHE)
def period(broadcast: Any, law: Any, F: Array, L: Array, quat: Array, omega: Array, ctrl: Array, j: int,
           t: float) -> int:
    """One control period at chunk instant j: sensors, broadcast and network, the law, actuators, effort."""
    h = L.view(np.int64)
    n, ne, bw = h[H_N], h[H_E], h[H_BW]
    impaired = h[H_IMPAIRED] != 0
    x, x_dot, omega_B = _v2(L, h[O_X], n, 3), _v2(L, h[O_XD], n, 3), _v2(L, h[O_W], n, 3)
    if impaired:
        sense_into(quat, omega, _v2(L, h[T_ATT] + 3 * n * j, n, 3), _v2(L, h[T_RATE] + 3 * n * j, n, 3), True, x,
                   x_dot, omega_B)
    else:
        sense_into(quat, omega, x, x, False, x, x_dot, omega_B)
    send, inbox = _v2(L, h[O_SEND], n, bw), _v2(L, h[O_INBOX], ne, bw)
    broadcast(F, x, x_dot, send)
    c = h[H_COUNT]
    h[H_COUNT] = c + 1
    history = L[h[O_HIST]:h[O_HIST] + (h[H_D] + 1) * n * bw].reshape((h[H_D] + 1, n, bw))
    deliver_into(history, c, send, h[h[O_SRC]:h[O_SRC] + ne], inbox)
    weight = L[h[T_WEIGHT] + ne * j:h[T_WEIGHT] + ne * (j + 1)] if impaired else L[h[O_ONES]:h[O_ONES] + ne]
    # The leader's rows, for the agents that see it only.
    x0, x0_dot, sees = _v2(L, h[O_LX0], n, 3), _v2(L, h[O_LX0D], n, 3), L[h[O_SEES]:h[O_SEES] + n]
    lead = h[T_LEAD] + 9 * j
    for i in range(n):
        for k in range(3):
            x0[i, k] = L[lead + k] * sees[i]
            x0_dot[i, k] = L[lead + 3 + k] * sees[i]
    u_B, diag = _v2(L, h[O_U], n, 3), _v2(L, h[O_DIAG], n, DW)
    code = law(F, x, x_dot, inbox, weight, x0, x0_dot, t, u_B, diag)
    if code != OK:
        return code
    alive = L[h[T_ALIVE] + n * j:h[T_ALIVE] + n * (j + 1)] if impaired else L[h[O_ONES]:h[O_ONES] + n]
    if not actuate_into(u_B, alive, impaired, ctrl):
        return NONFINITE
    a = h[O_ACC]
    inside = accumulate_into(L[a:a + NE], u_B, _v2(L, h[O_UPREV], n, 3), diag[:, 6:9], L[a + NE], c == 0)
    if not inside and L[a + NE + 1] < 0.0:
        L[a + NE + 1] = t  # first control instant outside the envelope
    return OK


@numba.njit(**NOCACHE)
def period_logged(broadcast: Any, law: Any, F: Array, L: Array, quat: Array, omega: Array, ctrl: Array, j: int,
                  t: float, row: int, log_t: Array, log_x0: Array, log_quat: Array, log_omega: Array, log_diag: Array,
                  log_u: Array) -> int:
    """``period``, then the log row (true plant attitude and rates)."""
    code = period(broadcast, law, F, L, quat, omega, ctrl, j, t)
    if code != OK:
        return code
    h = L.view(np.int64)
    n = h[H_N]
    write_row_into(row, t, L[h[T_LEAD] + 9 * j:h[T_LEAD] + 9 * j + 3], quat, omega,
                   _v2(L, h[O_DIAG], n, DW), _v2(L, h[O_U], n, 3), log_t, log_x0, log_quat,
                   log_omega, log_diag, log_u)
    return OK


def _entry_point(dispatcher: Any, *args: Any) -> Callable[..., int]:
    """The compiled entry point of ``dispatcher`` for the types of ``args``. The loop's argument types
    never change, so calling it directly skips numba's per-call type dispatch."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


class CompiledPeriod:
    """The loop state of the compiled path for one run, and its step(k, j, t, log_now)."""

    def __init__(self, controller: Any, n: int, graph: Any, x_init: Array, sees: Array, dt: float,
                 imp: Impairments, quat: Array, omega: Array, ctrl: Array, log: Log) -> None:
        self.controller, self.imp, self.log = controller, imp, log
        self.broadcast, self.law = controller.kernels()
        self.F = controller.F
        bw, ne, D = controller.broadcast_width, len(graph.src), imp.delay_controls
        sizes = {O_X: 3 * n, O_XD: 3 * n, O_W: 3 * n, O_SEND: n * bw, O_HIST: (D + 1) * n * bw, O_INBOX: ne * bw,
                 O_ONES: max(n, ne), O_LX0: 3 * n, O_LX0D: 3 * n, O_SEES: n, O_U: 3 * n, O_UPREV: 3 * n,
                 O_DIAG: n * DW, O_ACC: NE + 2, O_SRC: ne}
        self.fixed = HEADER + sum(sizes.values())
        L = np.zeros(self.fixed)
        h = L.view(np.int64)
        h[[H_N, H_E, H_BW, H_D, H_IMPAIRED]] = n, ne, bw, D, int(imp.active)
        o = HEADER
        for slot, size in sizes.items():
            h[slot], o = o, o + size
        L[h[O_X]:h[O_X] + 3 * n] = np.asarray(x_init, dtype=float).ravel()  # the sensors' first branch reference
        L[h[O_ONES]:h[O_ONES] + max(n, ne)] = 1.0
        L[h[O_SEES]:h[O_SEES] + n] = sees
        L[h[O_ACC] + NE], L[h[O_ACC] + NE + 1] = dt, -1.0
        h[h[O_SRC]:h[O_SRC] + ne] = graph.src
        self.L, self._chunk = L, None
        self.quat, self.omega, self.ctrl = quat, omega, ctrl
        self._period = _entry_point(period, self.broadcast, self.law, self.F, L, quat, omega, ctrl, 0, 0.0)
        self._logged = _entry_point(period_logged, self.broadcast, self.law, self.F, L, quat, omega, ctrl, 0, 0.0, 0,
                                    *log.arrays())

    def load_chunk(self, leader: Array) -> None:
        """Copy the chunk's leader (C, 9) and impairment tables behind the fixed regions."""
        imp = self.imp
        parts = [(T_LEAD, leader)]
        if imp.active:
            parts += [(T_ATT, imp.att_noise), (T_RATE, imp.rate_noise), (T_WEIGHT, imp.edge_weight),
                      (T_ALIVE, imp.alive)]
        need = self.fixed + sum(table.size for _, table in parts)
        if len(self.L) < need:  # a chunk longer than any before: grow, keeping the loop state
            self.L = np.concatenate([self.L, np.zeros(need - len(self.L))])
            self._period = _entry_point(period, self.broadcast, self.law, self.F, self.L, self.quat, self.omega,
                                        self.ctrl, 0, 0.0)
            self._logged = _entry_point(period_logged, self.broadcast, self.law, self.F, self.L, self.quat, self.omega,
                                        self.ctrl, 0, 0.0, 0, *self.log.arrays())
        L, h, o = self.L, self.L.view(np.int64), self.fixed
        for slot, table in parts:
            h[slot] = o
            L[o:o + table.size] = table.ravel()
            o += table.size

    def step(self, j: int, t: float, log_now: bool) -> int:
        """One control period; returns OK, BREACH or NONFINITE."""
        if log_now:
            code = self._logged(self.broadcast, self.law, self.F, self.L, self.quat, self.omega, self.ctrl, j, t,
                                self.log.rows, *self.log.arrays())
            if code == OK:
                self.log.rows += 1
            return code
        return self._period(self.broadcast, self.law, self.F, self.L, self.quat, self.omega, self.ctrl, j, t)

    def effort(self) -> tuple[dict[str, float], float | None]:
        """The running figures (EFFORT names) and the first time outside the envelope (None: never)."""
        a = self.L.view(np.int64)[O_ACC]
        first = float(self.L[a + NE + 1])
        return dict(zip(EFFORT, (float(v) for v in self.L[a:a + NE]), strict=True)), (first if first >= 0 else None)

