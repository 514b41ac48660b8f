"""ppc_mj.envs on chain agents (robot arms): the PettingZoo and Gymnasium conformance checks, an episode is the
run of its policy as a PolicyController bit for bit (sensor noise, link delay and a held decision included),
batched copies are their seeds' episodes, a copy that ends is reset alone, and the observation's neighbourhood
error and the reward are eq. (3) on the plant's own joint state."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test
from test_envs import Recorded, episode, rows

import ppc_mj
from ppc_mj.envs import FormationAttitudeEnv, JointEnv, PolicyController, VectorFormationEnv
from ppc_mj.errors import Diverged, ScenarioError
from ppc_mj.loop.runner import run
from ppc_mj.maths.formation import neighbourhood_error

ROOT = Path(__file__).resolve().parents[1]
ARM2 = ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml"
ARM3 = ROOT / "scenarios" / "arms" / "arm3_scenario2.yaml"
NOISY = "faults={sensor_noise: {attitude: 0.002, rate: 0.01}, delay: 0.0006}"  # 3 control periods of delay


def scenario(path: Path, duration: float, *more: str) -> ppc_mj.scenario.build.Scenario:
    return ppc_mj.load_scenario(path, [f"duration={duration}", *more])


def linear(p: int, size: int, seed: int = 0):
    w = np.random.default_rng(seed).normal(scale=4.0, size=(p, size))
    return lambda o: o @ w.T


def test_parallel_api_on_arms():
    env = FormationAttitudeEnv(scenario(ARM2, 0.01))
    assert env.possible_agents[0] == "chain_1" and env.action_space("chain_1").shape == (2,)
    parallel_api_test(env, num_cycles=60)


def test_single_agent_view_of_arms_passes_gymnasium_check_env():
    env = JointEnv(scenario(ARM3, 0.01))
    assert env.action_space.shape == (18,) and env.action_space.high[0] == ppc_mj.envs.policy.DEFAULT_JOINT_TORQUE_BOUND
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("path,hold,more", [(ARM2, 1, NOISY), (ARM3, 3, "seed=4")], ids=["arm2-noise-delay",
                                                                                     "arm3-hold3"])
def test_an_episode_on_arms_is_the_run_of_its_policy_as_a_controller(path, hold, more):
    # isolation none: the run's controller is this very object, so what it observed is compared too
    scn = scenario(path, 0.02, more, "controller.isolation=none", f"controller.decision_period={hold * 0.0002}")
    env = FormationAttitudeEnv(scn)
    assert env.decision_periods == hold
    policy = linear(scn.p, env.engine.size)
    seen, torques = episode(env, policy)
    assert np.abs(np.array(torques)).max() == env.torque_bound  # some torque was clipped
    recorded = Recorded(policy)
    result = run(scn, PolicyController(ppc_mj.controller_setup(scn), recorded))
    assert result.status == "completed"
    assert len(recorded.seen) == len(torques)
    np.testing.assert_array_equal(np.array(recorded.seen), np.array(seen[:-1]))  # what it observed, bit for bit
    per_log = scn.steps_per_log // scn.steps_per_control
    u_env = np.repeat(np.array(torques), hold, axis=0)
    np.testing.assert_array_equal(result.series["u"], u_env[::per_log][:len(result.series["u"])])
    assert env.engine.t == pytest.approx(scn.duration)


def copies_trace(scn, policy, copies=3, mode="NextStep", steps=None, decision_period=None):
    venv = VectorFormationEnv(scn, copies, decision_period=decision_period, autoreset_mode=mode)
    obs, info = venv.reset(seed=11)
    out = [(obs, None, None, None, info)]
    while (not venv.done) if steps is None else len(out) <= steps:
        out.append(venv.step(policy(obs)))
        obs = out[-1][0]
    return venv, out


def test_copies_of_arms_are_the_episodes_of_their_seeds():
    scn = scenario(ARM2, 0.01, NOISY)
    policy = linear(2, FormationAttitudeEnv(scn).engine.size, 1)
    act = lambda obs: np.clip(policy(obs), -20, 20)  # noqa: E731
    _, out = copies_trace(scn, act)
    got = np.array([o for o, *_ in out])
    env = FormationAttitudeEnv(scn)
    for b in (0, 2):
        obs, _ = env.reset(seed=11 + b)
        want = [rows(obs)]
        while env.agents:
            obs, *_ = env.step(dict(zip(env.possible_agents, act(want[-1]), strict=True)))
            want.append(rows(obs))
        np.testing.assert_array_equal(got[:, b], np.array(want))
    assert not np.array_equal(got[0, 0], got[0, 1])  # different seeds, different initial joint angles


def pushed(copy: int):
    """Joint damping for every copy, and full torque on copy ``copy`` (which then leaves the envelope)."""
    full = np.zeros((3, 1, 1))
    full[copy] = 1.0 if copy >= 0 else 0.0
    return lambda obs: np.where(full > 0, 20.0, np.clip(-5.0 * obs[..., 2:4], -20, 20))


def test_an_arm_copy_that_terminates_is_reset_alone_and_the_others_go_on_unchanged():
    scn = scenario(ARM2, 1.0)
    _, calm = copies_trace(scn, pushed(-1), steps=60, decision_period=0.002)
    _, push = copies_trace(scn, pushed(1), steps=60, decision_period=0.002)
    end = next(i for i, (_, _, term, _, _) in enumerate(push[1:], start=1) if term[1])
    assert 1 < end < 55 and push[end][4]["terminated_by"][1] == "left the envelope"
    assert push[end][1][1].sum() < -3.0 * scn.n * (scn.duration - end * 0.002) * 0.999  # the exit cost
    for (o_c, r_c, *_), (o_p, r_p, term, _, _) in zip(calm[1:], push[1:], strict=True):  # copies 0, 2: bit for bit
        np.testing.assert_array_equal(o_c[[0, 2]], o_p[[0, 2]])
        np.testing.assert_array_equal(r_c[[0, 2]], r_p[[0, 2]])
        assert not term[[0, 2]].any()
    # NEXT_STEP: the step after the end resets copy 1 alone: its first observation, reward 0, its clock at 0,
    # the first episode of its next seed
    obs, reward, term, trunc, info = push[end + 1]
    assert not term[1] and not trunc[1] and np.all(reward[1] == 0.0) and info["t"][1] == 0.0
    env = FormationAttitudeEnv(scn, decision_period=0.002)
    np.testing.assert_array_equal(obs[1], rows(env.reset(seed=int(info["seeds"][1]))[0]))
    step, *_ = env.step({a: np.full(2, 20.0) for a in env.possible_agents})
    np.testing.assert_array_equal(push[end + 2][0][1], rows(step))
    # SAME_STEP: reset in the step it ends, its last observation in info["final_obs"]
    _, same = copies_trace(scn, pushed(1), mode="SameStep", steps=end + 1, decision_period=0.002)
    obs, _, term, _, info = same[end]
    assert term[1] and info["_final_obs"].tolist() == [False, True, False]
    np.testing.assert_array_equal(info["final_obs"][1], push[end][0][1])
    np.testing.assert_array_equal(obs[1], push[end + 1][0][1])


def test_the_observation_holds_eq3_and_the_reward_is_the_referee_on_the_joint_state():
    scn = scenario(ARM3, 0.01, "graph.neighbors={1: [0, 6, 4], 2: [1], 3: [2], 4: [3, 1], 5: [4], 6: [5]}")
    env = FormationAttitudeEnv(scn)
    rng = np.random.default_rng(5)
    x, x_dot = scn.x_init + rng.normal(scale=0.05, size=(scn.n, 3)), rng.normal(scale=0.3, size=(scn.n, 3))
    obs, _ = env.reset(options={"state": (x, x_dot)})
    o = rows(obs)
    col = {name: k for k, name in enumerate(env.observation_names())}
    pick = lambda prefix: o[:, [col[f"{prefix}[{c}]"] for c in range(3)]]  # noqa: E731
    np.testing.assert_array_equal(pick("x"), x)  # the encoders, without noise
    # eq. (3) from the row alone: sum over real slots a (x_i - x_j + c_ij), plus a_i0 (x_i - x0 + c_i0)
    e_row = pick("leader.x0") * 0.0
    for s in range(env.engine.layout.slots):
        weight = (o[:, col[f"in{s}.mask"]] * o[:, col[f"in{s}.a"]])[:, None]
        e_row += weight * (pick("x") - pick(f"in{s}.x") + pick(f"in{s}.c"))
    e_row += o[:, [col["leader.a0"]]] * (pick("x") - pick("leader.x0") + pick("leader.c0"))
    g = scn.graph
    x0, x0_dot, _ = scn.leader.evaluate(0.0)
    e, _ = neighbourhood_error(g, x, x_dot, x[g.src], x_dot[g.src], np.ones(len(g.src)), x0, x0_dot)
    np.testing.assert_allclose(e_row, e, rtol=0, atol=1e-15)
    # rho0: auto sizes the envelope on the state the episode starts from
    envelope = ppc_mj.scenario.build.initial_envelope(dataclasses.replace(scn, x_init=x, x_dot_init=x_dot))
    np.testing.assert_array_equal(pick("rho"), envelope.rho(0.0))
    # one step with torques beyond the bound: they are clipped, and the reward is -(|xi|^2 + 0.01 |u|^2) dt with
    # xi eq. (3) on MuJoCo's joint state after the period over rho(t)
    u = rng.uniform(-30.0, 30.0, size=(scn.n, 3))
    _, rewards, *_ = env.step(dict(zip(env.possible_agents, u, strict=True)))
    q, q_dot = env.engine.joint_state()
    t = scn.control_period
    x0, x0_dot, _ = scn.leader.evaluate(t)
    e, _ = neighbourhood_error(g, q, q_dot, q[g.src], q_dot[g.src], np.ones(len(g.src)), x0, x0_dot)
    xi = e / envelope.rho(t)
    clipped = np.clip(u, -env.torque_bound, env.torque_bound)
    want = -(np.sum(xi**2, axis=1) + 0.01 * np.sum(clipped**2, axis=1)) * t
    np.testing.assert_allclose([rewards[a] for a in env.possible_agents], want, rtol=1e-12)
    assert not np.allclose(q, x)  # the arms moved


def test_bad_actions_on_arms_are_refused_naming_the_joint():
    env = FormationAttitudeEnv(scenario(ARM2, 0.01))
    env.reset()
    before = env.engine.joint_state()[0].copy()
    u = {a: np.zeros(2) for a in env.agents}
    u["chain_3"] = np.array([0.0, np.inf])
    with pytest.raises(Diverged, match=r"agent 3 \(copy 0\) joint elbow is not finite"):
        env.step(u)
    np.testing.assert_array_equal(env.engine.joint_state()[0], before)
    with pytest.raises(ScenarioError, match=r"2 numbers \(joint torques"):
        env.step({a: np.zeros(3) for a in env.agents})
    with pytest.raises(ScenarioError, match=r"\[2, 6, 2\]"):
        venv = VectorFormationEnv(scenario(ARM2, 0.01), 2)
        venv.reset()
        venv.step(np.zeros((2, 6, 3)))


def test_an_arm_episode_is_recorded_on_request(tmp_path: Path):
    from test_recording import read_rrd, scalars, verify

    path = tmp_path / "arms.rrd"
    env = FormationAttitudeEnv(scenario(ARM2, 0.05), record=path)
    env.reset()
    tau = {a: np.array([1.5, -0.5 * k]) for k, a in enumerate(env.possible_agents)}
    while env.agents:
        env.step(tau)
    assert verify(path).returncode == 0
    temporal, _ = read_rrd(path)
    # one row per log period, named by joint, and the torque each arm was given
    elbow = temporal["/agents/sc3/torque/elbow"]
    np.testing.assert_allclose(elbow["sim_time"], np.arange(0.0, 0.05, 0.01), atol=1e-9)
    np.testing.assert_array_equal(scalars(elbow), -1.0)
