"""Non-idealities of a formation, declared once each: how a scenario writes it (``faults.<key>``), what
it contributes to the per-control-instant tables that the loop's sensor, network and actuator blocks
read, and how ``metrics.json`` reports it. None acts inside a controller's maths; all are off by default.

A fault type is a class registered in ``FAULTS``; it declares the type of its section (``section``, the
scenario schema's ``faults.<key>``), checks it against the formation in ``build``, and writes its share of
the ``Impairments`` tables in ``static`` (once) and ``chunk`` (for each chunk of control instants).
The blocks apply the tables: sensor noise (``loop.sensors``), link weights and delay (``loop.network``),
live actuators (``loop.actuators``), torque limits (the plant's actuator range).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import BeforeValidator, Field, model_validator

from ..maths.attitude import Array
from ..maths.graph import Graph
from ..registry import Registry
from .fields import Integer, Number, Section, checked, fail, join, kind_of, number, short

FAULTS: Registry[type[Fault]] = Registry("fault")


MAX_DELAY_PERIODS = 10_000


@dataclass(frozen=True)
class FaultContext:
    """What a fault section is checked against: the formation and the control period."""

    n: int
    graph: Graph
    control_period: float

    def edge_index(self) -> dict[tuple[int, int], int]:
        """Edge number of each follower link (i, j), 1-based agents, i receiving from j."""
        g = self.graph
        return {(int(d) + 1, int(s) + 1): k for k, (d, s) in enumerate(zip(g.dst, g.src, strict=True))}


class Fault:
    """Base of a fault type: off unless its section is given (its values come from the section only)."""

    key: ClassVar[str]
    section: ClassVar[Any]  # the type of ``faults.<key>`` in the scenario schema
    default: ClassVar[Any] = None  # its value where absent
    measured: ClassVar[bool] = False  # whether it acts between the true state and what the sensors deliver

    @classmethod
    def build(cls, value: Any, ctx: FaultContext, path: str) -> Fault:
        """The fault from its validated section ``value`` (at key path ``path``), checked against ``ctx``."""
        raise NotImplementedError

    def static(self, imp: Impairments) -> None:
        """Contributions that do not change over the run (delay, torque limit)."""

    def chunk(self, imp: Impairments, t: Array) -> None:
        """Contributions to the tables at the control instants ``t`` of the next chunk."""

    @property
    def active(self) -> bool:
        """Whether the control paths must read the per-instant tables for this fault."""
        return False

    def report(self, imp: Impairments) -> dict[str, Any]:
        """Its entries of ``metrics.json['faults']``."""
        raise NotImplementedError

    def warnings(self, imp: Impairments) -> list[str]:
        """Warnings to show before a run."""
        return []


def _list_of_mappings(v: Any) -> list:
    """A list-valued key (absent or null = no items)."""
    v = [] if v is None else v
    if not isinstance(v, list):
        fail("", f"expected a list of mappings, got {kind_of(v)}")
    return v


def _links(v: Any) -> list:
    if not isinstance(v, list) or not v:
        fail("", "expected a list of \"i,j\" links (agent i receives from j)")
    return v


def _link(v: Any) -> tuple[int, int]:
    try:
        i, j = (int(p) for p in str(v).split(","))
    except ValueError:
        fail("", f"expected \"i,j\" (agent i receives from j), got {short(v)}")
    return i, j


class Noise(Section):
    """White noise on each agent's attitude (rotation-vector std [rad]) and gyro (std [rad/s]); for a chain, on each
    joint encoder (std [rad]) and joint rate (std [rad/s])."""

    attitude: Number(min=0.0) = Field(0.0, description="Std of the attitude error, a rotation vector [rad] (a "
                                                        "chain's: of each joint encoder)")
    rate: Number(min=0.0) = Field(0.0, description="Std of the gyro's error [rad/s] (a chain's: of each joint rate)")


class Window(Section):
    """Follower links "i,j" (agent i receives from j) that deliver nothing in [start, end) [s]."""

    start: Number(min=0.0) = Field(description="Start of the window [s]")
    end: Number() = Field(description="End of the window [s], after start")
    links: Annotated[list[Annotated[tuple[int, int], *checked(_link, {"type": "string", "pattern": r"^\d+,\d+$"})]],
                     BeforeValidator(_links)] = Field(description='The links "i,j" that deliver nothing')

    @model_validator(mode="after")
    def _ordered(self) -> Window:
        if self.end <= self.start:
            fail("end", f"must be after start ({self.start:g} s)")
        return self


class Failure(Section):
    """From ``time`` [s] on, ``agent``'s actuators give no torque."""

    agent: Integer(min=1) = Field(description="The agent whose actuators fail")
    time: Number(min=0.0) = Field(description="When they fail [s]")


def Items(model: type[Section]) -> Any:
    """A list of mappings, each a ``model``; absent or null is none."""
    return Annotated[list[model] | None, BeforeValidator(_list_of_mappings)]


@FAULTS.register("torque_limit")
@dataclass(frozen=True)
class TorqueLimit(Fault):
    """Actuator saturation |u_B,k| <= limit per body axis [N m] (a chain's: |tau_k| per joint motor), applied by the
    plant's actuators."""

    key: ClassVar[str] = "torque_limit"
    section: ClassVar[Any] = Number(positive=True) | None
    limit: float | None

    @classmethod
    def build(cls, value: float | None, ctx: FaultContext, path: str) -> TorqueLimit:
        return cls(value)

    def static(self, imp: Impairments) -> None:
        imp.torque_limit = self.limit

    def report(self, imp: Impairments) -> dict[str, Any]:
        return {"torque_limit": self.limit}


@FAULTS.register("sensor_noise")
@dataclass(frozen=True)
class SensorNoise(Fault):
    """Sensor noise (its section: ``Noise``), drawn per control instant from the run's noise stream."""

    key: ClassVar[str] = "sensor_noise"
    section: ClassVar[Any] = Noise
    default: ClassVar[Any] = Noise()
    measured: ClassVar[bool] = True
    attitude: float
    rate: float

    @classmethod
    def build(cls, value: Noise, ctx: FaultContext, path: str) -> SensorNoise:
        return cls(value.attitude, value.rate)

    @property
    def active(self) -> bool:
        return bool(self.attitude or self.rate)

    def chunk(self, imp: Impairments, t: Array) -> None:
        # Drawn block by block (imp.block instants: a log period in a run), attitude then rate, so that the
        # noise of a run does not depend on how many log periods its chunks hold.
        step = imp.block or len(t)
        for a in range(0, len(t), step):
            size = (min(step, len(t) - a), imp.n, imp.p)
            if self.attitude:
                imp.att_noise[a:a + size[0]] = imp.rng.normal(scale=self.attitude, size=size)
            if self.rate:
                imp.rate_noise[a:a + size[0]] = imp.rng.normal(scale=self.rate, size=size)

    def report(self, imp: Impairments) -> dict[str, Any]:
        return {"sensor_noise": {"attitude": self.attitude, "rate": self.rate}}


@FAULTS.register("link_loss")
@dataclass(frozen=True)
class LinkLoss(Fault):
    """Windows [start, end) during which listed follower links "i,j" deliver nothing (a_ij = 0)."""

    key: ClassVar[str] = "link_loss"
    section: ClassVar[Any] = Items(Window)
    default: ClassVar[Any] = []  # as a section holds it: a list
    windows: tuple[tuple[float, float, tuple[tuple[int, int], ...]], ...]

    @classmethod
    def build(cls, value: list[Window], ctx: FaultContext, path: str) -> LinkLoss:
        edges = ctx.edge_index()
        for k, w in enumerate(value):
            for m, (i, j) in enumerate(w.links):
                where = join(path, k, "links", m)
                if j == 0:
                    fail(where, "leader links cannot be lost; list follower links \"i,j\" with j >= 1 in "
                                "graph.neighbors.i")
                if (i, j) not in edges:
                    fail(where, f"{i},{j} is not a link of the graph (agent {i} does not receive from {j}); list "
                                f"links \"i,j\" with j in graph.neighbors.{i}")
        return cls(tuple((w.start, w.end, tuple(w.links)) for w in value))

    @property
    def active(self) -> bool:
        return bool(self.windows)

    def chunk(self, imp: Impairments, t: Array) -> None:
        w = imp.edge_weight
        for start, end, links in self.windows:
            down = (t >= start) & (t < end)
            for link in links:
                w[down, imp.edges[link]] = 0.0

    def windows_report(self, imp: Impairments) -> list[dict[str, Any]]:
        """For each window: whether Assumption A still held with those links down."""
        out = []
        for start, end, links in self.windows:
            w = np.ones(len(imp.graph.src))
            for link in links:
                w[imp.edges[link]] = 0.0
            problem = imp.graph.assumption_a_problem(w)
            out.append({"start": start, "end": end, "links": [f"{i},{j}" for i, j in links],
                        "assumption_a_holds": problem is None, "problem": problem})
        return out

    def report(self, imp: Impairments) -> dict[str, Any]:
        return {"link_loss": self.windows_report(imp)}

    def warnings(self, imp: Impairments) -> list[str]:
        return [f"warning: faults.link_loss {w['start']:g}-{w['end']:g} s: Assumption A fails while "
                f"{', '.join(w['links'])} are down ({w['problem']})"
                for w in self.windows_report(imp) if not w["assumption_a_holds"]]


@FAULTS.register("delay")
@dataclass(frozen=True)
class Delay(Fault):
    """Neighbours' broadcasts arrive this many seconds late (a whole number of control periods, at most
    MAX_DELAY_PERIODS: the network keeps every broadcast in flight)."""

    key: ClassVar[str] = "delay"
    section: ClassVar[Any] = Number(min=0.0)
    default: ClassVar[Any] = 0.0
    seconds: float
    periods: int

    @classmethod
    def build(cls, value: float, ctx: FaultContext, path: str) -> Delay:
        delay = number(value, path, min_=0.0, max_=MAX_DELAY_PERIODS * ctx.control_period)
        periods = delay / ctx.control_period
        if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0):
            fail(path, f"{delay:g} s is not a whole number of control periods ({ctx.control_period:g} s); use e.g. "
                       f"{max(round(periods), 1) * ctx.control_period:g}")
        return cls(delay, int(round(periods)))

    @property
    def active(self) -> bool:
        return bool(self.periods)

    def static(self, imp: Impairments) -> None:
        imp.delay_controls = self.periods

    def report(self, imp: Impairments) -> dict[str, Any]:
        return {"delay": self.seconds, "delay_control_periods": self.periods}


@FAULTS.register("agent_failure")
@dataclass(frozen=True)
class AgentFailure(Fault):
    """From its time on, an agent's actuators give no torque (it still senses and broadcasts)."""

    key: ClassVar[str] = "agent_failure"
    section: ClassVar[Any] = Items(Failure)
    default: ClassVar[Any] = []  # as a section holds it: a list
    failures: tuple[tuple[int, float], ...]  # (agent 1-based, time)

    @classmethod
    def build(cls, value: list[Failure], ctx: FaultContext, path: str) -> AgentFailure:
        for k, f in enumerate(value):
            if f.agent > ctx.n:
                fail(join(path, k, "agent"), f"agent {f.agent} does not exist ({ctx.n} followers, numbered 1..{ctx.n})")
        return cls(tuple((f.agent, f.time) for f in value))

    @property
    def active(self) -> bool:
        return bool(self.failures)

    def chunk(self, imp: Impairments, t: Array) -> None:
        for agent, when in self.failures:
            imp.alive[t >= when, agent - 1] = 0.0

    def report(self, imp: Impairments) -> dict[str, Any]:
        return {"agent_failure": [{"agent": agent, "time": when} for agent, when in self.failures]}


@dataclass(frozen=True)
class Faults:
    """Every registered fault type of a scenario (off where its section is absent)."""

    items: Mapping[str, Fault]

    @classmethod
    def build(cls, section: Section, ctx: FaultContext) -> Faults:
        """Every registered type from its key of the validated ``faults`` section."""
        return cls({name: kind.build(getattr(section, name), ctx, f"faults.{name}") for name, kind in FAULTS.items()})

    def __getitem__(self, key: str) -> Fault:
        return self.items[key]

    @property
    def torque_limit(self) -> float | None:
        """The plant's actuator range [N m] (None = unlimited)."""
        return self.items["torque_limit"].limit


class Impairments:
    """Per-control-instant tables of a chunk, filled by the faults: attitude and rate noise (C, N, P) (a chain's:
    its joints'), edge weights (C, E), live actuators (C, N); and the run's link delay in control periods."""

    def __init__(self, faults: Faults, graph: Graph, n: int, control_period: float, seed: int,
                 block: int | None = None, p: int = 3) -> None:
        """``block``: control instants per draw of the random faults (a run's log period), so that the draws
        do not depend on the chunks' lengths; None: one draw per chunk. ``p``: the width of x."""
        self.faults, self.graph, self.n, self.dt, self.block, self.p = faults, graph, n, control_period, block, p
        # A stream of its own, so switching noise on does not change the initial conditions.
        self.rng = np.random.default_rng([seed, 0x5E45])
        self.edges = FaultContext(n, graph, control_period).edge_index()
        self.delay_controls = 0
        self.torque_limit: float | None = None
        for fault in faults.items.values():
            fault.static(self)
        self.active = any(f.active for f in faults.items.values())
        # With none, the sensors deliver the true state bit for bit and the referee reuses their reading.
        self.measured = any(f.measured and f.active for f in faults.items.values())
        self._tables(0)

    def _tables(self, count: int) -> None:
        self.att_noise = np.zeros((count, self.n, self.p))
        self.rate_noise = np.zeros((count, self.n, self.p))
        self.edge_weight = np.ones((count, len(self.graph.src)))
        self.alive = np.ones((count, self.n))

    def chunk(self, t: Array) -> None:
        """Fill the tables at the control instants ``t`` of the next chunk (nothing to do when no fault is
        on: the control paths read these tables only while ``active``)."""
        if not self.active:
            return
        self._tables(len(t))
        for fault in self.faults.items.values():
            if fault.active:
                fault.chunk(self, t)

    def report(self) -> dict[str, Any]:
        """The run's faults for metrics.json."""
        out: dict[str, Any] = {}
        for fault in self.faults.items.values():
            out.update(fault.report(self))
        return out

    def warnings(self) -> list[str]:
        """Lines to show before a run (e.g. a link-loss window during which Assumption A fails)."""
        return [line for fault in self.faults.items.values() for line in fault.warnings(self)]
