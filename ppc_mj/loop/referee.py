"""The referee: the testbed's own yardstick of eq. (3), computed from the physics' true state at every
control instant, the same for every controller and both loop paths.

A controller sees its sensors, its inbox and the leader where it has access, and may report what it
believes (its own e, rho, xi); the referee reads the engine's true attitudes and rates, the scenario's
graph as written (weights a_ij and a_i0, formation offsets: a link that is down or late does not change
the task) and the true leader, with the scenario's envelope rho(t). Every figure that ranks a controller
(``max_abs_xi``, ``first_violation_time``, ``envelope_violated``, the logged e, rho, xi) is the
referee's; what the controller reports is logged beside it and compared (``max_xi_disagreement``).

All of it lives in one float64 buffer ``R`` (integers in an int64 view of its head), so the native
period reaches it through one address and calls the same compiled functions the Python path calls.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..maths.attitude import Array
from ..maths.envelope import Envelope, envelope_rho
from ..maths.formation import neighbourhood_error_into
from ..maths.graph import Graph
from ..maths.kernels import JIT, region
from .sensors import sense_into

# Integer header of R: sizes and the offsets of its regions.
(H_N, H_E, H_SENSE, O_SRC, O_PTR, O_OFFSETS, O_A0, O_OFFSETS0, O_SPAN, O_ENV, O_X, O_XD, O_W, O_NBX, O_NBXD, O_X0,
 O_X0D, O_ONES, O_E, O_EDOT, O_RHO, O_XI, O_FIG) = range(23)
HEADER = 23
E_RHO_INF, E_DECAY = range(2)  # the envelope's scalars
# The referee's running figures: max |xi|, the first instant outside (-1: none), the largest
# |reported xi - true xi| (-1: the controller reported no xi).
F_MAX_XI, F_FIRST_OUTSIDE, F_DISAGREEMENT = range(3)
FIGURES = ("max_abs_xi", "first_outside", "max_xi_disagreement")
TRUTH = {"e": 3, "rho": 3, "xi": 3}  # the referee's series per agent, in the order of its log row
TW = sum(TRUTH.values())
_envelope_rho = numba.njit(inline="always", **JIT)(envelope_rho)  # the same function, for scalars


class Referee:
    """The yardstick of one run: the graph, the envelope and the truth's MRP branch, in the buffer ``R``."""

    def __init__(self, graph: Graph, envelope: Envelope, x_init: Array, sense: bool = True) -> None:
        """``sense``: the referee reads the true attitudes itself; without it (no impairment between the truth
        and the sensors) it takes the sensors' reading, which is then the truth bit for bit."""
        n, ne = graph.n, len(graph.src)
        sizes = {O_SRC: ne, O_PTR: n + 1, O_OFFSETS: 3 * ne, O_A0: n, O_OFFSETS0: 3 * n, O_SPAN: 3 * n, O_ENV: 2,
                 O_X: 3 * n, O_XD: 3 * n, O_W: 3 * n, O_NBX: 3 * ne, O_NBXD: 3 * ne, O_X0: 3 * n, O_X0D: 3 * n,
                 O_ONES: ne, O_E: 3 * n, O_EDOT: 3 * n, O_RHO: 3 * n, O_XI: 3 * n, O_FIG: len(FIGURES)}
        R = self.R = np.zeros(HEADER + sum(sizes.values()))
        h = R.view(np.int64)
        h[H_N], h[H_E], h[H_SENSE] = n, ne, int(sense)
        o = HEADER
        for slot, size in sizes.items():
            h[slot], o = o, o + size
        h[h[O_SRC]:h[O_SRC] + ne] = graph.src
        h[h[O_PTR]:h[O_PTR] + n + 1] = graph.ptr
        self._region(O_OFFSETS, (ne, 3))[:] = graph.offsets
        self._region(O_A0, (n,))[:] = graph.a0
        self._region(O_OFFSETS0, (n, 3))[:] = graph.offsets0
        self._region(O_SPAN, (n, 3))[:] = envelope.rho0 - envelope.rho_inf
        self._region(O_ENV, (2,))[:] = envelope.rho_inf, envelope.decay
        self._region(O_X, (n, 3))[:] = x_init  # the truth's first MRP branch reference
        self._region(O_ONES, (ne,))[:] = 1.0
        self._region(O_FIG, (len(FIGURES),))[:] = 0.0, -1.0, -1.0

    def _region(self, slot: int, shape: tuple[int, ...]) -> Array:
        h = self.R.view(np.int64)
        return self.R[h[slot]:h[slot] + int(np.prod(shape))].reshape(shape)

    def figures(self) -> dict[str, float | None]:
        """The running figures (FIGURES names; None where nothing was judged or reported)."""
        fig = self._region(O_FIG, (len(FIGURES),))
        return {"max_abs_xi": float(fig[F_MAX_XI]),
                "first_outside": float(fig[F_FIRST_OUTSIDE]) if fig[F_FIRST_OUTSIDE] >= 0 else None,
                "max_xi_disagreement": float(fig[F_DISAGREEMENT]) if fig[F_DISAGREEMENT] >= 0 else None}


@numba.njit(**JIT)
def judge(R: Array, quat: Array, omega: Array, x_sensed: Array, x_dot_sensed: Array, lead: Array, t: float) -> None:
    """Eq. (3) e_i on the true attitudes (quat (N, 4) wxyz, as an MRP on the continuous branch) and rates
    (omega (N, 3)) with the scenario's graph and the true leader (lead: x0, x0_dot, ...), rho(t) of the
    scenario's envelope and xi = e / rho; updates the running max |xi| and the first instant outside
    (some |xi_ij| >= 1, NaN included). A referee built without ``sense`` takes the MRP and its rate from
    the sensors' noiseless reading of this instant (x_sensed, x_dot_sensed) instead of reading them again."""
    h = R.view(np.int64)
    n, ne = h[H_N], h[H_E]
    if h[H_SENSE] != 0:
        x, x_dot, w = region(R, h[O_X], n, 3), region(R, h[O_XD], n, 3), region(R, h[O_W], n, 3)
        sense_into(quat, omega, x, x, False, x, x_dot, w)  # the sensor block without its noise: the truth
    else:
        x, x_dot = x_sensed, x_dot_sensed
    src = h[h[O_SRC]:h[O_SRC] + ne]
    nb_x, nb_x_dot = region(R, h[O_NBX], ne, 3), region(R, h[O_NBXD], ne, 3)
    x0, x0_dot = region(R, h[O_X0], n, 3), region(R, h[O_X0D], n, 3)
    for k in range(ne):
        for c in range(3):
            nb_x[k, c], nb_x_dot[k, c] = x[src[k], c], x_dot[src[k], c]
    for i in range(n):
        for c in range(3):
            x0[i, c], x0_dot[i, c] = lead[c], lead[3 + c]
    e, e_dot = region(R, h[O_E], n, 3), region(R, h[O_EDOT], n, 3)
    neighbourhood_error_into(x, x_dot, nb_x, nb_x_dot, R[h[O_ONES]:h[O_ONES] + ne], h[h[O_PTR]:h[O_PTR] + n + 1],
                             region(R, h[O_OFFSETS], ne, 3), R[h[O_A0]:h[O_A0] + n], region(R, h[O_OFFSETS0], n, 3),
                             x0, x0_dot, e, e_dot)
    span, rho, xi = region(R, h[O_SPAN], n, 3), region(R, h[O_RHO], n, 3), region(R, h[O_XI], n, 3)
    env, fig = h[O_ENV], h[O_FIG]
    rho_inf, f = R[env + E_RHO_INF], math.exp(-R[env + E_DECAY] * t)
    inside, top = True, 0.0
    for i in range(n):
        for c in range(3):
            r = _envelope_rho(span[i, c], rho_inf, f)
            rho[i, c], xi[i, c] = r, e[i, c] / r
            mag = abs(xi[i, c])
            if not mag < 1.0:
                inside = False
            if mag > top:  # NaN counts as outside, not in the max (as the effort figures do)
                top = mag
    R[fig + F_MAX_XI] = max(R[fig + F_MAX_XI], top)
    if not inside and R[fig + F_FIRST_OUTSIDE] < 0.0:
        R[fig + F_FIRST_OUTSIDE] = t


@numba.njit(**JIT)
def compare_reported(R: Array, reported_xi: Array) -> None:
    """The largest |reported xi - true xi| so far, over the entries the controller reported (finite)."""
    h = R.view(np.int64)
    n = h[H_N]
    xi, fig = region(R, h[O_XI], n, 3), h[O_FIG]
    for i in range(n):
        for c in range(3):
            r = reported_xi[i, c]
            if abs(r) < math.inf:
                gap = abs(r - xi[i, c])
                if not gap <= R[fig + F_DISAGREEMENT]:  # NaN truth: the gap is unbounded
                    R[fig + F_DISAGREEMENT] = gap if gap == gap else math.inf


@numba.njit(**JIT)
def truth_row_into(R: Array, out: Array) -> None:
    """This instant's e, rho, xi into a log row out (N, TW)."""
    h = R.view(np.int64)
    n = h[H_N]
    e, rho, xi = region(R, h[O_E], n, 3), region(R, h[O_RHO], n, 3), region(R, h[O_XI], n, 3)
    for i in range(n):
        for c in range(3):
            out[i, c], out[i, 3 + c], out[i, 6 + c] = e[i, c], rho[i, c], xi[i, c]
