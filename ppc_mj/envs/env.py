"""``FormationAttitudeEnv``: a PettingZoo ``ParallelEnv`` of any scenario, each spacecraft an agent that sees
what the controller interface gives it and nothing more; and ``JointEnv``, a single-agent Gymnasium view of
the same episode (one agent commanding every spacecraft, for single-agent tools and ``check_env``).

One env step is one decision: the scenario's ``controller.decision_period`` (default: one control period),
or the ``decision_period`` given, a whole number of control periods with the action held in between.
Sensors (the star tracker, gyro and MEKF of ``spacecraft.sensors``, or faults.sensor_noise), the network's
delay and lost links, failed actuators, wheels, panels and the gravity gradient act as in ``ppc-mj run``
(``envs.engine``); the observation is what the sensors or the navigation give the controller, the reward
the referee's judgement of the true state.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import mujoco
import numpy as np
from pettingzoo import ParallelEnv

from ..errors import PPCError, ScenarioError
from ..maths.attitude import Array
from ..scenario.analysis import feasibility
from ..scenario.build import Scenario, decision_periods, load_scenario
from .chains import engine_for
from .engine import Reward
from .period import DIVERGED, LEFT, TRUNCATED

MAX_SEED = 2**63 - 1
TERMINATED = (LEFT, DIVERGED)
RENDER_SIZE = (480, 640)  # height, width [px]


def agent_names(scn: Scenario) -> list[str]:
    """The agents' names: ``spacecraft_1`` .. ``spacecraft_N``, or a chain scenario's ``chain_1`` .. ``chain_N``."""
    return [f"{scn.kind.name}_{i + 1}" for i in range(scn.n)]


def scenario_of(scenario: Scenario | str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """A Scenario as given, or read from its file with ``key.path=value`` overrides."""
    if isinstance(scenario, Scenario):
        if overrides:
            raise ScenarioError("overrides: apply them when loading (give the scenario's file, not a Scenario)")
        return scenario
    return load_scenario(scenario, overrides)


def with_decision(scn: Scenario, decision_period: float | None) -> Scenario:
    """The scenario with its controller.decision_period set to ``decision_period`` [s] (a whole number of
    control periods; None: as the scenario has it), so that the scenario says at what rate its policy acts."""
    if decision_period is None:
        return scn
    decision_periods(decision_period, scn.control_period, "decision_period")
    raw = copy.deepcopy(dict(scn.raw))
    raw["controller"] = {**dict(raw.get("controller") or {}), "decision_period": float(decision_period)}
    return dataclasses.replace(scn, raw=raw, controller=dataclasses.replace(scn.controller,
                                                                          decision_period=float(decision_period)))


class Seeds:
    """Episode seeds: the scenario's own first, else the one reset() was given; later resets without a
    seed draw the next from a generator seeded by the last given (or the scenario's)."""

    def __init__(self, first: int) -> None:
        self.first, self.rng = first, None

    def next(self, seed: int | None) -> int:
        """The seed of the next episode."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            return int(seed)
        if self.rng is None:
            self.rng = np.random.default_rng(self.first)
            return self.first
        return int(self.rng.integers(MAX_SEED))


class Renderer:
    """MuJoCo's offscreen renderer on an engine's plant, looking at the ring of spacecraft."""

    def __init__(self, plant: Any, size: tuple[int, int] = RENDER_SIZE) -> None:
        try:
            self.r = mujoco.Renderer(plant.model, *size)
        except Exception as exc:
            raise PPCError(f"render_mode='rgb_array': MuJoCo could not open an OpenGL context ({type(exc).__name__}: "
                           f"{exc}); on a machine without a display set MUJOCO_GL=egl (or osmesa) in the environment "
                           "before Python starts") from None
        self.plant = plant
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = 0.0
        self.camera.distance = 4.0 + 1.5 * float(np.max(np.linalg.norm(plant.data.xpos, axis=1)))
        self.camera.elevation, self.camera.azimuth = -30.0, 90.0

    def frame(self) -> Array:
        """The current state as an RGB image (H, W, 3) uint8."""
        mujoco.mj_forward(self.plant.model, self.plant.data)
        self.r.update_scene(self.plant.data, self.camera)
        return self.r.render()

    def close(self) -> None:
        """Release the GL context."""
        self.r.close()


class FormationAttitudeEnv(ParallelEnv):
    """The scenario's formation as a PettingZoo parallel environment: agents ``spacecraft_1`` ..
    ``spacecraft_N`` (a chain scenario's ``chain_1`` .. ``chain_N``, stepped by ``envs.chains``); observations
    ``envs.observation`` rows; actions body torques (a chain's joint torques) [N m] in a Box of the actuators'
    bound (``engine.torque_bound``); rewards ``engine.Reward``; all agents terminate together
    when some |xi| >= 1 on the true state (``terminate_on_exit``) or the state diverges, and are truncated
    at the scenario's duration. ``decision_period`` [s] overrides the scenario's controller.decision_period
    (``scenario`` then records it). ``record``: write each episode's Rerun recording to that file."""

    metadata = {"name": "ppc_mj_formation_attitude_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, scenario: Scenario | str | Path, overrides: Sequence[str] = (),
                 decision_period: float | None = None, torque_bound: float | None = None,
                 reward: Reward | None = None, terminate_on_exit: bool = True, render_mode: str | None = None,
                 record: str | Path | None = None, render_size: tuple[int, int] = RENDER_SIZE) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ScenarioError(f"render_mode: '{render_mode}' is not one of {self.metadata['render_modes']} or None")
        scn = self.scenario = with_decision(scenario_of(scenario, overrides), decision_period)
        self.record = None if record is None else Path(record)
        self.engine = engine_for(scn, 1, None, torque_bound, reward, terminate_on_exit,
                             log_rows=1024 if self.record is not None else 0)
        self.possible_agents = agent_names(scn)
        self.agents: list[str] = []
        self._live: set[str] = set()
        self.render_mode, self.render_size = render_mode, render_size
        self.seeds = Seeds(scn.seed)
        self._renderer: Renderer | None = None
        self._recording: Any = None
        self._obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.engine.size,), np.float64)
        b = self.engine.bound
        self._act_space = gymnasium.spaces.Box(-b, b, (scn.p,), np.float64)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Every agent's observation row, the same object every call (``observation_names()`` names its entries)."""
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """Every agent's body torque (a chain's joint torques) [N m], within the actuators' bound per axis."""
        return self._act_space

    def observation_names(self) -> list[str]:
        """What each entry of an observation row is."""
        return self.engine.layout.names()

    @property
    def torque_bound(self) -> float:
        """The action bound per body axis (a chain's: per joint) [N m]."""
        return self.engine.bound

    @property
    def decision_periods(self) -> int:
        """Control periods per env step."""
        return self.engine.decision

    def reset(self, seed: int | None = None,
              options: Mapping[str, Any] | None = None) -> tuple[dict[str, Array], dict[str, dict]]:
        """A new episode: the scenario drawn from ``seed`` (see ``Seeds``); ``options['state']`` = (MRP (N, 3),
        body rates (N, 3)), a chain's (joint positions (N, P), joint velocities (N, P)), starts it from that state
        instead; other options are ignored."""
        self._finish_recording("interrupted")
        options = dict(options or {})  # other keys are ignored, as PettingZoo's API test expects
        obs = self.engine.reset([self.seeds.next(seed)], options.get("state"))
        self.agents = list(self.possible_agents)
        self._live = set(self.agents)
        if self.record is not None:
            self._start_recording()
        return self._split(obs), {a: {"t": 0.0} for a in self.agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One decision step with every live agent's torque (an agent left out gets zero torque)."""
        agents, p = self.agents, self.scenario.p
        if not agents:
            raise ScenarioError("step(): the episode is over; reset() the environment first")
        if len(actions) > len(agents) or not self._live.issuperset(actions):
            unknown = sorted(set(actions) - self._live)
            raise ScenarioError(f"actions: {unknown} are not live agents ({agents[0]} .. {agents[-1]})")
        try:
            u = (np.array([actions[a] for a in agents], dtype=float) if len(actions) == len(agents) else
                 np.array([actions.get(a, np.zeros(p)) for a in agents], dtype=float))
        except (TypeError, ValueError):
            u = None
        if u is not None and u.shape != (len(agents), p) and u.size == p * len(agents) and len(u) == len(agents):
            u = u.reshape(len(agents), p)  # e.g. (1, 3) or (3, 1) per agent
        if u is None or u.shape != (len(agents), p):
            shapes = {a: np.shape(v) for a, v in actions.items()}
            what = "joint torques [N m]" if self.scenario.is_chain else "a body torque [N m]"
            raise ScenarioError(f"actions: expected {p} numbers ({what}) per agent, got shapes {shapes}")
        engine = self.engine
        term = trunc = False
        why = None
        if engine.step(u):
            how = int(engine.ended[0])
            term, trunc = how in TERMINATED, how == TRUNCATED
            why = engine.terminated_by(0)
        obs = engine.obs.copy()
        info = {"t": engine.t, "max_abs_xi": float(engine.max_xi[0]), "terminated_by": why}
        if self.record is not None:
            self._drain()
            if term or trunc:
                self._finish_recording("completed" if trunc else "breach", why or "")
        if term or trunc:
            self.agents = []
        return (dict(zip(agents, obs, strict=True)), dict(zip(agents, engine.reward.tolist(), strict=True)),
                dict.fromkeys(agents, term), dict.fromkeys(agents, trunc), {a: info.copy() for a in agents})

    def _split(self, obs: Array) -> dict[str, Array]:
        obs = obs.copy()
        return {a: obs[k] for k, a in enumerate(self.possible_agents)}

    def render(self) -> Array | None:
        """An RGB frame (H, W, 3) of the formation (render_mode='rgb_array'), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.engine.plant, self.render_size)
        return self._renderer.frame()

    def close(self) -> None:
        """Release the renderer and finish a recording in progress."""
        self._finish_recording("interrupted")
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- the episode's Rerun recording (outputs.recording) -----------------------------------------
    def _start_recording(self) -> None:
        from ..outputs.recording import RecordingFile

        scn = self.engine.episode
        self._recording = RecordingFile(scn, self.record, feasibility(scn))

    def _drain(self) -> None:
        block = self.engine.drain() if self._recording is not None else None
        if block is not None:
            self._recording.append(block)

    def _finish_recording(self, status: str, message: str = "") -> None:
        if self._recording is None:
            return
        self._drain()
        end = self.engine.t
        result = _Ended(status, message, {"end_time": end, **self.engine.referee.figures()})
        recording, self._recording = self._recording, None
        recording.close(result)


class _Ended:
    """How an episode ended, in the form a recording's ``close`` reads."""

    def __init__(self, status: str, message: str, metrics: dict[str, Any]) -> None:
        self.status, self.message, self.metrics = status, message, metrics


class JointEnv(gymnasium.Env):
    """One agent commanding every spacecraft: the observation is every agent's row side by side (N size,),
    the action every agent's torque (P N,), the reward their sum. For single-agent tools and baselines; it
    gives up the locality that ``FormationAttitudeEnv`` keeps."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, scenario: Scenario | str | Path, **kwargs: Any) -> None:
        self.env = FormationAttitudeEnv(scenario, **kwargs)
        self.render_mode = self.env.render_mode
        n, size, b = self.env.scenario.n, self.env.engine.size, self.env.torque_bound
        self.p = self.env.scenario.p
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (n * size,), np.float64)
        self.action_space = gymnasium.spaces.Box(-b, b, (self.p * n,), np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Array, dict]:
        """A new episode (see FormationAttitudeEnv.reset)."""
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._join(obs), infos[self.env.possible_agents[0]]

    def step(self, action: Array) -> tuple[Array, float, bool, bool, dict]:
        """One decision step with all torques (P N,: 3 per spacecraft, a chain's joints)."""
        u = np.asarray(action, dtype=float).reshape(-1, self.p)
        agents = self.env.possible_agents
        obs, rewards, term, trunc, infos = self.env.step({a: u[k] for k, a in enumerate(agents)})
        a0 = agents[0]
        return self._join(obs), float(sum(rewards.values())), bool(term[a0]), bool(trunc[a0]), infos[a0]

    def _join(self, obs: Mapping[str, Array]) -> Array:
        return np.concatenate([obs[a] for a in self.env.possible_agents])

    def render(self) -> Array | None:
        """An RGB frame of the formation."""
        return self.env.render()

    def close(self) -> None:
        """Close the underlying environment."""
        self.env.close()
