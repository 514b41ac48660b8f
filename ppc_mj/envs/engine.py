"""B copies of a scenario stepped one decision at a time on the compiled loop's blocks, each copy with its
own clock, seed and episode.

The run's control period is split where the law sits (``loop.native``: ``sense`` and ``exchange`` before
it, ``act`` after): the engine returns the observation at that point and takes the action as the command.
Each copy has the loop buffer of a compiled period (``loop.compiled.CompiledPeriod``, which lays out its
sensors or navigation, network, actuators and tables exactly as a run's) and a referee of its own; the
decision step runs in native code (``envs.period``), MuJoCo's ``mj_step`` included. The same blocks, in the
same order, on the same plant: an episode driven by a policy is the run of that policy as a
``PolicyController`` (the Python loop path, whose blocks are the same compiled functions).

The copies share one MuJoCo model: the scenario's formation repeated B times (one body tree per
spacecraft, no contacts), so one ``mj_step`` serves all of them. Each copy reads its own tables (faults,
sensors, the leader) at its own control instants, from its own seed: a copy whose episode ended is
restarted alone (``restart``), and the others' episodes go on unchanged.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import mujoco
import numpy as np

from ..controllers import leader_sees
from ..errors import Diverged, ScenarioError
from ..loop.compiled import CompiledPeriod
from ..loop.layout import LOOP, OK, Slot
from ..loop.log import Log, diagnostic_layout
from ..loop.referee import Referee
from ..loop.runner import hardware_blocks, leader_table, loop_parts, sensor_tables
from ..maths.attitude import Array, mrp_to_quat, quat_to_mrp
from ..maths.envelope import Envelope
from ..maths.graph import Graph
from ..physics.plant import Plant
from ..scenario.build import Scenario, decision_periods, initial_envelope, scenario_from_dict
from ..scenario.faults import Impairments
from ..scenario.schema import MAX_SPACECRAFT
from ..scenario.sensors import SensorTables
from . import period as native
from .observation import Layout
from .period import BAD_ACTION, DIVERGED, ENV, LEFT, MJ_STEP, NEED_TABLES, RUNNING, Env
from .policy import DEFAULT_JOINT_TORQUE_BOUND, DEFAULT_TORQUE_BOUND

CHUNK_INSTANTS = 1024  # control instants of fault, sensor and leader tables prepared at a time (whole log periods)
LEADER_CHUNKS = 8  # chunks of the leader's table kept for copies at the same instants (it depends on no seed)
WHY = {LEFT: "left the envelope", DIVERGED: "diverged"}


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


class Held:
    """What a compiled period needs of a controller that has no kernels: its broadcast is the default
    (x, x_dot), and its torques come from outside, through ``native.act``."""

    broadcast_width = 6
    F = np.zeros(1)


@dataclass(frozen=True)
class CopyPlant:
    """Copy b's spacecraft of the batch's plant, as a compiled period reads them."""

    model: Any
    data: Any
    n: int
    n_panels: int


def torque_bound(scn: Scenario, bound: float | None = None) -> float:
    """The action bound per body axis (a chain's: per joint) [N m]: ``bound`` if given, else the scenario's
    faults.torque_limit, else its wheels' max_torque, else DEFAULT_TORQUE_BOUND (a chain's
    DEFAULT_JOINT_TORQUE_BOUND)."""
    if bound is not None:
        if not (math.isfinite(bound) and bound > 0):
            raise ScenarioError(f"torque_bound: must be a positive number of N m, got {bound!r}")
        return float(bound)
    if scn.faults.torque_limit is not None:
        return float(scn.faults.torque_limit)
    if scn.hardware.wheels is not None:
        return float(scn.hardware.wheels.max_torque)
    return DEFAULT_JOINT_TORQUE_BOUND if scn.is_chain else DEFAULT_TORQUE_BOUND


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
    states and estimates each copy's own; its faults and sensors are the first copy's (the engine draws
    each copy's tables from that copy's own scenario)."""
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
                               x_dot_init=None if first.x_dot_init is None else stack("x_dot_init"),
                               graph=block_graph(first.graph, count), controller=controller)


@dataclass
class Episode:
    """One copy's episode: its scenario (from its seed), fault and sensor tables, referee and loop buffer."""

    seed: int
    scn: Scenario
    envelope: Envelope
    imp: Impairments
    tables: SensorTables | None
    referee: Referee
    period: CompiledPeriod
    loaded: int = 0  # control instants whose tables have been prepared


class EnvDims(NamedTuple):
    """The sizes the engine's buffer is laid out for: copies, agents per copy, slots and row length."""

    copies: int
    n: int
    slots: int
    size: int


class Engine:
    """B copies of a scenario, stepped decision by decision (``decision`` control periods each: the
    scenario's ``controller.decision_period``, unless ``decision_periods`` is given)."""

    def __init__(self, scn: Scenario, copies: int = 1, decision_periods: int | None = None,
                 bound: float | None = None, reward: Reward | None = None, terminate_on_exit: bool = True,
                 log_rows: int = 0) -> None:
        """``log_rows``: keep each step's log rows for a recording (one copy only; 0: no log)."""
        if scn.is_chain:  # the compiled period is a spacecraft's; chains step through the loop's Python blocks
            raise ScenarioError(f"agents.kind: {scn.name}'s agents are {scn.agents_text}; the compiled engine steps "
                                "spacecraft: build envs.chains.ChainEngine (envs.chains.engine_for picks the kind's)")
        self._configure(scn, copies, decision_periods, bound, reward, terminate_on_exit, log_rows)
        self.batch = replicate([scn] * copies)
        self.plant: Plant = loop_parts(self.batch)[0]
        self.hw = hardware_blocks(self.plant, self.batch)
        self.layout = Layout.of(scn.graph)
        self._allocate()

    def _configure(self, scn: Scenario, copies: int, decision_periods: int | None, bound: float | None,
                   reward: Reward | None, terminate_on_exit: bool, log_rows: int) -> None:
        """What an engine of either kind of agent is given, checked, and its clocks and records."""
        if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
            raise ScenarioError(f"copies: need a whole number >= 1, got {copies!r}")
        self.decision = _decisions(scn) if decision_periods is None else decision_periods
        if isinstance(self.decision, bool) or not isinstance(self.decision, int) or self.decision < 1:
            raise ScenarioError(f"decision_periods: need a whole number of control periods >= 1, got "
                                f"{self.decision!r}")
        if log_rows and copies != 1:
            raise ScenarioError("log_rows: an engine of one copy only keeps a log (a recording is one episode)")
        self.scn, self.copies, self.n, self.p = scn, copies, scn.n, scn.p
        self.bound, self.reward_spec = torque_bound(scn, bound), reward or Reward()
        self.terminate_on_exit = terminate_on_exit
        self.spc, self.dt = scn.steps_per_control, scn.control_period
        self.instants = -(-scn.steps // self.spc)  # control periods of an episode (the last stepped whole)
        self.per_log = scn.steps_per_log // self.spc
        self.chunk = self.per_log * max(1, CHUNK_INSTANTS // self.per_log)
        self.logging = log_rows > 0
        self.log_capacity = max(log_rows, self.decision // self.per_log + 2)  # a whole step's rows
        self.episodes: list[Any] = [None] * copies
        self.seeds = np.zeros(copies, dtype=np.int64)
        self._leaders: dict[int, Array] = {}
        self.warnings: list[str] = []
        self._warned = self.warnings.append
        self.log: Log | None = None
        self.started = False

    def _allocate(self) -> None:
        """The engine's buffer E (``period.ENV``) and its constant parts."""
        b, n, lay = self.copies, self.n, self.layout
        E = self.E = ENV.allocate(EnvDims(b, n, lay.slots, lay.size))
        h = self.h = E.view(np.int64)  # the integer view of E's header and integer regions
        d = self.plant.data
        warnings = d.warning.number  # a view into mjData: the count of each kind of warning
        for key, value in (("copies", b), ("n", n), ("ne", len(self.scn.graph.src)), ("size", lay.size),
                           ("slots", lay.slots), ("spc", self.spc), ("decision", self.decision),
                           ("instants", self.instants), ("per_log", self.per_log), ("logging", int(self.logging)),
                           ("terminate", int(self.terminate_on_exit)), ("mj_step", MJ_STEP),
                           ("model", self.plant.model._address), ("data", d._address),
                           ("warnings", warnings.ctypes.data), ("n_warnings", len(warnings))):
            h[Env[key]] = value
        s, env = self.reward_spec, initial_envelope(self.scn)
        ENV.view(E, "scalars", 8)[:] = (s.xi_weight, s.torque_weight, s.exit_cost, self.dt, self.scn.duration,
                                        self.bound, env.rho_inf, env.decay)
        ENV.view(h, "edge", (n, lay.slots))[:] = lay.edge
        ENV.view(E, "mask", (n, lay.slots))[:] = lay.mask
        ENV.view(E, "offsets", (n, lay.slots, 3))[:] = lay.offsets
        ENV.view(E, "a0", n)[:] = lay.a0
        ENV.view(E, "offsets0", (n, 3))[:] = lay.offsets0
        view = lambda key, *shape: ENV.view(E, key, shape)  # noqa: E731
        self.u, self.reward, self.obs = view("u", b * n, 3), view("reward", b * n), view("obs", b * n, lay.size)
        self.max_xi = view("max_xi", b)
        self.k, self.state, self.ended = (ENV.view(h, key, b) for key in ("k", "state", "ended"))
        self.pending = ENV.view(h, "pending", b)
        self.addresses = {key: ENV.view(h, key, (b, 2)) for key in ("Ls", "Rs")}
        p = self.plant
        width = lambda a: a.size // p.n  # noqa: E731
        self.qpos, self.qvel = d.qpos.reshape(p.n, width(d.qpos)), d.qvel.reshape(p.n, width(d.qvel))
        self.ctrl, self.xfrc = d.ctrl.reshape(p.n, width(d.ctrl)), d.xfrc_applied
        self.warmstart = d.qacc_warmstart.reshape(p.n, width(d.qvel))
        for key, a in (("qpos", self.qpos), ("qvel", self.qvel), ("ctrl", self.ctrl), ("xfrc", self.xfrc)):
            h[Env[key]] = a.ctypes.data
        h[[Env.qpos_width, Env.qvel_width, Env.ctrl_width, Env.n_body]] = (self.qpos.shape[1], self.qvel.shape[1],
                                                                           self.ctrl.shape[1], len(self.xfrc))

    @property
    def size(self) -> int:
        """Length of one agent's observation row."""
        return self.layout.size

    @property
    def t(self) -> float:
        """Copy 0's time [s] (``times()``: every copy's)."""
        return float(self.k[0]) * self.dt

    def times(self) -> Array:
        """Every copy's time [s] (B,)."""
        return self.k * self.dt

    @property
    def episode(self) -> Scenario:
        """The scenario of the episodes under way (the copies side by side)."""
        return replicate([e.scn for e in self.episodes])

    @property
    def referee(self) -> Referee:
        """Copy 0's referee."""
        return self.episodes[0].referee

    def reset(self, seeds: Sequence[int], state: tuple[Array, Array] | None = None) -> Array:
        """Start every copy from its seed's scenario (``state``: attitudes as MRP and body rates, (B N, 3)
        each, instead of the seeds' initial ones); returns the first observation rows (B N, size)."""
        if len(seeds) != self.copies:
            raise ScenarioError(f"seeds: need one per copy ({self.copies}), got {len(seeds)}")
        if state is not None:
            state = tuple(np.asarray(a, dtype=float).reshape(self.copies, self.n, 3) for a in state)
            if not all(np.all(np.isfinite(a)) for a in state):
                raise ScenarioError("options['state']: attitudes and rates must be finite numbers")
        mujoco.mj_resetData(self.plant.model, self.plant.data)
        self.h[[Env.warning_count, Env.warned, Env.period, Env.resume]] = 0
        self.warnings.clear()
        for b, seed in enumerate(seeds):
            self.restart(b, int(seed), None if state is None else (state[0][b], state[1][b]))
        mujoco.mj_forward(self.plant.model, self.plant.data)  # the momentum sensors' first reading, as a run's
        self.started = True
        return self.obs

    def restart(self, b: int, seed: int, state: tuple[Array, Array] | None = None) -> Array:
        """Copy b anew from ``seed`` (``state``: its MRP and rates (N, 3) instead), the others untouched (its
        bodies' state is its own: MuJoCo computes the next step from qpos, qvel and ctrl alone, there being
        no constraints); returns its first observation rows (N, size)."""
        scn = with_seed(self.scn, seed)
        if state is not None:
            scn = dataclasses.replace(scn, x_init=np.array(state[0], dtype=float), omega_init=np.array(state[1]))
        n, lo = self.n, b * self.n
        envelope = initial_envelope(scn)
        imp = Impairments(scn.faults, scn.graph, n, self.dt, scn.seed, block=self.per_log)
        tables = sensor_tables(scn, block=self.per_log)
        referee = Referee(scn.graph, envelope, scn.x_init, sense=imp.measured or tables is not None)
        log = self._log(tables is not None)
        hw = dataclasses.replace(self.hw, J=self.hw.J[lo:lo + n], bus_ids=self.hw.bus_ids[lo:lo + n])
        view = CopyPlant(self.plant.model, self.plant.data, n, self.plant.n_panels)
        period = CompiledPeriod(Held(), view, scn.graph, scn.x_init, leader_sees(scn), self.dt, imp, log, self.per_log,
                                referee, hw, tables)
        LOOP.view(period.L, "diag", (n, log.diag.shape[2]))[:] = np.nan  # the environment reports no diagnostics
        self.episodes[b] = Episode(seed, scn, envelope, imp, tables, referee, period)
        self.seeds[b] = seed
        self.addresses["Rs"][b] = referee.R.ctypes.data, len(referee.R)
        self._load(b)
        if self.logging:
            self.log = log
            slots = ENV.view(self.h, "slots_table", len(Slot))
            for key, value in period.log_addresses().items():
                slots[Slot[key]] = value
        ENV.view(self.E, "span", (self.copies, n, 3))[b] = envelope.rho0 - envelope.rho_inf
        self.k[b], self.state[b], self.pending[b] = 0, RUNNING, 0
        rows = slice(lo, lo + n)
        p = self.plant
        self.qpos[rows] = p.model.qpos0.reshape(self.qpos.shape)[rows]
        self.qpos[rows, 3:7] = mrp_to_quat(scn.x_init)
        self.qvel[rows] = 0.0
        self.qvel[rows, 3:6] = scn.omega_init
        self.warmstart[rows] = 0.0
        self.ctrl[rows] = 0.0
        self.xfrc[self.hw.bus_ids[rows]] = 0.0
        if native.start(self.E, b) != OK:
            raise RuntimeError(f"copy {b}: its first chunk of tables is not loaded")
        return self.obs[rows]

    def _log(self, navigation: bool) -> Log:
        """The log a copy's compiled period writes (rows only with logging)."""
        p = self.plant
        return Log.allocate(self.log_capacity if self.logging else 1, self.n, p.n_wheels, p.n_panels,
                            diagnostic_layout({}), p.angular_momentum.shape[1], navigation=navigation)

    def _load(self, b: int) -> None:
        """Copy b's next chunk of tables (its faults, sensors and the leader at its next control instants)."""
        ep = self.episodes[b]
        k0 = ep.loaded
        tk = (k0 + np.arange(self.chunk)) * self.dt
        ep.imp.chunk(tk)  # before load_chunk: the compiled period copies these tables
        if ep.tables is not None:
            ep.tables.chunk(tk)
        ep.period.load_chunk(k0, self._leader(ep.scn, k0, tk))
        ep.loaded = k0 + self.chunk
        self.addresses["Ls"][b] = ep.period.L.ctypes.data, len(ep.period.L)

    def _leader(self, scn: Scenario, k0: int, tk: Array) -> Array:
        """The leader's table at the instants tk (from k0), shared by copies at the same instants."""
        if scn.leader != self.scn.leader:
            return leader_table(scn, tk)
        if k0 not in self._leaders:
            if len(self._leaders) >= LEADER_CHUNKS:
                del self._leaders[next(k for k in self._leaders if k)]  # the first chunk stays: every copy starts there
            self._leaders[k0] = leader_table(self.scn, tk)
        return self._leaders[k0]

    def step(self, action: Array) -> int:
        """Hold the torques ``action`` (B N, 3), clipped to the bound, for one decision step of every running
        copy (a copy whose episode ended holds zero torque until it is restarted); returns how many copies'
        episodes ended in it (``ended`` says how, per copy; ``obs``, ``reward`` hold the step's rows)."""
        if not self.started:
            raise ScenarioError("reset() the environment before step()")
        self.u[:] = action
        h = self.h
        previous, callback = mujoco.get_mju_user_warning(), mujoco.get_mjcb_control()
        mujoco.set_mju_user_warning(self._warned)  # MuJoCo's warnings end the episode, not on the terminal
        if callback is not None:  # the loop's callbacks are installed only during a run
            mujoco.set_mjcb_control(None)
        try:
            code = native.advance(self.E)
            while code == NEED_TABLES:
                for b in np.flatnonzero(self.pending):
                    if self.k[b] >= self.episodes[b].loaded:
                        self._load(int(b))
                code = native.advance(self.E)
        finally:
            mujoco.set_mju_user_warning(previous)
            if callback is not None:
                mujoco.set_mjcb_control(callback)
        if code == BAD_ACTION:
            r, c = divmod(int(h[Env.bad]), 3)
            raise Diverged(f"action: agent {r % self.n + 1} (copy {r // self.n}) axis {'xyz'[c]} is not finite "
                           f"({self.u[r, c]}); nothing was stepped")
        h[Env.warned] = 0
        return int(h[Env.ended_now])

    def terminated_by(self, b: int) -> str | None:
        """Why copy b's episode terminated in the last step (None: it did not, or it was truncated)."""
        why = WHY.get(int(self.ended[b]))
        if why is not None and self.ended[b] == DIVERGED and self.warnings:
            why += f" (MuJoCo: {self.warnings[0]})"
        return why

    def drain(self) -> dict[str, Array] | None:
        """Copy 0's log rows since the last drain as a block of series (None without any)."""
        ep = self.episodes[0]
        if self.log is None or ep is None:
            return None
        ep.period.sync()
        if not self.log.rows:
            return None
        block = self.log.drain(ep.scn.x_init)
        ep.period.drained()
        return block

    def attitudes(self) -> Array:
        """The true attitudes (B N, 3) as MRP (for rendering and tests; no agent observes this)."""
        return quat_to_mrp(self.plant.quat)


def _decisions(scn: Scenario) -> int:
    """Control periods per decision of the scenario's controller.decision_period."""
    return decision_periods(scn.controller.decision_period, scn.control_period)


__all__ = ["Engine", "Reward"]
