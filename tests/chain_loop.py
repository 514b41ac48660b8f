"""A minimal closed loop of N chain agents (``ppc_mj.agents.chain``) under the compiled law of eqs. (3), (7a)-(7d)
in P, without a scenario file or the runner: MuJoCo steps N arms (``physics.chains``), the law runs once per
physics step and its torque is held for the step (zero-order hold), and the referee judges the true joint
state with the graph, the offsets and the envelope as given (``loop.referee.judge_state``).

Each agent's law sees its own joint encoders (exact), its in-neighbours' broadcasts (x, x_dot, theta_hat)
and the leader where a_i0 > 0; its model is the chain's Pinocchio model with the nominal parameters
theta_hat(0), which the estimator (7d) adapts. ``tests/test_chain_loop.py`` runs it on short horizons,
``benchmarks/chain_loop.py`` on full ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ppc_mj.agents import kappa
from ppc_mj.agents.chain import ChainKind
from ppc_mj.controllers.ppc_law import envelope_velocity_into, torque_and_estimator_into
from ppc_mj.errors import EnvelopeBreach
from ppc_mj.loop.referee import Referee, judge_state
from ppc_mj.maths.envelope import Envelope, initial_rho
from ppc_mj.maths.feasibility import Feasibility, assess
from ppc_mj.maths.formation import formation_edge_offsets, neighbourhood_error, neighbourhood_error_into
from ppc_mj.maths.graph import Graph
from ppc_mj.maths.leader import MultiSine, SineTerm
from ppc_mj.physics.chains import ChainPlant

# The paper's graphs (augmented neighbour sets, 0 = leader): scenario 1 undirected, scenario 2 a directed ring.
SCENARIO1_GRAPH = {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}
SCENARIO2_GRAPH = {1: [0, 6], 2: [1], 3: [2], 4: [3], 5: [4], 6: [5]}
# Joint-space leaders: the two-link arm's shoulder swings about 0.2 rad below horizontal, its elbow about 0.6 rad,
# each with two sines; the three-joint arm's turret sweeps +-0.8 rad while shoulder and elbow swing, faster.
ARM2_LEADER = MultiSine((SineTerm((0.35, 0.3), (0.6, 0.9), (0.0, 1.0)), SineTerm((0.1, 0.15), (1.7, 1.3), (0.5, 0.0))),
                        (0.2, 0.6))
ARM3_LEADER = MultiSine((SineTerm((0.8, 0.3, 0.4), (0.9, 1.3, 1.7), (0.0, 1.0, 2.0)),
                         SineTerm((0.1, 0.1, 0.15), (2.3, 2.9, 3.1), (0.5, 0.0, 1.5))), (0.0, 0.3, 0.7))


@dataclass(frozen=True)
class ChainLoop:
    """Everything that determines a run: the arm, the graph and formation, the leader, the gains and envelope,
    the control rate, the initial state (seeded) and the estimate theta_hat(0) (the true parameters scaled by
    1 + u, |u| < spread, seeded; spread 0 gives the true ones)."""

    model: str = "arm2.xml"
    neighbors: dict[int, list[int]] = field(default_factory=lambda: dict(SCENARIO1_GRAPH))
    leader: MultiSine = ARM2_LEADER
    formation_radius: float = 0.15  # [rad] c_i on a circle in joint space
    initial_spread: float = 0.3  # [rad] |x_i(0) - (x0(0) - c_i)| per joint, at most
    duration: float = 1.0  # [s]
    control_rate: float = 5000.0  # [Hz]; also the physics rate (one step per period)
    kp: float = 0.5
    kv: float = 4.0
    Gamma: float = 0.02
    gamma: float = 1.0
    rho_inf: float = 0.05  # [rad]
    decay: float = 1.0  # [1/s]
    spread: float = 0.3  # theta_hat(0) = theta (1 + u), |u| < spread
    seed: int = 1
    record_every: int = 10  # periods between recorded rows

    @property
    def n(self) -> int:
        """Number of agents."""
        return len(self.neighbors)


@dataclass
class ChainRun:
    """What a run produced: recorded rows every ``record_every`` periods (t, the referee's true xi, the law's
    tau and theta_hat, the joint state), the referee's figures, the prediction for the rate, and the breach that
    ended it early, if any."""

    t: np.ndarray
    xi: np.ndarray  # (K, N, P) the referee's, on the true state
    tau: np.ndarray  # (K, N, P)
    theta_hat: np.ndarray  # (K, N, Q)
    x: np.ndarray  # (K, N, P)
    x_dot: np.ndarray  # (K, N, P)
    s: np.ndarray  # (K, N, P) the law's s = x_dot - v_d (7b)
    figures: dict
    feasibility: Feasibility
    theta: np.ndarray  # the true parameters
    breach: EnvelopeBreach | None
    wall_time: float

    def series(self) -> tuple[np.ndarray, ...]:
        """Every recorded series, for bitwise comparison."""
        return self.t, self.xi, self.tau, self.theta_hat, self.x, self.x_dot, self.s


def setup(cfg: ChainLoop) -> tuple:
    """The run's pieces: kind, plant, graph, envelope, the true and estimated parameters, the initial state."""
    kind = ChainKind(cfg.model)
    P, n = kind.P, cfg.n
    rng = np.random.default_rng(cfg.seed)
    c = cfg.formation_radius * np.cos(2 * np.pi * np.arange(n)[:, None] / n + np.arange(P)[None, :])
    graph = Graph.from_neighbors(cfg.neighbors, n, formation_edge_offsets(c, cfg.neighbors), p=P)
    x0, x0_dot, _ = cfg.leader.evaluate(0.0)
    x_init = x0 - c + rng.uniform(-cfg.initial_spread, cfg.initial_spread, size=(n, P))
    zero = np.zeros((n, P))
    e0, _ = neighbourhood_error(graph, x_init, zero, x_init[graph.src], zero[graph.src], np.ones(len(graph.src)),
                                x0, x0_dot)
    envelope = Envelope(initial_rho(e0, cfg.rho_inf, coordinates=kind.coordinate_names), cfg.rho_inf, cfg.decay)
    true = kind.model()
    theta_hat0 = np.stack([true.perturbed(cfg.spread, rng) for _ in range(n)])
    return kind, graph, envelope, true.theta_true, theta_hat0, x_init


def run(cfg: ChainLoop) -> ChainRun:
    """Simulate ``cfg`` to its duration or to the first envelope breach the law finds."""
    kind, graph, envelope, theta, theta_hat0, x_init = setup(cfg)
    n, P, Q = cfg.n, kind.P, len(kind.theta_names)
    dt = 1.0 / cfg.control_rate
    plant = ChainPlant.build(kind, n, timestep=dt, integrator="RK4")
    plant.set_state(x_init, np.zeros((n, P)))
    configurations = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(64, P))
    kap = kappa(kind.model(), theta, theta_hat0, configurations)
    feasibility = assess(graph, envelope, cfg.kp, kap, dt, cfg.duration)

    model = kind.model(theta_hat0[0])  # the agents' model: only its regressor is used, which theta does not change
    referee = Referee(graph, envelope, x_init, sense=False)
    theta_hat = theta_hat0.copy()
    Gamma = np.full(Q, cfg.Gamma)
    A = np.broadcast_to(np.eye(P), (n, P, P)).copy()  # a chain's regressor needs no factor: Y = A^T Rb, A = I
    span = envelope.rho0 - envelope.rho_inf
    rho, xi, v_d, v_d_dot, tau, e, e_dot = (np.zeros((n, P)) for _ in range(7))
    theta_dot, work = np.zeros((n, Q)), np.zeros(2 * P)
    sees = graph.a0[:, None] > 0
    weight = np.ones(len(graph.src))
    periods = int(round(cfg.duration / dt))
    rows: dict[str, list] = {k: [] for k in ("t", "xi", "tau", "theta_hat", "x", "x_dot", "s")}
    breach, start = None, time.perf_counter()
    for k in range(periods + 1):
        t = k * dt
        x, x_dot = kind.state(plant.x, plant.x_dot)  # each agent's joint encoders
        lead = np.concatenate(cfg.leader.evaluate(t))
        judge_state(referee.R, x, x_dot, lead, t)  # the referee, on the truth, before the torque acts
        x0_rows = np.where(sees, lead[:P], np.nan)  # the leader, where a_i0 > 0
        x0_dot_rows = np.where(sees, lead[P:2 * P], np.nan)
        nb_x, nb_x_dot, nb_theta = x[graph.src], x_dot[graph.src], theta_hat[graph.src]  # the broadcasts
        neighbourhood_error_into(x, x_dot, nb_x, nb_x_dot, weight, graph.ptr, graph.offsets, graph.a0, graph.offsets0,
                                 x0_rows, x0_dot_rows, e, e_dot)
        worst, xi_worst, _ = envelope_velocity_into(e, e_dot, span, envelope.rho_inf, envelope.decay, t, cfg.kp, rho,
                                                    xi, v_d, v_d_dot)
        if not abs(xi_worst) < 1.0:
            breach = EnvelopeBreach(t, worst // P, worst % P, float(xi_worst), kind.coordinate_names)
            break
        Y = model.regressor(x, x_dot, v_d, v_d_dot)
        torque_and_estimator_into(Y, A, x_dot, v_d, theta_hat, nb_theta, weight, graph.ptr, cfg.kv, cfg.gamma, Gamma,
                                  dt, tau, theta_dot, work)
        if k % cfg.record_every == 0:
            for key, value in (("t", t), ("xi", referee.xi()), ("tau", tau), ("theta_hat", theta_hat), ("x", x),
                               ("x_dot", x_dot), ("s", x_dot - v_d)):
                rows[key].append(np.array(value, copy=True))
        if k == periods:
            break
        plant.torque[:] = kind.actuator_commands(x, tau)
        plant.step()
    wall = time.perf_counter() - start
    return ChainRun(*(np.array(rows[key]) for key in rows), referee.figures(), feasibility, theta, breach, wall)


def exact(cfg: ChainLoop) -> ChainLoop:
    """The same run with theta_hat(0) = the true parameters and adaptation off (Gamma = 0)."""
    return replace(cfg, spread=0.0, Gamma=0.0)
