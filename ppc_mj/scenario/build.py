"""Scenarios: a file read, validated against its schema (``scenario.schema``) and built into the frozen
``Scenario`` a run uses: the checks that need the spacecraft count or the graph, and the random initial
conditions drawn from the seed. ``Scenario.raw`` keeps the fully resolved mapping (defaults filled in),
so any run can be written back out and rerun.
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

from ..errors import ModelError, ScenarioError
from ..maths.attitude import Array, axis_angle_to_quat, mrp_to_quat, quat_multiply, quat_to_mrp
from ..maths.envelope import Envelope, initial_rho
from ..maths.formation import formation_edge_offsets, neighbourhood_error
from ..maths.graph import Graph
from ..maths.leader import MRP, Leader
from ..maths.model import check_inertia
from . import schema
from .faults import FaultContext, Faults
from .fields import kind_of, matrix, numbers, parse_yaml, read_text, set_path, short, to_params, validate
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
    theta_hat0: Array  # (N, 6)
    options: Mapping[str, Any] = field(default_factory=dict)
    leader_access: str = schema.LEADER_ACCESS[0]  # granted: "graph" (a_i0 > 0) or "all"
    exchange_rounds: int | None = None  # granted per control period; None: 1, or a registered type's own
    decision_period: float | None = None  # [s] a learned policy's hold, a whole number of control periods
    isolation: str = schema.ISOLATION[0]  # a user's controller in its own "process", or "none"
    deadline: float | None = None  # [s] of wall time per control period the controller may take


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Arrays are per spacecraft (rows = agents 1..N)."""

    name: str
    duration: float
    timestep: float
    integrator: str
    control_rate: float
    log_rate: float
    seed: int
    n: int
    theta: Array  # true inertia, THETA_NAMES order
    mass: float
    x_init: Array  # (N, 3) MRP
    omega_init: Array  # (N, 3) body rates
    leader: Leader
    graph: Graph
    controller: ControllerSpec
    faults: Faults
    raw: Mapping[str, Any] = field(repr=False)
    source_dir: Path | None = None  # folder of the scenario file (relative controller paths start there)
    hardware: Hardware = field(default_factory=Hardware)  # opt-in wheels, panels, gravity gradient
    navigation: NavigationSpec | None = None  # opt-in star tracker, gyro and estimator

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

    sc = doc.spacecraft
    n = sc.count
    theta = np.array([getattr(sc.inertia, k) for k in schema.INERTIA_KEYS])
    try:
        check_inertia(theta, "spacecraft.inertia")
    except ModelError as exc:
        raise ScenarioError(str(exc)) from None
    leader = to_params(doc.leader)
    x_init = _initial_attitude(sc.initial_attitude, n, leader.evaluate(0.0)[0], rng)
    omega_init = _initial_rate(sc.initial_rate, n)
    hardware = build_hardware(doc, raw)

    g = doc.graph
    neighbors = _neighbors(g.neighbors, n)
    offsets = _offsets(g.offsets or {})
    if g.formation is not None:
        if offsets:
            raise ScenarioError("graph.formation: give the formation either as per-agent offsets c_i (formation) "
                                "or as per-edge offsets c_ij (offsets), not both")
        offsets = formation_edge_offsets(_formation(g.formation, n), neighbors)
    graph = Graph.from_neighbors(neighbors, n, offsets, where="graph")

    controller = _controller(doc.controller, n, theta, rng)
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
                   sc.mass, x_init, omega_init, leader, graph, controller, faults, resolved, source_dir, hardware,
                   navigation)
    if controller.performance.rho0 is not None:
        initial_envelope(scn)  # checks rho0 > |e(0)| from the initial attitudes
    return scn


def _navigation(doc: schema.Scenario, raw: dict, dt: float, sensor_noise: bool) -> NavigationSpec | None:
    """The sensors and estimator of the validated ``doc`` (None without spacecraft.sensors); the resolved
    sensor values (defaults filled in) are written back into ``raw``."""
    sensors = doc.spacecraft.sensors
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
    e0, _ = neighbourhood_error(g, x, zero, x[g.src], zero[g.src], np.ones(len(g.src)), x0, np.zeros(3))
    perf = scn.controller.performance
    rho0 = initial_rho(e0, perf.rho_inf, perf.rho0, perf.rho0_factor, perf.rho0_floor)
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


def _formation(value: Any, n: int) -> Array:
    """graph.formation: {agent: [x, y, z]} -> c (N, 3); agents not named have c_i = 0."""
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.formation: expected a mapping agent -> [x, y, z] (c_i, the offset from the "
                            f"leader), got {kind_of(value)}")
    c = np.zeros((n, 3))
    for k, v in value.items():
        key = f"graph.formation.{k}"
        try:
            i = int(k)
        except (TypeError, ValueError):
            raise ScenarioError(f"{key}: keys are agent numbers 1..{n}") from None
        if not 1 <= i <= n:
            raise ScenarioError(f"{key}: no agent {i} (agents are 1..{n})")
        try:
            vec = np.asarray(v, dtype=float) if isinstance(v, list | tuple) else np.empty(0)
        except (TypeError, ValueError):
            vec = np.empty(0)
        if vec.shape != (3,) or not np.all(np.isfinite(vec)):
            raise ScenarioError(f"{key}: expected three finite numbers, got {short(v)}")
        c[i - 1] = vec
    return c


def _controller(spec: schema.Controller, n: int, theta: Array, rng: np.random.Generator) -> ControllerSpec:
    where = "controller.performance"
    perf = spec.performance
    if isinstance(perf.rho0, list):
        rho0 = numbers(matrix(perf.rho0, f"{where}.rho0", (n, 3)), f"{where}.rho0", {"max": schema.ENVELOPE["max"]})
    else:
        rho0 = None if perf.rho0 == "auto" else np.full((n, 3), perf.rho0)
    if rho0 is not None and np.any(rho0 < perf.rho_inf):
        raise ScenarioError(f"{where}.rho0: must be at least rho_inf = {perf.rho_inf:g}")
    est = spec.initial_estimate
    if est.values is not None:
        v, where = est.values, "controller.initial_estimate.values"
        one = isinstance(v, list) and bool(v) and not isinstance(v[0], list)  # the same six for every agent
        values = numbers(matrix(v, where, (6,) if one else (n, 6)), where,
                         {"min": -schema.MAX_INERTIA, "max": schema.MAX_INERTIA})
        theta_hat0 = np.tile(values, (n, 1) if one else (1, 1))
    else:
        rel = est.relative_error
        theta_hat0 = theta * (1.0 + rng.uniform(-rel, rel, size=(n, 6)))
    performance = Performance(perf.decay, perf.rho_inf, rho0, perf.rho0_factor, perf.rho0_floor)
    return ControllerSpec(spec.type, spec.backend, dict(spec.gains), performance, theta_hat0, spec.options,
                          spec.leader_access, spec.exchange_rounds, spec.decision_period, spec.isolation,
                          spec.deadline)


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
