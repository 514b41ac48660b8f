"""The communication graph of Section 2: A, A0, L, L + A0 of the paper's two graphs, Assumption A
with messages that name the failing part, sigma_min(L + A0) and its topology-free bound, and the
formation offsets of eq. (5)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import PAPER_GRAPHS, paper_raw

from ppc_mj.api import scenario_from_dict
from ppc_mj.controllers.base import Inbox
from ppc_mj.errors import GraphError, ScenarioError
from ppc_mj.loop.network import Network
from ppc_mj.maths.formation import neighbourhood_error
from ppc_mj.maths.graph import Graph, random_balanced_digraph, ring

# Written out from the neighbour sets of Section 4 (row i: whom agent i listens to; a_ij = 1).
A_SCENARIO1 = np.array([
    [0, 1, 0, 0, 0, 1],
    [1, 0, 1, 0, 0, 0],
    [0, 1, 0, 1, 0, 0],
    [0, 0, 1, 0, 1, 0],
    [0, 0, 0, 1, 0, 1],
    [1, 0, 0, 0, 1, 0],
], dtype=float)
A0_SCENARIO1 = np.array([1, 0, 0, 1, 0, 0], dtype=float)
A_SCENARIO2 = np.array([
    [0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0],
    [0, 1, 0, 0, 0, 0],
    [0, 0, 1, 0, 0, 0],
    [0, 0, 0, 1, 0, 0],
    [0, 0, 0, 0, 1, 0],
], dtype=float)
A0_SCENARIO2 = np.array([1, 0, 0, 0, 0, 0], dtype=float)


@pytest.mark.parametrize(("number", "A", "A0"), [(1, A_SCENARIO1, A0_SCENARIO1), (2, A_SCENARIO2, A0_SCENARIO2)])
def test_matrices_of_the_papers_graphs(number, A, A0):
    """A, A0, L = D - A and L + A0 of the two graphs of Section 4; scenario 1's graph is undirected."""
    g = Graph.from_neighbors(PAPER_GRAPHS[number], 6)
    np.testing.assert_array_equal(g.adjacency, A)
    np.testing.assert_array_equal(g.a0, A0)
    L = np.diag(A.sum(axis=1)) - A
    np.testing.assert_array_equal(g.laplacian, L)
    np.testing.assert_array_equal(g.laplacian.sum(axis=1), np.zeros(6))
    np.testing.assert_array_equal(g.L_plus_A0, L + np.diag(A0))
    np.testing.assert_array_equal(g.degree, A.sum(axis=1))
    # CSR layout: the edges of agent i are ptr[i]:ptr[i+1], each receiving from a listed neighbour.
    for i in range(6):
        received = sorted(int(j) + 1 for j in g.src[g.ptr[i]:g.ptr[i + 1]])
        assert received == sorted(j for j in PAPER_GRAPHS[number][i + 1] if j != 0)
        assert np.all(g.dst[g.ptr[i]:g.ptr[i + 1]] == i)
    assert np.array_equal(g.adjacency, g.adjacency.T) == (number == 1)


def test_ring_helper_is_scenario2s_graph():
    """graph.ring(6) is the directed ring of scenario 2."""
    assert ring(6) == PAPER_GRAPHS[2]


def _problem(neighbors: dict, n: int) -> str:
    with pytest.raises(GraphError) as info:
        Graph.from_neighbors(neighbors, n)
    return str(info.value)


def _reachable(neighbors: dict, n: int, start: int) -> set[int]:
    """Agents that information from ``start`` reaches (i listens to j: j -> i), 1-based."""
    seen, todo = {start}, [start]
    while todo:
        j = todo.pop()
        for i in range(1, n + 1):
            if j in neighbors.get(i, []) and i not in seen:
                seen.add(i)
                todo.append(i)
    return seen


def test_not_strongly_connected_names_the_agents():
    """Two balanced cycles {1, 2} and {3, 4} with the leader seen by 1: the message names an agent
    that is truly unreachable from the other one."""
    nb = {1: [0, 2], 2: [1], 3: [4], 4: [3]}
    msg = _problem(nb, 4)
    m = re.search(r"not strongly connected: agent (\d+) is not reachable from agent (\d+)", msg)
    assert m, msg
    missing, start = int(m.group(1)), int(m.group(2))
    assert missing not in _reachable(nb, 4, start)


def test_not_balanced_names_the_agent():
    """Agent 2 receives from one agent and sends to two: Assumption A's balance fails there."""
    nb = {1: [0, 2], 2: [3], 3: [1, 2]}
    msg = _problem(nb, 3)
    assert "not balanced: agent 2 receives from 1 agents but sends to 2" in msg, msg


def test_no_follower_sees_the_leader():
    msg = _problem({1: [3], 2: [1], 3: [2]}, 3)
    assert "no follower sees the leader" in msg


def test_self_loop_and_unknown_agents_are_rejected():
    assert "agent 2 lists itself" in _problem({1: [0, 2], 2: [1, 2]}, 2)
    assert "agent 7 does not exist" in _problem({**PAPER_GRAPHS[1], 3: [2, 4, 7]}, 6)
    assert "agent 7 does not exist" in _problem({**PAPER_GRAPHS[1], 7: [1]}, 6)
    assert "listed twice" in _problem({1: [0, 2, 2], 2: [1]}, 2)


def test_scenario_loader_reports_the_graph_key_path():
    """A scenario whose graph breaks Assumption A fails at load with the key path 'graph'."""
    raw = paper_raw(2, {"graph.neighbors": {1: [6], 2: [1], 3: [2], 4: [3], 5: [4], 6: [5]}})
    with pytest.raises(ScenarioError, match=r"^graph: no follower sees the leader"):
        scenario_from_dict(raw)
    raw = paper_raw(1, {"graph.neighbors": {**PAPER_GRAPHS[1], 2: [1]}})  # 2 no longer hears 3
    with pytest.raises(ScenarioError, match=r"^graph: not balanced: agent 2 receives from 1 agents but sends to 2"):
        scenario_from_dict(raw)


@pytest.mark.parametrize("number", [1, 2])
def test_sigma_min_of_the_papers_graphs(number):
    """sigma_min(L + A0) is sqrt(lambda_min(W^T W)) and at least the topology-free bound of Section 3;
    for the undirected graph W is symmetric positive definite, so sigma_min = lambda_min(W)."""
    g = Graph.from_neighbors(PAPER_GRAPHS[number], 6)
    W = g.L_plus_A0
    assert g.sigma_min == pytest.approx(np.sqrt(np.linalg.eigvalsh(W.T @ W)[0]), rel=1e-10)
    n = 6
    bound = ((n - 1) / n) ** ((n - 1) / 2) / (n**2 + n - 1)
    assert g.sigma_min_lower_bound == pytest.approx(bound, rel=1e-14)
    assert g.sigma_min >= bound
    assert g.lambda_max == pytest.approx(np.max(np.abs(np.linalg.eigvals(W))), rel=1e-12)
    if number == 1:
        assert g.sigma_min == pytest.approx(np.linalg.eigvalsh(W)[0], rel=1e-10)


def test_sigma_min_bound_on_random_graphs():
    """On random graphs that satisfy Assumption A: sigma_min matches the SVD and respects the bound."""
    rng = np.random.default_rng(3)
    for _ in range(40):
        n = int(rng.integers(2, 9))
        extra = int(rng.integers(0, 3 if n >= 6 else 2)) if n >= 4 else 0
        g = Graph.from_neighbors(random_balanced_digraph(n, int(rng.integers(1, n + 1)), rng, extra), n)
        W = g.L_plus_A0
        assert g.sigma_min == pytest.approx(np.linalg.svd(W, compute_uv=False).min(), rel=1e-10)
        assert g.sigma_min >= g.sigma_min_lower_bound > 0.0


@pytest.mark.parametrize("number", [1, 2])
def test_formation_offsets_of_eq5(number):
    """With c_ij = c_i - c_j and c_i0 = c_i for chosen c_i, eq. (5) returns those c_i; the sparse
    neighbourhood errors equal eq. (4) (L + A0)(x - x0 + c) and vanish in formation x_i = x0 - c_i."""
    rng = np.random.default_rng(number)
    nb = PAPER_GRAPHS[number]
    c = rng.normal(size=(6, 3))
    offsets = {(i, j): (c[i - 1] - (0.0 if j == 0 else c[j - 1])).tolist() for i, js in nb.items() for j in js}
    g = Graph.from_neighbors(nb, 6, offsets)
    np.testing.assert_allclose(g.formation_offsets(), c, atol=1e-12)
    x0 = rng.normal(size=3)
    x = rng.normal(size=(6, 3))
    x_dot, x0_dot = rng.normal(size=(6, 3)), rng.normal(size=3)

    def errors(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rec = Network(g).exchange(0, {"x": x, "x_dot": x_dot}, None, Inbox(np.ones(len(g.src))))
        return neighbourhood_error(g, x, x_dot, rec["x"], rec["x_dot"], rec.weight, x0, x0_dot)

    e, e_dot = errors(x)
    np.testing.assert_allclose(e, g.L_plus_A0 @ (x - x0 + c), atol=1e-12)
    np.testing.assert_allclose(e_dot, g.L_plus_A0 @ (x_dot - x0_dot), atol=1e-12)  # offsets are constant
    np.testing.assert_allclose(errors(x0 - c)[0], 0.0, atol=1e-12)


def test_inconsistent_or_misplaced_offsets_are_rejected():
    """Offsets that sum to nonzero around a cycle, or sit on a missing edge, name their key."""
    nb = PAPER_GRAPHS[2]
    with pytest.raises(GraphError, match=r"graph\.offsets\.[0-9],[0-9]: offsets are inconsistent around a cycle"):
        Graph.from_neighbors(nb, 6, {(2, 1): [0.1, 0.0, 0.0]})
    with pytest.raises(GraphError, match=r"graph\.offsets\.1,2: agent 1 does not receive from 2"):
        Graph.from_neighbors(nb, 6, {(1, 2): [0.1, 0.0, 0.0]})
    with pytest.raises(GraphError, match=r"graph\.offsets\.2,1: expected three finite numbers"):
        Graph.from_neighbors(nb, 6, {(2, 1): [0.1, 0.0]})
