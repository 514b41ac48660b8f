"""The referee: the testbed's own yardstick of eq. (3), computed from the physics' true state at every
control instant, the same for every controller and both loop paths.

A controller sees its sensors, its inbox and the leader where it has access, and may report what it
believes (its own e, rho, xi); the referee reads the engine's true attitudes and rates, the scenario's
graph as written (weights a_ij and a_i0, formation offsets: a link that is down or late does not change
the task) and the true leader, with the scenario's envelope rho(t). Every figure that ranks a controller
(``max_abs_xi``, ``first_violation_time``, ``envelope_violated``, the logged e, rho, xi) is the
referee's; what the controller reports is logged beside it and compared (``max_xi_disagreement``).

All of it lives in one float64 buffer ``R`` (integers in an int64 view of its head), so the native
period reaches it through one address and calls the same compiled functions the Python path calls. It is
written in P, the width of x: ``judge_state`` judges any kind of agent on its true x and x_dot, ``judge`` is
the spacecraft's, which first reads the MRP and its rate from the engine's quaternions and body rates.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.envelope import Envelope, envelope_rho
from ..maths.formation import neighbourhood_error_into
from ..maths.graph import Graph
from ..maths.kernels import JIT, Layout, flat, grid
from .sensors import sense_into

# The referee's running figures: max |xi|, the first instant outside (-1: none), the largest
# |reported xi - true xi| (-1: the controller reported no xi).
F_MAX_XI, F_FIRST_OUTSIDE, F_DISAGREEMENT = range(3)
FIGURES = ("max_abs_xi", "first_outside", "max_xi_disagreement")
# The referee's buffer R. Header: agents, edges, whether it reads the truth itself. Regions, sized by
# RefereeDims (agents n, edges ne):
REFEREE = Layout("Ref", ("n", "ne", "sense", "p"), {
    "src": lambda d: d.ne,  # (int64) the source agent of each edge
    "ptr": lambda d: d.n + 1,  # (int64) each agent's first in-edge
    "offsets": lambda d: d.p * d.ne,  # the formation offsets c_ij (E, P)
    "a0": lambda d: d.n,  # the leader weights a_i0
    "offsets0": lambda d: d.p * d.n,  # the offsets to the leader (N, P)
    "span": lambda d: d.p * d.n,  # rho0 - rho_inf per entry (N, P)
    "envelope": lambda d: 2,  # rho_inf, decay
    "x": lambda d: d.p * d.n,  # the truth's x (N, P); a spacecraft's MRP is its branch reference
    "x_dot": lambda d: d.p * d.n,
    "omega_B": lambda d: d.p * d.n,  # a spacecraft's body rate (N, 3)
    "nb_x": lambda d: d.p * d.ne,  # the neighbours' rows per edge (E, P)
    "nb_x_dot": lambda d: d.p * d.ne,
    "x0": lambda d: d.p * d.n,  # the true leader's rows per agent (N, P)
    "x0_dot": lambda d: d.p * d.n,
    "ones": lambda d: d.ne,  # the graph's weights as written
    "e": lambda d: d.p * d.n,  # eq. (3) e_i and its rate (N, P)
    "e_dot": lambda d: d.p * d.n,
    "rho": lambda d: d.p * d.n,
    "xi": lambda d: d.p * d.n,
    "figures": lambda d: len(FIGURES),  # the running FIGURES
})
Ref = REFEREE.index
E_RHO_INF, E_DECAY = range(2)  # the envelope's scalars


def truth_widths(p: int = 3) -> dict[str, int]:
    """The referee's series per agent, in the order of its log row: e, rho, xi, P each."""
    return {"e": p, "rho": p, "xi": p}


TRUTH = truth_widths(3)  # a spacecraft's
TW = sum(TRUTH.values())


class RefereeDims(NamedTuple):
    """The sizes the referee's buffer is laid out for: agents, edges and the width of x."""

    n: int
    ne: int
    p: int = 3


_envelope_rho = numba.njit(inline="always", **JIT)(envelope_rho)  # the same function, for scalars


class Referee:
    """The yardstick of one run: the graph, the envelope and the truth's first x (a spacecraft's MRP branch), in
    the buffer ``R``; P is the width of x_init."""

    def __init__(self, graph: Graph, envelope: Envelope, x_init: Array, sense: bool = True) -> None:
        """``sense``: the referee reads the true attitudes itself (``judge``); without it (no impairment between
        the truth and the sensors) it takes the sensors' reading, which is then the truth bit for bit."""
        n, ne, p = graph.n, len(graph.src), np.shape(x_init)[-1]
        R = self.R = REFEREE.allocate(RefereeDims(n, ne, p))
        h = R.view(np.int64)
        h[Ref.n], h[Ref.ne], h[Ref.sense], h[Ref.p] = n, ne, int(sense), p
        view = partial(REFEREE.view, R)
        REFEREE.view(h, "src", ne)[:] = graph.src
        REFEREE.view(h, "ptr", n + 1)[:] = graph.ptr
        view("offsets", (ne, p))[:] = graph.offsets
        view("a0", n)[:] = graph.a0
        view("offsets0", (n, p))[:] = graph.offsets0
        view("span", (n, p))[:] = envelope.rho0 - envelope.rho_inf
        view("envelope", 2)[:] = envelope.rho_inf, envelope.decay
        view("x", (n, p))[:] = x_init  # the truth's first MRP branch reference
        view("ones", ne)[:] = 1.0
        view("figures", len(FIGURES))[:] = 0.0, -1.0, -1.0

    def xi(self) -> Array:
        """This instant's xi = e / rho (N, P), as last judged (a view into R)."""
        h = self.R.view(np.int64)
        return REFEREE.view(self.R, "xi", (int(h[Ref.n]), int(h[Ref.p])))

    def figures(self) -> dict[str, float | None]:
        """The running figures (FIGURES names; None where nothing was judged or reported)."""
        fig = REFEREE.view(self.R, "figures", len(FIGURES))
        return {"max_abs_xi": float(fig[F_MAX_XI]),
                "first_outside": float(fig[F_FIRST_OUTSIDE]) if fig[F_FIRST_OUTSIDE] >= 0 else None,
                "max_xi_disagreement": float(fig[F_DISAGREEMENT]) if fig[F_DISAGREEMENT] >= 0 else None}


@numba.njit(**JIT)
def judge(R: Array, quat: Array, omega: Array, x_sensed: Array, x_dot_sensed: Array, lead: Array, t: float) -> None:
    """The spacecraft's judgement (``judge_state``) on the true attitudes (quat (N, 4) wxyz, as an MRP on the
    continuous branch) and rates (omega (N, 3)). A referee built without ``sense`` takes the MRP and its rate
    from the sensors' noiseless reading of this instant (x_sensed, x_dot_sensed) instead of reading them
    again."""
    h = R.view(np.int64)
    n = h[Ref.n]
    if h[Ref.sense] != 0:
        x, x_dot, w = grid(R, Ref.x, n, 3), grid(R, Ref.x_dot, n, 3), grid(R, Ref.omega_B, n, 3)
        sense_into(quat, omega, x, x, False, x, x_dot, w)  # the sensor block without its noise: the truth
    else:
        x, x_dot = x_sensed, x_dot_sensed
    judge_state(R, x, x_dot, lead, t)


@numba.njit(**JIT)
def judge_state(R: Array, x: Array, x_dot: Array, lead: Array, t: float) -> None:
    """Eq. (3) e_i on the true x and x_dot (N, P) with the scenario's graph and the true leader (lead: x0 (P),
    x0_dot (P), ...), rho(t) of the scenario's envelope and xi = e / rho; updates the running max |xi| and the
    first instant outside (some |xi_ij| >= 1, NaN included). The spacecraft's width P = 3 is compiled as a
    constant (its loops unrolled)."""
    p = R.view(np.int64)[Ref.p]
    if p == 3:
        _judge(R, x, x_dot, lead, t, 3)
    else:
        _judge(R, x, x_dot, lead, t, p)


@numba.njit(inline="always", **JIT)
def _judge(R: Array, x: Array, x_dot: Array, lead: Array, t: float, p: int) -> None:
    """``judge_state`` for x of width p."""
    h = R.view(np.int64)
    n, ne = h[Ref.n], h[Ref.ne]
    src = h[h[Ref.src]:h[Ref.src] + ne]
    nb_x, nb_x_dot = grid(R, Ref.nb_x, ne, p), grid(R, Ref.nb_x_dot, ne, p)
    x0, x0_dot = grid(R, Ref.x0, n, p), grid(R, Ref.x0_dot, n, p)
    for k in range(ne):
        for c in range(p):
            nb_x[k, c], nb_x_dot[k, c] = x[src[k], c], x_dot[src[k], c]
    for i in range(n):
        for c in range(p):
            x0[i, c], x0_dot[i, c] = lead[c], lead[p + c]
    e, e_dot = grid(R, Ref.e, n, p), grid(R, Ref.e_dot, n, p)
    neighbourhood_error_into(x, x_dot, nb_x, nb_x_dot, flat(R, Ref.ones, ne), h[h[Ref.ptr]:h[Ref.ptr] + n + 1],
                             grid(R, Ref.offsets, ne, p), flat(R, Ref.a0, n), grid(R, Ref.offsets0, n, p), x0, x0_dot,
                             e, e_dot)
    span, rho, xi = grid(R, Ref.span, n, p), grid(R, Ref.rho, n, p), grid(R, Ref.xi, n, p)
    env, fig = flat(R, Ref.envelope, 2), flat(R, Ref.figures, len(FIGURES))
    rho_inf, f = env[E_RHO_INF], math.exp(-env[E_DECAY] * t)
    inside, top = True, 0.0
    for i in range(n):
        for c in range(p):
            r = _envelope_rho(span[i, c], rho_inf, f)
            rho[i, c], xi[i, c] = r, e[i, c] / r
            mag = abs(xi[i, c])
            if not mag < 1.0:
                inside = False
            if mag > top:  # NaN counts as outside, not in the max (as the effort figures do)
                top = mag
    fig[F_MAX_XI] = max(fig[F_MAX_XI], top)
    if not inside and fig[F_FIRST_OUTSIDE] < 0.0:
        fig[F_FIRST_OUTSIDE] = t


@numba.njit(**JIT)
def compare_reported(R: Array, reported_xi: Array) -> None:
    """The largest |reported xi - true xi| so far, over the entries the controller reported (finite). The
    spacecraft's width P = 3 is compiled as a constant."""
    p = R.view(np.int64)[Ref.p]
    if p == 3:
        _compare(R, reported_xi, 3)
    else:
        _compare(R, reported_xi, p)


@numba.njit(inline="always", **JIT)
def _compare(R: Array, reported_xi: Array, p: int) -> None:
    """``compare_reported`` for x of width p."""
    n = R.view(np.int64)[Ref.n]
    xi, fig = grid(R, Ref.xi, n, p), flat(R, Ref.figures, len(FIGURES))
    for i in range(n):
        for c in range(p):
            r = reported_xi[i, c]
            if abs(r) < math.inf:
                gap = abs(r - xi[i, c])
                if not gap <= fig[F_DISAGREEMENT]:  # NaN truth: the gap is unbounded
                    fig[F_DISAGREEMENT] = gap if gap == gap else math.inf


@numba.njit(**JIT)
def truth_row_into(R: Array, out: Array) -> None:
    """This instant's e, rho, xi into a log row out (N, 3 P)."""
    h = R.view(np.int64)
    n, p = h[Ref.n], h[Ref.p]
    e, rho, xi = grid(R, Ref.e, n, p), grid(R, Ref.rho, n, p), grid(R, Ref.xi, n, p)
    for i in range(n):
        for c in range(p):
            out[i, c], out[i, p + c], out[i, 2 * p + c] = e[i, c], rho[i, c], xi[i, c]
