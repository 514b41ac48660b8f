"""The network block: delivery over the graph's edges, with delay, against a plain queue of broadcasts."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.controllers.base import Inbox
from ppc_mj.errors import ControllerError
from ppc_mj.loop.network import Network
from ppc_mj.maths.graph import Graph, random_balanced_digraph


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_delivery_is_the_broadcast_sent_delay_periods_ago(delay: int):
    """Edge k delivers agent src[k]'s broadcast of period max(0, c - delay), for every field and round."""
    rng = np.random.default_rng(delay)
    graph = Graph.from_neighbors(random_balanced_digraph(6, 2, rng, 1), 6)
    net = Network(graph, delay)
    sent = []
    for c in range(8):
        x, th = rng.normal(size=(6, 3)), rng.normal(size=(6, 6))
        sent.append((x, th))
        inbox = net.exchange(0, {"x": x, "theta_hat": th}, None, Inbox(net.ones))
        inbox = net.exchange(1, {"s": 2 * x}, None, inbox)  # a second round of the same period
        old_x, old_th = sent[max(0, c - delay)]
        assert np.array_equal(inbox["x"], old_x[graph.src])
        assert np.array_equal(inbox["theta_hat"], old_th[graph.src])
        assert np.array_equal(inbox["s"], 2 * old_x[graph.src])
        assert np.array_equal(inbox.weight, np.ones(len(graph.src)))


def test_link_weights_and_a_changing_broadcast_are_refused():
    """The weights given are the inbox's; an agent that changes what it sends mid-run is an error."""
    graph = Graph.from_neighbors({1: [0, 2], 2: [1]}, 2)
    net = Network(graph)
    w = np.array([0.0, 1.0])
    inbox = net.exchange(0, {"x": np.zeros((2, 3))}, w, Inbox(w))
    assert inbox.weight is w
    with pytest.raises(ControllerError, match="sends the same fields, of the same widths, every period"):
        net.exchange(0, {"y": np.zeros((2, 3))}, w, Inbox(w))
