"""The distributed prescribed-performance controller of Theorem 1 (eqs. 3, 7a-7d), reference backend:
NumPy across agents, with the regressor evaluated by Pinocchio every control step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..attitude import Array, Z, quat_to_mrp
from ..envelope import Envelope
from ..errors import EnvelopeBreach
from ..graph import Graph
from ..model import AttitudeModel
from ..network import Received


@dataclass(frozen=True)
class PPCGains:
    """K_p, K_v, Gamma (scalar or one per parameter) and the consensus gain gamma of (7a)-(7d)."""

    kp: float = 1.0
    kv: float = 4.0
    Gamma: float | tuple[float, ...] = 0.06
    gamma: float = 1.0


def segment_sum(values: Array, graph: Graph) -> Array:
    """Sum edge rows into their receiving agent: out[i] = sum over edges e with dst[e] = i."""
    starts = graph.ptr[:-1]
    has = np.diff(graph.ptr) > 0
    if has.all():  # every agent has neighbours (the usual case): no masking needed
        return np.add.reduceat(values, starts, axis=0)
    out = np.zeros((graph.n,) + values.shape[1:])
    if len(values):
        out[has] = np.add.reduceat(values, starts[has], axis=0)
    return out


def neighbourhood_error(x: Array, rec: Received, graph: Graph, x0: Array, a0: Array) -> Array:
    """Eq. (3): e_i = sum_j a_ij (x_i - x_j + c_ij) over the augmented neighbour set."""
    w = rec.weight[:, None]
    edge = w * (x[graph.dst] - rec.x + graph.offsets)
    return segment_sum(edge, graph) + a0[:, None] * (x - x0 + graph.offsets0)


def neighbourhood_rate(x_dot: Array, rec: Received, graph: Graph, x0_dot: Array, a0: Array) -> Array:
    """Time derivative of eq. (3) from the neighbours' broadcast rates (offsets are constant)."""
    edge = rec.weight[:, None] * (x_dot[graph.dst] - rec.x_dot)
    return segment_sum(edge, graph) + a0[:, None] * (x_dot - x0_dot)


def reference_velocity(e: Array, e_dot: Array, rho: Array, rho_dot: Array, kp: float) -> tuple[Array, Array, Array]:
    """Eq. (7a) v_d and its analytic time derivative; returns (xi, v_d, v_d_dot)."""
    xi = e / rho
    r = 1.0 / (1.0 - xi * xi)
    eps = np.log((1.0 + xi) / (1.0 - xi))  # eq. (11)
    g = eps * r
    v_d = -2.0 * kp * g / rho
    xi_dot = (e_dot - rho_dot * xi) / rho
    g_dot = (2.0 + 2.0 * xi * eps) * r * r * xi_dot
    v_d_dot = -2.0 * kp * (g_dot / rho - g * rho_dot / (rho * rho))
    return xi, v_d, v_d_dot


class PPCController:
    """Eqs. (7a)-(7d) for all agents at once; theta_hat integrated by explicit Euler at the control
    period (the estimator's own time scale, 1/(Gamma |Y|^2), is many periods long)."""

    name = "ppc"

    def __init__(
        self,
        graph: Graph,
        envelope: Envelope,
        gains: PPCGains,
        model: AttitudeModel,
        theta_hat0: Array,
        dt: float,
        x_init: Array,
    ) -> None:
        self.graph, self.envelope, self.gains, self.model, self.dt = graph, envelope, gains, model, dt
        self.theta_hat = np.array(theta_hat0, dtype=float).reshape(graph.n, -1)
        self.Gamma = np.broadcast_to(np.asarray(gains.Gamma, dtype=float), (self.theta_hat.shape[1],))
        self.x = np.array(x_init, dtype=float)  # branch reference for continuous MRPs
        self._Zx = Z(self.x)
        n = graph.n
        self.e, self.xi, self.rho, self.tau, self.u = (np.zeros((n, 3)) for _ in range(5))
        self.a0 = graph.a0.copy()

    def measure(self, quat: Array, omega: Array) -> tuple[Array, Array]:
        """Own attitude sensor (wxyz) and gyro to MRP x_i (continuous branch) and x_dot_i = Z omega."""
        self.x = quat_to_mrp(quat, reference=self.x)
        self._Zx = Z(self.x)  # update() maps the torque back with the same Z when it gets this x
        x_dot = np.einsum("nij,nj->ni", self._Zx, omega)
        return self.x, x_dot

    def update(self, t: float, x: Array, x_dot: Array, rec: Received, x0: Array, x0_dot: Array,
               x0_ddot: Array | None = None) -> Array:
        """One control period: body torques u (N, 3); advances theta_hat by one period. The leader's
        acceleration is not used by PPC (only agents with a_i0 = 1 read x0 and x0_dot)."""
        g, graph = self.gains, self.graph
        e = neighbourhood_error(x, rec, graph, x0, self.a0)
        e_dot = neighbourhood_rate(x_dot, rec, graph, x0_dot, self.a0)
        rho, rho_dot = self.envelope.rho(t), self.envelope.rho_dot(t)
        self.e, self.rho = e, rho
        xi = e / rho
        if not np.max(np.abs(xi)) < 1.0:  # NaN included
            worst = np.unravel_index(np.argmax(np.abs(xi)), e.shape)
            self.xi = xi
            raise EnvelopeBreach(t, int(worst[0]), int(worst[1]), float(xi[worst]))
        self.xi, v_d, v_d_dot = reference_velocity(e, e_dot, rho, rho_dot, g.kp)
        s = x_dot - v_d  # eq. (7b)
        Y = self.model.regressor(x, x_dot, v_d, v_d_dot)
        self.tau = np.einsum("nij,nj->ni", Y, self.theta_hat) - g.kv * s  # eq. (7c)
        consensus = segment_sum(rec.weight[:, None] * (self.theta_hat[graph.dst] - rec.theta_hat), graph)
        theta_dot = -self.Gamma * (np.einsum("nij,ni->nj", Y, s) + g.gamma * consensus)  # eq. (7d)
        self.theta_hat = self.theta_hat + self.dt * theta_dot
        Zx = self._Zx if x is self.x else Z(x)
        self.u = np.einsum("nji,nj->ni", Zx, self.tau)  # tau = Z^-T u
        return self.u
