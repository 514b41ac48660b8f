"""``VectorFormationEnv``: B copies of a scenario stepped at once, in one MuJoCo model on the compiled loop's
blocks (``envs.engine``), for training throughput. Arrays carry the copies first: observations (B, N, size),
actions (B, N, P) (P = 3 for spacecraft, a chain's joints), rewards (B, N).

Each copy has its own clock and its own stream of seeds: copy b of ``reset(seed=s)`` is the episode
``FormationAttitudeEnv``'s ``reset(seed=s + b)`` gives, and its later episodes are the ones that environment
gives on ``reset()`` after it. A copy whose episode ends is reset alone, as Gymnasium's vector environments
do (``autoreset_mode``, Gymnasium's ``AutoresetMode``):

- ``NEXT_STEP`` (the default, as Gymnasium's): the step in which copy b ends returns its last observation
  with terminated or truncated; the next step ignores b's action, resets it and returns its first
  observation with reward 0 and neither flag.
- ``SAME_STEP``: the step in which b ends resets it at once and returns its first observation; the last one
  is in ``info["final_obs"]`` (B, N, size), and its info in ``info["final_info"]``, where
  ``info["_final_obs"]`` (B,) is True.
- ``DISABLED``: a copy that ended holds zero torque and earns nothing until ``reset()``; ``done`` says when
  every copy has ended.

The other copies' episodes are unchanged by a copy's reset, bit for bit. ``done`` is True once every copy
has ended an episode since the last ``reset()`` (a loop ``while not env.done`` sees every copy's first
episode to its end).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode

from ..errors import ScenarioError
from ..maths.attitude import Array
from ..scenario.build import Scenario
from .chains import engine_for
from .engine import Reward
from .env import Seeds, agent_names, scenario_of, with_decision
from .period import DIVERGED, LEFT, TRUNCATED


class VectorFormationEnv:
    """B copies of a scenario's formation, each with its own clock and seeds (see the module's docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, scenario: Scenario | str | Path, copies: int, overrides: Sequence[str] = (),
                 decision_period: float | None = None, torque_bound: float | None = None,
                 reward: Reward | None = None, terminate_on_exit: bool = True,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ScenarioError(f"autoreset_mode: {autoreset_mode!r} is not one of "
                                f"{[m.value for m in AutoresetMode]} (gymnasium.vector.AutoresetMode)") from None
        scn = self.scenario = with_decision(scenario_of(scenario, overrides), decision_period)
        self.engine = engine_for(scn, copies, None, torque_bound, reward, terminate_on_exit)
        self.copies, self.n = copies, scn.n
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode}
        self.p = scn.p
        self.possible_agents = agent_names(scn)
        b = self.engine.bound
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.engine.size,), np.float64)
        self.single_action_space = gymnasium.spaces.Box(-b, b, (scn.p,), np.float64)
        self.seeds = [Seeds(scn.seed + c) for c in range(copies)]
        self.ended = np.zeros(copies, dtype=bool)  # copies whose episode has ended (and, NEXT_STEP, not yet reset)
        self.finished = np.zeros(copies, dtype=bool)  # copies that ended an episode since reset()
        self.started = False

    @property
    def torque_bound(self) -> float:
        """The action bound per body axis [N m]."""
        return self.engine.bound

    @property
    def decision_periods(self) -> int:
        """Control periods per env step."""
        return self.engine.decision

    @property
    def done(self) -> bool:
        """Whether every copy has ended an episode since the last ``reset()``."""
        return self.started and bool(self.finished.all())

    def reset(self, seed: int | None = None, state: tuple[Array, Array] | None = None) -> tuple[Array, dict[str, Any]]:
        """Every copy anew: copy b from seed s + b (s: ``seed``, else the scenario's own the first time, then
        the next of each copy's stream); ``state`` = (MRP, rates), (B, N, 3) each (a chain's joint positions
        and velocities, (B, N, P)), starts them from those states. Returns (obs, info)."""
        if seed is not None:
            seeds = [s.next(int(seed) + c) for c, s in enumerate(self.seeds)]
        else:
            seeds = [s.next(None) for s in self.seeds]
        if state is not None:
            state = tuple(np.asarray(a, dtype=float).reshape(self.copies * self.n, self.p) for a in state)
        obs = self.engine.reset(seeds, state)
        self.ended[:] = self.finished[:] = False
        self.started = True
        return self._shape(obs).copy(), {"seeds": list(seeds), "t": self.engine.times()}

    def step(self, actions: Array) -> tuple[Array, Array, Array, Array, dict[str, Any]]:
        """One decision step of every copy with torques (B, N, P); returns obs (B, N, size), rewards (B, N),
        terminated (B,), truncated (B,) and info (per copy: its time, max |xi| this step, why it terminated,
        the seed of its episode; with SAME_STEP the last observations of the copies reset)."""
        if not self.started:
            raise ScenarioError("step(): reset() first")
        if self.autoreset_mode == AutoresetMode.DISABLED and self.ended.all():
            raise ScenarioError("step(): every copy has ended (autoreset_mode DISABLED); reset() first")
        u = np.asarray(actions, dtype=float)
        if u.shape != (self.copies, self.n, self.p):
            raise ScenarioError(f"actions: expected shape [{self.copies}, {self.n}, {self.p}] (copies, agents, "
                                f"torque), got {list(u.shape)}")
        engine = self.engine
        count = engine.step(u.reshape(-1, self.p))
        obs = self._shape(engine.obs).copy()
        reward = engine.reward.reshape(self.copies, self.n).copy()
        how = engine.ended
        terminated, truncated = (how == LEFT) | (how == DIVERGED), how == TRUNCATED
        ended = terminated | truncated
        info: dict[str, Any] = {"t": engine.times(), "max_abs_xi": engine.max_xi.copy(), "terminated_by": [
            engine.terminated_by(c) for c in range(self.copies)] if count else [None] * self.copies}
        self.finished |= ended
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._restart(self.ended, obs)  # the copies that ended in the step before, idle in this one
            self.ended = ended
        elif self.autoreset_mode == AutoresetMode.SAME_STEP:
            info.update(final_obs=obs.copy(), _final_obs=ended,
                        final_info={k: info[k] for k in ("t", "max_abs_xi", "terminated_by")})
            self._restart(ended, obs)
        else:
            self.ended |= ended
        info.update(t=engine.times(), seeds=engine.seeds.tolist())
        return obs, reward, terminated, truncated, info

    def _restart(self, copies: Array, obs: Array) -> None:
        """The copies flagged in ``copies`` (B,) anew from their next seeds, their first rows into obs."""
        for c in np.flatnonzero(copies):
            obs[c] = self.engine.restart(int(c), self.seeds[c].next(None))

    def _shape(self, obs: Array) -> Array:
        return obs.reshape(self.copies, self.n, -1)
