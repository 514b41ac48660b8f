"""The distributed-controller interfaces: what a controller is built from, what it receives every control
period and what it returns. The loop talks to controllers only through these; no controller sees MuJoCo,
the true state or the loop's bookkeeping.

Two ways to write a law. ``controllers.agent.AgentController`` (exported as ``ppc_mj.AgentController``) is
one agent's law: the testbed builds one instance per agent and calls each with that agent's measurement,
the inbox rows of its in-edges, its leader view where granted and its own slice of the setup, so the law is
local by construction. ``Controller`` below is the vectorised form, for all N agents at once: the compiled
built-ins use it, and a user may opt in (the loop then probes the law's locality during the run,
``loop.probe.LocalityProbe``).

Every period, for all N agents at once (rows are agents, vectorise across them):

1. ``broadcast(round, t, measurement, inbox, leader)`` for each exchange round (``rounds``, usually one):
   what each agent sends its out-neighbours, from its own measurement and state (and, from round 1 on,
   what earlier rounds delivered). The network delivers it, with its delay and link losses, into the
   inbox: one row per graph edge ``k``, sent by ``setup.graph.src[k]`` to ``setup.graph.dst[k]``. A link
   that is down delivers nothing: its row keeps the last value delivered before the loss, and
   ``inbox.age`` says how many control periods ago that was.
2. ``command(t, measurement, inbox, leader)`` returns the actuator command per agent (a spacecraft's body
   torque ``u_B``, a chain's joint torque ``tau``; ``Command``) and, optionally, diagnostics for the log:
   the standard ones (e, rho, xi, tau, theta_hat) and those the class declares in ``diagnostics`` (name ->
   values per agent, or "P" / "Q" for the agents' widths). They are what the controller believes: the testbed judges
   every run on its own yardstick from the true state (``loop.referee``) and logs a reported e, rho, xi
   beside it as reported_e, reported_rho, reported_xi.

``leader`` holds x0, x0_dot, x0_ddot only in the rows of agents with leader access; the other rows are NaN.
Access is the scenario's to grant: the agents with a_i0 > 0, or every agent where the scenario says
``controller.leader_access: all``; a controller whose law needs every agent to know the leader declares it
(``leader_access``) and is refused where the scenario does not grant it. So are exchange rounds: a class
declaring more ``rounds`` than ``controller.exchange_rounds`` grants is refused before it runs.

The agents are of one kind (``ControllerSetup.kind``, ``ppc_mj.agents``): x is P wide (a spacecraft's MRP, P = 3;
a chain's joint positions, P its joints) and theta Q wide (the kind's parameters), and every array above is
(N, P) or (N, Q) accordingly. A controller declares the kinds it serves (``kinds``; default: any).

Everything a controller is handed is its own: the setup is a frozen copy whose arrays are read-only, and
each period's measurement, inbox and leader view are fresh read-only arrays. The loop never reads back
anything it handed out, so writing into them (or setting ``self.rounds``) changes nothing the loop does.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..agents import AGENT_KINDS, LagrangianModel
from ..agents.spacecraft import NOMINAL_THETA  # noqa: F401 (importable from here, as it always was)
from ..maths.attitude import Array
from ..maths.envelope import Envelope
from ..maths.graph import Graph
from ..maths.model import THETA_NAMES
from ..registry import Registry

# Diagnostics the log keeps when a controller gives them, with their width per agent (a spacecraft's; in general
# ``standard_diagnostics(P, Q)``).
DIAGNOSTICS: dict[str, int] = {"e": 3, "rho": 3, "xi": 3, "tau": 3, "theta_hat": len(THETA_NAMES)}


def standard_diagnostics(p: int = 3, q: int = len(THETA_NAMES)) -> dict[str, int]:
    """The standard diagnostics (DIAGNOSTICS' names, in its order) for agents of width p with q parameters:
    e, rho, xi and tau P wide, theta_hat Q wide."""
    return {name: q if name == "theta_hat" else p for name in DIAGNOSTICS}


# The allowed range of a gain, declared as the metadata of its field in a Gains dataclass (the scenario
# schema checks it, ``controllers.sections``): ``kp: float = field(default=1.0, metadata=POSITIVE_GAIN)``
# for a gain the law divides by.
MAX_GAIN = 1e6
GAIN: Mapping[str, float] = {"min": 0.0, "max": MAX_GAIN}
POSITIVE_GAIN: Mapping[str, float] = {"min": 1e-6, "max": MAX_GAIN}


@dataclass(frozen=True)
class Measurement:
    """Each agent's own sensors this period: a spacecraft's attitude as an MRP on the continuous branch, its rate
    and the gyro's body rate; a chain's joint encoders (positions) and joint rates, and no gyro."""

    x: Array  # (N, P): a spacecraft's MRP, a chain's joint positions [rad] ([m] for a slide joint)
    x_dot: Array  # (N, P): a spacecraft's MRP rate Z(x) omega_B, a chain's joint velocities
    omega_B: Array  # (N, 3) a spacecraft's body rate [rad/s]; (N, 0) for a chain


@dataclass(frozen=True)
class Inbox:
    """What the in-neighbours' broadcasts delivered, one row per graph edge. A link that is down delivers
    nothing: its row keeps the last value delivered before the loss (zeros if none was), its weight is 0,
    and its age counts the control periods since that delivery."""

    weight: Array  # (E,) a_ij of the edge, 0 while the link is down
    fields: Mapping[str, Array] = field(default_factory=dict)  # broadcast name -> (E, k)
    # (E,) control periods since the row was delivered: 0 this period, inf if never; None when built by hand
    age: Array | None = None

    def __getitem__(self, name: str) -> Array:
        return self.fields[name]


@dataclass(frozen=True)
class LeaderView:
    """The virtual leader as the agents with access see it (rows of the others are NaN)."""

    x0: Array  # (N, P): an MRP, or a chain's joint positions
    x0_dot: Array  # (N, P)
    x0_ddot: Array  # (N, P)
    sees: Array  # (N,) bool


@dataclass
class Command:
    """What a controller returns: the actuator command and optional diagnostics (names in DIAGNOSTICS or in the
    class's declared ``diagnostics``; any other name is an error). The command is the kind's (its ``command``
    field): a spacecraft's body torques ``u_B`` (positional, as it always was: ``Command(u_B, diagnostics)``), a
    chain's joint torques ``tau`` (``Command(tau=..., diagnostics=...)``), which its motors apply as they are."""

    u_B: Array | None = None  # (N, 3) [N m] a spacecraft's body torques
    diagnostics: Mapping[str, Array] = field(default_factory=dict)
    tau: Array | None = None  # (N, P) [N m] (a slide joint's [N]) a chain's joint torques


def command_field(kind: str) -> str:
    """The field of Command that carries the command of agents of ``kind``: "u_B" (spacecraft) or "tau"."""
    return AGENT_KINDS.get(kind, "agents.kind").command


def command_hint(kind: str, width: int) -> str:
    """What the command of agents of ``kind`` (``width`` values per agent) is, for messages."""
    if command_field(kind) == "u_B":
        return f"a spacecraft's command is its body torque: Command(u_B, diagnostics), u_B {width} per agent [N m]"
    return (f"a {kind}'s command is its joint torques: Command(tau=..., diagnostics=...), {width} per agent [N m] "
            "(u_B is a spacecraft's body torque)")


def command_for(kind: str, x: Array, tau: Array, diagnostics: Mapping[str, Array]) -> Command:
    """The Command that applies the generalised torque tau (N, P) at x to agents of ``kind``: a spacecraft's
    u_B = Z(x)^T tau, a chain's tau itself (the kind's ``actuator_commands``)."""
    cls = AGENT_KINDS.get(kind, "agents.kind")
    return Command(**{cls.command: cls.actuator_commands(x, tau)}, diagnostics=diagnostics)


@dataclass(frozen=True)
class ControllerSetup:
    """What a controller is built from. ``model`` is the agents' structure (Pinocchio-backed, the kind's
    ``LagrangianModel``: M, C, G, D and the regressor of eq. 2) with nominal parameters: never the true ones."""

    n: int
    graph: Graph  # neighbour lists (CSR), formation offsets c_ij and a_i0
    leader_access: Array  # (N,) bool: the agents the scenario grants the leader
    control_period: float  # [s]
    gains: Any  # the controller type's Gains dataclass
    options: Mapping[str, Any]
    model: LagrangianModel
    theta_hat0: Array  # (N, Q) initial estimates, in the model's theta_names order
    envelope: Envelope  # the scenario's performance specification rho(t)
    decision_period: float | None = None  # [s] controller.decision_period: a learned policy's hold (None: not set)
    kind: str = "spacecraft"  # what the agents are (agents.kind): "spacecraft" or "chain"


@dataclass(frozen=True)
class NoGains:
    """A controller without gains."""


class Declared:
    """What a controller class declares, the same for both interfaces (``Controller`` and
    ``agent.AgentController``): they are its section of the scenario schema, and what the scenario must
    grant it (leader access, exchange rounds)."""

    name: ClassVar[str] = ""  # the controller.type a scenario gives
    Gains: ClassVar[type] = NoGains  # frozen dataclass of float fields (or float | tuple for per-parameter)
    options: ClassVar[Mapping[str, tuple[str, ...]]] = {}  # controller.<option>: allowed values, default first
    option_docs: ClassVar[Mapping[str, str]] = {}  # controller.<option>: its description (schema, editors, docs)
    search_ranges: ClassVar[Mapping[str, tuple[float, float]]] = {}  # log-uniform ranges for ``tune``
    backend: ClassVar[str] = "reference"
    preferred: ClassVar[bool] = False  # the type's default backend
    rounds: ClassVar[int] = 1  # exchange rounds per period (granted by controller.exchange_rounds)
    kinds: ClassVar[tuple[str, ...] | None] = None  # the kinds of agent it serves (agents.kind; None: any)
    diagnostics: ClassVar[Mapping[str, int]] = {}  # the controller's own logged series: name -> values per agent

    def option(self, key: str) -> str:
        """The value of ``controller.<key>``: as written, else the first of its declared values."""
        return self.setup.options.get(key, self.options[key][0])

    @classmethod
    def leader_access(cls, options: Mapping[str, Any]) -> str:
        """What the law needs to know of the leader with these options: ``"graph"`` (the agents with
        a_i0 > 0 see it) or ``"all"`` (every agent must), which the scenario must grant."""
        return "graph"

    def reset(self) -> None:
        """Restore the state the controller was built with (``simulate`` calls it before every run of an
        instance it is given). Override it where ``__init__`` does more than set up state from ``setup``."""
        type(self).__init__(self, self.setup)

    def not_reproducible(self) -> str | None:
        """Why a scenario naming this class would not rebuild this instance from its setup (None: it would);
        a class built with more than its setup says so (``envs.PolicyController`` given a policy)."""
        return None


class Controller(Declared, ABC):
    """Base class of a vectorised distributed controller (all agents at once); subclass it, set the class
    attributes and define ``command`` (and ``broadcast`` if the agents send more than their attitude and
    rate). ``agent.AgentController`` is the per-agent form, local by construction."""

    def __init__(self, setup: ControllerSetup) -> None:
        self.setup = setup

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, Array]:
        """What each agent sends in exchange round ``round``: by default its own x and x_dot."""
        return {"x": meas.x, "x_dot": meas.x_dot}

    @abstractmethod
    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """The actuator command for this period (body torques u_B (N, 3), or a chain's joint torques tau (N, P)),
        from local information only."""


def read_only(a: Any, dtype: Any = None) -> Array:
    """A copy of ``a`` that cannot be written (what the loop hands a controller: its own, and read-only)."""
    out = a.copy() if type(a) is np.ndarray and (dtype is None or a.dtype == dtype) else np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


def frozen_copy(obj: Any) -> Any:
    """A frozen dataclass (a Graph, an Envelope) with every array field replaced by a read-only copy."""
    return dataclasses.replace(obj, **{f.name: read_only(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                                       if isinstance(getattr(obj, f.name), np.ndarray)})


CONTROLLERS: Registry[dict[str, type[Declared]]] = Registry("controller type")


def register(cls: type[Declared]) -> type[Declared]:
    """Class decorator: declare ``cls`` as backend ``cls.backend`` of controller type ``cls.name``."""
    if cls.name not in CONTROLLERS:
        CONTROLLERS.add(cls.name, {})
    backends = CONTROLLERS.get(cls.name, "controller.type")
    if cls.backend in backends:
        raise ValueError(f"controller '{cls.name}' backend '{cls.backend}' is declared twice")
    backends[cls.backend] = cls
    return cls


def default_backend(backends: Mapping[str, type[Controller]]) -> str:
    """The preferred backend of a type, else its first."""
    return next((b for b, c in backends.items() if c.preferred), next(iter(backends)))
