"""B copies of a chain scenario (``agents.kind: chain``) stepped one decision at a time through the loop's own
Python period, each copy with its own clock, seed and episode.

The compiled control period is a spacecraft's (MRP attitudes, body rates, body torques), so a chain's copy
runs the blocks ``ppc-mj run`` runs for chains (``loop.runner.PythonPeriod``): its joint encoders and rate
sensors with the sensor-noise fault, the referee on the true joint state, the default broadcast (x, x_dot)
through the network with its delays and lost links, and the joint motors with the failed-actuator fault;
``PythonPeriod.sense`` gives what a controller's ``command`` receives, from which the observation rows are
built (``observation.Layout.build``, the function a ``PolicyController`` calls in a run), and the action,
clipped to the bound, is the command ``PythonPeriod.actuate`` applies. Each block is vectorised over the
copy's agents; the engine's Python runs once per copy and control period.

Each copy has a MuJoCo model of its own, the run's (``loop.runner.loop_parts``): its N chains where a run has
them, so that an episode driven by a policy is the run of that policy as a ``PolicyController`` bit for bit,
and a copy restarted alone (``restart``) leaves the others' models untouched.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ..controllers import leader_sees
from ..controllers.base import Controller
from ..errors import Diverged, ScenarioError
from ..loop.log import Log, diagnostic_layout
from ..loop.referee import Referee
from ..loop.runner import PythonPeriod, loop_parts
from ..maths.attitude import Array
from ..maths.envelope import Envelope
from ..physics.chains import ChainPlant
from ..scenario.build import Scenario, initial_envelope
from ..scenario.faults import Impairments
from .engine import Engine, Reward, with_seed
from .observation import Layout
from .period import RUNNING, charge, ending


class Outside:
    """The controller a copy's Python period talks to: it broadcasts the default (x, x_dot) in one exchange
    round (``Controller.broadcast``), as a ``PolicyController`` does; its torques are the action."""

    rounds = 1
    broadcast = Controller.broadcast


@dataclass
class ChainEpisode:
    """One copy's episode: its scenario (from its seed), envelope, fault tables, referee and Python period, and
    what the period's last ``sense`` gave (the observation's source)."""

    seed: int
    scn: Scenario
    envelope: Envelope
    imp: Impairments
    referee: Referee
    period: PythonPeriod
    sensed: tuple
    loaded: int = 0  # control instants whose tables have been prepared


class ChainEngine(Engine):
    """B copies of a chain scenario, stepped decision by decision (``decision`` control periods each), with the
    spacecraft engine's interface: ``reset``, ``restart``, ``step``, and the rows ``obs`` (B N, size),
    ``reward`` (B N), ``ended``, ``k``, ``max_xi`` (B,)."""

    def __init__(self, scn: Scenario, copies: int = 1, decision_periods: int | None = None,
                 bound: float | None = None, reward: Reward | None = None, terminate_on_exit: bool = True,
                 log_rows: int = 0) -> None:
        """``log_rows``: keep each step's log rows for a recording (one copy only; 0: no log)."""
        if not scn.is_chain:
            raise ScenarioError(f"agents.kind: {scn.name}'s agents are spacecraft; build envs.engine.Engine")
        self._configure(scn, copies, decision_periods, bound, reward, terminate_on_exit, log_rows)
        self.plants: list[ChainPlant] = [loop_parts(scn)[0] for _ in range(copies)]
        self.plant = self.plants[0]  # copy 0's, for rendering
        self.layout = Layout.of(scn.graph, gyro=0)
        b, n = copies, self.n
        self.u = np.zeros((b * n, self.p))
        self.reward, self.obs = np.zeros(b * n), np.zeros((b * n, self.layout.size))
        self.max_xi = np.zeros(b)
        self.k, self.state, self.ended = (np.zeros(b, dtype=np.int64) for _ in range(3))
        self._counts = np.zeros(b, dtype=np.int64)  # each copy's MuJoCo warnings so far

    def reset(self, seeds: Sequence[int], state: tuple[Array, Array] | None = None) -> Array:
        """Start every copy from its seed's scenario (``state``: joint positions and velocities, (B N, P) each,
        instead of the seeds' initial ones); returns the first observation rows (B N, size)."""
        if len(seeds) != self.copies:
            raise ScenarioError(f"seeds: need one per copy ({self.copies}), got {len(seeds)}")
        if state is not None:
            state = tuple(np.asarray(a, dtype=float).reshape(self.copies, self.n, self.p) for a in state)
            if not all(np.all(np.isfinite(a)) for a in state):
                raise ScenarioError("options['state']: joint positions and velocities must be finite numbers")
        self.warnings.clear()
        for b, seed in enumerate(seeds):
            self.restart(b, int(seed), None if state is None else (state[0][b], state[1][b]))
        self.started = True
        return self.obs

    def restart(self, b: int, seed: int, state: tuple[Array, Array] | None = None) -> Array:
        """Copy b anew from ``seed`` (``state``: its joint positions and velocities (N, P) instead), the others
        untouched; returns its first observation rows (N, size)."""
        scn = with_seed(self.scn, seed)
        if state is not None:
            scn = _with_state(scn, *state)
        n, plant = self.n, self.plants[b]
        mujoco.mj_resetData(plant.model, plant.data)
        plant.set_state(scn.x_init, scn.x_dot_init)  # as loop_parts leaves a run's plant
        self._counts[b] = int(plant.data.warning.number.sum())
        envelope = initial_envelope(scn)
        imp = Impairments(scn.faults, scn.graph, n, self.dt, scn.seed, block=self.per_log, p=self.p)
        referee = Referee(scn.graph, envelope, scn.x_init, sense=imp.measured)
        log = self._log()
        period = PythonPeriod(Outside(), scn, referee, leader_sees(scn), imp, plant, log, "the environment's action")
        ep = self.episodes[b] = ChainEpisode(seed, scn, envelope, imp, referee, period, ())
        if self.logging:
            self.log = log
        self.seeds[b] = seed
        self.k[b], self.state[b], self.ended[b] = 0, RUNNING, RUNNING
        self._load(b)
        ep.sensed = period.sense(0, 0.0)
        return self._observe(b)

    def _log(self) -> Log:
        """The log a copy's period writes (rows only with logging)."""
        layout = diagnostic_layout({}, p=self.p, q=len(self.scn.theta))  # the environment reports none: NaN
        return Log.allocate(self.log_capacity if self.logging else 1, self.n, diagnostics=layout, p=self.p, chain=True)

    def _load(self, b: int) -> None:
        """Copy b's next chunk of tables (its faults and the leader at its next control instants)."""
        ep = self.episodes[b]
        k0 = ep.loaded
        tk = (k0 + np.arange(self.chunk)) * self.dt
        ep.imp.chunk(tk)
        ep.period.load_chunk(k0, self._leader(ep.scn, k0, tk))
        ep.loaded = k0 + self.chunk

    def _observe(self, b: int) -> Array:
        """Copy b's observation rows from what its period sensed last."""
        ep, lo = self.episodes[b], b * self.n
        t = float(self.k[b]) * self.dt
        self.obs[lo:lo + self.n] = self.layout.build(t, *ep.sensed, ep.envelope)
        return self.obs[lo:lo + self.n]

    def step(self, action: Array) -> int:
        """Hold the joint torques ``action`` (B N, P), clipped to the bound, for one decision step of every
        running copy (a copy whose episode ended holds zero torque until it is restarted); returns how many
        copies' episodes ended in it (``ended`` says how, per copy; ``obs``, ``reward`` hold the step's rows)."""
        if not self.started:
            raise ScenarioError("reset() the environment before step()")
        u = np.asarray(action, dtype=float).reshape(self.copies, self.n, self.p)
        running = self.state == RUNNING
        bad = np.argwhere(~np.isfinite(u) & running[:, None, None])
        if len(bad):
            b, i, c = (int(v) for v in bad[0])
            raise Diverged(f"action: agent {i + 1} (copy {b}) {self.scn.kind.coordinate_names[c]} is not finite "
                           f"({u[b, i, c]}); nothing was stepped")
        self.u[:] = np.clip(u, -self.bound, self.bound).reshape(-1, self.p)
        self.reward[:] = 0.0
        self.ended[:] = RUNNING
        previous, callback = mujoco.get_mju_user_warning(), mujoco.get_mjcb_control()
        mujoco.set_mju_user_warning(self._warned)  # MuJoCo's warnings end the episode, not on the terminal
        if callback is not None:  # the loop's callbacks are installed only during a run
            mujoco.set_mjcb_control(None)
        try:
            for b in np.flatnonzero(running):
                self._advance(int(b))
        finally:
            mujoco.set_mju_user_warning(previous)
            if callback is not None:
                mujoco.set_mjcb_control(callback)
        return int(np.count_nonzero(self.ended))

    def _advance(self, b: int) -> None:
        """Copy b's decision step: per control period its action through the actuators (and the log row at log
        instants), MuJoCo's steps, then its sensors, network and referee at the next instant, which the reward
        and the termination read (``Reward``)."""
        ep, plant, lo, n = self.episodes[b], self.plants[b], b * self.n, self.n
        u, reward, spec, dt = self.u[lo:lo + n], self.reward[lo:lo + n], self.reward_spec, self.dt
        xi = ep.referee.xi()  # a view: each sense judges into it
        state = RUNNING
        for _ in range(self.decision):
            k = int(self.k[b])
            ep.period.actuate(k, k * dt, u, self.logging and k % self.per_log == 0)
            plant.step(self.spc)
            k += 1
            self.k[b] = k
            if k >= ep.loaded:
                self._load(b)
            ep.sensed = ep.period.sense(k, k * dt)
            inside, top = charge(reward, xi, u, spec.xi_weight, spec.torque_weight, dt)
            count = int(plant.data.warning.number.sum())
            finite = count == self._counts[b] and bool(np.all(np.isfinite(plant.x)) & np.all(np.isfinite(plant.x_dot)))
            self._counts[b] = count
            state = ending(reward, finite, inside, self.terminate_on_exit, k, self.instants, spec.exit_cost,
                           self.scn.duration, dt)
            if state != RUNNING:
                break
        self.max_xi[b] = top
        self.state[b] = state
        self.ended[b] = state
        self._observe(b)

    def drain(self) -> dict[str, Array] | None:
        """Copy 0's log rows since the last drain as a block of series (None without any)."""
        ep = self.episodes[0]
        if self.log is None or ep is None or not self.log.rows:
            return None
        return self.log.drain(ep.scn.x_init)

    def joint_state(self) -> tuple[Array, Array]:
        """The true joint positions and velocities (B N, P) each (for tests; no agent observes this)."""
        return (np.concatenate([p.x for p in self.plants]), np.concatenate([p.x_dot for p in self.plants]))


def _with_state(scn: Scenario, x: Array, x_dot: Array) -> Scenario:
    """The scenario started from joint positions and velocities (N, P) each."""
    return dataclasses.replace(scn, x_init=np.array(x, dtype=float), x_dot_init=np.array(x_dot, dtype=float))


def engine_for(scn: Scenario, *args: Any, **kwargs: Any) -> Engine:
    """The engine of the scenario's kind of agent: the compiled one for spacecraft, ``ChainEngine`` for chains."""
    return (ChainEngine if scn.is_chain else Engine)(scn, *args, **kwargs)


__all__ = ["ChainEngine", "engine_for"]
