"""Eq. (3), the graph's offsets, the referee and the control-rate rule for x of any width P (a chain's joints, not
only a spacecraft's MRP), each against the equation written out agent by agent in NumPy here."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.errors import EnvelopeBreach, GraphError, ScenarioError
from ppc_mj.loop.referee import Referee, judge_state, truth_row_into
from ppc_mj.maths.envelope import Envelope, initial_rho
from ppc_mj.maths.feasibility import assess, closed_loop_rate
from ppc_mj.maths.formation import formation_edge_offsets, neighbourhood_error
from ppc_mj.maths.graph import Graph

NEIGHBORS = {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}  # the paper's scenario 1
N = 6


def _independent_errors(x, x_dot, x0, x0_dot, c):
    """e_i = sum_{j in N_i-bar} (x_i - x_j + c_i - c_j) with x_0 the leader and c_0 = 0, and its rate."""
    xs, xds, cs = np.vstack([x0, x]), np.vstack([x0_dot, x_dot]), np.vstack([np.zeros_like(c[0]), c])
    e = np.array([sum(xs[i] - xs[j] + cs[i] - cs[j] for j in NEIGHBORS[i]) for i in range(1, N + 1)])
    e_dot = np.array([sum(xds[i] - xds[j] for j in NEIGHBORS[i]) for i in range(1, N + 1)])
    return e, e_dot


def _case(p: int, seed: int):
    rng = np.random.default_rng(seed)
    c = rng.normal(scale=0.2, size=(N, p))
    graph = Graph.from_neighbors(NEIGHBORS, N, formation_edge_offsets(c, NEIGHBORS), p=p)
    x, x_dot = rng.normal(size=(2, N, p))
    x0, x0_dot = rng.normal(size=(2, p))
    return graph, c, x, x_dot, x0, x0_dot


@pytest.mark.parametrize("p", [1, 2, 3, 6])
def test_neighbourhood_error_in_P(p):
    """Eq. (3) and its rate from the graph's CSR rows and offsets c_ij = c_i - c_j equal the sums written out,
    and the formation's c_i are recovered from the offsets (eq. 5), for P = 1, 2, 3, 6."""
    graph, c, x, x_dot, x0, x0_dot = _case(p, 50 + p)
    assert graph.offsets.shape == (len(graph.src), p) and graph.offsets0.shape == (N, p)
    e, e_dot = neighbourhood_error(graph, x, x_dot, x[graph.src], x_dot[graph.src], np.ones(len(graph.src)), x0,
                                   x0_dot)
    e_ref, e_dot_ref = _independent_errors(x, x_dot, x0, x0_dot, c)
    np.testing.assert_allclose(e, e_ref, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(e_dot, e_dot_ref, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(graph.formation_offsets(), c, rtol=1e-12, atol=1e-13)


def test_offsets_of_the_wrong_width_are_named():
    """An offset with three numbers for agents of width 2 is a GraphError naming the key and the width."""
    with pytest.raises(GraphError, match=r"graph.offsets.2,1: expected 2 finite numbers"):
        Graph.from_neighbors(NEIGHBORS, N, {(2, 1): [0.1, 0.2, 0.3]}, p=2)
    with pytest.raises(GraphError, match="expected three finite numbers"):  # the spacecraft's message, as before
        Graph.from_neighbors(NEIGHBORS, N, {(2, 1): [0.1, 0.2]})


@pytest.mark.parametrize("p", [2, 6])
def test_referee_judges_any_width_on_the_true_state(p):
    """judge_state with P = 2 and 6: e (eq. 3) on the true state, rho(t), xi = e / rho in the log row [e, rho, xi]
    (N, 3P), the running max |xi| and the first instant outside; the referee's xi view has width P."""
    graph, c, x, x_dot, x0, x0_dot = _case(p, 60 + p)
    e_ref, _ = _independent_errors(x, x_dot, x0, x0_dot, c)
    rho0 = 2.0 * np.abs(e_ref) + 0.5
    envelope = Envelope(rho0, 0.05, 0.3)
    referee = Referee(graph, envelope, x, sense=False)
    lead = np.concatenate([x0, x0_dot, np.zeros(p)])
    t = 1.7
    judge_state(referee.R, x, x_dot, lead, t)
    rho = (rho0 - 0.05) * np.exp(-0.3 * t) + 0.05
    row = np.zeros((N, 3 * p))
    truth_row_into(referee.R, row)
    np.testing.assert_allclose(row[:, :p], e_ref, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(row[:, p:2 * p], rho, rtol=1e-15)
    np.testing.assert_allclose(referee.xi(), e_ref / rho, rtol=1e-13, atol=1e-14)
    figures = referee.figures()
    assert figures["max_abs_xi"] == pytest.approx(np.abs(e_ref / rho).max(), rel=1e-13)
    assert (figures["first_outside"] is None) == bool(np.all(np.abs(e_ref / rho) < 1))
    judge_state(referee.R, x + 10.0 * np.eye(N, p), x_dot, lead, t + 1.0)  # agent 1 far off: outside
    assert referee.figures()["first_outside"] == (t if np.any(np.abs(e_ref / rho) >= 1) else t + 1.0)


def test_the_rate_rule_depends_on_the_envelope_not_on_the_width():
    """The fastest sampled rate of Lambda(t) = 4 K_p kappa (L + A0) diag(1/rho_j(t)^2) over the coordinates: an
    envelope of width 2 made of two of a width-3 envelope's columns, the larger one among them, gives the same
    rate as the width-3 one and the same prediction."""
    graph = Graph.from_neighbors(NEIGHBORS, N)
    rho0 = np.random.default_rng(70).uniform(0.5, 2.0, size=(N, 3))
    rho0[:, 2] = rho0[:, 0] * 1.5  # the third column is never the tightest
    wide, narrow = Envelope(rho0, 0.05, 0.5), Envelope(rho0[:, :2], 0.05, 0.5)
    t = np.linspace(0.0, 10.0, 50)
    np.testing.assert_array_equal(closed_loop_rate(graph, narrow, 1.0, 1.2, t),
                                  closed_loop_rate(graph, wide, 1.0, 1.2, t))
    a, b = assess(graph, narrow, 1.0, 1.2, 1e-3, 10.0), assess(graph, wide, 1.0, 1.2, 1e-3, 10.0)
    assert a == b and not a.feasible


def test_messages_name_the_coordinates_of_the_kind():
    """A rho0 below |e(0)| and a breach name a chain's joint (the kind's coordinate names), a spacecraft's axis
    by default, and a coordinate number past the third."""
    names = ("joint shoulder", "joint elbow")
    with pytest.raises(ScenarioError, match="agent 2 joint elbow at t = 0"):
        initial_rho(np.array([[0.1, 0.1], [0.1, 0.9]]), 0.05, 0.5, coordinates=names)
    with pytest.raises(ScenarioError, match="agent 1 axis z at t = 0"):
        initial_rho(np.array([[0.1, 0.1, 0.9]]), 0.05, 0.5)
    assert "agent 3 joint shoulder has |xi| = 1.2000" in str(EnvelopeBreach(1.0, 2, 0, -1.2, names))
    assert "agent 1 axis y" in str(EnvelopeBreach(1.0, 0, 1, 1.1))
    assert "agent 1 coordinate 5" in str(EnvelopeBreach(1.0, 0, 4, 1.1))
