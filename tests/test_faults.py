"""Faults act in the plant, sensor and link paths and have exactly the effect they name.

Short runs of the paper's scenario 1 at 1 kHz (reference backend). Each test checks the fault against
an independent truth: MuJoCo's own actuator forces, scipy's rotations for the sensor noise, a dense
recomputation of e_i (eq. 3) from the logged states, conservation of angular momentum for a failed
spacecraft, and the graph's Assumption A.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_GRAPHS, PAPER_THETA, paper_raw
from scipy.spatial.transform import Rotation

import ppc_mj.loop.runner as runner
from ppc_mj import cli
from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.controllers.base import Inbox
from ppc_mj.loop.network import Network
from ppc_mj.loop.sensors import Sensors
from ppc_mj.maths.graph import Graph
from ppc_mj.scenario.faults import Impairments

FAULT_SCENARIOS = sorted((Path(__file__).parents[1] / "scenarios" / "faults").glob("*.yaml"))
FEASIBLE = {"controller.performance.rho_inf": 0.2}


@pytest.fixture
def captured(monkeypatch):
    """The plant a run builds, and every sensor reading (MRP, gyro) with the true state beside it."""
    seen: dict = {"readings": []}
    build_plant = runner.Plant.build

    def plant(*args, **kwargs):
        seen["plant"] = built = build_plant(*args, **kwargs)
        return built

    class Recorded(Sensors):
        def read(self, quat, omega, *noise):
            m = super().read(quat, omega, *noise)
            seen["readings"].append((m.x, m.omega_B, quat.copy(), omega.copy()))
            return m

    monkeypatch.setattr(runner.Plant, "build", plant)
    monkeypatch.setattr(runner, "Sensors", Recorded)
    return seen


def dense_error(q: np.ndarray, q_neighbour: np.ndarray, q_leader: np.ndarray, graph: Graph,
                weight: np.ndarray | None = None) -> np.ndarray:
    """Eq. (3) with dense matrices: e_i = sum_j a_ij (x_i - x_j) + a_i0 (x_i - x0), no offsets."""
    A = np.zeros((graph.n, graph.n))
    A[graph.dst, graph.src] = 1.0 if weight is None else weight
    return (A.sum(1)[:, None] * q - np.einsum("ij,tjk->tik", A, q_neighbour)
            + graph.a0[:, None] * (q - q_leader[:, None, :]))


# --- actuator saturation ---------------------------------------------------------------------------------
def test_torque_limit_is_applied_by_mujoco(paper_scenario, captured):
    limit = 1.0
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.3, "faults.torque_limit": limit})
    applied = []
    result = simulate(scn, on_sample=lambda log, rows: applied.append(captured["plant"].data.actuator_force.copy()))
    applied = np.abs(np.array(applied))
    assert result.status == "completed"
    assert np.abs(result.series["u"]).max() > 5 * limit  # the controller asked for more than the limit...
    assert applied.max() <= limit  # ...and MuJoCo applied at most the limit
    assert np.isclose(applied.max(), limit)  # saturated, not merely small
    assert result.metrics["faults"]["torque_limit"] == limit


# --- sensor noise ----------------------------------------------------------------------------------------
def test_sensor_noise_has_the_stated_statistics(paper_scenario, captured):
    """What the controller reads differs from MuJoCo's state by the stated white noise."""
    att, rate = 0.002, 0.0005
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.5, "faults.sensor_noise": {"attitude": att, "rate": rate}})
    simulate(scn)
    mrp_read, omega_read, quat_true, omega_true = (np.array(a) for a in zip(*captured["readings"], strict=True))
    rot = (Rotation.from_quat(quat_true.reshape(-1, 4), scalar_first=True).inv()
           * Rotation.from_mrp(mrp_read.reshape(-1, 3))).as_rotvec()
    gyro = (omega_read - omega_true).reshape(-1, 3)
    assert len(rot) == 500 * 6  # one reading per control period and spacecraft
    for noise, std in ((rot, att), (gyro, rate)):
        assert np.allclose(noise.std(axis=0), std, rtol=0.05)
        assert np.all(np.abs(noise.mean(axis=0)) < 4 * std / np.sqrt(len(noise)))
    assert abs(np.corrcoef(rot[:, 0], gyro[:, 0])[0, 1]) < 0.1  # independent streams


def test_sensor_noise_is_seeded_and_changes_the_run(paper_scenario):
    noisy = {**FEASIBLE, "duration": 0.2, "faults.sensor_noise": {"attitude": 0.001, "rate": 0.001}}
    a, b = simulate(paper_scenario(1, noisy)), simulate(paper_scenario(1, noisy))
    clean = simulate(paper_scenario(1, {**FEASIBLE, "duration": 0.2}))
    other = paper_scenario(1, {**noisy, "seed": 2})
    for k in ("q", "omega", "e", "u", "theta_hat"):
        assert np.array_equal(a.series[k], b.series[k])  # bit-identical with the same seed
    assert not np.array_equal(a.series["u"], clean.series["u"])
    assert np.array_equal(a.series["q"][0], clean.series["q"][0])  # noise has its own stream: same x(0)
    assert not np.array_equal(other.x_init, paper_scenario(1, noisy).x_init)


# --- link loss -------------------------------------------------------------------------------------------
def test_link_weights_are_zero_inside_the_window_only():
    graph = Graph.from_neighbors(PAPER_GRAPHS[1], 6)
    scn_faults = load_faults({"link_loss": [{"start": 0.1, "end": 0.2, "links": ["2,1", "1,2"]}]})
    imp = Impairments(scn_faults, graph, 6, 0.001, seed=1)
    t = np.arange(300) * 0.001
    imp.chunk(t)
    down = [k for k, (d, s) in enumerate(zip(graph.dst, graph.src, strict=True)) if {d, s} == {0, 1}]
    inside = (t >= 0.1) & (t < 0.2)
    assert len(down) == 2
    assert np.all(imp.edge_weight[np.ix_(inside, down)] == 0.0)
    assert np.all(imp.edge_weight[np.ix_(~inside, down)] == 1.0)
    assert np.all(np.delete(imp.edge_weight, down, axis=1) == 1.0)


def load_faults(faults: dict):
    """The Faults of the paper's scenario 1 with ``faults`` (validated through the scenario loader)."""
    return scenario_from_dict({**paper_raw(1), "faults": faults}).faults


def test_link_loss_reaches_the_controller(paper_scenario):
    """During the window, e_1 and e_2 are those of the graph without the 1-2 link; outside, of the full one."""
    window = {"start": 0.05, "end": 0.12, "links": ["1,2", "2,1"]}
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.2, "log_rate": 1000.0, "faults.link_loss": [window]})
    s = simulate(scn).series
    graph = scn.graph
    w = np.array([0.0 if {d, src} == {0, 1} else 1.0 for d, src in zip(graph.dst, graph.src, strict=True)])
    full = dense_error(s["q"], s["q"], s["q_leader"], graph)
    cut = dense_error(s["q"], s["q"], s["q_leader"], graph, w)
    inside = (s["t"] >= 0.05) & (s["t"] < 0.12)
    # What the controller saw lost the link; the referee's task did not.
    assert np.allclose(s["reported_e"][inside], cut[inside], rtol=0, atol=1e-12)
    assert np.allclose(s["reported_e"][~inside], full[~inside], rtol=0, atol=1e-12)
    assert np.allclose(s["e"], full, rtol=0, atol=1e-12)
    assert np.abs(full[inside][:, :2] - cut[inside][:, :2]).min() > 1e-6  # the two really differ


@pytest.mark.parametrize(("graph", "links", "holds", "problem"), [
    (2, ["2,1"], False, "not balanced"),  # a directed ring with one link down is a path
    (1, ["2,1"], False, "not balanced: agent 1"),  # one direction of an undirected link
    (1, ["2,1", "1,2"], True, None),  # the undirected ring minus one edge is still connected
])
def test_assumption_a_report(paper_scenario, graph: int, links: list[str], holds: bool, problem: str | None):
    loss = [{"start": 0.02, "end": 0.04, "links": links}]
    result = simulate(paper_scenario(graph, {**FEASIBLE, "duration": 0.05, "faults.link_loss": loss}))
    (report,) = result.metrics["faults"]["link_loss"]
    assert result.status == "completed"
    assert report["assumption_a_holds"] is holds
    assert report["links"] == links and (report["start"], report["end"]) == (0.02, 0.04)
    assert (report["problem"] is None) if problem is None else (problem in report["problem"])


# --- communication delay ---------------------------------------------------------------------------------
def test_network_delivers_broadcasts_late():
    graph = Graph.from_neighbors(PAPER_GRAPHS[2], 6)
    net = Network(graph, delay=3)
    sent = [np.full((6, 3), float(k)) + np.arange(6)[:, None] for k in range(8)]
    for k, x in enumerate(sent):
        rec = net.exchange(0, {"x": x, "x_dot": -x}, None, Inbox(np.ones(len(graph.src))))
        old = sent[max(k - 3, 0)]
        assert np.array_equal(rec["x"], old[graph.src]) and np.array_equal(rec["x_dot"], -old[graph.src])


def test_delay_lags_neighbour_states_by_the_stated_time(paper_scenario):
    """e_i(t) = sum_j (x_i(t) - x_j(t - delay)) + a_i0 (x_i(t) - x0(t)), from the logged true states."""
    delay, dt = 0.005, 0.001
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.1, "log_rate": 1000.0, "faults.delay": delay})
    s = simulate(scn).series
    lag = round(delay / dt)
    late = s["q"][np.maximum(np.arange(len(s["t"])) - lag, 0)]
    assert np.allclose(s["reported_e"], dense_error(s["q"], late, s["q_leader"], scn.graph), rtol=0, atol=1e-12)
    assert not np.allclose(s["reported_e"], dense_error(s["q"], s["q"], s["q_leader"], scn.graph), rtol=0, atol=1e-6)
    assert np.allclose(s["e"], dense_error(s["q"], s["q"], s["q_leader"], scn.graph), rtol=0, atol=1e-12)


# --- agent failure ---------------------------------------------------------------------------------------
def test_failed_agent_gets_no_torque_and_keeps_its_momentum(paper_scenario, captured):
    when, agent = 0.1, 3
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.3, "log_rate": 1000.0,
                             "faults.agent_failure": [{"agent": agent, "time": when}]})
    forces = []
    result = simulate(scn, on_sample=lambda log, rows: forces.append(
        captured["plant"].data.actuator_force.reshape(6, 3).copy()))
    s, forces = result.series, np.array(forces)  # one sample per one-step chunk: the torque held over it
    after = s["t"] >= when
    assert np.all(forces[after, agent - 1] == 0.0)
    assert np.all(np.abs(forces[~after, agent - 1]).max(axis=-1) > 0.0)
    assert np.abs(forces[after][:, [k for k in range(6) if k != agent - 1]]).max() > 0.0
    # no torque on a free rigid body: its inertial angular momentum R J omega stays constant
    xx, yy, zz, xy, xz, yz = PAPER_THETA
    J = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    k = np.flatnonzero(after)[1:]  # states logged from the first step after the failure on
    h = np.einsum("tij,jk,tk->ti", Rotation.from_mrp(s["q"][k, agent - 1]).as_matrix(), J, s["omega"][k, agent - 1])
    assert np.abs(h - h[0]).max() < 1e-9 * np.abs(h).max()
    h_others = np.einsum("tij,jk,tk->ti", Rotation.from_mrp(s["q"][k, 0]).as_matrix(), J, s["omega"][k, 0])
    assert np.abs(h_others - h_others[0]).max() > 1e-3 * np.abs(h_others).max()  # a driven one does not


# --- a fault never ends in a traceback -------------------------------------------------------------------
def test_fault_that_breaks_the_envelope_ends_cleanly(tmp_path: Path, capsys):
    """A torque limit far too small: status "breach", exit code 3, partial results on disk."""
    import yaml

    raw = paper_raw(1, {"duration": 5.0, "controller.performance.decay": 2.0, "faults.torque_limit": 1e-3})
    path = tmp_path / "weak.yaml"
    path.write_text(yaml.safe_dump(raw))
    code = cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    series = np.load(tmp_path / "out" / "timeseries.npz")
    assert code == cli.EXIT_EARLY
    assert metrics["status"] == "breach" and metrics["max_abs_xi"] >= 1.0
    assert 0 < metrics["end_time"] < 5.0
    assert 0 < len(series["t"]) < 500 and np.all(np.isfinite(series["e"]))
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("path", FAULT_SCENARIOS, ids=[p.stem for p in FAULT_SCENARIOS])
def test_fault_scenarios_are_scenario_1_with_one_fault(path: Path):
    """Each shipped fault scenario is the 1 kHz scenario 1 with exactly one fault switched on."""
    base = load_scenario(path.parents[1] / "scenario1_1khz.yaml")
    scn = load_scenario(path)
    assert scn.faults != base.faults
    changed = [k for k, v in scn.faults.items.items() if v != base.faults[k]]
    assert len(changed) == 1  # sensor noise (attitude and rate) is one fault
    assert np.array_equal(scn.x_init, base.x_init) and np.array_equal(scn.controller.theta_hat0,
                                                                       base.controller.theta_hat0)
    assert (scn.timestep, scn.control_rate, scn.controller.performance.rho_inf) == (0.001, 1000.0, 0.2)
    assert set(scn.raw) - {"faults"} == set(base.raw)
    assert len(FAULT_SCENARIOS) == 5
