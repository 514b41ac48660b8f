"""The distributed prescribed-performance controller of Theorem 1 (eqs. 3, 7a-7d), compiled backend.

The model terms are Pinocchio's: the body regressor is linear in an acceleration term and bilinear in two
body rates (R(omega, alpha) theta = J alpha + omega x J omega for the Christoffel C, J a + b x J w for the
corrected eq. (20)), so the tensors that ``AttitudeModel.regressor_tensors`` and
``paper_regressor_tensors`` extract from Pinocchio on basis vectors reproduce it exactly; the compiled law
contracts them as ``model.regressor_from_tensors`` does, over their nonzero terms only (``feature_terms``),
and never calls Pinocchio. Eq. (3) and
eqs. (7a)-(7d) are the shared compiled functions of ``maths.formation`` and ``ppc_law``, as in the
reference backend.

The loop runs this controller inside its own compiled control period (``loop.compiled``) through the two
kernels ``compiled_broadcast`` and ``compiled_law``; ``command`` calls the same law from Python. All state
lives in one preallocated float64 buffer laid out by ``FAST`` (integers in an int64 view): a kernel call
passes a handful of arrays and allocates nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import Any, NamedTuple

import numba
import numpy as np

from ..agents.spacecraft import body_torque_into, store_coordinate_map
from ..errors import EnvelopeBreach, ModelError
from ..maths.attitude import Array, Z_inv
from ..maths.formation import neighbourhood_error_into
from ..maths.kernels import JIT, Layout, Z_entries, Z_inv_entries, flat, grid
from ..maths.model import THETA_NAMES
from .base import DIAGNOSTICS, Command, ControllerSetup, Inbox, LeaderView, Measurement, register
from .ppc import PPCBase
from .ppc_law import envelope_velocity_into, torque_and_estimator_into

Q = len(THETA_NAMES)  # parameters per agent
BW = 6 + Q  # a broadcast: x, x_dot, theta_hat
DW = sum(DIAGNOSTICS.values())  # a diagnostics row: e, rho, xi, tau, theta_hat
RB = 3 * Q  # entries of the body regressor Rb (3, Q), row-major
TERMS = 3  # the most nonzero terms of the feature tensor in one entry of Rb (Christoffel C: three)
# Parameters: scalars, then Gamma (Q).
S_KP, S_KV, S_GAMMA, S_DT, S_DECAY, S_RHO_INF, S_BREACH_XI, S_CORIOLIS = range(8)
P_GAMMA = 8
# The law's buffer F. Header: agents, edges, and where a breach happened. Regions, sized by FastDims (agents n,
# edges ne):
FAST = Layout("Fast", ("n", "ne", "agent", "axis"), {
    "ptr": lambda d: d.n + 1,  # (int64) each agent's first in-edge
    "offsets": lambda d: 3 * d.ne,  # the formation offsets c_ij (E, 3)
    "a0": lambda d: d.n,  # the leader weights a_i0
    "offsets0": lambda d: 3 * d.n,  # the offsets to the leader (N, 3)
    "span": lambda d: 3 * d.n,  # rho0 - rho_inf (N, 3)
    "theta_hat": lambda d: d.n * Q,
    "theta_dot": lambda d: d.n * Q,
    "e": lambda d: 3 * d.n,
    "e_dot": lambda d: 3 * d.n,
    "rho": lambda d: 3 * d.n,
    "xi": lambda d: 3 * d.n,
    "v_d": lambda d: 3 * d.n,
    "v_d_dot": lambda d: 3 * d.n,
    "tau": lambda d: 3 * d.n,
    "Rb": lambda d: RB * d.n,
    "A": lambda d: 9 * d.n,  # Z(x)^-1 (N, 3, 3), the regressor's factor Y = A^T Rb
    "work": lambda d: 6,  # the law's scratch
    "term_feature": lambda d: RB * TERMS,  # (int64) the feature each term of each entry of Rb takes (RB, TERMS)
    "term_value": lambda d: RB * TERMS,  # their coefficients (RB, TERMS), zero where an entry has fewer
    "params": lambda d: P_GAMMA + Q,
})
Fast = FAST.index
# Return codes of the law.
OK, BREACH = 0, 1
# Features of the body regressor (``feature_tensor``): an acceleration term (3) and products of two body
# rates (3 x 3).
CORIOLIS_CODES = {"christoffel": 0.0, "paper": 1.0}  # params[S_CORIOLIS]


class FastDims(NamedTuple):
    """The sizes the law's buffer is laid out for: agents and edges."""

    n: int
    ne: int


def feature_tensor(L: Array, K: Array) -> Array:
    """(12, RB) matrix T with R.ravel() = f @ T, f = [alpha, u_l w_m (row-major l, m)], from the Pinocchio
    tensors R = sum_l alpha_l L[l] + sum_lm u_l w_m K[l, m]: ``regressor_tensors()`` (L, G) for the
    Christoffel C, ``paper_regressor_tensors()`` (L, K) for the corrected eq. (20)."""
    rows = [L[k].ravel() for k in range(3)] + [K[a, b].ravel() for a in range(3) for b in range(3)]
    return np.ascontiguousarray(rows, dtype=float)


def feature_terms(T: Array) -> tuple[Array, Array]:
    """The nonzero entries of the feature tensor T (12, RB) by column, features ascending, padded to TERMS:
    (feature, value), each (RB, TERMS). Most of T is zero (J enters each entry of Rb through at most three
    of its six parameters); summing a column's nonzero terms, and zeros after them, in the order of the
    dense sum gives the dense sum's floating-point result."""
    feature, value = np.zeros((T.shape[1], TERMS), dtype=np.int64), np.zeros((T.shape[1], TERMS))
    for j in range(T.shape[1]):
        k = np.flatnonzero(T[:, j])
        if len(k) > TERMS:
            raise ModelError(f"feature tensor: entry {j} of Rb has {len(k)} terms, more than the {TERMS} the "
                             "compiled law sums")
        feature[j, :len(k)], value[j, :len(k)] = k, T[k, j]
    return feature, value


# --- compiled pieces ----------------------------------------------------------------------------------
@numba.njit(inline="always", **JIT)
def _mapped(zi: tuple, q0: float, q1: float, q2: float, X0: float, X1: float, X2: float, D0: float, D1: float,
            D2: float, A0: float, A1: float, A2: float) -> tuple:
    """w = Z^-1 X and Z^-1 (A - Z_dot(q, D) w), as in model.regressor_from_tensors."""
    w0 = zi[0] * X0 + zi[1] * X1 + zi[2] * X2
    w1 = zi[3] * X0 + zi[4] * X1 + zi[5] * X2
    w2 = zi[6] * X0 + zi[7] * X1 + zi[8] * X2
    # Z_dot(q, D) w = 1/2 (-(q.D) w + D x w + D (q.w) + q (D.w))
    qD, qw, Dw = q0 * D0 + q1 * D1 + q2 * D2, q0 * w0 + q1 * w1 + q2 * w2, D0 * w0 + D1 * w1 + D2 * w2
    b0 = A0 - 0.5 * (-qD * w0 + (D1 * w2 - D2 * w1) + D0 * qw + q0 * Dw)
    b1 = A1 - 0.5 * (-qD * w1 + (D2 * w0 - D0 * w2) + D1 * qw + q1 * Dw)
    b2 = A2 - 0.5 * (-qD * w2 + (D0 * w1 - D1 * w0) + D2 * qw + q2 * Dw)
    return (w0, w1, w2, zi[0] * b0 + zi[1] * b1 + zi[2] * b2, zi[3] * b0 + zi[4] * b1 + zi[5] * b2,
            zi[6] * b0 + zi[7] * b1 + zi[8] * b2)


@numba.njit(inline="always", **JIT)
def _products(a: tuple, u: tuple, w: tuple) -> tuple:
    """Features [a, u_l w_m] (row-major l, m)."""
    return (a[0], a[1], a[2], u[0] * w[0], u[0] * w[1], u[0] * w[2], u[1] * w[0], u[1] * w[1], u[1] * w[2],
            u[2] * w[0], u[2] * w[1], u[2] * w[2])


@numba.njit(inline="always", **JIT)
def _christoffel_features(zi: tuple, q0: float, q1: float, q2: float, d0: float, d1: float, d2: float,
                          v0: float, v1: float, v2: float, a0: float, a1: float, a2: float) -> tuple:
    """Christoffel C by polarisation (model.regressor): f = (f(w+, alpha+) - f(w-, alpha-)) / 4 with
    w+- = Z^-1 (q_dot +- v), alpha+- = Z^-1 (+-2 v_dot - Z_dot(q, q_dot +- v) w+-)."""
    p = _mapped(zi, q0, q1, q2, d0 + v0, d1 + v1, d2 + v2, d0 + v0, d1 + v1, d2 + v2, 2.0 * a0, 2.0 * a1, 2.0 * a2)
    m = _mapped(zi, q0, q1, q2, d0 - v0, d1 - v1, d2 - v2, d0 - v0, d1 - v1, d2 - v2, -2.0 * a0, -2.0 * a1,
                -2.0 * a2)
    fp = _products((p[3], p[4], p[5]), (p[0], p[1], p[2]), (p[0], p[1], p[2]))
    fm = _products((m[3], m[4], m[5]), (m[0], m[1], m[2]), (m[0], m[1], m[2]))
    return (0.25 * (fp[0] - fm[0]), 0.25 * (fp[1] - fm[1]), 0.25 * (fp[2] - fm[2]), 0.25 * (fp[3] - fm[3]),
            0.25 * (fp[4] - fm[4]), 0.25 * (fp[5] - fm[5]), 0.25 * (fp[6] - fm[6]), 0.25 * (fp[7] - fm[7]),
            0.25 * (fp[8] - fm[8]), 0.25 * (fp[9] - fm[9]), 0.25 * (fp[10] - fm[10]), 0.25 * (fp[11] - fm[11]))


@numba.njit(inline="always", **JIT)
def _paper_features(zi: tuple, q0: float, q1: float, q2: float, d0: float, d1: float, d2: float,
                    v0: float, v1: float, v2: float, a0: float, a1: float, a2: float) -> tuple:
    """Corrected eq. (20): f = [a, b_l w_m] with b = Z^-1 v, a = Z^-1 (v_dot - Z_dot(q, q_dot) b),
    w = Z^-1 q_dot, so that Rb = J a + b x J w."""
    b = _mapped(zi, q0, q1, q2, v0, v1, v2, d0, d1, d2, a0, a1, a2)
    w0 = zi[0] * d0 + zi[1] * d1 + zi[2] * d2
    w1 = zi[3] * d0 + zi[4] * d1 + zi[5] * d2
    w2 = zi[6] * d0 + zi[7] * d1 + zi[8] * d2
    return _products((b[3], b[4], b[5]), (b[0], b[1], b[2]), (w0, w1, w2))


@numba.njit(**JIT)
def regressor_into(F: Array, x: Array, x_dot: Array, v: Array, v_dot: Array, Rb: Array, A: Array) -> None:
    """Property 1 (model.regressor_from_tensors): Rb (N, 3, Q) with Y(x, x_dot, v, v_dot) = Z^-T Rb, the features
    of the Christoffel C (by polarisation) or of the corrected eq. (20) contracted with the nonzero terms of
    the feature tensor in F; and the factor A = Z^-1 (N, 3, 3) it computes on the way (as
    ``agents.spacecraft.coordinate_map_into``), for the law's Y = A^T Rb."""
    h = F.view(np.int64)
    paper = F[h[Fast.params] + S_CORIOLIS] != 0.0
    feature, value = flat(h, Fast.term_feature, RB * TERMS), flat(F, Fast.term_value, RB * TERMS)
    for i in range(x.shape[0]):
        q0, q1, q2 = x[i, 0], x[i, 1], x[i, 2]
        d0, d1, d2, v0, v1, v2 = x_dot[i, 0], x_dot[i, 1], x_dot[i, 2], v[i, 0], v[i, 1], v[i, 2]
        a0, a1, a2 = v_dot[i, 0], v_dot[i, 1], v_dot[i, 2]
        zi = Z_inv_entries(Z_entries(q0, q1, q2), q0, q1, q2)
        store_coordinate_map(zi, A, i)
        if paper:
            g = _paper_features(zi, q0, q1, q2, d0, d1, d2, v0, v1, v2, a0, a1, a2)
        else:
            g = _christoffel_features(zi, q0, q1, q2, d0, d1, d2, v0, v1, v2, a0, a1, a2)
        o = 0
        for r in range(3):
            for m in range(Q):  # TERMS = 3 terms, unrolled
                Rb[i, r, m] = (0.0 + g[feature[o]] * value[o] + g[feature[o + 1]] * value[o + 1]
                               + g[feature[o + 2]] * value[o + 2])
                o += TERMS


@numba.njit(**JIT)
def compiled_broadcast(F: Array, x: Array, x_dot: Array, out: Array) -> None:
    """Each agent's broadcast row [x, x_dot, theta_hat] (N, BW)."""
    n = F.view(np.int64)[Fast.n]
    th = grid(F, Fast.theta_hat, n, Q)
    for i in range(n):
        for c in range(3):
            out[i, c], out[i, 3 + c] = x[i, c], x_dot[i, c]
        for m in range(Q):
            out[i, 6 + m] = th[i, m]


@numba.njit(**JIT)
def compiled_law(F: Array, x: Array, x_dot: Array, inbox: Array, weight: Array, x0: Array, x0_dot: Array, t: float,
                 u_B: Array, diag: Array) -> int:
    """Eqs. (3), (7a)-(7d) for all agents: body torques into u_B, [e, rho, xi, tau, theta_hat] into diag;
    advances theta_hat one period. Returns BREACH (agent, axis and xi in F) or OK."""
    h = F.view(np.int64)
    n, ne = h[Fast.n], h[Fast.ne]
    params = flat(F, Fast.params, P_GAMMA + Q)
    ptr = flat(h, Fast.ptr, n + 1)
    e, e_dot = grid(F, Fast.e, n, 3), grid(F, Fast.e_dot, n, 3)
    rho, xi = grid(F, Fast.rho, n, 3), grid(F, Fast.xi, n, 3)
    v_d, v_d_dot, tau = grid(F, Fast.v_d, n, 3), grid(F, Fast.v_d_dot, n, 3), grid(F, Fast.tau, n, 3)
    neighbourhood_error_into(x, x_dot, inbox[:, 0:3], inbox[:, 3:6], weight, ptr, grid(F, Fast.offsets, ne, 3),
                             flat(F, Fast.a0, n), grid(F, Fast.offsets0, n, 3), x0, x0_dot, e, e_dot)
    worst, xi_worst, _ = envelope_velocity_into(e, e_dot, grid(F, Fast.span, n, 3), params[S_RHO_INF],
                                                params[S_DECAY], t, params[S_KP], rho, xi, v_d, v_d_dot)
    for i in range(n):
        for c in range(3):
            diag[i, c], diag[i, 3 + c], diag[i, 6 + c] = e[i, c], rho[i, c], xi[i, c]
    if not abs(xi_worst) < 1.0:
        h[Fast.agent], h[Fast.axis], params[S_BREACH_XI] = worst // 3, worst % 3, xi_worst
        return BREACH
    Rb = flat(F, Fast.Rb, n * RB).reshape((n, 3, Q))
    A = flat(F, Fast.A, 9 * n).reshape((n, 3, 3))
    regressor_into(F, x, x_dot, v_d, v_d_dot, Rb, A)
    th = grid(F, Fast.theta_hat, n, Q)
    torque_and_estimator_into(Rb, A, x_dot, v_d, th, inbox[:, 6:6 + Q], weight, ptr, params[S_KV], params[S_GAMMA],
                              params[P_GAMMA:], params[S_DT], tau, grid(F, Fast.theta_dot, n, Q), flat(F, Fast.work, 6))
    body_torque_into(x, tau, u_B)
    for i in range(n):
        for c in range(3):
            diag[i, 9 + c] = tau[i, c]
        for m in range(Q):
            diag[i, 12 + m] = th[i, m]
    return OK


@register
class FastPPCController(PPCBase):
    """Eqs. (7a)-(7d) for all agents in compiled code; the same results as PPCController to round-off.

    ``theta_hat`` is a live view of the kernel state: it changes in place at every control period."""

    backend = "fast"
    preferred = True
    broadcast_width = BW
    kinds = ("spacecraft",)  # its regressor is compiled from the attitude model's tensors
    kinds_note = " (its regressor is compiled from the attitude model's tensors; a chain's is Pinocchio's)"

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        graph, env, g = setup.graph, setup.envelope, setup.gains
        n, ne = graph.n, len(graph.src)
        if self.theta_hat.shape[1] != Q:
            raise ValueError(f"theta_hat0: expected {Q} parameters {THETA_NAMES} per agent, "
                             f"got {self.theta_hat.shape[1]}")
        model = setup.model
        feature, value = feature_terms(feature_tensor(*(model.paper_regressor_tensors() if self.coriolis == "paper"
                                                       else model.regressor_tensors())))
        F = self.F = FAST.allocate(FastDims(n, ne))
        h = F.view(np.int64)
        h[Fast.n], h[Fast.ne] = n, ne
        view = partial(FAST.view, F)
        FAST.view(h, "ptr", n + 1)[:] = graph.ptr
        FAST.view(h, "term_feature", feature.shape)[:] = feature
        view("term_value", value.shape)[:] = value
        view("offsets", (ne, 3))[:] = graph.offsets
        view("a0", n)[:] = graph.a0
        view("offsets0", (n, 3))[:] = graph.offsets0
        view("span", (n, 3))[:] = env.rho0 - env.rho_inf
        view("theta_hat", (n, Q))[:] = self.theta_hat
        self.theta_hat = view("theta_hat", (n, Q))
        self.theta_dot = view("theta_dot", (n, Q))
        self.params = P = view("params", P_GAMMA + Q)
        P[[S_KP, S_KV, S_GAMMA, S_DT, S_DECAY, S_RHO_INF]] = (g.kp, g.kv, g.gamma, setup.control_period, env.decay,
                                                            env.rho_inf)
        P[S_CORIOLIS] = CORIOLIS_CODES[self.coriolis]
        P[P_GAMMA:] = self.Gamma
        self._u = np.zeros((n, 3))
        self._diag = np.zeros((n, DW))

    # --- the compiled hooks of loop.compiled ------------------------------------------------------------
    def kernels(self) -> tuple[Any, Any]:
        """(compiled_broadcast, compiled_law) and their state: the loop calls them inside its compiled period."""
        return compiled_broadcast, compiled_law

    def breach(self, t: float) -> EnvelopeBreach:
        """The breach the law reported at time t."""
        h = self.F.view(np.int64)
        return EnvelopeBreach(t, int(h[Fast.agent]), int(h[Fast.axis]), float(self.params[S_BREACH_XI]))

    # --- the Python interface ------------------------------------------------------------------------------
    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """One control period through the compiled law: body torques; advances theta_hat by one period."""
        nb = np.concatenate([_f64(inbox["x"]), _f64(inbox["x_dot"]), _f64(inbox["theta_hat"])], axis=1)
        code = compiled_law(self.F, _f64(meas.x), _f64(meas.x_dot), nb, _f64(inbox.weight), _f64(leader.x0),
                            _f64(leader.x0_dot), float(t), self._u, self._diag)
        if code == BREACH:
            raise self.breach(t)
        return Command(self._u.copy(), split_diagnostics(self._diag))

    def regressor(self, q: Array, q_dot: Array, v: Array, v_dot: Array) -> Array:
        """Y(q, q_dot, v, v_dot) (N, 3, Q) of Property 1 as the compiled law computes it from the tensors."""
        q, q_dot, v, v_dot = (np.atleast_2d(_f64(a)) for a in (q, q_dot, v, v_dot))
        Rb = np.zeros((len(q), 3, Q))
        regressor_into(self.F, q, q_dot, v, v_dot, Rb, np.zeros((len(q), 3, 3)))
        return np.swapaxes(Z_inv(q), -1, -2) @ Rb


def split_diagnostics(diag: Array) -> Mapping[str, Array]:
    """The named diagnostics of a (N, DW) row block, as copies."""
    out, c = {}, 0
    for name, width in DIAGNOSTICS.items():
        out[name] = diag[:, c:c + width].copy()
        c += width
    return out


def _f64(a: Any) -> Array:
    return np.ascontiguousarray(a, dtype=float)
