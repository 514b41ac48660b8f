"""Scenario files: YAML loaded into frozen dataclasses, every problem reported with its key path.

The schema (keys and meanings) is the public contract documented in the README. ``Scenario.raw`` keeps
the fully resolved mapping (defaults filled in), so any run can be written back out and rerun.
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .attitude import Array, axis_angle_to_quat, mrp_to_quat, quat_multiply, quat_to_mrp
from .errors import ModelError, ScenarioError
from .graph import Graph
from .leader import Cone, Constant, Leader, MultiSine
from .model import THETA_NAMES, check_inertia

_REQUIRED = object()
INTEGRATOR_NAMES = ("RK4", "Euler", "implicitfast")
CONTROLLER_TYPES = ("ppc", "chung2009", "smc")
BACKENDS = ("reference", "fast")
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")  # THETA_NAMES order


class Node:
    """A mapping being read: remembers its key path and which keys were used."""

    def __init__(self, data: Any, path: str) -> None:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ScenarioError(f"{path or 'scenario'}: expected a mapping of keys, got {_kind(data)}")
        self.data, self.path, self.used = data, path, set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else str(k)

    def has(self, k: str) -> bool:
        return k in self.data

    def get(self, k: str, default: Any = _REQUIRED) -> Any:
        self.used.add(k)
        if k not in self.data:
            if default is _REQUIRED:
                raise ScenarioError(f"{self.key(k)}: required key is missing")
            return default
        return self.data[k]

    def child(self, k: str, default: Any = _REQUIRED) -> Node:
        return Node(self.get(k, default), self.key(k))

    def number(self, k: str, default: Any = _REQUIRED, *, positive: bool = False, min_: float | None = None) -> float:
        return number(self.get(k, default), self.key(k), positive=positive, min_=min_)

    def integer(self, k: str, default: Any = _REQUIRED, *, min_: int | None = None) -> int:
        v = self.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{self.key(k)}: expected a whole number, got {_kind(v)} {v!r}")
        if min_ is not None and v < min_:
            raise ScenarioError(f"{self.key(k)}: must be at least {min_}, got {v}")
        return v

    def choice(self, k: str, options: Sequence[str], default: Any = _REQUIRED) -> str:
        v = self.get(k, default)
        if v not in options:
            lower = {o.lower(): o for o in options}
            hint = difflib.get_close_matches(str(v).lower(), list(lower), n=1)
            tip = f" (did you mean '{lower[hint[0]]}'?)" if hint else ""
            raise ScenarioError(f"{self.key(k)}: '{v}' is not one of {list(options)}{tip}")
        return v

    def finish(self) -> None:
        """Reject keys that nothing read, suggesting the nearest known key."""
        for k in self.data:
            if k not in self.used:
                hint = difflib.get_close_matches(str(k), [str(u) for u in self.used], n=1)
                tip = f"; did you mean '{hint[0]}'?" if hint else ""
                raise ScenarioError(f"{self.key(k)}: unknown key{tip}")


def _kind(v: Any) -> str:
    return {list: "a list", dict: "a mapping", str: "text", bool: "true/false"}.get(type(v), type(v).__name__)


def number(v: Any, path: str, *, positive: bool = False, min_: float | None = None) -> float:
    """A finite real number, optionally > 0 or >= min_."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        tip = ""
        if isinstance(v, str) and _is_float(v):  # YAML 1.1 reads 1e-3 (no dot) as text
            tip = f"; write it with a decimal point, e.g. {float(v):.1e}"
        raise ScenarioError(f"{path}: expected a number, got {_kind(v)} {v!r}{tip}")
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"{path}: must be a finite number, got {v}")
    if positive and not v > 0.0:
        raise ScenarioError(f"{path}: must be positive, got {v:g}")
    if min_ is not None and v < min_:
        raise ScenarioError(f"{path}: must be at least {min_:g}, got {v:g}")
    return v


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def matrix(v: Any, path: str, shape: tuple[int, ...]) -> Array:
    """A nested list of finite numbers with the given shape."""
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{path}: expected numbers of shape {list(shape)}, got {v!r}") from None
    if a.shape != shape:
        if len(shape) == 2:
            what = f"{a.shape[0]} rows" if a.ndim >= 1 and a.shape[0] != shape[0] else f"shape {list(a.shape)}"
            raise ScenarioError(f"{path}: expected shape {list(shape)} (one row per spacecraft), got {what}")
        raise ScenarioError(f"{path}: expected {shape[0]} numbers, got shape {list(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{path}: contains a non-finite number")
    return a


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
    """Which controller, its backend, gains and initial estimates."""

    type: str
    backend: str
    gains: Mapping[str, Any]
    performance: Performance
    theta_hat0: Array  # (N, 6)
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Faults:
    """Non-idealities of the plant, sensors and links (all off by default)."""

    torque_limit: float | None = None
    attitude_noise: float = 0.0  # std of each rotation-vector component of the attitude error [rad]
    rate_noise: float = 0.0  # std of gyro noise [rad/s]
    link_loss: tuple[tuple[float, float, tuple[tuple[int, int], ...]], ...] = ()  # (start, end, edges)
    delay: float = 0.0  # [s] on neighbours' states
    agent_failure: tuple[tuple[int, float], ...] = ()  # (agent 1-based, time)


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


def _parse_yaml(text: str, source: str) -> Any:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"{source}: YAML syntax error{where}: {problem}") from None
    if data is None:
        raise ScenarioError(f"{source}: the file is empty; a scenario needs at least name, duration, "
                            "spacecraft, leader, graph and controller")
    return data


def set_path(raw: dict, assignment: str) -> None:
    """Apply one ``key.path=value`` override (value parsed as YAML) to a raw scenario mapping."""
    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment}: expected key.path=value")
    path, value = assignment.split("=", 1)
    keys = path.strip().split(".")
    node = raw
    for k in keys[:-1]:
        key: Any = int(k) if k.isdigit() and isinstance(node, dict) and int(k) in node else k
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    last: Any = keys[-1]
    if last.isdigit() and int(last) in node:
        last = int(last)
    parsed = _parse_yaml(value, f"--set {path}") if value.strip() else None
    if isinstance(parsed, str) and _is_float(parsed):  # YAML 1.1 reads 1e-5 as text; a number is meant
        parsed = float(parsed)
    node[last] = parsed


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read and validate a scenario file, applying ``key.path=value`` overrides first."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from None
    raw = _parse_yaml(text, str(path))
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: expected a mapping of keys at the top level, got {_kind(raw)}")
    for assignment in overrides:
        set_path(raw, assignment)
    return scenario_from_dict(raw)


def scenario_from_dict(raw: Mapping[str, Any]) -> Scenario:
    """Validate a raw scenario mapping (as read from YAML) into a Scenario."""
    raw = copy.deepcopy(dict(raw))
    top = Node(raw, "")
    name = top.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ScenarioError(f"name: expected a non-empty folder name without '/', got {name!r}")
    duration = top.number("duration", positive=True)
    timestep = top.number("timestep", 0.001, positive=True)
    integrator = top.choice("integrator", INTEGRATOR_NAMES, "RK4")
    control_rate = top.number("control_rate", 1.0 / timestep, positive=True)
    steps_per_control = _steps_per_period("control_rate", control_rate, timestep)
    # Default: the shortest log period of at least 10 ms that is a whole number of control periods.
    period = steps_per_control * timestep
    default_log = 1.0 / (period * max(1, math.ceil(0.01 / period - 1e-9)))
    log_rate = top.number("log_rate", default_log, positive=True)
    if _steps_per_period("log_rate", log_rate, timestep) % steps_per_control:
        raise ScenarioError(
            f"log_rate: {log_rate:g} Hz does not divide the control rate {control_rate:g} Hz (samples are "
            f"taken at control instants); choose {control_rate:g} Hz divided by a whole number"
        )
    seed = top.integer("seed", 0, min_=0)
    if duration < timestep:
        raise ScenarioError(f"duration: {duration:g} s is shorter than one timestep ({timestep:g} s)")
    rng = np.random.default_rng(seed)

    sc = top.child("spacecraft")
    n = sc.integer("count", min_=1)
    inertia = sc.child("inertia")
    theta = np.array([inertia.number(k) for k in INERTIA_KEYS])
    inertia.finish()
    try:
        check_inertia(theta, "spacecraft.inertia")
    except ModelError as exc:
        raise ScenarioError(str(exc)) from None
    mass = sc.number("mass", 10.0, positive=True)

    leader = _leader(top.child("leader"))
    x0 = leader.evaluate(0.0)[0]
    x_init = _initial_attitude(sc.child("initial_attitude", {"random": {"around": "leader", "max_angle_deg": 40.0}}),
                               n, x0, rng)
    omega_init = _initial_rate(sc.child("initial_rate", {"zeros": True}), n)
    sc.finish()

    gnode = top.child("graph")
    neighbors = _neighbors(gnode.get("neighbors"), n)
    offsets = _offsets(gnode.get("offsets", {}) or {})
    gnode.finish()
    graph = Graph.from_neighbors(neighbors, n, offsets, where="graph")

    controller = _controller(top.child("controller"), n, theta, rng)
    faults = _faults(top.child("faults", {}), n, graph, steps_per_control * timestep)
    top.finish()
    resolved = dict(raw)
    resolved.update(timestep=timestep, integrator=integrator, control_rate=control_rate, log_rate=log_rate,
                    seed=seed)
    scn = Scenario(name, duration, timestep, integrator, control_rate, log_rate, seed, n, theta, mass,
                   x_init, omega_init, leader, graph, controller, faults, resolved)
    if controller.performance.rho0 is not None:
        from .runner import initial_envelope  # checks rho0 > |e(0)| from the initial attitudes

        initial_envelope(scn)
    return scn


def _steps_per_period(key: str, rate: float, timestep: float) -> int:
    """Physics steps per period of ``rate``; it must be a whole number of at least one."""
    ratio = 1.0 / (rate * timestep)
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise ScenarioError(
            f"{key}: {rate:g} Hz does not divide the physics rate {1.0 / timestep:g} Hz "
            f"(timestep {timestep:g} s); choose a rate with an integer number of steps per period"
        )
    return round(ratio)


def _leader(node: Node) -> Leader:
    kind = node.choice("type", ("cone", "multisine", "constant"))
    if kind == "cone":
        leader: Leader = Cone(node.number("aperture", math.pi / 6), node.number("frequency", 0.1),
                              node.number("scale", 1.0))
    elif kind == "multisine":
        terms = node.get("terms")
        if not isinstance(terms, list) or not terms:
            raise ScenarioError(f"{node.key('terms')}: expected a list of {{amplitude, frequency, phase}} "
                                "mappings with three numbers each (one per axis)")
        amp, freq, phase = [], [], []
        for k, term in enumerate(terms):
            t = Node(term, node.key(f"terms.{k}"))
            amp.append(tuple(matrix(t.get("amplitude"), t.key("amplitude"), (3,))))
            freq.append(tuple(matrix(t.get("frequency"), t.key("frequency"), (3,))))
            phase.append(tuple(matrix(t.get("phase", [0, 0, 0]), t.key("phase"), (3,))))
            t.finish()
        offset = tuple(matrix(node.get("offset", [0, 0, 0]), node.key("offset"), (3,)))
        leader = MultiSine(offset, tuple(amp), tuple(freq), tuple(phase))
    else:
        leader = Constant(tuple(matrix(node.get("value", [0, 0, 0]), node.key("value"), (3,))))
    node.finish()
    return leader


def _initial_attitude(node: Node, n: int, x0: Array, rng: np.random.Generator) -> Array:
    if node.has("mrp"):
        x = matrix(node.get("mrp"), node.key("mrp"), (n, 3))
    elif node.has("random"):
        r = node.child("random")
        around = r.choice("around", ("leader", "identity"), "leader")
        max_angle = r.number("max_angle_deg", 40.0, min_=0.0)
        r.finish()
        base = x0 if around == "leader" else np.zeros(3)
        axis = rng.normal(size=(n, 3))
        angle = np.deg2rad(max_angle) * rng.uniform(0.0, 1.0, size=n)
        quat = quat_multiply(mrp_to_quat(base), axis_angle_to_quat(axis, angle))
        x = quat_to_mrp(quat, reference=np.broadcast_to(base, (n, 3)))
    else:
        raise ScenarioError(f"{node.path}: give either 'mrp' (one row per spacecraft) or 'random'")
    node.finish()
    return x


def _initial_rate(node: Node, n: int) -> Array:
    if node.has("values"):
        w = matrix(node.get("values"), node.key("values"), (n, 3))
    elif node.get("zeros", False) is True:
        w = np.zeros((n, 3))
    else:
        raise ScenarioError(f"{node.path}: give either 'zeros: true' or 'values' (rad/s, body frame)")
    node.finish()
    return w


def _neighbors(value: Any, n: int) -> dict[int, list[int]]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.neighbors: expected a mapping agent -> [neighbours], got {_kind(value)}")
    out: dict[int, list[int]] = {}
    for k, v in value.items():
        key = int(k) if isinstance(k, str) and k.isdigit() else k
        if not isinstance(key, int) or isinstance(key, bool):
            raise ScenarioError(f"graph.neighbors.{k}: agent keys are numbers 1..{n}")
        if not isinstance(v, list) or not all(isinstance(j, int) and not isinstance(j, bool) for j in v):
            raise ScenarioError(f"graph.neighbors.{k}: expected a list of agent numbers (0 = leader), got {v!r}")
        out[key] = list(v)
    missing = [i for i in range(1, n + 1) if i not in out]
    if missing:
        raise ScenarioError(f"graph.neighbors.{missing[0]}: agent {missing[0]} has no neighbour list "
                            f"({n} followers need one each)")
    return out


def _offsets(value: Any) -> dict[tuple[int, int], Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"graph.offsets: expected a mapping \"i,j\" -> [x, y, z], got {_kind(value)}")
    out = {}
    for k, v in value.items():
        try:
            i, j = (int(p) for p in str(k).split(","))
        except ValueError:
            raise ScenarioError(f"graph.offsets.{k}: keys are \"i,j\" pairs of agent numbers") from None
        out[(i, j)] = v
    return out


def _controller(node: Node, n: int, theta: Array, rng: np.random.Generator) -> ControllerSpec:
    kind = node.choice("type", CONTROLLER_TYPES)
    backend = node.choice("backend", BACKENDS, "fast")
    gains_node = node.child("gains", {})
    gains = {k: gains_node.get(k) for k in gains_node.data}
    for k, v in gains.items():
        if isinstance(v, list):
            arr = matrix(v, gains_node.key(k), (len(v),))
            if np.any(arr < 0):
                raise ScenarioError(f"{gains_node.key(k)}: gains must not be negative")
        else:
            number(v, gains_node.key(k), min_=0.0)
    perf = node.child("performance", {})
    decay = perf.number("decay", 0.16, min_=0.0)
    rho_inf = perf.number("rho_inf", 0.01, positive=True)
    rho0_raw = perf.get("rho0", "auto")
    factor = perf.number("rho0_factor", 2.0, positive=True)
    floor = perf.number("rho0_floor", 1.0, min_=0.0)
    if rho0_raw == "auto":
        rho0 = None
    elif isinstance(rho0_raw, int | float) and not isinstance(rho0_raw, bool):
        rho0 = np.full((n, 3), number(rho0_raw, perf.key("rho0"), positive=True))
    elif not isinstance(rho0_raw, list):
        raise ScenarioError(f"{perf.key('rho0')}: expected 'auto', one number or one row of three per "
                            f"spacecraft, got {_kind(rho0_raw)} {rho0_raw!r}")
    else:
        rho0 = matrix(rho0_raw, perf.key("rho0"), (n, 3))
    if rho0 is not None and np.any(rho0 < rho_inf):
        raise ScenarioError(f"{perf.key('rho0')}: must be at least rho_inf = {rho_inf:g}")
    perf.finish()
    est = node.child("initial_estimate", {"relative_error": 0.5})
    if est.has("values"):
        v = est.get("values")
        one = isinstance(v, list) and bool(v) and not isinstance(v[0], list)  # the same six for every agent
        theta_hat0 = np.tile(matrix(v, est.key("values"), (6,) if one else (n, 6)), (n, 1) if one else (1, 1))
    else:
        rel = est.number("relative_error", 0.5, min_=0.0)
        theta_hat0 = theta * (1.0 + rng.uniform(-rel, rel, size=(n, 6)))
    est.finish()
    common = [str(u) for u in node.used]
    options = {k: node.get(k) for k in node.data if k not in node.used}  # controller-specific keys
    for k in options:  # a near miss of a common key is a typo, not an option
        hint = difflib.get_close_matches(str(k), common, n=1)
        if hint:
            raise ScenarioError(f"{node.key(k)}: unknown key; did you mean '{hint[0]}'?")
    return ControllerSpec(kind, backend, gains, Performance(decay, rho_inf, rho0, factor, floor), theta_hat0,
                          options)


def _faults(node: Node, n: int, graph: Graph, control_period: float) -> Faults:
    limit = node.get("torque_limit", None)
    limit = None if limit is None else number(limit, node.key("torque_limit"), positive=True)
    noise = node.child("sensor_noise", {})
    att = noise.number("attitude", 0.0, min_=0.0)
    rate = noise.number("rate", 0.0, min_=0.0)
    noise.finish()
    edges = {(int(d) + 1, int(s) + 1) for d, s in zip(graph.dst, graph.src, strict=True)}
    windows = []
    for k, item in enumerate(_items(node, "link_loss")):
        w = Node(item, node.key(f"link_loss.{k}"))
        start, end = w.number("start", min_=0.0), w.number("end")
        if end <= start:
            raise ScenarioError(f"{w.key('end')}: must be after start ({start:g} s)")
        links = w.get("links")
        if not isinstance(links, list) or not links:
            raise ScenarioError(f"{w.key('links')}: expected a list of \"i,j\" links (agent i receives from j)")
        lost = []
        for m, link in enumerate(links):
            try:
                i, j = (int(p) for p in str(link).split(","))
            except ValueError:
                raise ScenarioError(f"{w.key(f'links.{m}')}: expected \"i,j\" (agent i receives from j), "
                                    f"got {link!r}") from None
            if j == 0:
                raise ScenarioError(f"{w.key(f'links.{m}')}: leader links cannot be lost; list follower links "
                                    f"\"i,j\" with j >= 1 in graph.neighbors.i")
            if (i, j) not in edges:
                raise ScenarioError(f"{w.key(f'links.{m}')}: {i},{j} is not a link of the graph (agent {i} does "
                                    f"not receive from {j}); list links \"i,j\" with j in graph.neighbors.{i}")
            lost.append((i, j))
        w.finish()
        windows.append((start, end, tuple(lost)))
    delay = node.number("delay", 0.0, min_=0.0)
    periods = delay / control_period
    if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0):
        raise ScenarioError(f"{node.key('delay')}: {delay:g} s is not a whole number of control periods "
                            f"({control_period:g} s); use e.g. {max(round(periods), 1) * control_period:g}")
    failures = []
    for k, item in enumerate(_items(node, "agent_failure")):
        f = Node(item, node.key(f"agent_failure.{k}"))
        agent = f.integer("agent", min_=1)
        if agent > n:
            raise ScenarioError(f"{f.key('agent')}: agent {agent} does not exist ({n} followers, numbered 1..{n})")
        failures.append((agent, f.number("time", min_=0.0)))
        f.finish()
    node.finish()
    return Faults(limit, att, rate, tuple(windows), delay, tuple(failures))


def _items(node: Node, k: str) -> list:
    """A list-valued key (absent or empty = no items)."""
    v = node.get(k, None) or []
    if not isinstance(v, list):
        raise ScenarioError(f"{node.key(k)}: expected a list of mappings, got {_kind(v)}")
    return v


__all__ = ["THETA_NAMES", "Scenario", "ScenarioError", "load_scenario", "scenario_from_dict", "set_path"]
