"""The schema of scenario and sweep files, declared once as typed models: every key, its type, its
allowed range and its default. Leaders, hardware and faults come from their registries and
declarations; controllers' own gains and options from theirs (``controllers.sections`` adds them to the
exported JSON Schema). Validating a file is only parsing: what depends on the spacecraft count or the
graph (row counts, agent numbers, links) and drawing the random initial conditions happen where the
scenario is built (``scenario.build``)."""

import re
from typing import Annotated, Any, ClassVar, Literal

from pydantic import ConfigDict, Field, model_validator

from ..agents.chain import DEFAULT_ROOT, DEFAULT_SPACING
from ..errors import ScenarioError
from ..maths.envelope import DEFAULT_RHO0_FACTOR, DEFAULT_RHO0_FLOOR
from ..maths.leader import LEADERS
from ..maths.model import DEFAULT_MASS
from ..physics.hardware import GravityGradient, PanelSpec, WheelSpec
from ..physics.plant import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, INTEGRATORS
from .faults import FAULTS
from .fields import (
    Choice,
    Flag,
    Integer,
    Number,
    Rows,
    Section,
    checked,
    fail,
    kind_of,
    number,
    params_model,
    section,
    short,
    tagged,
)
from .sensors import ESTIMATORS, SCALE_FACTOR_MODES, GyroSpec, StarTrackerSpec

INTEGRATOR_NAMES = tuple(INTEGRATORS)
AGENT_KIND_NAMES = ("spacecraft", "chain")  # agents.kind; default first
LEADER_ACCESS = ("graph", "all")  # what the scenario grants a controller of the leader; default first
MAX_ROUNDS = 64  # exchange rounds per control period (a strongly connected graph of N agents floods in N - 1)
ISOLATION = ("process", "none")  # where a user's controller runs: its own process, or the testbed's; default first
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")  # THETA_NAMES order
# Allowed ranges of the scenario's physical quantities (errors give the key path and the range).
MAX_SPACECRAFT = 1000  # the loop benchmark goes to 600
TIMESTEP = {"min": 1e-9, "max": 1.0}  # [s]
MAX_DURATION = 1e10  # [s]; how long a run may take is the pre-flight estimate's business
MIN_RATE = 1e-6  # [Hz] control and log rates (their periods must fit in a whole number of steps)
DEFAULT_LOG_PERIOD = 0.01  # [s]: without log_rate, the shortest whole number of control periods this long
MAX_SEED = 2**63 - 1
MASS = {"min": 1e-3, "max": 1e6}  # [kg] (MuJoCo refuses bodies lighter than its mjMINVAL)
MAX_INERTIA = 1e6  # [kg m^2], each entry
MAX_RATE = 1e3  # [rad/s], initial body rates (and a chain's joint rates)
MAX_SPREAD = 10.0  # [rad] (or [m]) of a chain's random initial joint positions about their targets
MAX_JOINT = 1e3  # [rad] (or [m]) of a chain's initial joint positions and formation offsets, each
MAX_PARAMETER = 1e6  # of a chain's true parameter (kg, kg m, kg m^2, N m s)
CHAIN_SPACING = {"min": 0.0, "max": 1e3}  # [m] between neighbouring chains' bases
MAX_RELATIVE_ERROR = 1.0  # the initial estimates stay within (0, 2 theta) on the diagonal
ENVELOPE = {"min": 1e-9, "max": 1e3}  # rho_inf, rho0 and the rho0 rule's factor and floor
MAX_DECAY = 1e3  # [1/s]
MAX_SAMPLES = 100_000  # a sweep or a gain search holds every run's scenario in memory: the cap of every --samples
VARIANT_NAME = r"^[A-Za-z0-9_.+-]+$"  # a sweep variant's name names its runs' folders
ACTUATOR_TYPES = ("reaction_wheels",)


def check_name(name: Any) -> str:
    """A scenario name is one safe folder name: the default output folder is ``runs/<name>``."""
    if not isinstance(name, str) or not name.strip():
        fail("", f"expected a non-empty folder name, got {kind_of(name)} {short(name)}")
    bad = next((c for c in name if c in "/\\" or not c.isprintable()), None)
    problem = (f"contains {bad!r}" if bad is not None else "is not a folder of its own" if name in (".", "..")
               else "has leading or trailing spaces" if name != name.strip() else "")
    if problem:
        fail("", f"{short(name)} {problem}; a scenario name is one folder name (its results go to runs/<name>), e.g. "
                 "my_scenario; choose another place with --out")
    return name


Name = Annotated[str, *checked(check_name, {"type": "string", "pattern": r"^[^/\\\s]([^/\\]*[^/\\\s])?$"})]
Entry = Number(min=-MAX_INERTIA, max=MAX_INERTIA)
Rate = Number(positive=True, min=MIN_RATE)


class Inertia(Section):
    """The true inertia J [kg m^2] about the body axes (the controller does not know it)."""

    xx: Entry = Field(description="J_xx [kg m^2]")
    yy: Entry = Field(description="J_yy [kg m^2]")
    zz: Entry = Field(description="J_zz [kg m^2]")
    xy: Entry = Field(description="J_xy [kg m^2], the product of inertia as MJCF's fullinertia gives it")
    xz: Entry = Field(description="J_xz [kg m^2]")
    yz: Entry = Field(description="J_yz [kg m^2]")


class RandomAttitude(Section):
    """Attitudes drawn uniformly in angle up to max_angle_deg about a random axis (through the seed)."""

    around: Choice(("leader", "identity")) = Field("leader", description="Drawn about the leader's initial "
                                                   "attitude (plus the agent's offset) or about the identity")
    max_angle_deg: Number(min=0.0, max=180.0) = Field(40.0, description="Largest rotation angle [deg]")


def _one_of(model: Section, keys: tuple[str, str], first: str) -> Section:
    """``model`` if exactly one of ``keys`` is given (``first`` says how to write the first)."""
    given = [k for k in keys if getattr(model, k) not in (None, False)]
    if len(given) != 1:
        fail("", f"give either {first} or '{keys[1]}'" + (", not both" if given else ""))
    return model


class InitialAttitude(Section):
    """Either explicit MRPs (one row per spacecraft) or random attitudes."""

    mrp: Rows(3) | None = Field(None, description="One MRP [x, y, z] per spacecraft")
    random: RandomAttitude | None = Field(None, description="Random attitudes instead (the default)")

    @model_validator(mode="after")
    def _either(self) -> "InitialAttitude":
        return _one_of(self, ("mrp", "random"), "'mrp' (one row per spacecraft)")


class InitialRate(Section):
    """Either zeros: true or explicit body rates [rad/s] (one row per spacecraft)."""

    zeros: Flag | None = Field(None, description="true: every spacecraft starts at rest (the default)")
    values: Rows(3) | None = Field(None, description="One body rate [x, y, z] [rad/s] per spacecraft")

    @model_validator(mode="after")
    def _either(self) -> "InitialRate":
        return _one_of(self, ("zeros", "values"), "'zeros: true'")


Actuators = section("Actuators", WheelSpec.__doc__, {"type": (Choice(ACTUATOR_TYPES), Field(
    description="The kind of actuator"))},
                    base=params_model(WheelSpec))


class Appendages(Section):
    """Flexible appendages of each spacecraft."""

    solar_panels: params_model(PanelSpec) | None = None


class Sensors(Section):
    """The attitude sensors of each spacecraft, as flown: a star tracker and a rate gyro (the controller reads
    them through navigation.estimator)."""

    star_tracker: params_model(StarTrackerSpec, ("x", "y", "z")) = params_model(StarTrackerSpec, ("x", "y", "z"))()
    gyro: params_model(GyroSpec) = params_model(GyroSpec)()


class Navigation(Section):
    """What stands between the sensors and the controller."""

    estimator: Choice(ESTIMATORS) = Field(ESTIMATORS[0], description=(
        "'none': the controller reads the true state (or faults.sensor_noise's); 'mekf': a multiplicative "
        "extended Kalman filter per agent on spacecraft.sensors"))
    scale_factor: Choice(SCALE_FACTOR_MODES) = Field(SCALE_FACTOR_MODES[0], description=(
        "The gyro's scale factor in the mekf: 'estimate' it (a state per axis), or 'consider' it (not "
        "estimated; its uncertainty, spacecraft.sensors.gyro.scale_factor_ppm, carried in the covariance)"))


class Spacecraft(Section):
    """The followers: how many, their true inertia and mass, initial state and optional hardware."""

    count: Integer(min=1, max=MAX_SPACECRAFT) = Field(description="Number of followers N (agents 1..N)")
    inertia: Inertia
    mass: Number(**MASS) = Field(DEFAULT_MASS, description="[kg] (the attitude dynamics do not depend on it)")
    initial_attitude: InitialAttitude = InitialAttitude(random=RandomAttitude())
    initial_rate: InitialRate = InitialRate(zeros=True)
    actuators: Actuators | None = Field(None, description="Reaction wheels instead of body torque motors")
    appendages: Appendages | None = None
    sensors: Sensors | None = Field(None, description="A star tracker and a gyro (needs navigation.estimator)")


class ChainRandomState(Section):
    """Joint positions drawn uniformly within ``spread`` of each agent's place in the formation, x0(0) - c_i
    (through the seed)."""

    spread: Number(min=0.0, max=MAX_SPREAD) = Field(0.3, description=(
        "The largest |x_ij(0) - (x0_j(0) - c_ij)| per joint [rad] (a slide joint's [m])"))


class ChainInitialState(Section):
    """A chain's initial joint positions, random about the formation's places or explicit (one row of P per agent),
    and its joint velocities (default: at rest)."""

    random: ChainRandomState | None = Field(None, description="Random positions (the default)")
    x: Rows(None) | None = Field(None, description="One row of joint positions per agent [rad] ([m] for a slide joint)")
    x_dot: Rows(None) | None = Field(None, description="One row of joint velocities per agent (default: zeros)")

    @model_validator(mode="after")
    def _either(self) -> "ChainInitialState":
        return _one_of(self, ("x", "random"), "'x' (one row of joint positions per agent)")


def _parameters(v: Any) -> dict[str, float]:
    """{name: value}; a body's or joint's parameters may nest under its name ({fore: {m: 0.9}} is fore.m, as
    ``--set agents.parameters.fore.m=0.9`` and a sweep's or falsification's key paths write it)."""
    v = {} if v is None else v
    if not isinstance(v, dict):
        fail("", f"expected a mapping of parameter name -> value, e.g. {{fore.m: 0.9}}, got {kind_of(v)}")
    flat = {}
    for k, value in v.items():
        inner = value.items() if isinstance(value, dict) else [(None, value)]
        for k2, x in inner:
            name = str(k) if k2 is None else f"{k}.{k2}"
            number(x, name, min_=-MAX_PARAMETER, max_=MAX_PARAMETER)
            flat[name] = float(x)
    return flat


CHAIN_KEYS = ("model", "count", "root", "spacing", "parameters", "initial_state")  # those of agents.kind: chain


class Agents(Section):
    """What the followers are: the spacecraft of the ``spacecraft`` section (kind 'spacecraft', the default) or N
    copies of a fixed-base kinematic chain from an MJCF file (kind 'chain': P joints, x their positions). A
    chain's run is deterministic given the scenario file alone (an independent implementation can reproduce it)
    with controller.initial_estimate.relative_error: 0 (the estimate is the true parameters), controller.gains.Gamma:
    0 (no adaptation) and an explicit agents.initial_state.x (and x_dot): scenarios/arms/arm2_scenario1_exact.yaml."""

    kind: Choice(AGENT_KIND_NAMES) = Field(AGENT_KIND_NAMES[0], description=(
        "'spacecraft': the spacecraft section's free bodies (x: MRP); 'chain': a fixed-base chain of hinge and slide "
        "joints from agents.model, one motor per joint (x: joint positions)"))
    model: Annotated[str, *checked(lambda v: v if isinstance(v, str) and v.strip() else fail(
        "", f"expected the path of an MJCF file, got {kind_of(v)} {short(v)}"), {"type": "string", "minLength": 1})] \
        | None = Field(None, description="The chain's MJCF file: a path from the scenario's folder or the working "
                                         "directory, or a shipped arm (arm2.xml, arm3.xml)")
    count: Integer(min=1, max=MAX_SPACECRAFT) | None = Field(None, description="Number of followers N (agents 1..N)")
    root: Annotated[str, *checked(lambda v: v if isinstance(v, str) and v.strip() else fail(
        "", f"expected a body name, got {kind_of(v)} {short(v)}"), {"type": "string", "minLength": 1})] = Field(
        DEFAULT_ROOT, description="The MJCF body replicated N times, with everything below it")
    spacing: Number(**CHAIN_SPACING) = Field(DEFAULT_SPACING, description="[m] between neighbouring chains' bases, "
                                                                          "along y")
    parameters: Annotated[dict[str, float], *checked(_parameters, {
        "type": ["object", "null"], "additionalProperties": {"anyOf": [
            {"type": "number"}, {"type": "object", "additionalProperties": {"type": "number"}}]}})] = Field(
        {}, description="The true parameters where they differ from the MJCF's, by name (e.g. fore.m: 0.9; "
                        "'ppc-mj validate' lists them)")
    initial_state: ChainInitialState = Field(ChainInitialState(random=ChainRandomState()), description=(
        "Initial joint positions and velocities"))

    @model_validator(mode="after")
    def _kind(self) -> "Agents":
        given = [k for k in CHAIN_KEYS if k in self.model_fields_set]
        if self.kind == "spacecraft" and given:
            fail(given[0], "a key of agents.kind: chain; the spacecraft's keys are in the spacecraft section")
        if self.kind == "chain":
            for key in ("model", "count"):
                if getattr(self, key) is None:
                    fail(key, "required key is missing (agents.kind: chain)")
        return self


def _leader(name: str, cls: type) -> type[Section]:
    return section(f"{cls.__name__}Leader", cls.__doc__, {"type": (Literal[name], Field(
        description=f"'{name}' selects this leader"))}, base=params_model(cls))


LEADER_MODELS = {name: _leader(name, cls) for name, cls in LEADERS.items()}
Leader = tagged(LEADER_MODELS)


def _structure(kind: str, schema: dict[str, Any]) -> Any:
    """A mapping only shaped here; its entries are checked against the formation when it is built."""

    def check(v: Any) -> Any:
        if not isinstance(v, dict):
            fail("", f"expected a mapping {kind}, got {kind_of(v)}")
        return v

    return Annotated[Any, *checked(check, {"type": "object", **schema})]


VECTOR = {"type": "array", "items": {"type": "number"}, "minItems": 1}  # one number per coordinate of x
AGENT = {"type": "integer", "minimum": 0}


class Graph(Section):
    """Who receives from whom: agent -> in-neighbours (0 = the leader); formation offsets per edge
    (offsets "i,j": c_ij) or per agent (formation i: c_i), not both."""

    neighbors: _structure("agent -> [neighbours]", {"patternProperties": {"^[0-9]+$": {
        "type": "array", "items": AGENT}}, "additionalProperties": False}) = Field(
        description="Each agent 1..N: the agents it receives from (0 = the leader); Assumption A must hold")
    offsets: _structure('"i,j" -> [x, y, z]', {"patternProperties": {"^[0-9]+,[0-9]+$": VECTOR},
                                                "additionalProperties": False}) | None = Field(
        None, description='Formation offsets c_ij per edge "i,j" (a spacecraft\'s MRP, a chain\'s joint positions), '
                          "consistent around every cycle")
    formation: _structure("agent -> [x, y, z] (c_i, the offset from the leader)", {
        "patternProperties": {"^[0-9]+$": VECTOR}, "additionalProperties": False}) | None = Field(
        None, description="Formation offsets c_i per agent from the leader (one number per coordinate of x): "
                          "c_ij = c_i - c_j")


def _rho0(v: Any) -> Any:
    if v == "auto" or isinstance(v, list):
        return v  # rows: checked against the count where the scenario is built
    if isinstance(v, int | float) and not isinstance(v, bool):
        return number(v, positive=True, min_=ENVELOPE["min"], max_=ENVELOPE["max"])
    fail("", f"expected 'auto', one number or one row of three per spacecraft, got {kind_of(v)} {short(v)}")


class Performance(Section):
    """The envelope rho(t) = (rho0 - rho_inf) exp(-decay t) + rho_inf; rho0 'auto' is
    max(rho0_factor |e(0)|, rho0_floor, rho_inf) per axis."""

    decay: Number(min=0.0, max=MAX_DECAY) = Field(0.16, description="l [1/s], the envelope's decay rate")
    rho_inf: Number(positive=True, **ENVELOPE) = Field(0.01, description="Steady-state bound on |e_ij|")
    rho0: Annotated[Any, *checked(_rho0, {"anyOf": [{"const": "auto"}, {"type": "number", "exclusiveMinimum": 0},
                                                   {"type": "array", "items": VECTOR}]})] = Field(
        "auto", description="rho_ij(0): 'auto', one number, or one row per agent (three per spacecraft, P per chain)")
    rho0_factor: Number(positive=True, **ENVELOPE) = Field(DEFAULT_RHO0_FACTOR, description="Of the 'auto' rule")
    rho0_floor: Number(min=0.0, max=ENVELOPE["max"]) = Field(DEFAULT_RHO0_FLOOR, description="Of the 'auto' rule")


class InitialEstimate(Section):
    """theta_hat(0): explicit values (Q for every agent, or one row of Q per agent), or the truth perturbed through
    the seed: a spacecraft's inertia scaled by 1 + U(-relative_error, relative_error) per entry, a chain's bodies'
    masses, centres of mass and inertias and its joints' armatures and dampings each scaled so (a rigid body's
    estimate; relative_error < 1). relative_error 0 is the true parameters."""

    values: Rows(None, one=True) | None = Field(None, description=(
        "theta_hat(0) in the parameters' order: a spacecraft's Jxx, Jyy, Jzz, Jxy, Jxz, Jyz; a chain's as "
        "'ppc-mj validate' lists them"))
    relative_error: Number(min=0.0, max=MAX_RELATIVE_ERROR) = Field(
        0.5, description="Largest relative error of each drawn initial estimate (0: the true parameters)")

    @model_validator(mode="after")
    def _either(self) -> "InitialEstimate":
        if self.values is not None and "relative_error" in self.model_fields_set:
            fail("", "give either 'values' or 'relative_error'")
        return self


def _controller_type(v: Any) -> str:
    if not isinstance(v, str) or not v.strip():
        fail("", f"expected a controller name, 'path/to/file.py:Class' or 'package.module:Class', got {kind_of(v)} "
                 f"{short(v)}")
    return v


def _backend(v: Any) -> str:
    if not isinstance(v, str):
        fail("", f"expected a backend name, got {kind_of(v)} {short(v)}")
    return v


def _gains(v: Any) -> dict[str, Any]:
    v = {} if v is None else v  # nothing under the key: no gains given
    if not isinstance(v, dict):
        fail("", f"expected a mapping of gains, got {kind_of(v)}")
    for k, g in v.items():
        if isinstance(g, list):
            try:
                bad = any(float(x) < 0 for x in g)
            except (TypeError, ValueError):
                fail(str(k), f"expected numbers, got {short(g)}")
            if bad:
                fail(str(k), "gains must not be negative")
        else:
            number(g, str(k), min_=0.0)
    return v


ControllerType = Annotated[str, *checked(_controller_type, {"type": "string", "minLength": 1})]


class Controller(Section):
    """Which controller (a registered name, 'path/to/file.py:Class', 'package.module:Class' or an entry
    point), its backend, gains and options (checked by the controller's own declaration), the envelope
    and the initial estimates."""

    open_schema: ClassVar[bool] = True  # the controller's own keys (options)
    type: ControllerType = Field(description="A registered controller, 'path/to/file.py:Class' or "
                                             "'package.module:Class'")
    backend: Annotated[str, *checked(_backend, {"type": "string"})] | None = Field(
        None, description="One of the type's backends (default: its preferred one)")
    gains: Annotated[dict[str, Any], *checked(_gains, {"type": ["object", "null"]})] = Field(
        {}, description="The type's gains, as its Gains dataclass declares them")
    leader_access: Choice(LEADER_ACCESS) = Field(LEADER_ACCESS[0], description=(
        "Who knows the virtual leader: 'graph', the agents with a_i0 > 0, or 'all', every agent (granted "
        "to a controller whose law needs it, and recorded with the results)"))
    exchange_rounds: Integer(min=1, max=MAX_ROUNDS) | None = Field(None, description=(
        "Exchange rounds with the in-neighbours per control period granted to the controller (default 1; a "
        "registered type is granted the rounds its published law uses, chung2009: 2); a controller declaring "
        "more is refused"))
    decision_period: Number(positive=True, max=MAX_DURATION) | None = Field(None, description=(
        "[s] How long a learned policy holds each torque, a whole number of control periods (default: one): "
        "the step of the learning environment (ppc_mj.envs) and a PolicyController's hold, recorded with the "
        "run; sensors, network and referee still run every control period. A law that acts every period "
        "refuses another value"))
    isolation: Choice(ISOLATION) = Field(ISOLATION[0], description=(
        "Where a controller that is not built into the package runs: 'process', its own process (an exit, a "
        "crash or a hang there ends the run as an error, with its record), or 'none', the testbed's own (no "
        "boundary to cross each period; a crash there ends the testbed). Built-in controllers always run in "
        "the testbed's process"))
    deadline: Number(positive=True, max=MAX_DURATION) | None = Field(None, description=(
        "[s] of wall time the controller may take per control period (its broadcasts and command); a period "
        "over it ends the run as an error (default: no deadline)"))
    performance: Performance = Performance()
    initial_estimate: InitialEstimate = InitialEstimate()

    @classmethod
    def unknown_message(cls, key: str, known: list[str]) -> str | None:
        """A near miss of a common key is a typo; any other key is one of the controller's options (where
        the section is open: a controller type's own section declares its options)."""
        hint = super().unknown_message(key, known)
        return None if cls.open_schema and hint == cls.unknown else hint

    @property
    def options(self) -> dict[str, Any]:
        """The controller-specific keys as written."""
        return dict(self.model_extra or {})


def _fault_fields() -> dict[str, tuple[Any, Any]]:
    return {name: (kind.section, Field(kind.default, description=" ".join((kind.__doc__ or "").split())))
            for name, kind in FAULTS.items()}


Faults = section("Faults", "Non-idealities, all off by default.", _fault_fields())


class Environment(Section):
    """What acts on the spacecraft beyond their actuators."""

    gravity_gradient: params_model(GravityGradient) | None = None


class Scenario(Section):
    """A ppc_mj scenario file."""

    name: Name = Field(description="The run's name: its default output folder is runs/<name>")
    duration: Number(positive=True, max=MAX_DURATION) = Field(description="Simulated time [s]")
    timestep: Number(**TIMESTEP) = Field(DEFAULT_TIMESTEP, description="Physics step [s]")
    integrator: Choice(INTEGRATOR_NAMES) = Field(DEFAULT_INTEGRATOR, description="MuJoCo's integrator")
    control_rate: Rate | None = Field(None, description="[Hz], a whole number of physics steps per period "
                                      "(default: every step); the controller holds its torque in between")
    log_rate: Rate | None = Field(None, description="[Hz] of the saved series, dividing the control rate "
                                  f"(default: the shortest period of at least {DEFAULT_LOG_PERIOD:g} s)")
    seed: Integer(min=0, max=MAX_SEED) = Field(0, description="Seeds every random choice of the run")
    agents: Agents = Field(Agents(), description="What the followers are (default: the spacecraft section's)")
    spacecraft: Spacecraft | None = Field(None, description="The spacecraft followers (agents.kind: spacecraft, the "
                                                            "default)")
    leader: Leader = Field(description="The virtual leader x0(t), by type")
    graph: Graph
    controller: Controller
    faults: Faults = Faults()
    environment: Environment | None = None
    navigation: Navigation = Navigation()

    model_config = ConfigDict(**{**Section.model_config, "json_schema_extra": lambda schema, cls: _scenario_schema(
        schema, cls)})

    @model_validator(mode="after")
    def _agents(self) -> "Scenario":
        if self.agents.kind == "spacecraft" and self.spacecraft is None:
            fail("spacecraft", "required key is missing (or give agents: {kind: chain, model: ..., count: ...})")
        if self.agents.kind == "chain":
            for key in ("spacecraft", "environment"):
                if getattr(self, key) is not None:
                    fail(key, f"a scenario of agents.kind: chain has no {key} section (it describes spacecraft); "
                              "remove it")
            if self.navigation.estimator != ESTIMATORS[0]:
                fail("navigation.estimator", f"'{self.navigation.estimator}' estimates a spacecraft's attitude; a "
                     f"chain's controller reads its joint encoders: remove the key (or set '{ESTIMATORS[0]}')")
        return self


def _scenario_schema(schema: dict[str, Any], cls: type) -> None:
    """The JSON Schema of a scenario: its keys closed, and either a spacecraft section or chain agents."""
    Section.model_config["json_schema_extra"](schema, cls)
    schema["if"] = {"required": ["agents"], "properties": {"agents": {"required": ["kind"], "properties": {
        "kind": {"const": "chain"}}}}}
    schema["else"] = {"required": ["spacecraft"]}


def _texts(what: str) -> Any:
    def check(v: Any) -> list[str]:
        v = [] if v is None else v
        if not isinstance(v, list) or not all(isinstance(a, str) for a in v):
            fail("", f"expected a list of {what} texts, got {short(v)}")
        return v

    return Annotated[list[str], *checked(check, {"type": ["array", "null"], "items": {"type": "string"}})]


def _seed(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        fail("", f"expected a whole number >= 0, got {short(v)}")
    return v


def _samples(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_SAMPLES:
        fail("", f"expected a whole number in [1, {MAX_SAMPLES}], got {short(v)}")
    return v


def samples_option(v: Any, where: str = "--samples") -> int:
    """A sample count given on the command line (sweep, tune): a ScenarioError naming ``where`` beyond
    [1, MAX_SAMPLES], before anything runs."""
    try:
        return _samples(v)
    except ScenarioError:
        big = isinstance(v, int) and v > MAX_SAMPLES
        raise ScenarioError(f"{where}: expected a whole number in [1, {MAX_SAMPLES}], got {short(v)}" + big * (
            " (a larger study holds too many runs in memory: run several with other --seed values)")) from None


def _sweep_scenario(v: Any) -> Any:
    if not ((isinstance(v, str) and v.strip()) or isinstance(v, dict)):
        fail("", "expected a scenario file path or an inline scenario mapping")
    return v


def _variants(v: Any) -> dict[str, list[str]]:
    if v is None:
        return {"": []}
    if not isinstance(v, dict):
        fail("", "expected a mapping name -> [key.path=value, ...]")
    for name, assignments in v.items():
        if not isinstance(assignments, list) or not all(isinstance(a, str) for a in assignments):
            fail(str(name), f"expected a list of key.path=value texts, got {short(assignments)}")
        if name and not re.fullmatch(VARIANT_NAME, str(name)):  # '' is the run without variants
            fail(str(name), "names are letters, digits and _ . + - (they name folders)")
    return {str(k): a for k, a in v.items()}


class Sweep(Section):
    """A ppc_mj sweep file: a base scenario (a path relative to this file, or inline), overrides, how many
    samples, the sweep seed, the variations (``--vary`` texts) and named variants run on every sample."""

    scenario: Annotated[Any, *checked(_sweep_scenario, {"anyOf": [{"type": "string", "minLength": 1},
                                                                 {"$ref": "#/$defs/Scenario"}]})] = Field(
        description="The base scenario: a path relative to this file, or an inline scenario")
    set: _texts("key.path=value") = Field([], description="Overrides applied to every sample, as --set takes them")
    samples: Annotated[int, *checked(_samples, {"type": "integer", "minimum": 1, "maximum": MAX_SAMPLES})] = Field(
        1, description="How many samples to draw")
    seed: Annotated[int, *checked(_seed, {"type": "integer", "minimum": 0})] = Field(
        0, description="The sweep seed: sample k draws variation v from default_rng([seed, k, v])")
    vary: _texts("KEY=DISTRIBUTION") = Field([], description="Variations, as --vary takes them, e.g. "
                                             "'controller.gains.kp=loguniform(0.3, 3)'")
    variants: Annotated[dict[str, list[str]], *checked(_variants, {
        "type": ["object", "null"], "propertyNames": {"pattern": VARIANT_NAME},
        "additionalProperties": {"type": "array", "items": {"type": "string"}}})] = Field(
        default_factory=lambda: {"": []}, description="Named override lists, each run on every sample")



FALSIFY_METHODS = ("cmaes", "random")  # the search's optimiser; default first
MAX_REPEAT = 1000


def _requirement(v: Any) -> str | None:
    if v is None or (isinstance(v, str) and v.strip()):
        return v
    fail("", f"expected a Signal Temporal Logic formula over the run's signals, got {kind_of(v)} {short(v)}")


def _repeat(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_REPEAT:
        fail("", f"expected a whole number in [1, {MAX_REPEAT}], got {short(v)}")
    return v


class Falsification(Section):
    """A ppc_mj falsification file: a base scenario (a path relative to this file, or inline), overrides, the
    box to search (``--vary`` texts with a range), the budget of simulations, the seed, the method, the
    requirement and how many repeats."""

    scenario: Annotated[Any, *checked(_sweep_scenario, {"anyOf": [{"type": "string", "minLength": 1},
                                                                 {"$ref": "#/$defs/Scenario"}]})] = Field(
        description="The base scenario: a path relative to this file, or an inline scenario")
    set: _texts("key.path=value") = Field([], description="Overrides applied to every evaluation, as --set takes them")
    vary: _texts("KEY=DISTRIBUTION") = Field([], description="The box, as --vary takes it: uniform(a, b), "
                                             "loguniform(a, b), int(a, b) or choice(...) per key")
    budget: Annotated[int, *checked(_samples, {"type": "integer", "minimum": 1, "maximum": MAX_SAMPLES})] = Field(
        100, description="The most simulations the search may run")
    seed: Annotated[int, *checked(_seed, {"type": "integer", "minimum": 0})] = Field(
        0, description="The search's seed (a repeat r uses seed + r)")
    method: Choice(FALSIFY_METHODS) = Field(FALSIFY_METHODS[0], description=(
        "'cmaes' (CMA-ES, the cma package) or 'random' (the same budget drawn uniformly: the baseline)"))
    requirement: Annotated[str | None, *checked(_requirement, {"type": ["string", "null"]})] = Field(
        None, description="An STL formula over the run's signals (default: the envelope, 1 - max |xi| from the "
                          "referee)")
    continue_after_violation: Flag = Field(False, description="Go on to the budget after the first violation")
    repeat: Annotated[int, *checked(_repeat, {"type": "integer", "minimum": 1, "maximum": MAX_REPEAT})] = Field(
        1, description="Independent searches per method, with the random baseline beside (ARCH-COMP's report)")
