"""Chain agents from a scenario file: the agents section checked against P and Q, the shipped arm scenarios run
through the runner (sensors, network, referee, log), PPC's guarantee held at the rule's rate on short horizons,
the deterministic variant reproduced bit for bit, the controller's model apart from the truth, and the closed
loop's energy identity. Full horizons: ``ppc-mj run scenarios/arms/...``."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import ppc_mj
from ppc_mj import AgentController, Command
from ppc_mj.controllers import controller_setup, instantiate
from ppc_mj.controllers.ppc_law import reference_velocity
from ppc_mj.errors import ScenarioError
from ppc_mj.scenario.analysis import feasibility

ROOT = Path(__file__).resolve().parents[1]
ARMS = ROOT / "scenarios" / "arms"
ARM2, ARM2_EXACT, ARM3 = ARMS / "arm2_scenario1.yaml", ARMS / "arm2_scenario1_exact.yaml", ARMS / "arm3_scenario2.yaml"


def raw(path: Path = ARM2, **changes: object) -> dict:
    """The scenario file's mapping with dotted-key ``changes`` (None deletes the key)."""
    doc = yaml.safe_load(path.read_text())
    for key, value in changes.items():
        *parents, last = key.split("__")
        node = doc
        for p in parents:
            node = node.setdefault(p, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return doc


def build(doc: dict) -> ppc_mj.Scenario:
    return ppc_mj.scenario_from_dict(copy.deepcopy(doc), ROOT)


@pytest.mark.parametrize(("changes", "message"), [
    ({"graph__formation": {"2": [0.1, 0.2, 0.3]}},
     r"graph\.formation\.2: 3 values for arm2\.xml with 2 joints \(shoulder, elbow\); give 2"),
    ({"graph__formation": None, "graph__offsets": {"1,2": [0.1]}}, r"graph\.offsets\.1,2: 1 value for arm2\.xml"),
    ({"leader": {"type": "cone"}}, r"leader\.type: 'cone' is an attitude .* use a leader of their width"),
    ({"leader__offset": [0.1, 0.2, 0.3]}, r"leader\.offset: 3 values for arm2\.xml with 2 joints"),
    ({"agents__parameters": {"fore.mass": 1.0}}, r"agents\.parameters\.fore\.mass: not a parameter of arm2\.xml"),
    ({"agents__parameters": {"fore.m": -1.0}}, r"agents\.parameters\.fore\.m: .*mass must exceed"),
    ({"agents__parameters": {"elbow.damping": -0.1}}, r"agents\.parameters\.elbow\.damping: -0\.1 is negative"),
    ({"agents__model": "no_such_arm.xml"}, r"agents\.model: no_such_arm\.xml does not exist"),
    ({"agents__count": None}, r"agents\.count: required key is missing"),
    ({"agents__initial_state": {"x": [[0.1, 0.2]] * 5}}, r"agents\.initial_state\.x: 5 rows for 6 agents"),
    ({"agents__initial_state": {"x": [[0.1, 0.2, 0.3]] * 6}}, r"agents\.initial_state\.x\.0: 3 values"),
    ({"agents__initial_state": {"x": [[1e30, 0.2]] + [[0.1, 0.2]] * 5}}, r"agents\.initial_state\.x\.0\.0: "),
    ({"graph__formation": {"3": [0.1, 1e30]}}, r"graph\.formation\.3\.1: "),
    ({"spacecraft": {"count": 6, "inertia": {k: 1.0 for k in ("xx", "yy", "zz", "xy", "xz", "yz")}}},
     r"spacecraft: a scenario of agents\.kind: chain has no spacecraft section"),
    ({"controller__initial_estimate": {"values": [1.0] * 6}},
     r"controller\.initial_estimate\.values: 6 values for arm2\.xml .*; give 24"),
    ({"controller__performance__rho0": [[0.5, 0.5, 0.5]] * 6}, r"controller\.performance\.rho0\.0: 3 values"),
    ({"controller__backend": "fast"}, r"controller\.backend: controller\.type 'ppc' backend 'fast' serves spacecraft "
                                      r"agents only .*set controller\.backend: reference"),
    ({"controller__coriolis": "paper"}, r"controller\.coriolis: 'paper' is a spacecraft's factorisation"),
    ({"navigation": {"estimator": "mekf"}}, r"navigation\.estimator: 'mekf' estimates a spacecraft's attitude"),
])
def test_a_chain_scenario_is_checked_against_its_width_with_messages_that_name_the_key(changes, message):
    """Every per-coordinate key against P, every per-parameter key against Q, and what only spacecraft have:
    a ScenarioError naming the key, what the agents are and what to give."""
    doc = raw(**changes)
    with pytest.raises(ScenarioError, match=message):
        scn = build(doc)
        controller_setup(scn)  # the controller's own checks (its options against the kind)
        ppc_mj.simulate(scn, quiet=True)


def test_a_spacecraft_scenario_names_its_missing_section():
    doc = raw(ROOT / "scenarios" / "scenario1_1khz.yaml", spacecraft=None)
    with pytest.raises(ScenarioError, match=r"spacecraft: required key is missing \(or give agents: \{kind: chain"):
        build(doc)


def test_parameter_overrides_are_the_truth_the_physics_simulates():
    """agents.parameters changes the truth by name: the scenario's theta and the plant's MuJoCo model (its mass
    matrix is Pinocchio's with that theta: ChainPlant checks it), never the controller's model."""
    from ppc_mj.loop.runner import loop_parts

    scn = build(raw(agents__parameters={"fore.m": 0.9, "shoulder": {"damping": 0.7}}))  # nested as --set writes it
    names = list(scn.kind.theta_names)
    assert scn.theta[names.index("fore.m")] == 0.9 and scn.theta[names.index("shoulder.damping")] == 0.7
    plant = loop_parts(scn)[0]
    assert plant.model.body("arm1/fore").mass[0] == pytest.approx(0.9)
    assert plant.model.dof_damping[0] == pytest.approx(0.7)
    setup = controller_setup(scn)
    assert not np.allclose(setup.model.theta, scn.theta)


def test_the_controllers_model_is_not_the_truth():
    """The controller is handed the chain's structure with nominal parameters (unit bodies, no armature or
    damping) and no true parameter; its estimates are the truth perturbed, each agent's differently, within the
    scenario's relative error (a rigid body's: masses positive)."""
    scn = build(raw())
    setup = controller_setup(scn)
    assert setup.kind == "chain" and setup.model.P == 2 and setup.model.theta_true is None
    assert not np.any(np.isclose(setup.model.theta, scn.theta) & (scn.theta != 0))
    th = np.asarray(setup.theta_hat0)
    assert th.shape == (6, 24) and not np.any(np.all(th == scn.theta, axis=1))
    assert len({row.tobytes() for row in th}) == 6
    masses = [list(scn.kind.theta_names).index(f"{b}.m") for b in ("upper", "fore")]
    assert np.all(np.abs(th[:, masses] / scn.theta[masses] - 1.0) < 0.3)


@pytest.fixture(scope="module")
def arm2_run():
    """arm2_scenario1 for 1 s through the runner (reference backend, adapting)."""
    scn = ppc_mj.load_scenario(ARM2, ["duration=1.0"])
    return scn, ppc_mj.simulate(scn, quiet=True)


def test_the_planar_arms_keep_the_envelope_at_the_rules_rate(arm2_run):
    """At 5 kHz, which the rule (kappa sampled over the arm's configurations) says holds, the referee finds
    every |e_ij| < rho_ij on the true joint state for 1 s (measured max |xi| 0.504, at the start); the estimates
    adapt; the series are P and Q wide with the chain's names."""
    scn, r = arm2_run
    feas = feasibility(scn)
    assert feas.feasible and feas.required_control_rate_hz < scn.control_rate and feas.kappa > 1.0
    assert r.status == "completed" and r.metrics["max_abs_xi"] < 1.0 and not r.metrics["envelope_violated"]
    s = r.series
    assert s["q"].shape == (100, 6, 2) and s["q_dot"].shape == (100, 6, 2) and s["u"].shape == (100, 6, 2)
    assert s["theta_hat"].shape == (100, 6, 24) and "omega" not in s
    assert list(s["coordinate_names"]) == ["shoulder", "elbow"] and list(s["theta_names"])[:2] == ["upper.m",
                                                                                                   "upper.mcx"]
    assert np.abs(s["theta_hat"][-1] - s["theta_hat"][0]).max() > 1e-4
    np.testing.assert_allclose(s["xi"], s["e"] / s["rho"])
    np.testing.assert_array_equal(s["u"], s["tau"])  # a chain's command is its joint torque


def test_at_a_rate_the_rule_rejects_the_envelope_is_lost_after_the_predicted_time():
    """At 500 Hz the rule predicts that the sampled loop of the planar arms loses stability at t_f (2.70 s); the
    referee finds the envelope breached after t_f and within 1 s of it (measured 3.33 s), on a joint."""
    scn = ppc_mj.load_scenario(ARM2, ["control_rate=500", "duration=4"])
    feas = feasibility(scn)
    assert not feas.feasible and feas.predicted_failure_time is not None
    r = ppc_mj.simulate(scn, quiet=True, feas=feas)
    assert r.status == "breach" and "joint" in r.message
    assert feas.predicted_failure_time < r.metrics["end_time"] < feas.predicted_failure_time + 1.0


def test_the_spatial_arms_keep_the_envelope_on_scenario_2s_ring():
    """arm3_scenario2 (three joints, the directed ring, the faster leader) at 5 kHz for 0.5 s: the rule holds
    and the referee finds no breach (measured max |xi| 0.50)."""
    scn = ppc_mj.load_scenario(ARM3, ["duration=0.5"])
    assert feasibility(scn).feasible
    r = ppc_mj.simulate(scn, quiet=True)
    assert r.status == "completed" and r.metrics["max_abs_xi"] < 1.0
    assert r.series["q"].shape[1:] == (6, 3)


def test_the_baselines_run_on_chains():
    """chung2009 and smc are Lagrangian laws: on the planar arms they run with the chain's regressor (their
    own default gains) and return joint torques."""
    for kind in ("chung2009", "smc"):
        scn = ppc_mj.load_scenario(ARM2, ["duration=0.1", f"controller.type={kind}", "controller.gains={}"])
        r = ppc_mj.simulate(scn, quiet=True)
        assert r.status == "completed", (kind, r.message)
        assert r.series["u"].shape == (10, 6, 2) and np.all(np.isfinite(r.series["u"]))


class JointPD(AgentController):
    """Per agent: joint-space PD on the neighbourhood error, returned as the joint torque (Command.tau)."""

    def command(self, t, meas, inbox, leader):
        assert meas.x.shape == (2,) and meas.omega_B.shape == (0,) and inbox["x"].shape[1] == 2
        e, e_dot = self.setup.neighbourhood_error(meas, inbox, leader)
        return Command(tau=-5.0 * e - 1.0 * e_dot, diagnostics={"e": e})


class BodyTorque(JointPD):
    """A spacecraft's command on a chain: refused with what a chain's command is."""

    def command(self, t, meas, inbox, leader):
        return Command(np.zeros(2))


def test_a_per_agent_controller_sees_p_wide_views_and_returns_joint_torques():
    scn = ppc_mj.load_scenario(ARM2, ["duration=0.05"])
    r = ppc_mj.simulate(scn, controller=instantiate(JointPD, controller_setup(scn)), quiet=True)
    assert r.status == "completed", r.message
    bad = ppc_mj.simulate(scn, controller=instantiate(BodyTorque, controller_setup(scn)), quiet=True)
    assert bad.status == "error" and "without tau" in bad.message and "Command(tau=" in bad.message


def test_the_deterministic_variant_is_reproduced_bit_for_bit():
    """arm2_scenario1_exact (the true parameters, Gamma 0, an explicit initial state): two runs give the same
    bits in every series, the estimates stay the truth, and no random draw depends on the seed."""
    scn = ppc_mj.load_scenario(ARM2_EXACT, ["duration=0.3"])
    assert np.array_equal(np.asarray(controller_setup(scn).theta_hat0), np.tile(scn.theta, (6, 1)))
    first = ppc_mj.simulate(scn, quiet=True).series
    second = ppc_mj.simulate(ppc_mj.load_scenario(ARM2_EXACT, ["duration=0.3", "seed=7"]), quiet=True).series
    for name in first:
        assert np.asarray(first[name]).tobytes() == np.asarray(second[name]).tobytes(), name
    np.testing.assert_array_equal(first["theta_hat"], np.broadcast_to(scn.theta, first["theta_hat"].shape))


def test_the_closed_loops_energy_identity():
    """With the exact feedforward (the deterministic variant) the loop is M s_dot + C s = -K_v s (eqs. 1, 7c), so
    V = 1/2 s^T M(x) s with s = x_dot - v_d (7b) obeys dV/dt = -K_v |s|^2 (skew-symmetry of M_dot - 2C): from the
    logged true joint state, the reported e and rho (v_d of eq. 7a) and the truth's M, V(t) - V(0) equals
    -K_v int |s|^2 dt to 1 % of V(0) (measured 0.26 %, the zero-order hold's error) and V decreases."""
    scn = ppc_mj.load_scenario(ARM2_EXACT, ["duration=0.3", "log_rate=5000"])
    s = ppc_mj.simulate(scn, quiet=True).series
    g = scn.controller.gains
    _, v_d, _ = reference_velocity(s["reported_e"], np.zeros_like(s["reported_e"]), s["reported_rho"],
                                   np.zeros_like(s["reported_rho"]), g["kp"])
    vel = s["q_dot"] - v_d  # (T, N, P)
    truth = scn.kind.model(scn.theta)
    M = truth.mass_matrix(s["q"].reshape(-1, 2)).reshape(*vel.shape, 2)
    V = 0.5 * np.einsum("tni,tnij,tnj->t", vel, M, vel)
    dt = 1.0 / scn.log_rate
    sq = np.einsum("tni,tni->t", vel, vel)
    dissipated = g["kv"] * np.concatenate([[0.0], np.cumsum(0.5 * (sq[1:] + sq[:-1]) * dt)])
    assert V[0] > 1e-3
    assert np.abs(V - V[0] + dissipated).max() < 0.01 * V[0]
    assert np.all(np.diff(V) < 0)


def test_the_compiled_engine_refuses_chains_with_what_to_give():
    """The learning environment's compiled engine steps the spacecraft's compiled period: it refuses a chain
    scenario with a typed error that says what to give (the environment itself steps chains on
    ``envs.chains.ChainEngine``; check-controller takes chains: tests/test_contract_chain.py)."""
    from ppc_mj.envs.engine import Engine

    with pytest.raises(ScenarioError, match=r"agents\.kind: .* the compiled engine steps spacecraft: build "
                       r"envs\.chains\.ChainEngine"):
        Engine(ppc_mj.load_scenario(ARM2))


def test_a_sweep_varies_a_chains_true_parameters_by_name(tmp_path):
    """A sweep over the truth of the planar arms (the forearm's mass, by its name) and the seed: every sample
    runs through the runner, and each sample's scenario holds the mass it drew."""
    from ppc_mj.studies.sweep import make_sweep, run_sweep

    base = ppc_mj.load_scenario(ARM2, ["duration=0.05"]).raw
    sweep = make_sweep(base, 2, 3, ["seed", "agents.parameters.fore.m=uniform(0.5, 1.0)"], source=str(ARM2))
    report = run_sweep(sweep, tmp_path, "local", workers=1, quiet=True)
    assert report.ran == 2
    masses = [yaml.safe_load(p.read_text())["agents"]["parameters"]["fore"]["m"]
              for p in sorted(tmp_path.glob("samples/*/scenario.yaml"))]
    assert len(masses) == 2 and all(0.5 <= m <= 1.0 for m in masses) and masses[0] != masses[1]
    assert all(json.loads(p.read_text())["status"] == "completed" for p in tmp_path.glob("samples/*/result.json"))
