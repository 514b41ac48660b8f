"""What the baselines share (controllers/baseline.py): their settings checked with key paths, short
closed-loop runs of the shipped tuned baselines on both scenarios, and their reference pair: a derivative
pair along the closed loop, settling on the leader-tracking reference."""

from __future__ import annotations

import numpy as np
import pytest
from baselines_common import BASELINES, SCENARIOS, N, _build, _envelope, _period, _short, _views
from conftest import PAPER_GRAPHS

from ppc_mj.api import load_scenario, simulate
from ppc_mj.controllers import build_controller
from ppc_mj.controllers.base import Inbox, LeaderView
from ppc_mj.controllers.chung2009 import Chung2009Controller
from ppc_mj.controllers.smc import SlidingModeController
from ppc_mj.errors import ScenarioError
from ppc_mj.loop.network import Network
from ppc_mj.maths.formation import formation_edge_offsets, neighbourhood_error
from ppc_mj.maths.graph import Graph
from ppc_mj.scenario.build import initial_envelope
from ppc_mj.studies.compare import build


@pytest.mark.parametrize(("key", "value", "message"), [
    ("controller.gains", {"lam": 1.0, "k3": 2.0}, r"controller\.gains\.k3: not a chung2009 gain"),
    ("controller.gains", {"lam": [1.0, 2.0]}, r"controller\.gains\.lam: expected a number, got a list \[1\.0, 2\.0\]"),
    ("controller.gains", {"Gamma": [0.1, 0.2]}, r"controller\.gains\.Gamma: expected one number or 6"),
    ("controller.leader_knowledge", "everyone", r"controller\.leader_knowledge: 'everyone' is not one of"),
    ("controller.leader_knowlege", "all", r"controller\.leader_knowlege: not a key of controller type 'chung2009'"),
    ("controller.backend", "fast", r"controller\.backend: 'fast' is not a backend of chung2009"),
])
def test_bad_baseline_settings_name_the_key(paper_scenario, key, value, message):
    """Unknown gains, misshapen gains, unknown options and the fast backend are ScenarioErrors that name
    the key path."""
    with pytest.raises(ScenarioError, match=message):  # when the scenario is read, or at the latest when built
        build_controller(paper_scenario(1, {"controller.type": "chung2009", "controller.gains": {}, key: value}),
                         _envelope())


@pytest.mark.parametrize("controller", ["chung2009", "smc"])
def test_tuned_baselines_track_on_scenario1_and_degrade_on_scenario2(controller):
    """The shipped tuned baseline of scenario 1 (1 kHz) shrinks the neighbourhood errors over 8 s (max |e|
    at 8 s below 0.6 of its initial value; measured 0.47 for both: the tuned gains are the laziest that
    keep the envelope), and the same gains on scenario 2 (10x faster leader, directed ring) stay bounded
    and reach a max |e|/rho over those 8 s more than 1.5 times that of scenario 1 (measured 1.72 against
    0.68 for chung2009, 3.00 against 0.66 for smc)."""
    runs = {}
    for number in (1, 2):
        scn = _short(BASELINES / f"scenario{number}_1khz_{controller}.yaml", 8.0)
        assert scn.controller.type == controller
        runs[number] = simulate(scn)
        assert runs[number].status == "completed"
    e = runs[1].series["e"]
    assert np.abs(e[-1]).max() < 0.6 * np.abs(e[0]).max()
    xi = {k: r.metrics["max_abs_xi"] for k, r in runs.items()}
    assert xi[2] > 1.5 * xi[1]


@pytest.mark.parametrize("controller", ["chung2009", "smc"])
def test_scenario2_baselines_carry_scenario1_gains_unchanged(controller):
    """The shipped scenario-2 baselines are scenario 2 (leader frequency 1, directed ring) with scenario 1's
    tuned gains and options, and the same envelope rule as the PPC scenarios they are compared with."""
    one = load_scenario(BASELINES / f"scenario1_1khz_{controller}.yaml")
    two = load_scenario(BASELINES / f"scenario2_1khz_{controller}.yaml")
    assert dict(two.controller.gains) == dict(one.controller.gains)
    assert dict(two.controller.options) == dict(one.controller.options)
    for number, scn in ((1, one), (2, two)):
        ppc = load_scenario(SCENARIOS / f"scenario{number}_1khz.yaml")
        assert scn.controller.performance == ppc.controller.performance
        np.testing.assert_array_equal(scn.x_init, ppc.x_init)
        np.testing.assert_array_equal(scn.controller.theta_hat0, ppc.controller.theta_hat0)
        assert scn.leader == ppc.leader
        assert scn.raw["graph"] == ppc.raw["graph"]


def test_a_baseline_leaving_the_envelope_is_a_result(paper_scenario):
    """A weak sliding mode on scenario 2 leaves a tight envelope: the run completes, the metrics say when the
    envelope was first left and how far (max |e|/rho > 1), and the logged xi agrees with the violation."""
    scn = paper_scenario(2, {"duration": 3.0, "controller.type": "smc",
                             "controller.performance": {"decay": 2.0, "rho_inf": 0.05, "rho0": "auto"},
                             "controller.gains": {"lam": 0.2, "k": 0.5, "eta": 0.01, "phi": 0.1}})
    result = simulate(scn)
    m = result.metrics
    assert result.status == "completed" and m["end_time"] == pytest.approx(3.0, abs=2e-3)
    assert m["envelope_violated"] and m["max_abs_xi"] > 1.0
    t, xi = result.series["t"], np.abs(result.series["xi"]).max(axis=(1, 2))
    first_logged = t[np.argmax(xi >= 1.0)]
    assert 0.0 < m["first_violation_time"] <= first_logged
    assert first_logged - m["first_violation_time"] < 1.0 / scn.log_rate
    assert xi.max() <= m["max_abs_xi"]


def test_ppc_refuses_another_controllers_option(paper_scenario):
    """A controller key that PPC does not know is rejected for it too, naming the key."""
    with pytest.raises(ScenarioError, match=r"controller\.leader_knowledge: not a key of controller type 'ppc'"):
        build_controller(paper_scenario(1, {"controller.leader_knowledge": "all"}), _envelope())


def _reference_record(ctrl, scn) -> dict[str, np.ndarray]:
    """Run ``scn`` with ``ctrl`` and return, per control period, t and the logged pair (q_dot_r, q_ddot_r),
    and beside it the pair the earlier construction formed from the same inbox: the rate from the
    neighbours' measured x_dot_j, the acceleration from their (earlier-construction) q_ddot_r,j."""
    graph, lam, inner = scn.graph, ctrl.setup.gains.lam, ctrl.command
    rec: dict[str, list] = {"t": [], "new": [], "new_dd": [], "old": [], "old_dd": []}
    old_dd = np.zeros((scn.n, 3))

    def command(t, meas, inbox, leader):
        nonlocal old_dd
        cmd = inner(t, meas, inbox, leader)
        e, e_dot = neighbourhood_error(graph, meas.x, meas.x_dot, inbox["x"], inbox["x_dot"], inbox.weight,
                                       leader.x0, leader.x0_dot)
        earlier = Inbox(inbox.weight, {"qr_dot": inbox["x_dot"], "qr_ddot": old_dd[graph.src]})
        old, old_dd = ctrl.received_reference(earlier, leader, e, e_dot, lam)
        for key, value in (("t", t), ("new", cmd.diagnostics["qr_dot"]), ("new_dd", cmd.diagnostics["qr_ddot"]),
                           ("old", old), ("old_dd", old_dd)):
            rec[key].append(np.array(value, dtype=float))
        return cmd

    ctrl.command = command
    assert simulate(scn, controller=ctrl).status == "completed"
    return {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize(("controller", "options"), [
    ("chung2009", {}), ("smc", {}), ("chung2009", {"leader_knowledge": "all", "leader_access": "all"})])
def test_the_reference_acceleration_is_the_derivative_of_the_reference_rate(controller, options):
    """Along 1.5 s of the closed loop on scenario 2 (the shipped scenario-1 gains), the logged q_ddot_r is the
    derivative of the logged q_dot_r: the trapezoidal rule (q_dot_r(t_k) - q_dot_r(t_k-1)) / dt = (q_ddot_r(t_k) +
    q_ddot_r(t_k-1)) / 2 holds to its truncation error dt^2 / 12 |q_dot_r'''| (the torque is held over each
    period, so the loop is smooth between control instants), q_dot_r''' estimated by the second difference of
    q_ddot_r; tolerance 4 times that estimate, after 0.5 s (the references broadcast before the first period
    are 0, a mismatch that decays by a factor 0.89 per period on this ring). Measured on t >= 0.5 s: error
    1.8e-7 against an estimate of 1.8e-7 for both distributed baselines. The earlier construction (rate from
    the neighbours' measured x_dot_j) fails the same test by six orders of magnitude (measured 0.4)."""
    scn = _short(BASELINES / f"scenario2_1khz_{controller}.yaml", 1.5)
    scn = build(scn.raw, [f"controller.{key}={value}" for key, value in options.items()])
    rec = _reference_record(build_controller(scn, initial_envelope(scn)), scn)
    t, dt = rec["t"], scn.control_period
    later = t[1:] >= 0.5

    def trapezoid_error(rate: np.ndarray, accel: np.ndarray) -> float:
        return float(np.abs((rate[1:] - rate[:-1]) / dt - 0.5 * (accel[1:] + accel[:-1]))[later].max())

    third = np.abs(np.diff(rec["new_dd"], 2, axis=0)) / dt**2  # q_dot_r''' at t_k-1 from q_ddot_r at k-2..k
    tolerance = 4.0 * dt**2 / 12.0 * third[later[1:]].max()
    assert 0.0 < trapezoid_error(rec["new"], rec["new_dd"]) < tolerance
    if not options:  # the distributed pair; the earlier one differs from it by sum_j a_ij (x_ddot_j - q_ddot_r,j) / d_i
        assert trapezoid_error(rec["old"], rec["old_dd"]) > 1e3 * tolerance


@pytest.mark.parametrize("number", [1, 2])
@pytest.mark.parametrize("cls", [Chung2009Controller, SlidingModeController])
def test_the_distributed_reference_settles_on_the_leader_tracking_one(baseline_inputs, number, cls):
    """With the states held and the pair exchanged every period, each follower's (q_dot_r, q_ddot_r) reaches
    the published leader-tracking reference (x0_dot - Lambda (x_i - x0 + c_i), x0_ddot - Lambda (x_dot_i -
    x0_dot)) in a formation with offsets, although only the agents with a_i0 > 0 see the leader. 400 periods:
    the mismatch shrinks by the spectral radius of D^-1 A (0.88, 0.89 on these graphs) per period; tolerance
    1e-12. The pair does not read the leader rows of the agents without access (NaN, as the loop gives them:
    0 in their place changes nothing)."""
    x, xd, x0, x0d, x0dd, th0 = baseline_inputs
    c = np.random.default_rng(3).normal(scale=0.1, size=(N, 3))
    graph = Graph.from_neighbors(PAPER_GRAPHS[number], N, formation_edge_offsets(c, PAPER_GRAPHS[number]))
    ctrl = _build(cls, graph, cls.Gains(lam=0.7), th0)
    meas, leader = _views(ctrl, x, xd, x0, x0d, x0dd)
    net = Network(graph)
    for _ in range(400):
        d = _period(ctrl, net, 0.0, meas, leader)[0].diagnostics
    np.testing.assert_allclose(graph.formation_offsets(), c, atol=1e-12)
    np.testing.assert_allclose(d["qr_dot"], x0d - 0.7 * (x - x0 + c), rtol=0, atol=1e-12)
    np.testing.assert_allclose(d["qr_ddot"], x0dd - 0.7 * (xd - x0d), rtol=0, atol=1e-12)
    inbox = Inbox(net.ones, {k: np.asarray(v)[graph.src] for k, v in ctrl.broadcast_reference(meas).items()})
    hidden = ~leader.sees[:, None]
    assert np.isnan(leader.x0_dot[hidden[:, 0]]).all()  # the rows of the agents without the leader
    zeros = LeaderView(*(np.where(hidden, 0.0, v) for v in (leader.x0, leader.x0_dot, leader.x0_ddot)), leader.sees)
    args = (d["e"], np.ones((N, 3)), 0.7)
    for with_nan, with_zero in zip(ctrl.received_reference(inbox, leader, *args),
                                   ctrl.received_reference(inbox, zeros, *args), strict=True):
        np.testing.assert_array_equal(with_nan, with_zero)
