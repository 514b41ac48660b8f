"""ppc_mj.envs: the PettingZoo and Gymnasium conformance checks (with and without sensors), locality of each
agent's observation, an episode is the run of its policy as a PolicyController (the navigation's estimate
included), batched copies are their seeds' episodes, a copy that ends is reset alone, the decision period is
a scenario key recorded with the run, and the reward, termination and seeding say what the documentation
says."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import ppc_mj
from ppc_mj.cli import main
from ppc_mj.envs import FormationAttitudeEnv, JointEnv, PolicyController, VectorFormationEnv
from ppc_mj.errors import ControllerError, ScenarioError
from ppc_mj.loop.runner import run
from ppc_mj.maths.attitude import Z, quat_to_mrp
from ppc_mj.maths.formation import neighbourhood_error

ROOT = Path(__file__).resolve().parents[1]
SCN1 = ROOT / "scenarios" / "scenario1_1khz.yaml"
FAULTS = ROOT / "scenarios" / "faults"
MEKF = ROOT / "scenarios" / "navigation" / "scenario1_1khz_mekf_outage.yaml"  # star tracker, gyro, MEKF


def scenario(path: Path = SCN1, duration: float = 0.05, *more: str) -> ppc_mj.scenario.build.Scenario:
    return ppc_mj.load_scenario(path, [f"duration={duration}", *more])


def rows(obs: dict) -> np.ndarray:
    return np.stack(list(obs.values()))


def linear(size: int, seed: int = 0):
    w = np.random.default_rng(seed).normal(scale=0.05, size=(3, size))
    return lambda o: o @ w.T


@pytest.mark.parametrize("path", [SCN1, MEKF], ids=["ideal", "sensors"])
def test_parallel_api(path):
    parallel_api_test(FormationAttitudeEnv(scenario(path, 0.03)), num_cycles=100)


@pytest.mark.parametrize("path", [SCN1, MEKF], ids=["ideal", "sensors"])
def test_single_agent_view_passes_gymnasium_check_env(path):
    check_env(JointEnv(scenario(path, 0.03)), skip_render_check=True)


def test_an_agent_does_not_observe_a_spacecraft_it_does_not_listen_to():
    scn = scenario()
    g = scn.graph
    j = 2  # agent 3; its listeners are the agents with 3 in their neighbour lists
    listeners = {int(d) for d, s in zip(g.dst, g.src, strict=True) if s == j}
    assert listeners == {1, 3}  # agents 2 and 4 (0-based) of graph.neighbors
    env_a, env_b = FormationAttitudeEnv(scn), FormationAttitudeEnv(scn)
    x = scn.x_init.copy()
    moved = x.copy()
    moved[j] += [0.05, -0.03, 0.02]
    obs_a, _ = env_a.reset(options={"state": (x, scn.omega_init)})
    obs_b, _ = env_b.reset(options={"state": (moved, scn.omega_init)})
    u = {a: np.array([0.01, -0.02, 0.03]) * (k + 1) for k, a in enumerate(env_a.possible_agents)}
    for _ in range(3):  # at reset and after steps: the network delivers only in-edges
        changed = {k for k in range(scn.n) if not np.array_equal(rows(obs_a)[k], rows(obs_b)[k])}
        assert changed == {j} | listeners
        obs_a, *_ = env_a.step(u)
        obs_b, *_ = env_b.step(u)


class Recorded:
    """A policy that keeps every observation it is given."""

    def __init__(self, policy) -> None:
        self.policy, self.seen = policy, []

    def __call__(self, obs):
        self.seen.append(np.array(obs))
        return self.policy(obs)


def episode(env, policy) -> tuple[list, list]:
    """(observations, clipped torques) of one episode of ``env`` under ``policy``."""
    obs, _ = env.reset()
    seen, torques = [rows(obs)], []
    while env.agents:
        u = np.clip(policy(seen[-1]), -env.torque_bound, env.torque_bound)
        torques.append(u)
        obs, *_ = env.step(dict(zip(env.possible_agents, u, strict=True)))
        seen.append(rows(obs))
    return seen, torques


@pytest.mark.parametrize("path,hold", [(FAULTS / "delay.yaml", 1), (FAULTS / "delay.yaml", 4), (MEKF, 1), (MEKF, 3)],
                         ids=["delay", "delay-hold4", "sensors", "sensors-hold3"])
def test_an_episode_is_the_run_of_its_policy_as_a_controller(path, hold):
    # a link delay and link losses (the environment's network is the run's), or the star tracker, gyro and
    # MEKF with its latency (the observation is the navigation's estimate); the decision period as the
    # scenario's key, which the PolicyController built from the same scenario holds
    scn = scenario(path, 0.3, f"controller.decision_period={hold * 0.001}")
    env = FormationAttitudeEnv(scn)
    assert env.decision_periods == hold
    policy = linear(env.engine.size)
    seen, torques = episode(env, policy)
    recorded = Recorded(policy)
    # In the testbed's process, so that what the policy observed in the run is here to compare.
    scn_run = scenario(path, 0.3, f"controller.decision_period={hold * 0.001}", "controller.isolation=none")
    result = run(scn_run, PolicyController(ppc_mj.controller_setup(scn_run), recorded))
    assert result.status == "completed" and result.loop["decision_period"] == pytest.approx(hold * 0.001)
    assert result.loop["isolation"] == "none" and len(recorded.seen) == len(torques)
    np.testing.assert_array_equal(np.array(recorded.seen), np.array(seen[:len(recorded.seen)]))  # what it observed
    per_log = scn.steps_per_log // scn.steps_per_control
    u_env = np.repeat(np.array(torques), hold, axis=0)
    np.testing.assert_array_equal(result.series["u"], u_env[::per_log][:len(result.series["u"])])
    assert len(result.series["u"]) == 30 and env.engine.t == pytest.approx(scn.duration)


@pytest.mark.parametrize("path", [FAULTS / "sensor_noise.yaml", MEKF], ids=["noise", "sensors"])
def test_copies_are_the_episodes_of_their_seeds(path):
    scn = scenario(path, 0.1)
    venv = VectorFormationEnv(scn, 3)
    policy = linear(venv.engine.size, 1)
    obs, info = venv.reset(seed=11)
    assert info["seeds"] == [11, 12, 13]
    got = [obs]
    while not venv.done:
        obs, *_ = venv.step(np.clip(policy(obs), -1, 1))
        got.append(obs)
    got = np.array(got)
    env = FormationAttitudeEnv(scn)
    for b in (0, 2):
        obs, _ = env.reset(seed=11 + b)
        want = [rows(obs)]
        while env.agents:
            obs, *_ = env.step(dict(zip(env.possible_agents, np.clip(policy(want[-1]), -1, 1), strict=True)))
            want.append(rows(obs))
        np.testing.assert_array_equal(got[:, b], np.array(want))
    assert not np.array_equal(got[0, 0], got[0, 1])  # different seeds, different initial attitudes


def pushed(copy: int):
    """Damping for every copy, and full torque on copy ``copy`` (which then leaves the envelope)."""
    def act(obs):
        u = np.clip(-2.0 * obs[..., 6:9], -1, 1)
        if copy >= 0:
            u[copy] = 1.0
        return u
    return act


def test_a_copy_that_terminates_is_reset_alone_and_the_others_go_on_unchanged():
    scn = scenario(MEKF, 4.0)
    def trace(policy, mode="NextStep"):
        venv = VectorFormationEnv(scn, 3, decision_period=0.01, autoreset_mode=mode)
        obs, _ = venv.reset(seed=5)
        out = []
        for _ in range(260):
            obs, reward, term, trunc, info = venv.step(policy(obs))
            out.append((obs, reward, term, trunc, info))
        return out
    calm, push = trace(pushed(-1)), trace(pushed(1))
    end = next(i for i, (_, _, term, _, _) in enumerate(push) if term[1])
    assert 100 < end < 250 and push[end][4]["terminated_by"][1] == "left the envelope"
    assert not any(term.any() or trunc.any() for _, _, term, trunc, _ in calm)
    for (o_c, r_c, *_), (o_p, r_p, term, _, _) in zip(calm, push, strict=True):  # copies 0 and 2: bit for bit
        np.testing.assert_array_equal(o_c[[0, 2]], o_p[[0, 2]])
        np.testing.assert_array_equal(r_c[[0, 2]], r_p[[0, 2]])
        assert not term[[0, 2]].any()
    # NEXT_STEP: the step after the end resets copy 1 alone: its first observation, reward 0, no flag, its
    # clock back to 0; then it is the episode a FormationAttitudeEnv gives on the reset after seed 6's
    obs, reward, term, trunc, info = push[end + 1]
    assert not term[1] and not trunc[1] and np.all(reward[1] == 0.0) and info["t"][1] == 0.0
    assert info["t"][0] == pytest.approx((end + 2) * 0.01)
    env = FormationAttitudeEnv(scn, decision_period=0.01)
    env.reset(seed=6)
    env.reset()
    assert info["seeds"][1] == env.engine.seeds[0]
    want = rows(env.reset(seed=int(info["seeds"][1]))[0])
    np.testing.assert_array_equal(obs[1], want)
    for o_p, *_ in push[end + 2:end + 6]:  # still pushed by full torque
        step, *_ = env.step({a: np.ones(3) for a in env.possible_agents})
        want = rows(step)
        np.testing.assert_array_equal(o_p[1], want)
    # SAME_STEP: the copy is reset in the step it ends, its last observation in info["final_obs"]
    same = trace(pushed(1), "SameStep")
    obs, _, term, _, info = same[end]
    assert term[1] and info["_final_obs"].tolist() == [False, True, False]
    np.testing.assert_array_equal(info["final_obs"][1], push[end][0][1])
    np.testing.assert_array_equal(obs[1], push[end + 1][0][1])
    np.testing.assert_array_equal(same[end + 1][0][[0, 2]], push[end + 1][0][[0, 2]])


def test_without_autoreset_an_ended_copy_waits_for_reset():
    scn = scenario(SCN1, 4.0)
    venv = VectorFormationEnv(scn, 2, decision_period=0.01, autoreset_mode="Disabled")
    obs, _ = venv.reset(seed=5)
    ended_at = None
    for i in range(399):
        obs, reward, term, *_ = venv.step(pushed(1)(obs))
        if ended_at is not None:
            assert np.all(reward[1] == 0.0) and not term[1]  # it holds zero torque and earns nothing
        elif term[1]:
            ended_at = i
    assert ended_at is not None and not venv.done
    *_, trunc, _ = venv.step(pushed(1)(obs))
    assert trunc[0] and venv.done
    with pytest.raises(ScenarioError, match="reset"):
        venv.step(pushed(1)(obs))
    with pytest.raises(ScenarioError, match="autoreset_mode"):
        VectorFormationEnv(scn, 2, autoreset_mode="sometimes")


def test_the_decision_period_is_a_scenario_key_recorded_with_the_run(tmp_path: Path):
    scn = scenario(SCN1, 0.05, "controller.decision_period=0.005")
    assert FormationAttitudeEnv(scn).decision_periods == 5
    given = FormationAttitudeEnv(scenario(SCN1, 0.05), decision_period=0.002).scenario
    assert given.controller.decision_period == 0.002 and given.raw["controller"]["decision_period"] == 0.002
    damp = lambda obs: -0.5 * obs[:, 6:9]  # noqa: E731
    policy = PolicyController(ppc_mj.controller_setup(scn), damp)
    result = ppc_mj.simulate(scn, policy, out=tmp_path / "run")
    assert result.metrics["decision_period"] == pytest.approx(0.005)
    saved = yaml.safe_load((tmp_path / "run" / "scenario.yaml").read_text())
    assert saved["controller"]["decision_period"] == pytest.approx(0.005)
    # an instance that holds its own decision period records it where the scenario had none
    held = PolicyController(ppc_mj.controller_setup(scenario(SCN1, 0.05)), damp, decision_periods=3)
    ppc_mj.simulate(scenario(SCN1, 0.05), held, out=tmp_path / "held")
    saved = yaml.safe_load((tmp_path / "held" / "scenario.yaml").read_text())
    assert saved["controller"]["decision_period"] == pytest.approx(0.003)
    assert json.loads((tmp_path / "held" / "metrics.json").read_text())["decision_period"] == pytest.approx(0.003)
    # a law that acts every control period, or a policy that holds another period, is refused
    with pytest.raises(ControllerError, match=r"controller\.decision_period: 0\.005 s.*'ppc' acts every control"):
        run(scn)
    with pytest.raises(ControllerError, match=r"holds each torque 0\.003 s"):
        run(scn, held)
    with pytest.raises(ScenarioError, match=r"controller\.decision_period: 0\.0015 s is not a whole number"):
        scenario(SCN1, 0.05, "controller.decision_period=0.0015")


def test_observation_rows_hold_what_their_names_say():
    # agents 1 and 4 listen to two spacecraft, the others to one: rows with padding
    scn = scenario(ROOT / "scenarios" / "scenario2_1khz.yaml", 0.02,
                   "graph.neighbors={1: [0, 6, 4], 2: [1], 3: [2], 4: [3, 1], 5: [4], 6: [5]}")
    env = FormationAttitudeEnv(scn)
    names = env.observation_names()
    layout = env.engine.layout
    rng = np.random.default_rng(2)
    n, e = scn.n, len(scn.graph.src)
    meas = ppc_mj.Measurement(*(rng.normal(size=(n, 3)) for _ in range(3)))
    inbox = ppc_mj.Inbox(rng.uniform(size=e), {"x": rng.normal(size=(e, 3)), "x_dot": rng.normal(size=(e, 3))})
    sees = scn.graph.a0 > 0
    lead = rng.normal(size=9)
    view = ppc_mj.LeaderView(*(np.where(sees[:, None], lead[3 * c:3 * c + 3], np.nan) for c in range(3)), sees)
    envelope = ppc_mj.scenario.build.initial_envelope(scn)
    got = layout.build(0.7, meas, inbox, view, envelope)
    col = {name: k for k, name in enumerate(names)}
    degree = np.diff(scn.graph.ptr)
    for i in range(n):
        np.testing.assert_array_equal(got[i, [col[f"x[{c}]"] for c in range(3)]], meas.x[i])
        np.testing.assert_array_equal(got[i, [col[f"omega_B[{c}]"] for c in range(3)]], meas.omega_B[i])
        for s in range(layout.slots):
            k = scn.graph.ptr[i] + s  # the in-edges of i in CSR order
            real = s < degree[i]
            np.testing.assert_array_equal(got[i, [col[f"in{s}.x_dot[{c}]"] for c in range(3)]],
                                          inbox["x_dot"][k] if real else 0.0)
            assert got[i, col[f"in{s}.a"]] == (inbox.weight[k] if real else 0.0)
            assert got[i, col[f"in{s}.mask"]] == float(real)
            np.testing.assert_array_equal(got[i, [col[f"in{s}.c[{c}]"] for c in range(3)]],
                                          scn.graph.offsets[k] if real else 0.0)
        np.testing.assert_array_equal(got[i, [col[f"leader.x0_ddot[{c}]"] for c in range(3)]],
                                      lead[6:9] if sees[i] else 0.0)
        assert got[i, col["leader.a0"]] == (scn.graph.a0[i] if sees[i] else 0.0)
        np.testing.assert_allclose(got[i, [col[f"rho[{c}]"] for c in range(3)]], envelope.rho(0.7)[i], rtol=1e-15)
        assert got[i, col["t"]] == 0.7
    assert degree.min() < layout.slots  # some padding was checked


def test_reward_is_minus_xi_squared_and_torque_squared_on_the_true_state():
    scn = scenario(duration=0.02)
    env = FormationAttitudeEnv(scn)
    env.reset()
    u = np.random.default_rng(3).uniform(-0.5, 0.5, size=(scn.n, 3))
    _, rewards, *_ = env.step(dict(zip(env.possible_agents, u, strict=True)))
    # independently: eq. (3) on the true attitudes (MuJoCo's quaternions) after the period, over rho(t)
    plant, t = env.engine.plant, scn.control_period
    x = quat_to_mrp(plant.quat, scn.x_init)
    x_dot = np.einsum("nij,nj->ni", Z(x), plant.omega)
    x0, x0_dot, _ = scn.leader.evaluate(t)
    e, _ = neighbourhood_error(scn.graph, x, x_dot, x[scn.graph.src], x_dot[scn.graph.src],
                               np.ones(len(scn.graph.src)), x0, x0_dot)
    xi = e / ppc_mj.scenario.build.initial_envelope(scn).rho(t)
    want = -(np.sum(xi**2, axis=1) + 0.01 * np.sum(u**2, axis=1)) * scn.control_period
    np.testing.assert_allclose([rewards[a] for a in env.possible_agents], want, rtol=1e-9)


def test_leaving_the_envelope_terminates_and_charges_the_time_left():
    scn = scenario(duration=3.0)
    env = FormationAttitudeEnv(scn, decision_period=0.01)
    env.reset()
    push = {a: np.full(3, env.torque_bound) for a in env.possible_agents}
    steps, total = 0, 0.0
    while env.agents:
        _, rewards, term, trunc, infos = env.step(push)
        steps += 1
        total = sum(rewards.values())
    info = next(iter(infos.values()))
    assert all(term.values()) and not any(trunc.values())
    assert info["terminated_by"] == "left the envelope" and info["max_abs_xi"] >= 1.0
    assert env.engine.t < scn.duration
    assert total < -3.0 * scn.n * (scn.duration - env.engine.t) * 0.999  # the exit cost of every agent
    free = FormationAttitudeEnv(scn, decision_period=0.01, terminate_on_exit=False)
    free.reset()
    for _ in range(steps):
        _, _, term, _, _ = free.step(push)
    assert not any(term.values()) and free.agents  # outside, and still running


def test_seeded_resets_repeat_and_the_first_is_the_scenarios_own():
    scn = scenario(FAULTS / "sensor_noise.yaml")
    env = FormationAttitudeEnv(scn)
    first, _ = env.reset()
    again, _ = env.reset(seed=scn.seed)
    np.testing.assert_array_equal(rows(first), rows(again))
    assert 0 < np.abs(rows(first)[:, 0:3] - scn.x_init).max() < 0.05  # the scenario's attitudes, with its noise
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(rows(a), rows(b))
    assert not np.array_equal(rows(a), rows(c))


def test_bad_options_are_refused_saying_what_to_change():
    scn = scenario()
    with pytest.raises(ScenarioError, match=r"decision_period.*whole number"):
        FormationAttitudeEnv(scn, decision_period=1.5 * scn.control_period)
    env = FormationAttitudeEnv(scn)
    with pytest.raises(ScenarioError, match="reset"):
        env.step({})
    with pytest.raises(ScenarioError, match="finite"):
        env.reset(options={"state": (np.full((scn.n, 3), np.nan), scn.omega_init)})
    with pytest.raises(ScenarioError, match="copies"):
        VectorFormationEnv(scn, 0)


def test_action_bound_is_the_torque_limit_else_the_default():
    limited = FormationAttitudeEnv(scenario(FAULTS / "torque_limit.yaml"))
    assert limited.action_space("spacecraft_1").high[0] == limited.scenario.faults.torque_limit
    assert FormationAttitudeEnv(scenario()).action_space("spacecraft_1").high[0] == ppc_mj.envs.DEFAULT_TORQUE_BOUND


def test_a_policy_controller_file_runs_and_passes_check_controller(tmp_path: Path, capsys):
    code = textwrap.dedent("""\
        import numpy as np
        from ppc_mj.envs import PolicyController

        class Damp(PolicyController):
            def __init__(self, setup):
                super().__init__(setup, lambda obs: -0.5 * obs[:, 6:9])
        """)
    (tmp_path / "damp.py").write_text(code)
    ref = f"{tmp_path / 'damp.py'}:Damp"
    assert main(["check-controller", ref]) == 0, capsys.readouterr().out
    scn = scenario(SCN1, 0.05, f"controller.type={ref}", "controller.gains={}")
    result = ppc_mj.simulate(scn)
    assert result.status == "completed"
    omega = result.series["omega"]
    np.testing.assert_allclose(result.series["u"], -0.5 * omega, atol=1e-12)  # the policy's torque, logged


def test_render_gives_frames_of_the_formation():
    code = textwrap.dedent(f"""\
        import numpy as np
        from ppc_mj.envs import FormationAttitudeEnv
        env = FormationAttitudeEnv({str(SCN1)!r}, overrides=["duration=0.05"], render_mode="rgb_array",
                                   render_size=(96, 128))
        env.reset()
        a = env.render()
        for _ in range(20):
            env.step({{k: np.full(3, 1.0) for k in env.agents}})
        b = env.render()
        print(a.shape, a.dtype, int(a.std() > 1), int(np.any(a != b)))
        """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"}, check=False)
    if out.returncode and "OpenGL" in out.stderr:
        pytest.skip(f"no EGL here: {out.stderr.strip().splitlines()[-1]}")
    assert out.stdout.split() == ["(96,", "128,", "3)", "uint8", "1", "1"], out.stderr


def test_an_episode_is_recorded_on_request(tmp_path: Path):
    from test_recording import read_rrd, verify

    path = tmp_path / "episode.rrd"
    env = FormationAttitudeEnv(scenario(duration=0.05), record=path)
    env.reset()
    while env.agents:
        env.step({a: np.zeros(3) for a in env.agents})
    assert verify(path).returncode == 0
    temporal, _ = read_rrd(path)
    t = temporal["/agents/sc1/error/x"]["sim_time"]
    np.testing.assert_allclose(t, np.arange(0.0, 0.05, 0.01), atol=1e-9)  # one row per log period


def test_an_action_that_is_not_finite_is_refused_before_anything_moves():
    env = FormationAttitudeEnv(scenario(duration=0.02))
    env.reset()
    before = env.engine.plant.data.qpos.copy()
    u = {a: np.zeros(3) for a in env.agents}
    u["spacecraft_2"] = np.array([0.0, np.nan, 0.0])
    with pytest.raises(ppc_mj.errors.Diverged, match=r"agent 2 \(copy 0\) axis y is not finite"):
        env.step(u)
    np.testing.assert_array_equal(env.engine.plant.data.qpos, before)
    assert env.engine.t == 0.0
    with pytest.raises(ScenarioError, match="3 numbers"):
        env.step({a: np.zeros(4) for a in env.agents})
