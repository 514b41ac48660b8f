"""How fast a sampled PPC controller must run: the loop's stiffness along rho(t).

Near xi = 0 the log barrier gives v_d ~ -4 K_p e / rho^2 and the feedforward Y theta_hat makes x_dot
follow v_d almost at once, so the error dynamics are e_dot ~ -Lambda(t) e with
Lambda = 4 K_p kappa (L + A0) diag(1/rho^2) and kappa = lambda_max(J^-1 J_hat). A torque computed every
dt and held (zero-order hold) advances e by explicit Euler, e_{k+1} = (I - dt Lambda) e_k, which is stable
iff |1 - dt lambda| < 1 for every eigenvalue lambda of Lambda, i.e. dt < 2 Re(lambda) / |lambda|^2. For a
real lambda this is dt lambda < 2; a directed graph has complex eigenvalues, for which the modulus rule
dt |lambda| < 2 (``criterion="modulus"``, kept for comparison) is optimistic. This module predicts when
the exact condition fails.

What the prediction assumes:

* kappa: the gradient law has no projection, so theta_hat can go anywhere; the prediction assumes the
  estimates stay between their initial values and the truth, and uses the larger of kappa(theta_hat(0))
  and kappa(theta) = 1 (``Feasibility.kappa_range``). Large initial torques (tight rho(0)) can carry
  theta_hat outside that range.
* xi = 0: the barrier's local gain grows with |xi| by g(xi) = (1 + xi eps) / (1 - xi^2)^2,
  eps = ln((1 + xi) / (1 - xi)) (x1.28 at |xi| = 0.25, x2.75 at 0.5, x12.9 at 0.75), so errors near the
  envelope lose stability earlier. ``Feasibility.xi_margin`` says for which |xi| a feasible prediction
  still holds, ``predicted_failure_time_xi`` when the loop fails if every |xi| sits at XI_REFERENCE.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .attitude import Array
from .envelope import Envelope
from .graph import Graph
from .model import inertia_from_theta

STABILITY_LIMIT = 2.0  # dt * rate at which a zero-order-held explicit loop loses stability
SAFETY = 2.0  # margin on the period in the suggestions
XI_REFERENCE = 0.5  # |xi| of the pessimistic failure time
CRITERIA: tuple[str, ...] = ("exact", "modulus")


@dataclass(frozen=True)
class Feasibility:
    """Prediction for one scenario's control period (rates r with stability iff dt r < 2)."""

    control_period: float
    kappa: float  # the kappa the prediction uses: the top of kappa_range
    lambda_max_graph: float
    lambda_final: float  # rate r at the end of the run [1/s]
    required_control_rate_hz: float  # lowest rate that keeps dt * r < 2 over the whole run
    feasible: bool
    predicted_failure_time: float | None  # the exact condition |1 - dt lambda| < 1 first fails
    rho_at_failure: float | None
    suggested_control_rate_hz: float
    suggested_rho_inf: float
    suggested_kp: float
    criterion: str = "exact"  # "exact" eigenvalues, or "gershgorin" (a sufficient bound) for large N
    kappa_range: tuple[float, float] = (1.0, 1.0)  # kappa between the truth and the initial estimates
    xi_margin: float = 0.0  # largest |xi| with dt r(t) g(xi) < 2 for all t <= duration (0 if infeasible)
    predicted_failure_time_abs: float | None = None  # the old rule dt |lambda| < 2, for comparison
    predicted_failure_time_xi: float | None = None  # dt r(t) g(XI_REFERENCE) first reaches 2

    def to_dict(self) -> dict:
        """Plain dict for metrics.json."""
        return asdict(self)

    def message(self) -> str:
        """A warning for users when infeasible, or a one-line confirmation."""
        rate = 1.0 / self.control_period
        if self.feasible:
            return (f"control rate {rate:g} Hz holds: the loop needs {self.required_control_rate_hz:.3g} Hz "
                    f"at the end of the run (fastest eigenvalue {self.lambda_final:.3g} 1/s; the linear "
                    f"estimate holds for errors up to |xi| = {self.xi_margin:.2f} of the envelope)")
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


def barrier_gain(xi: Array | float) -> Array:
    """g(xi) = (1 + xi eps) / (1 - xi^2)^2: d v_d / d e of eq. (7a) relative to its xi = 0 value -4 K_p / rho^2."""
    xi = np.abs(np.asarray(xi, dtype=float))
    return (1.0 + xi * np.log((1.0 + xi) / (1.0 - xi))) / (1.0 - xi**2) ** 2


def xi_for_gain(gain: float) -> float:
    """The |xi| in [0, 1) at which barrier_gain equals ``gain`` >= 1 (g is increasing; bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):  # 2^-60: below the spacing of doubles near 1
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if barrier_gain(mid) < gain else (lo, mid)
    return lo


def sampled_rate(eig: Array, criterion: str = "exact") -> Array:
    """Per eigenvalue lambda (Re lambda > 0) the rate r with |1 - dt lambda| < 1 iff dt r < 2: r = |lambda|^2
    / Re(lambda) (exact), or r = |lambda| (the modulus rule, optimistic for complex lambda)."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    modulus = np.abs(eig)
    return modulus**2 / np.real(eig) if criterion == "exact" else modulus


EXACT_MAX_AGENTS = 64  # above this, a Gershgorin bound replaces the dense eigenvalues
_BATCH = 256  # time samples per batch of dense eigenvalue problems (bounded memory)


def closed_loop_rate(graph: Graph, envelope: Envelope, kp: float, kap: float, t: Array,
                     criterion: str = "exact") -> Array:
    """Fastest sampled_rate of Lambda(t) = 4 K_p kappa (L + A0) diag(1/rho_j(t)^2) over the coordinates j of x.

    Up to EXACT_MAX_AGENTS agents the eigenvalues are computed; for larger formations the column
    Gershgorin bound max_i (1/rho_i^2) sum_k |W_ki| (W = L + A0) is used for both criteria. It is
    sufficient for the exact one: disc i of I - dt Lambda has centre 1 - dt c_i and radius dt r_i with
    c_i >= r_i (balanced graph), so it lies in the unit disc iff dt (c_i + r_i) <= 2. It costs O(N) per
    instant instead of O(N^3)."""
    return _rates(graph, envelope, kp, kap, t, (criterion,))[0]


def _rates(graph: Graph, envelope: Envelope, kp: float, kap: float, t: Array, criteria: tuple[str, ...]) -> Array:
    """``closed_loop_rate`` for each of ``criteria`` (C, T), from one eigenvalue problem per instant and axis."""
    W = graph.L_plus_A0 if graph.n <= EXACT_MAX_AGENTS else None
    column = None if W is not None else np.bincount(graph.src, minlength=graph.n) + graph.degree + graph.a0
    out = np.zeros((len(criteria), len(t)))
    for start in range(0, len(t), _BATCH):
        part = slice(start, start + _BATCH)
        inv2 = 1.0 / envelope.rho(t[part]) ** 2  # (T, N, P)
        for axis in range(inv2.shape[-1]):
            if W is None:
                lam = np.max(inv2[:, :, axis] * column, axis=-1)
                out[:, part] = np.maximum(out[:, part], lam)
                continue
            eig = np.linalg.eigvals(W[None, :, :] * inv2[:, None, :, axis])
            for c, criterion in enumerate(criteria):
                out[c, part] = np.maximum(out[c, part], np.max(sampled_rate(eig, criterion), axis=-1))
    return 4.0 * kp * kap * out


def _first(t: Array, ratio: Array) -> float | None:
    bad = np.flatnonzero(ratio >= STABILITY_LIMIT)
    return float(t[bad[0]]) if len(bad) else None


def assess(graph: Graph, envelope: Envelope, kp: float, kap: float, control_period: float,
           duration: float, samples: int = 2000) -> Feasibility:
    """Predict whether a zero-order-held controller with this period holds the envelope until
    ``duration`` (exact condition dt < 2 Re(lambda) / |lambda|^2), and what would make it hold. ``kap`` is
    kappa(theta, theta_hat(0)); the prediction uses max(kap, 1) (see the module docstring)."""
    t = np.linspace(0.0, duration, samples)
    kappa_range = (min(kap, 1.0), max(kap, 1.0))
    kap = kappa_range[1]
    lam, lam_abs = _rates(graph, envelope, kp, kap, t, ("exact", "modulus"))
    lam_max = float(lam.max())
    rho_end = float(np.min(envelope.rho(duration)))
    fail_t = _first(t, control_period * lam)
    rho_fail = float(np.min(envelope.rho(fail_t))) if fail_t is not None else None
    worst = control_period * lam_max
    xi_margin = xi_for_gain(STABILITY_LIMIT / worst) if worst < STABILITY_LIMIT else 0.0
    dt_safe = STABILITY_LIMIT / (SAFETY * lam_max)
    # At steady state rho = rho_inf on every axis and the rate is (rate at rho = 1) / rho_inf^2, linear in
    # kp: solve for rho_inf and kp with the same criterion.
    unit = float(closed_loop_rate(graph, Envelope(np.ones_like(envelope.rho0), 1.0, 0.0), kp, kap, np.zeros(1))[0])
    rho_needed = float(np.sqrt(SAFETY * unit * control_period / STABILITY_LIMIT))
    kp_needed = STABILITY_LIMIT * rho_end**2 * kp / (SAFETY * unit * control_period)
    return Feasibility(
        control_period, kap, graph.lambda_max, float(lam[-1]), lam_max / STABILITY_LIMIT, fail_t is None, fail_t,
        rho_fail, 1.0 / dt_safe, rho_needed, kp_needed,
        criterion="exact" if graph.n <= EXACT_MAX_AGENTS else "gershgorin",
        kappa_range=kappa_range,
        xi_margin=xi_margin,
        predicted_failure_time_abs=_first(t, control_period * lam_abs),
        predicted_failure_time_xi=_first(t, control_period * lam * barrier_gain(XI_REFERENCE)),
    )
