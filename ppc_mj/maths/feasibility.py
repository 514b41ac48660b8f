"""How fast a sampled PPC controller must run: the loop's stiffness along rho(t).

Near xi = 0 the log barrier gives v_d ~ -4 K_p e / rho^2 and the feedforward Y theta_hat makes x_dot
follow v_d almost at once, so the error dynamics are e_dot ~ -4 K_p kappa (L + A0) diag(1/rho^2) e with
kappa = lambda_max(J^-1 J_hat). A torque computed every dt and held (zero-order hold) stays stable while
dt * lambda(t) < 2, the explicit-Euler limit. This module predicts when that fails.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .attitude import Array
from .envelope import Envelope
from .graph import Graph
from .model import inertia_from_theta

STABILITY_LIMIT = 2.0  # dt * lambda at which a zero-order-held explicit loop loses stability
SAFETY = 2.0  # margin on the period in the suggestions


@dataclass(frozen=True)
class Feasibility:
    """Prediction for one scenario's control period."""

    control_period: float
    kappa: float
    lambda_max_graph: float
    lambda_final: float  # fastest closed-loop eigenvalue at the end of the run [1/s]
    required_control_rate_hz: float  # lowest rate that keeps dt * lambda < 2 over the whole run
    feasible: bool
    predicted_failure_time: float | None
    rho_at_failure: float | None
    suggested_control_rate_hz: float
    suggested_rho_inf: float
    suggested_kp: float

    def to_dict(self) -> dict:
        """Plain dict for metrics.json."""
        return asdict(self)

    def message(self) -> str:
        """A warning for users when infeasible, or a one-line confirmation."""
        rate = 1.0 / self.control_period
        if self.feasible:
            return (f"control rate {rate:g} Hz holds: the loop needs {self.required_control_rate_hz:.3g} Hz "
                    f"at the end of the run (fastest eigenvalue {self.lambda_final:.3g} 1/s)")
        return (
            f"control rate {rate:g} Hz is too low for this envelope: the sampled loop is predicted to lose "
            f"stability at t = {self.predicted_failure_time:.1f} s (rho = {self.rho_at_failure:.3g}), where "
            f"dt * lambda reaches {STABILITY_LIMIT:g}. To hold it, use control_rate >= "
            f"{self.suggested_control_rate_hz:.3g} Hz (and timestep <= its period), or rho_inf >= "
            f"{self.suggested_rho_inf:.3g}, or kp <= {self.suggested_kp:.3g}"
        )


def kappa(theta: Array, theta_hat: Array) -> float:
    """max_i lambda_max(J^-1 J_hat_i): how much the estimated inertia amplifies the feedforward."""
    J = inertia_from_theta(theta)
    Jh = inertia_from_theta(theta_hat)
    eig = np.linalg.eigvals(np.linalg.solve(J, Jh))
    return float(np.max(np.real(eig)))


EXACT_MAX_AGENTS = 64  # above this, a Gershgorin bound replaces the dense eigenvalues
_BATCH = 256  # time samples per batch of dense eigenvalue problems (bounded memory)


def closed_loop_rate(graph: Graph, envelope: Envelope, kp: float, kap: float, t: Array) -> Array:
    """Fastest eigenvalue modulus 4 K_p kappa |lambda|_max((L + A0) diag(1/rho_j(t)^2)) over axes j.

    Up to EXACT_MAX_AGENTS agents the eigenvalues are computed; for larger formations the column
    Gershgorin bound max_i (1/rho_i^2) sum_k |W_ki| (W = L + A0) is used, which over-estimates the
    rate (conservatively) and costs O(N) per instant instead of O(N^3)."""
    W = graph.L_plus_A0 if graph.n <= EXACT_MAX_AGENTS else None
    column = None if W is not None else np.bincount(graph.src, minlength=graph.n) + graph.degree + graph.a0
    out = np.zeros(len(t))
    for start in range(0, len(t), _BATCH):
        part = slice(start, start + _BATCH)
        inv2 = 1.0 / envelope.rho(t[part]) ** 2  # (T, N, 3)
        for axis in range(3):
            if W is None:
                lam = np.max(inv2[:, :, axis] * column, axis=-1)
            else:
                lam = np.max(np.abs(np.linalg.eigvals(W[None, :, :] * inv2[:, None, :, axis])), axis=-1)
            out[part] = np.maximum(out[part], lam)
    return 4.0 * kp * kap * out


def assess(graph: Graph, envelope: Envelope, kp: float, kap: float, control_period: float,
           duration: float, samples: int = 2000) -> Feasibility:
    """Predict whether a zero-order-held controller with this period holds the envelope until
    ``duration``, and what would make it hold."""
    t = np.linspace(0.0, duration, samples)
    lam = closed_loop_rate(graph, envelope, kp, kap, t)
    ratio = control_period * lam
    bad = np.flatnonzero(ratio >= STABILITY_LIMIT)
    lam_max = float(lam.max())
    lam_graph = graph.lambda_max
    rho_end = float(np.min(envelope.rho(duration)))
    fail_t = float(t[bad[0]]) if len(bad) else None
    rho_fail = float(np.min(envelope.rho(fail_t))) if fail_t is not None else None
    dt_safe = STABILITY_LIMIT / (SAFETY * lam_max)
    # At steady state lambda ~ 4 kp kappa lambda_graph / rho^2: solve for rho_inf and kp.
    rho_needed = float(np.sqrt(SAFETY * 4.0 * kp * kap * lam_graph * control_period / STABILITY_LIMIT))
    kp_needed = STABILITY_LIMIT * rho_end**2 / (SAFETY * 4.0 * kap * lam_graph * control_period)
    return Feasibility(control_period, kap, lam_graph, float(lam[-1]), lam_max / STABILITY_LIMIT,
                       fail_t is None, fail_t, rho_fail, 1.0 / dt_safe, rho_needed, kp_needed)
