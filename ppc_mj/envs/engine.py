"""B copies of a scenario stepped one control period at a time through the loop's own blocks.

The loop's Python period (``loop.runner.PythonPeriod``) is split into its two halves: ``sense`` (the
disturbance block, the sensors with their noise, the referee's judgement of the true state, every
exchange round through the network with its delay and lost links) and ``actuate`` (the actuator blocks,
failed agents, wheels, the effort figures, the log row). A run calls the controller between them from
MuJoCo's control callback; the engine returns the observation there and takes the action as the command,
then steps MuJoCo one control period with no callback installed. The same blocks, in the same order, on
the same plant: an episode driven by a policy is the run of that policy as a ``PolicyController``.

Several copies share one MuJoCo model: the scenario's formation repeated B times (graph block-diagonal,
faults repeated per copy, each copy's initial state and noise stream from its own seed), so one Python
period and one ``mj_step`` serve all of them. Copies share the clock: they reset together.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ..controllers import controller_setup, leader_sees
from ..controllers.base import Command, Controller
from ..errors import ControllerError, Diverged, ScenarioError
from ..loop.log import Log, diagnostic_layout
from ..loop.referee import Referee
from ..loop.runner import PythonPeriod, leader_table, plant_for
from ..maths.attitude import Array, quat_to_mrp
from ..maths.graph import Graph
from ..physics.plant import captured_warnings, control_callback
from ..scenario.build import Scenario, initial_envelope, scenario_from_dict
from ..scenario.faults import Impairments
from ..scenario.schema import MAX_SPACECRAFT
from .observation import Layout
from .policy import DEFAULT_TORQUE_BOUND

NAME = "ppc_mj.envs"  # the controller's name in the loop's messages
CHUNK_INSTANTS = 1024  # control instants of fault and leader tables prepared at a time (whole log periods)


@dataclass(frozen=True)
class Reward:
    """Each agent's reward over a decision step: -(xi_weight sum_c xi_ic^2 + torque_weight |u_B,i|^2) dt summed
    over its control periods (xi judged by the referee on the true state after each period's torque), and,
    when the episode terminates early, -exit_cost per second of the episode left (3 = sitting on the
    envelope's boundary, |xi| = 1 on three axes, so that leaving it never pays)."""

    xi_weight: float = 1.0
    torque_weight: float = 0.01  # per (N m)^2
    exit_cost: float = 3.0  # per second left

    def __post_init__(self) -> None:
        for name in ("xi_weight", "torque_weight", "exit_cost"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ScenarioError(f"Reward.{name}: must be a finite number >= 0, got {value!r}")


class Held(Controller):
    """The engine's stand-in for a law: agents broadcast their x and x_dot (the default); the torques come
    from outside, through ``PythonPeriod.actuate``."""

    def command(self, t: float, meas: Any, inbox: Any, leader: Any) -> Command:
        """Never called: the engine takes the command from the action."""
        raise ControllerError("the environment's torques come from its actions, not from command()")


def torque_bound(scn: Scenario, bound: float | None = None) -> float:
    """The action bound per body axis [N m]: ``bound`` if given, else the scenario's faults.torque_limit,
    else its wheels' max_torque, else DEFAULT_TORQUE_BOUND."""
    if bound is not None:
        if not (math.isfinite(bound) and bound > 0):
            raise ScenarioError(f"torque_bound: must be a positive number of N m, got {bound!r}")
        return float(bound)
    if scn.faults.torque_limit is not None:
        return float(scn.faults.torque_limit)
    if scn.hardware.wheels is not None:
        return float(scn.hardware.wheels.max_torque)
    return DEFAULT_TORQUE_BOUND


def with_seed(scn: Scenario, seed: int) -> Scenario:
    """The scenario drawn from another seed (initial attitudes, estimates, noise); itself for its own."""
    if seed == scn.seed:
        return scn
    raw = copy.deepcopy(dict(scn.raw))
    raw["seed"] = int(seed)
    return scenario_from_dict(raw, scn.source_dir)


def block_graph(graph: Graph, copies: int) -> Graph:
    """``copies`` of ``graph`` side by side (block-diagonal): agent i of copy b is b N + i, its edges after
    those of copy b - 1 in the same order. Each block satisfies Assumption A; the whole, by design, not."""
    n, e = graph.n, len(graph.src)
    shift = np.repeat(np.arange(copies) * n, e)
    ptr = np.concatenate([graph.ptr[:-1] + b * e for b in range(copies)] + [[copies * e]]).astype(np.int64)
    return Graph(n * copies, np.tile(graph.src, copies) + shift, np.tile(graph.dst, copies) + shift, ptr,
                 np.tile(graph.a0, copies), np.tile(graph.offsets, (copies, 1)), np.tile(graph.offsets0, (copies, 1)))


def replicate(copies: Sequence[Scenario]) -> Scenario:
    """One scenario holding the formations of ``copies`` (scenarios of one structure, differing in their
    seeds) side by side: agents of copy b are b N + 1 .. (b + 1) N, the graph block-diagonal, the initial
    states and estimates each copy's own. Its faults are the first copy's: the engine draws each copy's
    fault tables from that copy's own scenario (``StackedImpairments``)."""
    if len(copies) == 1:
        return copies[0]
    first, n, count = copies[0], copies[0].n, len(copies)
    if n * count > MAX_SPACECRAFT:
        raise ScenarioError(f"copies: {count} copies of {n} spacecraft exceed {MAX_SPACECRAFT} in one model; use "
                            f"at most {MAX_SPACECRAFT // n} copies")
    stack = lambda name: np.concatenate([getattr(s, name) for s in copies])  # noqa: E731
    spec = first.controller
    rho0 = spec.performance.rho0
    performance = dataclasses.replace(spec.performance, rho0=None if rho0 is None else np.tile(rho0, (count, 1)))
    controller = dataclasses.replace(spec, performance=performance,
                                     theta_hat0=np.concatenate([s.controller.theta_hat0 for s in copies]))
    return dataclasses.replace(first, n=n * count, x_init=stack("x_init"), omega_init=stack("omega_init"),
                               graph=block_graph(first.graph, count), controller=controller)


class StackedImpairments:
    """The fault tables of several copies side by side (agents and edges of copy b after those of b - 1),
    each copy's drawn from its own seed: what ``Impairments`` gives the loop's blocks, for the batch."""

    def __init__(self, parts: Sequence[Impairments]) -> None:
        self.parts = list(parts)
        head = self.parts[0]
        self.active, self.measured = head.active, head.measured
        self.delay_controls, self.torque_limit = head.delay_controls, head.torque_limit
        self.chunk(np.zeros(0))

    def chunk(self, t: Array) -> None:
        """Every copy's tables at the control instants ``t``, concatenated along agents and edges."""
        for p in self.parts:
            p.chunk(t)
        cat = lambda name: np.concatenate([getattr(p, name) for p in self.parts], axis=1)  # noqa: E731
        self.att_noise, self.rate_noise = cat("att_noise"), cat("rate_noise")
        self.edge_weight, self.alive = cat("edge_weight"), cat("alive")

    def report(self) -> dict[str, Any]:
        """The first copy's faults (the others' are the same)."""
        return self.parts[0].report()


@dataclass
class Transition:
    """What one decision step gave, per agent of the batch (B N rows) and per copy (B)."""

    obs: Array  # (B N, size)
    reward: Array  # (B N,)
    terminated: Array  # (B,) bool: left the envelope or diverged (this step or before)
    truncated: bool  # the duration is reached
    info: dict[str, Any]  # t, max |xi| (B,), why each copy terminated (B, None where it did not)


class Engine:
    """B copies of a scenario, stepped decision by decision (``decision_periods`` control periods each)."""

    def __init__(self, scn: Scenario, copies: int = 1, decision_periods: int = 1, bound: float | None = None,
                 reward: Reward | None = None, terminate_on_exit: bool = True, log_rows: int = 0) -> None:
        """``log_rows``: room for that many log rows between two ``drain`` calls (0: no log, nothing
        recorded)."""
        if not isinstance(copies, int) or copies < 1:
            raise ScenarioError(f"copies: need a whole number >= 1, got {copies!r}")
        if not isinstance(decision_periods, int) or decision_periods < 1:
            raise ScenarioError(f"decision_periods: need a whole number of control periods >= 1, got "
                                f"{decision_periods!r}")
        if scn.navigation is not None:
            raise ScenarioError("spacecraft.sensors: the environment's agents observe the true state (or "
                                "faults.sensor_noise's), not an estimator's; remove the sensors, or run the "
                                "scenario with ppc-mj run")
        self.scn, self.copies, self.decision = scn, copies, decision_periods
        self.n, self.bound = scn.n, torque_bound(scn, bound)
        self.reward_spec = reward or Reward()
        self.terminate_on_exit = terminate_on_exit
        self.batch = replicate([scn] * copies)
        self.held = Held(controller_setup(self.batch))
        self.plant = plant_for(self.batch)
        self.layout = Layout.of(self.batch.graph)
        self.spc, self.steps, self.dt = scn.steps_per_control, scn.steps, scn.control_period
        self.per_log = scn.steps_per_log // scn.steps_per_control
        self.chunk = self.per_log * max(1, CHUNK_INSTANTS // self.per_log)
        self.log_rows = log_rows
        self.path: PythonPeriod | None = None
        self.warnings: list[str] = []

    @property
    def size(self) -> int:
        """Length of one agent's observation row."""
        return self.layout.size

    def reset(self, seeds: Sequence[int], state: tuple[Array, Array] | None = None) -> Array:
        """Start every copy from its seed's scenario (``state``: attitudes as MRP and body rates, (B N, 3)
        each, instead of the seeds' initial ones); returns the first observation rows (B N, size)."""
        if len(seeds) != self.copies:
            raise ScenarioError(f"seeds: need one per copy ({self.copies}), got {len(seeds)}")
        parts = [with_seed(self.scn, int(s)) for s in seeds]
        batch = replicate(parts) if self.copies > 1 else parts[0]
        if state is not None:
            x, w = (np.asarray(a, dtype=float).reshape(batch.n, 3) for a in state)
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(w))):
                raise ScenarioError("options['state']: attitudes and rates must be finite numbers")
            batch = dataclasses.replace(batch, x_init=x.copy(), omega_init=w.copy())
        self.episode = batch
        plant = self.plant
        mujoco.mj_resetData(plant.model, plant.data)
        plant.set_attitude(batch.x_init, batch.omega_init)
        self.envelope = initial_envelope(batch)
        per = [Impairments(p.faults, p.graph, p.n, self.dt, p.seed, block=self.per_log) for p in parts]
        self.imp: Any = per[0] if self.copies == 1 else StackedImpairments(per)
        referee = self.referee = Referee(batch.graph, self.envelope, batch.x_init, sense=self.imp.measured)
        self.xi = referee.xi()  # a view: judged anew every period
        layout = diagnostic_layout({})
        self.log = Log.allocate(max(1, self.log_rows), batch.n, plant.n_wheels, plant.n_panels, layout)
        self.path = PythonPeriod(self.held, batch, referee, leader_sees(batch), self.imp, plant, self.log, NAME)
        self.k, self.done, self.loaded = 0, 0, 0
        self.exited = np.zeros(self.copies, dtype=bool)
        self.why: list[str] = [""] * self.copies
        self.end_time: list[float | None] = [None] * self.copies
        self.warnings = []
        self.obs = self._sense()
        return self.obs

    @property
    def t(self) -> float:
        """The time of the current control instant [s]."""
        return self.k * self.dt

    @property
    def truncated(self) -> bool:
        """Whether the episode has reached the scenario's duration."""
        return self.done >= self.steps

    def _sense(self) -> Array:
        """The first half of period k: its observation rows."""
        if self.k >= self.loaded:  # the next chunk of fault and leader tables
            tk = (self.k + np.arange(self.chunk)) * self.dt
            self.imp.chunk(tk)
            self.path.load_chunk(self.k, leader_table(self.episode, tk))
            self.loaded = self.k + self.chunk
        meas, inbox, leader = self.path.sense(self.k, self.t)
        return self.layout.build(self.t, meas, inbox, leader, self.envelope)

    def step(self, action: Array) -> Transition:
        """Hold the torques ``action`` (B N, 3), clipped to the bound, for one decision step."""
        if self.path is None:
            raise ScenarioError("reset() the environment before step()")
        n, b = self.n, self.copies
        u = np.clip(np.asarray(action, dtype=float).reshape(b * n, 3), -self.bound, self.bound)
        u = np.ascontiguousarray(np.where(np.repeat(self.exited, n)[:, None], 0.0, u))
        if not np.all(np.isfinite(u)):
            bad = np.argwhere(~np.isfinite(u))[0]
            raise Diverged(f"action: agent {bad[0] % n + 1} (copy {bad[0] // n}) axis {'xyz'[bad[1]]} is not finite")
        spec, before = self.reward_spec, self.exited.copy()
        live = ~np.repeat(before, n)
        reward = np.zeros(b * n)
        cost_u = spec.torque_weight * np.sum(u * u, axis=1)
        for _ in range(self.decision):
            if self.truncated or self.exited.all():
                break
            self.path.actuate(self.k, self.t, u, self.log_rows > 0 and self.k % self.per_log == 0)
            chunk = min(self.spc, self.steps - self.done)
            with control_callback(None), captured_warnings(self.warnings.append):
                self.plant.step(chunk)
            self.done += chunk
            self.k += 1
            self.obs = self._sense()
            xi = self.xi
            reward -= np.where(live, spec.xi_weight * np.sum(xi * xi, axis=1) + cost_u, 0.0) * self.dt
            self._judge(xi)
            live = ~np.repeat(self.exited, n)
        reward += self.exit_penalty(self.exited & ~before)
        info = {"t": self.t, "max_abs_xi": np.max(np.abs(self.xi).reshape(b, 3 * n), axis=1),
                "terminated_by": [w or None for w in self.why]}
        return Transition(self.obs, reward, self.exited.copy(), self.truncated, info)

    def _judge(self, xi: Array) -> None:
        """Copies that left the envelope or diverged this period end, charged the exit cost."""
        n, b = self.n, self.copies
        state = np.concatenate([self.plant.quat, self.plant.omega], axis=1).reshape(b, n * 7)
        bad_state = ~np.all(np.isfinite(state), axis=1) | bool(self.warnings)
        outside = ~np.all(np.abs(xi.reshape(b, n * 3)) < 1.0, axis=1)
        for c in np.flatnonzero((bad_state | (outside & self.terminate_on_exit)) & ~self.exited):
            self.exited[c] = True
            self.end_time[c] = self.t
            self.why[c] = ("diverged" + (f" (MuJoCo: {self.warnings[0]})" if self.warnings else "")
                           if bad_state[c] else "left the envelope")

    def exit_penalty(self, newly: Array) -> Array:
        """-exit_cost per second left, per agent of the copies in ``newly`` (B,) bool."""
        left = max(0.0, self.scn.duration - self.t)
        return -self.reward_spec.exit_cost * left * np.repeat(newly, self.n).astype(float)

    def attitudes(self) -> Array:
        """The true attitudes (B N, 3) as MRP (for rendering and tests; no agent observes this)."""
        return quat_to_mrp(self.plant.quat)
