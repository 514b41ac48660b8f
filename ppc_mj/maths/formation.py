"""The neighbourhood error of eq. (3) and its rate, written once for every controller and backend.

Agents are rows of width P (x in R^P: a spacecraft's MRP, a chain's joints); the graph's edges are in CSR
order (edge k carries agent ``src[k]``'s broadcast to agent ``dst[k]``, the edges of agent i are
``ptr[i]:ptr[i + 1]``). The compiled form is called from NumPy code and from the compiled control period
alike, so both backends sum in the same order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numba
import numpy as np

from .attitude import Array
from .graph import Graph

JIT = {"cache": True, "fastmath": False, "error_model": "numpy"}


@numba.njit(inline="always", **JIT)
def _agent_error(x: Array, x_dot: Array, nb_x: Array, nb_x_dot: Array, weight: Array, ptr: Array, offsets: Array,
                 a0: Array, offsets0: Array, x0: Array, x0_dot: Array, e: Array, e_dot: Array, i: int, p: int) -> None:
    """Eq. (3) and its rate for agent i."""
    for c in range(p):
        acc = accd = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            acc += weight[k] * ((x[i, c] - nb_x[k, c]) + offsets[k, c])
            accd += weight[k] * (x_dot[i, c] - nb_x_dot[k, c])
        if a0[i] != 0.0:  # an agent without the leader has NaN rows for it
            acc += a0[i] * ((x[i, c] - x0[i, c]) + offsets0[i, c])
            accd += a0[i] * (x_dot[i, c] - x0_dot[i, c])
        e[i, c], e_dot[i, c] = acc, accd


@numba.njit(**JIT)
def neighbourhood_error_into(x: Array, x_dot: Array, nb_x: Array, nb_x_dot: Array, weight: Array, ptr: Array,
                             offsets: Array, a0: Array, offsets0: Array, x0: Array, x0_dot: Array, e: Array,
                             e_dot: Array) -> None:
    """Eq. (3) e_i = sum_j a_ij (x_i - x_j + c_ij) + a_i0 (x_i - x0 + c_i0) and its rate (offsets are
    constant), into ``e`` and ``e_dot`` (N, P); nb_* are the received rows (E, P), x0 rows (N, P), read
    only where a_i0 > 0. The spacecraft's width P = 3 is compiled as a constant (its loop unrolled)."""
    p = x.shape[1]
    for i in range(x.shape[0]):
        if p == 3:
            _agent_error(x, x_dot, nb_x, nb_x_dot, weight, ptr, offsets, a0, offsets0, x0, x0_dot, e, e_dot, i, 3)
        else:
            _agent_error(x, x_dot, nb_x, nb_x_dot, weight, ptr, offsets, a0, offsets0, x0, x0_dot, e, e_dot, i, p)


def neighbourhood_error(graph: Graph, x: Array, x_dot: Array, nb_x: Array, nb_x_dot: Array, weight: Array,
                        x0: Array, x0_dot: Array) -> tuple[Array, Array]:
    """Eq. (3) and its rate for all agents: (e, e_dot), each (N, P)."""
    p = np.shape(x)[-1]
    e, e_dot = np.empty((graph.n, p)), np.empty((graph.n, p))
    x0 = np.broadcast_to(np.asarray(x0, dtype=float), (graph.n, p))
    x0_dot = np.broadcast_to(np.asarray(x0_dot, dtype=float), (graph.n, p))
    neighbourhood_error_into(_f(x), _f(x_dot), _f(nb_x), _f(nb_x_dot), _f(weight), graph.ptr, graph.offsets,
                             graph.a0, graph.offsets0, _f(x0), _f(x0_dot), e, e_dot)
    return e, e_dot


def formation_edge_offsets(c: Array, neighbors: Mapping[int, Sequence[int]]) -> dict[tuple[int, int], list[float]]:
    """Eq. (5)'s feasible formation from per-agent offsets c (N, P): c_ij = c_i - c_j, c_i0 = c_i on every
    edge of the augmented neighbour sets (0 = leader), so the offsets sum to zero around every cycle.
    Agent numbers outside 0..N are left out: building the graph refuses them, naming the key."""
    n = len(c)
    return {(i, j): (c[i - 1] - (0.0 if j == 0 else c[j - 1])).tolist()
            for i, js in neighbors.items() if 1 <= i <= n for j in js if 0 <= j <= n}


def target_attitude(x0: Array, c: Array) -> Array:
    """Where eq. (5)'s formation puts agent i (delta_i = x_i - x0 + c_i = 0): x0 - c_i, (..., N, P) from the
    leader's x0 (..., P) and c (N, P)."""
    return np.asarray(x0, dtype=float)[..., None, :] - np.asarray(c, dtype=float)


def segment_sum(values: Array, graph: Graph) -> Array:
    """Sum edge rows into their receiving agent: out[i] = sum over edges k with dst[k] = i."""
    starts = graph.ptr[:-1]
    has = np.diff(graph.ptr) > 0
    if has.all():  # every agent has neighbours (the usual case): no masking needed
        return np.add.reduceat(values, starts, axis=0)
    out = np.zeros((graph.n,) + values.shape[1:])
    if len(values):
        out[has] = np.add.reduceat(values, starts[has], axis=0)
    return out


def _f(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=float)
