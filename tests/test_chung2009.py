"""chung2009 (adaptive synchronisation, controllers/chung2009.py): its law against an independent NumPy
evaluation on fixed inputs, and its second exchange round on the same links and delay."""

from __future__ import annotations

import numpy as np
import pytest
from baselines_common import DT, N, _build, _mv, _period, _views, independent_errors, independent_regressor
from conftest import PAPER_GRAPHS

from ppc_mj.controllers.base import Inbox
from ppc_mj.controllers.chung2009 import Chung2009Controller, Chung2009Gains
from ppc_mj.loop.network import Network
from ppc_mj.maths.attitude import Z
from ppc_mj.maths.graph import Graph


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
