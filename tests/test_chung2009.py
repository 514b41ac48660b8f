"""chung2009 (adaptive synchronisation, controllers/chung2009.py): its law against an independent NumPy
evaluation on fixed inputs, its second exchange round on the same links and delay, and its energy identity
in continuous time."""

from __future__ import annotations

import numpy as np
import pytest
from baselines_common import DT, N, _build, _mv, _period, _views, independent_errors, independent_regressor
from conftest import PAPER_GRAPHS
from scipy.integrate import solve_ivp

from ppc_mj.controllers.base import NOMINAL_THETA, Inbox
from ppc_mj.controllers.chung2009 import Chung2009Controller, Chung2009Gains
from ppc_mj.loop.network import Network
from ppc_mj.maths.attitude import Z, omega_to_qdot
from ppc_mj.maths.formation import segment_sum
from ppc_mj.maths.graph import Graph
from ppc_mj.maths.model import AttitudeModel


@pytest.mark.parametrize("number", [1, 2])
@pytest.mark.parametrize("knowledge", ["neighbours", "all"])
def test_chung2009_law_matches_independent_evaluation(baseline_inputs, number, knowledge):
    """With leader_knowledge: neighbours (the default) q_dot_r,i is the mean over N_i-bar of the neighbours'
    broadcast q_dot_r,j of the last period (the leader's x0_dot where it is a neighbour) minus Lambda e_i /
    |N_i-bar|, and q_ddot_r,i the same of their q_ddot_r,j (the leader's x0_ddot) minus Lambda e_dot_i /
    |N_i-bar|; with leader_knowledge: all q_dot_r = q_dot_d - Lambda (q - q_d), q_ddot_r = q_ddot_d - Lambda
    (q_dot - q_dot_d). Then s = q_dot - q_dot_r, tau = Y(q, q_dot, q_dot_r, q_ddot_r) theta_hat - K1 s - K2
    sum_j a_ij (s_i - s_j), theta_hat_dot = -Gamma Y^T s, on the paper's two graphs, with s_j delivered by
    the second exchange round. Measured relative error 6e-16; tolerance 1e-12."""
    x, xd, x0, x0d, x0dd, th0 = baseline_inputs
    nb = PAPER_GRAPHS[number]
    graph = Graph.from_neighbors(nb, N)
    gains = Chung2009Gains(lam=0.7, k1=3.0, k2=1.5, Gamma=(0.1, 0.2, 0.3, 0.05, 0.04, 0.03))
    ctrl = _build(Chung2009Controller, graph, gains, th0, **({"leader_knowledge": "all"} if knowledge == "all" else {}))
    previous = np.random.default_rng(7).normal(scale=0.2, size=(2, N, 3))  # the last period's reference pair
    ctrl.qr_dot, ctrl.qr_ddot = previous.copy()
    assert ctrl.rounds == 2
    cmd, sent = _period(ctrl, Network(graph), 0.0, *_views(ctrl, x, xd, x0, x0d, x0dd))
    s, u, d = sent["s"], cmd.u_B, cmd.diagnostics

    e, ed = independent_errors(x, xd, x0, x0d, nb)
    if knowledge == "all":
        qr_d, qr_dd = x0d - 0.7 * (x - x0), x0dd - 0.7 * (xd - x0d)
    else:
        rates, accels = np.vstack([x0d, previous[0]]), np.vstack([x0dd, previous[1]])
        qr_d = np.array([np.mean([rates[j] for j in nb[i]], axis=0) - 0.7 * e[i - 1] / len(nb[i])
                         for i in range(1, N + 1)])
        qr_dd = np.array([np.mean([accels[j] for j in nb[i]], axis=0) - 0.7 * ed[i - 1] / len(nb[i])
                          for i in range(1, N + 1)])
    s_true = xd - qr_d
    coupling = np.array([sum(s_true[i - 1] - s_true[j - 1] for j in nb[i] if j) for i in range(1, N + 1)])
    Y = independent_regressor(x, xd, qr_d, qr_dd)
    tau = _mv(Y, th0) - 3.0 * s_true - 1.5 * coupling
    theta1 = th0 - DT * np.array(gains.Gamma) * np.einsum("nij,ni->nj", Y, s_true)
    u_true = np.einsum("nij,ni->nj", Z(x), tau)  # u = Z^T tau
    scale = np.abs(tau).max()
    assert np.abs(s - s_true).max() < 1e-12 * np.abs(s_true).max()
    assert np.abs(d["tau"] - tau).max() < 1e-12 * scale
    assert np.abs(u - u_true).max() < 1e-12 * np.abs(u_true).max()
    assert np.abs(ctrl.theta_hat - theta1).max() < 1e-12 * np.abs(th0).max()
    np.testing.assert_allclose(d["theta_hat"], ctrl.theta_hat, rtol=0, atol=0)
    np.testing.assert_allclose(d["e"], e, rtol=0, atol=1e-14)
    np.testing.assert_allclose(d["xi"], e / 2.0, rtol=0, atol=1e-14)
    for key, want in (("qr_dot", qr_d), ("qr_ddot", qr_dd)):  # logged, and broadcast next period
        assert np.abs(d[key] - want).max() < 1e-12 * np.abs(want).max()
        np.testing.assert_array_equal(getattr(ctrl, key), d[key])


def test_chung2009_refuses_a_torque_without_this_periods_s(baseline_inputs):
    """command() without this period's second round (own s_i and the neighbours' s_j) is a programming
    error, not a stale law: before any round 1, and in a later period that skipped it."""
    x, xd, x0, x0d, x0dd, th0 = baseline_inputs
    graph = Graph.from_neighbors(PAPER_GRAPHS[1], N)
    ctrl = _build(Chung2009Controller, graph, Chung2009Gains(), th0)
    meas, leader = _views(ctrl, x, xd, x0, x0d, x0dd)
    net = Network(graph)
    for t in (0.0, DT):
        inbox = net.exchange(0, ctrl.broadcast(0, t, meas, Inbox(net.ones), leader), None, Inbox(net.ones))
        with pytest.raises((KeyError, RuntimeError)):
            ctrl.command(t, meas, inbox, leader)
        _period(ctrl, Network(graph), t, meas, leader)  # a complete period (the next one must not reuse it)


def test_second_round_uses_the_same_links_and_delay():
    """The network delivers round 1 (s_j) over the follower edges with the delay of round 0: with a
    2-period delay both rounds deliver period k - 2's broadcasts (the oldest until two exist)."""
    graph = Graph.from_neighbors(PAPER_GRAPHS[2], N)
    net = Network(graph, delay=2)
    rng = np.random.default_rng(502)
    xs, ss = rng.normal(size=(2, 5, N, 3))
    for k in range(5):
        first = net.exchange(0, {"x": xs[k], "x_dot": xs[k]}, None, Inbox(net.ones))
        assert "s" not in first.fields  # the first round carries no velocity error
        both = net.exchange(1, {"s": ss[k]}, None, first)
        sent = max(k - 2, 0)
        np.testing.assert_array_equal(both["x"], xs[sent][graph.src])
        np.testing.assert_array_equal(both["s"], ss[sent][graph.src])


def test_chung2009_energy_identity_in_continuous_time(paper_scenario):
    """The law in continuous time on scenario 1 (6 agents, undirected graph, the leader, true inertia,
    initial estimates 50 % off) with the leader-tracking reference q_dot_r = x0_dot - Lambda (x - x0 + c) of
    every agent (the fixed point of the distributed pair), integrated by SciPy (DOP853, rtol 1e-11) with the
    package's M, C (forward dynamics) and regressor: E = 1/2 sum_i s_i^T M s_i + 1/2 sum_i theta_tilde_i^T
    Gamma^-1 theta_tilde_i obeys dE/dt = -K1 |s|^2 - K2 s^T L s, checked in integral form, E(t) - E(0) =
    int_0^t (-K1 |s|^2 - K2 s^T L s) dt (the integral as an extra ODE state), at 50 instants over 4 s, in
    which the damping takes 0.8 of the initial s energy. Measured largest mismatch 5e-14 of E(0); tolerance
    1e-9 (the solver's). The theta_tilde term is needed: without it the identity misses by 8e-3 E(0)
    (required > 1e-3)."""
    scn = paper_scenario(1)
    n, graph = scn.n, scn.graph
    gains = Chung2009Gains(lam=1.0, k1=3.0, k2=1.0, Gamma=0.5)
    law = AttitudeModel(NOMINAL_THETA)  # the controller's model: the regressor does not depend on theta
    plant = AttitudeModel(scn.theta)
    theta = np.asarray(scn.theta, dtype=float)
    c = graph.formation_offsets()
    shapes = [(n, 3), (n, 3), (n, 6), (1,)]
    sizes = [int(np.prod(s)) for s in shapes]

    def split(z: np.ndarray) -> list[np.ndarray]:
        return [part.reshape(s) for part, s in zip(np.split(z, np.cumsum(sizes)[:-1]), shapes, strict=True)]

    def sliding(t: float, x: np.ndarray, x_dot: np.ndarray) -> tuple[np.ndarray, ...]:
        x0, x0_dot, x0_ddot = (v[0] for v in scn.leader.evaluate(np.array([t])))
        qr_dot = x0_dot - gains.lam * (x - x0 + c)
        qr_ddot = x0_ddot - gains.lam * (x_dot - x0_dot)
        return x_dot - qr_dot, qr_dot, qr_ddot

    def laplacian(s: np.ndarray) -> np.ndarray:
        return segment_sum(s[graph.dst] - s[graph.src], graph)  # (L s)_i = sum_j a_ij (s_i - s_j)

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        x, x_dot, theta_hat, _ = split(z)
        s, qr_dot, qr_ddot = sliding(t, x, x_dot)
        Y = law.regressor(x, x_dot, qr_dot, qr_ddot)
        tau = _mv(Y, theta_hat) - gains.k1 * s - gains.k2 * laplacian(s)
        x_ddot = plant.forward_dynamics(x, x_dot, tau)
        theta_hat_dot = -gains.Gamma * np.einsum("nij,ni->nj", Y, s)
        power = -gains.k1 * np.sum(s * s) - gains.k2 * np.sum(s * laplacian(s))
        return np.concatenate([x_dot.ravel(), x_ddot.ravel(), theta_hat_dot.ravel(), [power]])

    def energies(t: float, z: np.ndarray) -> tuple[float, float, float]:
        x, x_dot, theta_hat, work = split(z)
        s = sliding(t, x, x_dot)[0]
        kinetic = 0.5 * np.einsum("ni,nij,nj->", s, plant.mass_matrix(x), s)
        estimate = 0.5 * np.sum((theta_hat - theta) ** 2) / gains.Gamma
        return kinetic, estimate, float(work[0])

    x_dot0 = omega_to_qdot(scn.x_init, scn.omega_init)
    z0 = np.concatenate([np.ravel(scn.x_init), x_dot0.ravel(), np.ravel(scn.controller.theta_hat0), [0.0]])
    t_eval = np.linspace(0.0, 4.0, 50)
    sol = solve_ivp(rhs, (0.0, 4.0), z0, method="DOP853", t_eval=t_eval, rtol=1e-11, atol=1e-12)
    assert sol.success and np.isfinite(sol.y).all()
    kinetic, estimate, work = np.array([energies(t, z) for t, z in zip(sol.t, sol.y.T, strict=True)]).T
    energy = kinetic + estimate
    assert work[-1] < -0.5 * kinetic[0]  # the run dissipates: the identity is not 0 = 0
    assert np.abs(energy - energy[0] - work).max() < 1e-9 * energy[0]
    assert np.abs(kinetic - kinetic[0] - work).max() > 1e-3 * energy[0]
