"""Scenarios: a file read, validated against its schema (``scenario.schema``) and built into the frozen
``Scenario`` a run uses: the checks that need the agent count, their width P or the graph, and the random
initial conditions drawn from the seed. ``Scenario.raw`` keeps the fully resolved mapping (defaults filled in),
so any run can be written back out and rerun.

The agents are a kind (``ppc_mj.agents``): the spacecraft of the ``spacecraft`` section (P = 3, x an MRP), or
N copies of a fixed-base chain from an MJCF file (``agents: {kind: chain, ...}``, P its joints). Everything per
coordinate (the leader, the formation offsets, rho0, the initial state) is checked against P, and everything
per parameter (the initial estimates, a per-parameter Gamma) against the kind's Q, with messages that name
the key and say what the agents are.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..agents import AgentKind
from ..agents.chain import ChainKind
from ..agents.spacecraft import SpacecraftKind
from ..errors import ModelError, ScenarioError
from ..maths.attitude import Array, axis_angle_to_quat, mrp_to_quat, quat_multiply, quat_to_mrp
from ..maths.envelope import Envelope, initial_rho
from ..maths.formation import formation_edge_offsets, neighbourhood_error
from ..maths.graph import Graph
from ..maths.leader import LEADERS, MRP, Leader
from ..maths.model import check_inertia
from . import schema
from .faults import FaultContext, Faults
from .fields import kind_of, matrix, not_numbers, numbers, parse_yaml, read_text, set_path, short, to_params, validate
from .hardware import Hardware, build_hardware, check_hardware
from .sensors import NavigationSpec, build_navigation


@dataclass(frozen=True)
class Performance:
    """Envelope parameters: decay l, rho_inf and the rho(0) rule (None = auto)."""

    decay: float
    rho_inf: float
    rho0: Array | None
    rho0_factor: float
    rho0_floor: float


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller (a registered name, ``path/to/file.py:Class``, ``package.module:Class`` or an
    entry point), its backend (None = the type's default), gains and options as written (checked by the
    controller's own declaration), the envelope and the initial estimates."""

    type: str
    backend: str | None
    gains: Mapping[str, Any]
    performance: Performance
    theta_hat0: Array  # (N, Q)
    options: Mapping[str, Any] = field(default_factory=dict)
    leader_access: str = schema.LEADER_ACCESS[0]  # granted: "graph" (a_i0 > 0) or "all"
    exchange_rounds: int | None = None  # granted per control period; None: 1, or a registered type's own
    decision_period: float | None = None  # [s] a learned policy's hold, a whole number of control periods
    isolation: str = schema.ISOLATION[0]  # a user's controller in its own "process", or "none"
    deadline: float | None = None  # [s] of wall time per control period the controller may take
    agent_kind: str = "spacecraft"  # agents.kind: what the controller is for (a backend may serve one kind only)
    parameter_names: tuple[str, ...] = ()  # the kind's theta_names, for per-parameter gains (): a spacecraft's


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Arrays are per agent (rows = agents 1..N), P wide (x) or Q wide (parameters);
    ``kind`` is what the agents are. A spacecraft's x_init is its MRP and omega_init its body rates; a chain's
    x_init its joint positions, x_dot_init its joint velocities (its omega_init is empty, (N, 0))."""

    name: str
    duration: float
    timestep: float
    integrator: str
    control_rate: float
    log_rate: float
    seed: int
    n: int
    theta: Array  # the true parameters (Q,): a spacecraft's inertia in THETA_NAMES order, a chain's theta_names
    mass: float  # [kg] of one agent
    x_init: Array  # (N, P): a spacecraft's MRP, a chain's joint positions
    omega_init: Array  # (N, 3) a spacecraft's body rates; (N, 0) for a chain
    leader: Leader
    graph: Graph
    controller: ControllerSpec
    faults: Faults
    raw: Mapping[str, Any] = field(repr=False)
    source_dir: Path | None = None  # folder of the scenario file (relative controller paths start there)
    hardware: Hardware = field(default_factory=Hardware)  # opt-in wheels, panels, gravity gradient
    navigation: NavigationSpec | None = None  # opt-in star tracker, gyro and estimator
    kind: AgentKind = field(default_factory=SpacecraftKind)  # what the agents are (agents.kind)
    x_dot_init: Array | None = None  # (N, P) a chain's joint velocities (None for a spacecraft)

    @property
    def p(self) -> int:
        """The width of x: 3 for a spacecraft's MRP, a chain's number of joints."""
        return self.kind.P

    @property
    def is_chain(self) -> bool:
        """Whether the agents are kinematic chains (agents.kind: chain)."""
        return isinstance(self.kind, ChainKind)

    @property
    def agents_text(self) -> str:
        """The followers, for messages: "6 spacecraft", "6 chains (arm2.xml with 2 joints (shoulder, elbow))"."""
        return f"{self.n} chains ({self.kind.describe()})" if self.is_chain else f"{self.n} spacecraft"

    @property
    def steps(self) -> int:
        """Physics steps of the whole run."""
        return int(round(self.duration / self.timestep))

    @property
    def steps_per_control(self) -> int:
        """Physics steps per control period (zero-order hold in between)."""
        return int(round(1.0 / (self.control_rate * self.timestep)))

    @property
    def steps_per_log(self) -> int:
        """Physics steps between saved samples."""
        return int(round(1.0 / (self.log_rate * self.timestep)))

    @property
    def control_period(self) -> float:
        """Control period [s]."""
        return self.steps_per_control * self.timestep


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read and validate a scenario file, applying ``key.path=value`` overrides first."""
    path = Path(path)
    raw = parse_yaml(read_text(path), str(path))
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: expected a mapping of keys at the top level, got {kind_of(raw)}")
    for assignment in overrides:
        set_path(raw, assignment)
    return scenario_from_dict(raw, path.resolve().parent)


def scenario_from_dict(raw: Mapping[str, Any], source_dir: Path | None = None) -> Scenario:
    """Validate a raw scenario mapping (as read from YAML) into a Scenario; ``source_dir`` is where a
    relative ``controller.type`` file path starts (else the working directory)."""
    raw = copy.deepcopy(dict(raw))
    doc = validate(schema.Scenario, raw)
    return build(doc, raw, source_dir)


def build(doc: schema.Scenario, raw: dict, source_dir: Path | None = None) -> Scenario:
    """The Scenario a validated file ``doc`` describes (``raw``, its mapping, is kept with the defaults
    resolved): checks what depends on the count and the graph, and draws the random initial conditions."""
    timestep = doc.timestep
    control_rate = doc.control_rate if doc.control_rate is not None else 1.0 / timestep
    steps_per_control = _steps_per_period("control_rate", control_rate, timestep)
    # Default: the shortest log period of at least DEFAULT_LOG_PERIOD that is a whole number of control periods.
    period = steps_per_control * timestep
    periods = max(1, math.ceil(schema.DEFAULT_LOG_PERIOD / period - 1e-9))
    log_rate = doc.log_rate if doc.log_rate is not None else 1.0 / (period * periods)
    if _steps_per_period("log_rate", log_rate, timestep) % steps_per_control:
        raise ScenarioError(
            f"log_rate: {log_rate:g} Hz does not divide the control rate {control_rate:g} Hz (samples are "
            f"taken at control instants); choose {control_rate:g} Hz divided by a whole number"
        )
    if doc.duration < timestep:
        raise ScenarioError(f"duration: {doc.duration:g} s is shorter than one timestep ({timestep:g} s)")
    rng = np.random.default_rng(doc.seed)

    g = doc.graph
    if doc.agents.kind == "chain":
        kind, n, theta = _chain(doc.agents, raw, source_dir)
        leader = fitted_leader(to_params(doc.leader), kind)
        graph = _graph(g, n, kind)
        x_init, x_dot_init = _chain_state(doc.agents.initial_state, n, kind, leader, graph, rng)
        omega_init, mass, hardware = np.zeros((n, 0)), kind.mass, Hardware()
    else:
        sc = doc.spacecraft
        n = sc.count
        kind = SpacecraftKind(sc.mass)
        theta = np.array([getattr(sc.inertia, k) for k in schema.INERTIA_KEYS])
        try:
            check_inertia(theta, "spacecraft.inertia")
        except ModelError as exc:
            raise ScenarioError(str(exc)) from None
        leader = fitted_leader(to_params(doc.leader), kind)
        x_init = _initial_attitude(sc.initial_attitude, n, leader.evaluate(0.0)[0], rng)
        omega_init, x_dot_init, mass = _initial_rate(sc.initial_rate, n), None, sc.mass
        hardware = build_hardware(doc, raw)
        graph = _graph(g, n, kind)

    controller = _controller(doc.controller, n, theta, rng, kind)
    if controller.decision_period is not None:
        decision_periods(controller.decision_period, steps_per_control * timestep)
    if is_file_reference(controller.type):  # absolute, so that derived files (sweep samples) still find it
        controller = dataclasses.replace(controller, type=resolve_file(controller.type, source_dir))
        raw["controller"]["type"] = controller.type
    faults = Faults.build(doc.faults, FaultContext(n, graph, steps_per_control * timestep))
    check_hardware(hardware, faults.torque_limit)
    navigation = _navigation(doc, raw, steps_per_control * timestep, faults["sensor_noise"].active)
    resolved = dict(raw)
    resolved.update(timestep=timestep, integrator=doc.integrator, control_rate=control_rate, log_rate=log_rate,
                    seed=doc.seed)
    scn = Scenario(doc.name, doc.duration, timestep, doc.integrator, control_rate, log_rate, doc.seed, n, theta,
                   mass, x_init, omega_init, leader, graph, controller, faults, resolved, source_dir, hardware,
                   navigation, kind, x_dot_init)
    if controller.performance.rho0 is not None:
        initial_envelope(scn)  # checks rho0 > |e(0)| from the initial attitudes
    return scn


JOINT_RANGE = {"min": -schema.MAX_JOINT, "max": schema.MAX_JOINT}  # a chain's joint positions and offsets


def _graph(g: schema.Graph, n: int, kind: AgentKind) -> Graph:
    """The graph of ``graph.neighbors`` with the offsets of ``graph.offsets`` or ``graph.formation`` (not both),
    each of the agents' width."""
    neighbors = _neighbors(g.neighbors, n)
    offsets = _offsets(g.offsets or {})
    if g.formation is not None:
        if offsets:
            raise ScenarioError("graph.formation: give the formation either as per-agent offsets c_i (formation) "
                                "or as per-edge offsets c_ij (offsets), not both")
        offsets = formation_edge_offsets(_formation(g.formation, n, kind), neighbors)
    elif isinstance(kind, ChainKind):
        for (i, j), value in offsets.items():
            numbers(width(value, f"graph.offsets.{i},{j}", kind), f"graph.offsets.{i},{j}", JOINT_RANGE)
    return Graph.from_neighbors(neighbors, n, offsets, where="graph", p=kind.P)


def width(value: Any, where: str, kind: AgentKind, count: int | None = None) -> Array:
    """``value`` as ``count`` (default: P) finite numbers, else a ScenarioError naming ``where``, the agents
    (``AgentKind.describe``) and how many to give."""
    count = kind.P if count is None else count
    try:
        vec = np.asarray(value, dtype=float) if isinstance(value, list | tuple) and not not_numbers(value) else None
    except (TypeError, ValueError):
        vec = None
    if vec is None or vec.ndim != 1 or not np.all(np.isfinite(vec)):
        raise ScenarioError(f"{where}: expected {count} finite numbers (one per coordinate of {kind.describe()}), got "
                            f"{short(value)}")
    if len(vec) != count:
        raise ScenarioError(f"{where}: {len(vec)} value{'s' * (len(vec) != 1)} for {kind.describe()}; give {count}")
    return vec


def fitted_leader(leader: Leader, kind: AgentKind) -> Leader:
    """The leader for the agents' width P (``Leader.fitted``), every vector it gives checked against P."""
    p = kind.P
    fixed = getattr(type(leader), "width", None)
    if isinstance(fixed, int) and fixed != p:
        raise ScenarioError(f"leader.type: '{_leader_type(leader)}' is an attitude ({fixed} MRP coordinates), and "
                            f"the agents are {kind.describe()}; use a leader of their width: multisine or constant")
    for k, term in enumerate(getattr(leader, "terms", ())):
        for key in ("amplitude", "frequency", "phase"):
            if getattr(term, key):
                width(getattr(term, key), f"leader.terms.{k}.{key}", kind)
    for key in ("offset", "value"):
        if getattr(leader, key, None):
            width(getattr(leader, key), f"leader.{key}", kind)
    return leader.fitted(p)


def _leader_type(leader: Leader) -> str:
    return next((name for name, cls in LEADERS.items() if isinstance(leader, cls)), type(leader).__name__)


def _chain(spec: schema.Agents, raw: dict, source_dir: Path | None) -> tuple[ChainKind, int, Array]:
    """The chain kind of ``agents`` (its MJCF found from the scenario's folder), the count and the true parameters
    (the MJCF's with ``agents.parameters``); the model's path is written back into ``raw`` resolved."""
    search = (source_dir,) if source_dir is not None else ()
    try:
        kind = ChainKind(spec.model, spec.root, search=search, spacing=spec.spacing)
        theta = kind.parameters(spec.parameters)
    except ModelError as exc:
        text = str(exc)
        raise ScenarioError(text if text.startswith("agents.") else f"agents.model: {text}") from None
    raw["agents"]["model"] = str(kind.mjcf)
    return kind, spec.count, theta


def _chain_state(spec: schema.ChainInitialState, n: int, kind: ChainKind, leader: Leader, graph: Graph,
                 rng: np.random.Generator) -> tuple[Array, Array]:
    """x(0) and x_dot(0) (N, P) of chain agents: the rows given, or each agent's place in the formation
    x0(0) - c_i plus U(-spread, spread) per joint (through the seed); at rest unless x_dot is given."""
    where, p = "agents.initial_state", kind.P
    if spec.x is not None:
        x = _rows(spec.x, f"{where}.x", n, kind, meta=JOINT_RANGE)
    else:
        place = leader.evaluate(0.0)[0] - graph.formation_offsets()
        x = place + rng.uniform(-spec.random.spread, spec.random.spread, size=(n, p))
    x_dot = np.zeros((n, p)) if spec.x_dot is None else _rows(spec.x_dot, f"{where}.x_dot", n, kind)
    numbers(x_dot, f"{where}.x_dot", {"min": -schema.MAX_RATE, "max": schema.MAX_RATE})
    return x, x_dot


def _rows(value: Any, where: str, n: int, kind: AgentKind, count: int | None = None,
          meta: Mapping[str, Any] | None = None) -> Array:
    """One row of ``count`` (default: P) numbers per agent, checked: how many rows, how wide, each entry's range."""
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise ScenarioError(f"{where}: expected a list of rows, one per agent ({n}), got {short(value)}")
    if len(value) != n:
        raise ScenarioError(f"{where}: {len(value)} rows for {n} agents; give one row per agent")
    out = np.stack([width(r, f"{where}.{i}", kind, count) for i, r in enumerate(value)])
    return numbers(out, where, meta or {})


def _navigation(doc: schema.Scenario, raw: dict, dt: float, sensor_noise: bool) -> NavigationSpec | None:
    """The sensors and estimator of the validated ``doc`` (None without spacecraft.sensors); the resolved
    sensor values (defaults filled in) are written back into ``raw``."""
    sensors = None if doc.spacecraft is None else doc.spacecraft.sensors
    if sensors is None:
        return build_navigation(None, None, doc.navigation.estimator, dt, sensor_noise,
                                scale_factor=doc.navigation.scale_factor)
    star, gyro = to_params(sensors.star_tracker), to_params(sensors.gyro)
    nav = build_navigation(star, gyro, doc.navigation.estimator, dt, sensor_noise, doc.spacecraft.count,
                           doc.navigation.scale_factor)
    section = raw["spacecraft"].get("sensors")
    if not isinstance(section, dict):
        section = raw["spacecraft"]["sensors"] = {}
    section["star_tracker"] = {**dataclasses.asdict(star), "noise_arcsec": list(np.broadcast_to(
        np.asarray(star.noise_arcsec, dtype=float), (3,)).tolist())}
    section["star_tracker"]["outages"] = [{"start": w.start, "end": w.end, **({"agents": list(w.agents)} if w.agents
                                                                              else {})} for w in star.outages]
    if not star.outages:  # none is the default, and an empty list is no list of windows: the file reloads
        del section["star_tracker"]["outages"]
    section["gyro"] = dataclasses.asdict(gyro)
    return nav


def initial_envelope(scn: Scenario) -> Envelope:
    """rho_ij(0) from each agent's own e_i(0) (default rule or the scenario's explicit values)."""
    g, x = scn.graph, scn.x_init
    zero = np.zeros_like(x)
    x0 = scn.leader.evaluate(0.0)[0]
    e0, _ = neighbourhood_error(g, x, zero, x[g.src], zero[g.src], np.ones(len(g.src)), x0, np.zeros(scn.p))
    perf = scn.controller.performance
    rho0 = initial_rho(e0, perf.rho_inf, perf.rho0, perf.rho0_factor, perf.rho0_floor,
                       coordinates=scn.kind.coordinate_names)
    return Envelope(rho0, perf.rho_inf, perf.decay)


def is_file_reference(type_name: str) -> bool:
    """Whether ``type_name`` names a Python file (``something.py:Class``)."""
    module, sep, _ = type_name.rpartition(":")
    return bool(sep) and module.endswith(".py")


def resolve_file(type_name: str, source_dir: Path | None) -> str:
    """``file.py:Class`` with the file made absolute: relative to the scenario's folder where it exists
    there, else to the working directory (unchanged when found in neither: loading says so)."""
    module, _, cls = type_name.rpartition(":")
    path = Path(module).expanduser()
    if not path.is_absolute():
        for base in ([source_dir] if source_dir is not None else []) + [Path.cwd()]:
            if (base / path).is_file():
                return f"{(base / path).resolve()}:{cls}"
        return type_name
    return f"{path.resolve()}:{cls}"


def _steps_per_period(key: str, rate: float, timestep: float) -> int:
    """Physics steps per period of ``rate``; it must be a whole number of at least one."""
    ratio = 1.0 / (rate * timestep)
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise ScenarioError(
            f"{key}: {rate:g} Hz does not divide the physics rate {1.0 / timestep:g} Hz "
            f"(timestep {timestep:g} s); choose a rate with an integer number of steps per period"
        )
    return round(ratio)


def _initial_attitude(spec: schema.InitialAttitude, n: int, x0: Array, rng: np.random.Generator) -> Array:
    where = "spacecraft.initial_attitude"
    if spec.mrp is not None:
        return numbers(matrix(spec.mrp, f"{where}.mrp", (n, 3)), f"{where}.mrp", MRP)
    base = x0 if spec.random.around == "leader" else np.zeros(3)
    axis = rng.normal(size=(n, 3))
    angle = np.deg2rad(spec.random.max_angle_deg) * rng.uniform(0.0, 1.0, size=n)
    quat = quat_multiply(mrp_to_quat(base), axis_angle_to_quat(axis, angle))
    return quat_to_mrp(quat, reference=np.broadcast_to(base, (n, 3)))


def _initial_rate(spec: schema.InitialRate, n: int) -> Array:
    if spec.values is None:
        return np.zeros((n, 3))
    where = "spacecraft.initial_rate.values"
    return numbers(matrix(spec.values, where, (n, 3)), where, {"min": -schema.MAX_RATE, "max": schema.MAX_RATE})


def _neighbors(value: Any, n: int) -> dict[int, list[int]]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.neighbors: expected a mapping agent -> [neighbours], got {kind_of(value)}")
    out: dict[int, list[int]] = {}
    for k, v in value.items():
        key = int(k) if isinstance(k, str) and k.isascii() and k.isdigit() else k
        if not isinstance(key, int) or isinstance(key, bool):
            raise ScenarioError(f"graph.neighbors.{k}: agent keys are numbers 1..{n}")
        if not isinstance(v, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in v):
            raise ScenarioError(f"graph.neighbors.{k}: expected a list of agent numbers (0 = leader), got {short(v)}")
        out[key] = list(v)
    missing = [i for i in range(1, n + 1) if i not in out]
    if missing:
        raise ScenarioError(f"graph.neighbors.{missing[0]}: agent {missing[0]} has no neighbour list "
                            f"({n} followers need one each)")
    return out


def _offsets(value: Any) -> dict[tuple[int, int], Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.offsets: expected a mapping \"i,j\" -> [x, y, z], got {kind_of(value)}")
    out = {}
    for k, v in value.items():
        try:
            i, j = (int(p) for p in str(k).split(","))
        except ValueError:
            raise ScenarioError(f"graph.offsets.{k}: keys are \"i,j\" pairs of agent numbers") from None
        out[(i, j)] = v
    return out


def _formation(value: Any, n: int, kind: AgentKind) -> Array:
    """graph.formation: {agent: [x, y, z]} -> c (N, P); agents not named have c_i = 0."""
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.formation: expected a mapping agent -> [x, y, z] (c_i, the offset from the "
                            f"leader), got {kind_of(value)}")
    c = np.zeros((n, kind.P))
    for k, v in value.items():
        key = f"graph.formation.{k}"
        try:
            i = int(k)
        except (TypeError, ValueError):
            raise ScenarioError(f"{key}: keys are agent numbers 1..{n}") from None
        if not 1 <= i <= n:
            raise ScenarioError(f"{key}: no agent {i} (agents are 1..{n})")
        if isinstance(kind, ChainKind):
            c[i - 1] = numbers(width(v, key, kind), key, JOINT_RANGE)
            continue
        try:
            vec = np.asarray(v, dtype=float) if isinstance(v, list | tuple) and not not_numbers(v) else np.empty(0)
        except (TypeError, ValueError):
            vec = np.empty(0)
        if vec.shape != (3,) or not np.all(np.isfinite(vec)):
            raise ScenarioError(f"{key}: expected three finite numbers, got {short(v)}")
        c[i - 1] = vec
    return c


def _controller(spec: schema.Controller, n: int, theta: Array, rng: np.random.Generator,
                kind: AgentKind) -> ControllerSpec:
    where, p, chain = "controller.performance", kind.P, isinstance(kind, ChainKind)
    perf = spec.performance
    if isinstance(perf.rho0, list):
        rho0 = (_rows(perf.rho0, f"{where}.rho0", n, kind) if chain else matrix(perf.rho0, f"{where}.rho0", (n, 3)))
        rho0 = numbers(rho0, f"{where}.rho0", {"max": schema.ENVELOPE["max"]})
    else:
        rho0 = None if perf.rho0 == "auto" else np.full((n, p), perf.rho0)
    if rho0 is not None and np.any(rho0 < perf.rho_inf):
        raise ScenarioError(f"{where}.rho0: must be at least rho_inf = {perf.rho_inf:g}")
    est, q = spec.initial_estimate, len(theta)
    if est.values is not None:
        v, where = est.values, "controller.initial_estimate.values"
        one = isinstance(v, list) and bool(v) and not isinstance(v[0], list)  # the same Q for every agent
        bounds = {"min": -schema.MAX_INERTIA, "max": schema.MAX_INERTIA}
        if chain:
            values = numbers(width(v, where, kind, q)[None] if one else _rows(v, where, n, kind, q), where, bounds)
        else:
            values = numbers(matrix(v, where, (6,) if one else (n, 6)), where, bounds)
        theta_hat0 = np.tile(values, (n, 1) if one else (1, 1))
    elif chain:
        theta_hat0 = _chain_estimate(kind, theta, est.relative_error, n, rng)
    else:
        rel = est.relative_error
        theta_hat0 = theta * (1.0 + rng.uniform(-rel, rel, size=(n, 6)))
    performance = Performance(perf.decay, perf.rho_inf, rho0, perf.rho0_factor, perf.rho0_floor)
    return ControllerSpec(spec.type, spec.backend, dict(spec.gains), performance, theta_hat0, spec.options,
                          spec.leader_access, spec.exchange_rounds, spec.decision_period, spec.isolation,
                          spec.deadline, kind.name, tuple(kind.theta_names) if chain else ())


def _chain_estimate(kind: ChainKind, theta: Array, spread: float, n: int, rng: np.random.Generator) -> Array:
    """theta_hat(0) (N, Q) of chain agents: the true parameters where ``spread`` is 0, else each agent's a rigid
    body's perturbation of them (``ChainModel.perturbed``) through the seed."""
    if spread == 0.0:
        return np.tile(theta, (n, 1))
    if spread >= 1.0:
        raise ScenarioError(f"controller.initial_estimate.relative_error: {spread:g}; a chain's estimate scales each "
                            "body's mass, centre of mass and inertia by 1 + u with |u| < relative_error, so that it "
                            "stays a rigid body's: give a value below 1")
    truth = kind.model(theta)
    return np.stack([truth.perturbed(spread, rng) for _ in range(n)])


def decision_periods(decision_period: float | None, control_period: float,
                     key: str = "controller.decision_period") -> int:
    """Control periods per decision: 1 for None, else ``decision_period`` [s] as a whole number (>= 1) of
    control periods; a ScenarioError naming ``key`` otherwise."""
    if decision_period is None:
        return 1
    m = decision_period / control_period
    if not (math.isfinite(m) and m >= 1 - 1e-9 and abs(m - round(m)) <= 1e-6 * m):
        raise ScenarioError(f"{key}: {decision_period!r} s is not a whole number (>= 1) of control periods "
                            f"({control_period:g} s); use e.g. {max(1, round(m)) * control_period:g}"
                            if math.isfinite(m) else f"{key}: {decision_period!r} is not a number of seconds")
    return int(round(m))


__all__ = ["Scenario", "ScenarioError", "initial_envelope", "load_scenario", "scenario_from_dict", "set_path"]
