"""smc (distributed sliding mode, controllers/smc.py): its law against an independent NumPy evaluation on
fixed inputs, the boundary layer of the switching term, and the chattering of the sign law."""

from __future__ import annotations

import numpy as np
import pytest
from baselines_common import N, _build, _mv, _period, _views, independent_errors, independent_regressor
from conftest import PAPER_GRAPHS

from ppc_mj.api import simulate
from ppc_mj.controllers.smc import SlidingModeController, SMCGains, sat
from ppc_mj.loop.network import Network
from ppc_mj.maths.attitude import Z
from ppc_mj.maths.graph import Graph


@pytest.mark.parametrize("number", [1, 2])
@pytest.mark.parametrize("phi", [0.0, 0.05, 10.0])
def test_smc_law_matches_independent_evaluation(baseline_inputs, phi, number):
    """s = x_dot - q_dot_r, tau = Y(q, q_dot, q_dot_r, q_ddot_r) theta_0 - K s - eta sat(s / phi), with theta_0
    fixed, after several periods on the same inputs; phi = 0 (sign), inside (10) and across (0.05) the
    boundary layer. The reference pair is iterated per agent from the neighbours' pair of the period before
    (0 before the first, the leader's x0_dot, x0_ddot where it is a neighbour): q_dot_r,i = (sum_j
    q_dot_r,j - Lambda e_i) / |N_i-bar|, q_ddot_r,i = (sum_j q_ddot_r,j - Lambda e_dot_i) / |N_i-bar|.
    Measured relative error 3.5e-16; tolerance 1e-12."""
    x, xd, x0, x0d, x0dd, th0 = baseline_inputs
    nb = PAPER_GRAPHS[number]
    graph = Graph.from_neighbors(nb, N)
    ctrl = _build(SlidingModeController, graph, SMCGains(lam=0.8, k=4.0, eta=0.6, phi=phi), th0)
    assert ctrl.rounds == 1
    net = Network(graph)
    periods = 3
    for _ in range(periods):
        cmd, _ = _period(ctrl, net, 0.0, *_views(ctrl, x, xd, x0, x0d, x0dd))
    u = cmd.u_B
    e, ed = independent_errors(x, xd, x0, x0d, nb)
    v, v_dot = np.zeros_like(xd), np.zeros_like(xd)  # what the agents broadcast before the first period
    for _ in range(periods):
        rates, accels = np.vstack([x0d, v]), np.vstack([x0dd, v_dot])
        v = np.array([(sum(rates[j] for j in nb[i]) - 0.8 * e[i - 1]) / len(nb[i]) for i in range(1, N + 1)])
        v_dot = np.array([(sum(accels[j] for j in nb[i]) - 0.8 * ed[i - 1]) / len(nb[i]) for i in range(1, N + 1)])
    s = xd - v
    switching = np.sign(s) if phi == 0.0 else np.array([[min(max(c / phi, -1.0), 1.0) for c in row] for row in s])
    tau = _mv(independent_regressor(x, xd, v, v_dot), th0) - 4.0 * s - 0.6 * switching
    assert np.abs(cmd.diagnostics["tau"] - tau).max() < 1e-12 * np.abs(tau).max()
    assert np.abs(u - np.einsum("nij,ni->nj", Z(x), tau)).max() < 1e-12 * np.abs(u).max()
    np.testing.assert_array_equal(ctrl.theta_hat, th0)  # not adapted
    np.testing.assert_array_equal(cmd.diagnostics["theta_hat"], th0)
    if phi == 10.0:
        assert np.abs(s).max() < phi  # the case really is inside the layer


def test_boundary_layer_saturation():
    """sat(s / phi): linear with slope 1/phi inside |s| < phi, exactly +-1 outside, odd, and the sign law
    (including sign(0) = 0) at phi = 0."""
    phi = 0.1
    s = np.linspace(-0.3, 0.3, 61)
    out = sat(s, phi)
    inside = np.abs(s) < phi
    np.testing.assert_allclose(out[inside], s[inside] / phi, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(out[~inside], np.sign(s[~inside]))
    np.testing.assert_array_equal(sat(-s, phi), -out)
    np.testing.assert_array_equal(sat(np.array([-1e-12, 0.0, 1e-12, 5.0]), 0.0), [-1.0, 0.0, 1.0, 1.0])
    # As phi -> 0 the layer converges to the sign law away from s = 0.
    far = np.abs(s) > 1e-9
    assert np.abs(sat(s[far], 1e-12) - np.sign(s[far])).max() == 0.0


def test_sign_law_chatters_in_the_torque(paper_scenario):
    """With phi = 0 the sampled sign law switches every period near the sliding surface: over 2 s of
    scenario 1 at 1 kHz the torque's total variation is several times that of the same gains with a
    boundary layer (measured ratio 479; required > 20), while the peak torque is of the same order."""
    metrics = {}
    for phi in (0.0, 0.2):
        scn = paper_scenario(1, {"duration": 2.0, "controller.type": "smc", "controller.performance.rho_inf": 0.2,
                                 "controller.gains": {"lam": 1.0, "k": 5.0, "eta": 2.0, "phi": phi}})
        result = simulate(scn)
        assert result.status == "completed"
        metrics[phi] = result.metrics
    ratio = metrics[0.0]["torque_total_variation"] / metrics[0.2]["torque_total_variation"]
    assert ratio > 20.0
    assert metrics[0.0]["max_norm_u_B"] < 3.0 * metrics[0.2]["max_norm_u_B"]
