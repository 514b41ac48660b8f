"""One agent's law: the per-agent controller interface, local by construction, and the adapter that makes N
of them the vectorised ``Controller`` the loop drives.

A user writes ``AgentController.command`` for one agent. The testbed builds one instance per agent, each
from that agent's own ``AgentSetup`` (its in-edges with their weights and offsets, c_i, a_i0, its leader
access, its initial estimate row and its envelope rows), and calls each with that agent's own measurement,
the inbox rows of its in-edges and its leader view (None where the scenario grants it none). Each array is
the agent's own read-only copy; nothing it is given holds another agent's state, so no convention or check
is needed for the law to be distributed. The shapes are one agent's, with P the width of x (3 for a
spacecraft's MRP, a chain's joints):

    meas.x, meas.x_dot                    (P,)
    meas.omega_B                          (3,) a spacecraft's gyro, (0,) for a chain
    inbox.weight, inbox.age               (D,)   D = the agent's in-degree, rows in ``setup.neighbors`` order
    inbox["x"], ...                       (D, k)
    leader.x0, leader.x0_dot, leader.x0_ddot   (P,), or leader None
    broadcast returns {name: (k,)}, command returns Command(u_B (3,), {name: (width,)}) for a spacecraft,
    Command(tau=(P,), diagnostics={name: (width,)}) for a chain

``AgentGroup`` (built by ``controllers.instantiate``) cuts the views from the loop's arrays and stacks what
the agents return; it is picklable whenever the agent class and its state are.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..agents import LagrangianModel
from ..errors import ControllerError
from ..maths.attitude import Array
from ..maths.envelope import Envelope
from ..maths.formation import neighbourhood_error_into
from .base import (
    Command,
    Controller,
    ControllerSetup,
    Declared,
    Inbox,
    LeaderView,
    Measurement,
    command_field,
    command_hint,
    read_only,
)

AGENT_ATTRIBUTE = "__ppc_agent__"  # set on an exception raised by agent i's code: the loop's message names it


@dataclass(frozen=True)
class AgentSetup:
    """What one agent's controller is built from: its slice of the scenario, read-only, P wide (the width of x).
    ``model`` is the agents' structure (Pinocchio-backed, the kind's ``LagrangianModel``) with nominal parameters,
    the agent's own instance."""

    agent: int  # this agent's row, 0-based (agent ``agent + 1`` of the scenario file)
    n: int  # agents in the formation
    neighbors: Array  # (D,) int: the agents it hears from (0-based), in the order of its inbox rows
    weights: Array  # (D,) a_ij of its in-edges as the graph writes them (a down link's inbox weight is 0)
    offsets: Array  # (D, P) c_ij of its in-edges
    a0: float  # a_i0: 1 where the graph gives it the leader
    offset0: Array  # (P,) c_i0
    c: Array  # (P,) c_i of eq. (5): its place in the formation is x0 - c_i
    leader_access: bool  # whether the scenario grants it the leader (its ``leader`` argument is None if not)
    control_period: float  # [s]
    gains: Any  # the controller type's Gains dataclass
    options: Mapping[str, Any]
    model: LagrangianModel
    theta_hat0: Array  # (Q,) its initial estimate, in the model's theta_names order
    envelope: Envelope  # its rows: rho0 (P,), rho_inf, decay; envelope.rho(t) is (P,)
    kind: str = "spacecraft"  # what the agents are (agents.kind)

    def neighbourhood_error(self, meas: Measurement, inbox: Inbox,
                            leader: LeaderView | None) -> tuple[Array, Array]:
        """Eq. (3) e_i = sum_j a_ij (x_i - x_j + c_ij) + a_i0 (x_i - x0 + c_i0) and its rate, (P,) each, from
        this agent's measurement, its inbox's x and x_dot rows (the default broadcast) and its leader view
        (read only where a_i0 > 0)."""
        d, p = len(self.neighbors), len(self.c)
        no_leader = np.full((1, p), np.nan)
        x0, x0_dot = ((no_leader, no_leader) if leader is None
                      else (_rows(leader.x0, 1, (p,)), _rows(leader.x0_dot, 1, (p,))))
        e, e_dot = np.empty((1, p)), np.empty((1, p))
        neighbourhood_error_into(_rows(meas.x, 1, (p,)), _rows(meas.x_dot, 1, (p,)), _rows(inbox["x"], d, (p,)),
                                 _rows(inbox["x_dot"], d, (p,)), _rows(inbox.weight, d, ()), np.array([0, d]),
                                 _rows(self.offsets, d, (p,)), np.array([self.a0]), _rows(self.offset0, 1, (p,)), x0,
                                 x0_dot, e, e_dot)
        return e[0], e_dot[0]


def _rows(a: Array, d: int, width: tuple[int, ...] = (3,)) -> Array:
    """``a`` as a contiguous float array of d rows (a view where it already is one: eq. (3) only reads it)."""
    return np.ascontiguousarray(a, dtype=float).reshape((d, *width))


class AgentController(Declared, ABC):
    """Base class of one agent's law; subclass it, set the class attributes (as for ``Controller``: ``Gains``,
    ``options``, ``diagnostics``, ``rounds``, ...) and define ``command`` (and ``broadcast`` if the agent
    sends more than its attitude and rate). ``self.setup`` is the agent's ``AgentSetup``."""

    def __init__(self, setup: AgentSetup) -> None:
        self.setup = setup

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView | None) -> Mapping[str, Array]:
        """What the agent sends its out-neighbours in exchange round ``round``: by default its x and x_dot."""
        return {"x": meas.x, "x_dot": meas.x_dot}

    @abstractmethod
    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView | None) -> Command:
        """The agent's command for this period (a spacecraft's body torque u_B (3,), a chain's joint torques
        tau (P,)), with optional diagnostics {name: (width,)}."""


def agent_setups(setup: ControllerSetup) -> list[AgentSetup]:
    """Each agent's own slice of a controller setup (copies: no two agents share an array or a model)."""
    g, env = setup.graph, setup.envelope
    c = g.formation_offsets()
    theta = np.asarray(setup.theta_hat0, dtype=float).reshape(setup.n, -1)
    out = []
    for i in range(setup.n):
        a, b = int(g.ptr[i]), int(g.ptr[i + 1])
        out.append(AgentSetup(i, setup.n, read_only(g.src[a:b], np.int64), read_only(np.ones(b - a)),
                              read_only(g.offsets[a:b], float), float(g.a0[i]), read_only(g.offsets0[i], float),
                              read_only(c[i]), bool(setup.leader_access[i]), setup.control_period,
                              copy.deepcopy(setup.gains), dict(setup.options), copy.deepcopy(setup.model),
                              read_only(theta[i]), Envelope(read_only(env.rho0[i], float), env.rho_inf, env.decay),
                              setup.kind))
    return out


def _agent_call(i: int, call: Any, *args: Any) -> Any:
    """Agent i's ``call(*args)``; an exception from the user's code is marked with the agent's row."""
    try:
        return call(*args)
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        setattr(exc, AGENT_ATTRIBUTE, i)
        raise


def _stacked(values: list[Any], what: str, label: str, shape: tuple[int, ...] | None = None) -> Array:
    """One row per agent from each agent's array (a number is one value); a ControllerError names the first
    agent whose value has another shape than agent 1's (or than ``shape``)."""
    try:
        out = np.array(values, dtype=float)
        if out.ndim == 1:
            out = out[:, None]
        if out.ndim == 2 and (shape is None or out.shape[1:] == shape):
            return out
    except (TypeError, ValueError):
        pass  # not one width for all: the loop below names the agent
    rows = []
    for i, v in enumerate(values):
        try:
            a = np.atleast_1d(np.asarray(v, dtype=float))
        except (TypeError, ValueError) as exc:
            raise ControllerError(f"controller.type '{label}': {what} of agent {i + 1} is not an array of numbers "
                                  f"({exc})") from None
        want = shape if shape is not None else (rows[0].shape if rows else None)
        if a.ndim != 1 or (want is not None and a.shape != want):
            expected = list(want) if want is not None else "[k]"
            raise ControllerError(f"controller.type '{label}': {what} of agent {i + 1} has shape {list(a.shape)}, "
                                  f"expected {expected} (one agent's values; every agent gives the same width)")
        rows.append(a)
    return np.stack(rows)


class AgentGroup(Controller):
    """N ``AgentController`` instances of one class as the vectorised ``Controller`` the loop drives: every
    period each agent is called with its own views, cut here, and what they return is stacked (agent i's
    row). The loop reads the declarations (gains, rounds, diagnostics, leader access) from ``agent_class``."""

    def __init__(self, agent_class: type[AgentController], setup: ControllerSetup, label: str = "") -> None:
        """``label``: the controller as messages name it (default: module:Class)."""
        super().__init__(setup)
        self.agent_class = agent_class
        self.label = label or f"{agent_class.__module__}:{agent_class.__qualname__}"
        self.agents = [agent_class(s) for s in agent_setups(setup)]
        self.ptr = np.asarray(setup.graph.ptr, dtype=np.int64)
        self._views: tuple[Any, Any, list[Measurement], list[LeaderView | None]] | None = None

    def reset(self) -> None:
        """Every agent restored to the state it was built with."""
        for i, agent in enumerate(self.agents):
            _agent_call(i, agent.reset)
        self._views = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_views": None}  # a period's views are rebuilt from its own arguments

    def _own(self, meas: Measurement, leader: LeaderView) -> tuple[list[Measurement], list[LeaderView | None]]:
        """Each agent's measurement and leader view this period (cut once per period, on first use): views
        of one read-only row of its own, so that nothing reachable from them is another agent's."""
        if self._views is None or self._views[0] is not meas or self._views[1] is not leader:
            parts = [meas.x, meas.x_dot, meas.omega_B, leader.x0, leader.x0_dot, leader.x0_ddot]
            rows = np.concatenate(parts, axis=1, dtype=float)
            cut = np.cumsum([0] + [np.shape(a)[1] for a in parts])
            sees = np.asarray(leader.sees, dtype=bool)
            own, lead = [], []
            for i in range(self.setup.n):
                r = rows[i].copy()
                r.flags.writeable = False
                v = [r[cut[k]:cut[k + 1]] for k in range(len(parts))]
                own.append(Measurement(v[0], v[1], v[2]))
                lead.append(LeaderView(v[3], v[4], v[5], True) if sees[i] else None)
            self._views = (meas, leader, own, lead)
        return self._views[2], self._views[3]

    def _inboxes(self, inbox: Inbox) -> list[Inbox]:
        """Each agent's rows of the inbox (those of the edges into it), its weights, ages and fields as views
        of one read-only buffer of its own."""
        n_e = len(inbox.weight)
        age = np.full(n_e, np.nan) if inbox.age is None else inbox.age
        parts = [np.asarray(p, dtype=float).reshape(n_e, -1) for p in (inbox.weight, age, *inbox.fields.values())]
        widths = [p.shape[1] for p in parts[2:]]
        out = []
        for i in range(self.setup.n):
            a, b = self.ptr[i], self.ptr[i + 1]
            d = b - a
            flat = np.concatenate([p[a:b].ravel() for p in parts])  # weights, ages, then each field row-major
            flat.flags.writeable = False
            fields, o = {}, 2 * d
            for k, w in zip(inbox.fields, widths, strict=True):
                fields[k] = flat[o:o + d * w].reshape(d, w)
                o += d * w
            out.append(Inbox(flat[0:d], fields, None if inbox.age is None else flat[d:2 * d]))
        return out

    def broadcast(self, round: int, t: float, meas: Measurement, inbox: Inbox,
                  leader: LeaderView) -> Mapping[str, Array]:
        """Every agent's broadcast of round ``round``, one row each."""
        own, lead = self._own(meas, leader)
        boxes = self._inboxes(inbox)
        sent = [_agent_call(i, agent.broadcast, round, t, own[i], boxes[i], lead[i])
                for i, agent in enumerate(self.agents)]
        for i, s in enumerate(sent):
            if not isinstance(s, Mapping):
                raise ControllerError(f"controller.type '{self.label}': broadcast round {round} of agent {i + 1} "
                                      f"returned {type(s).__name__}, not a mapping of name -> (k,) array")
            if list(s) != list(sent[0]):
                raise ControllerError(f"controller.type '{self.label}': broadcast round {round} of agent {i + 1} "
                                      f"sent {list(s)}, agent 1 {list(sent[0])}; every agent sends the same fields")
        return {key: _stacked([s[key] for s in sent], f"broadcast round {round} key '{key}'", self.label)
                for key in sent[0]}

    def command(self, t: float, meas: Measurement, inbox: Inbox, leader: LeaderView) -> Command:
        """Every agent's command, their torques one row each; a diagnostic an agent leaves out is NaN in its
        row."""
        own, lead = self._own(meas, leader)
        boxes = self._inboxes(inbox)
        cmds = [_agent_call(i, agent.command, t, own[i], boxes[i], lead[i]) for i, agent in enumerate(self.agents)]
        for i, cmd in enumerate(cmds):
            if not isinstance(cmd, Command):
                raise ControllerError(f"controller.type '{self.label}': command() of agent {i + 1} returned "
                                      f"{type(cmd).__name__}, not a ppc_mj.Command")
        field, width = command_field(self.setup.kind), self.setup.model.P
        for i, cmd in enumerate(cmds):
            if getattr(cmd, field) is None:
                raise ControllerError(f"controller.type '{self.label}': command() of agent {i + 1} returned a Command "
                                      f"without {field}; {command_hint(self.setup.kind, width)}")
        torque = _stacked([getattr(cmd, field) for cmd in cmds], f"Command.{field}", self.label, (width,))
        names = list(dict.fromkeys(k for cmd in cmds for k in cmd.diagnostics))
        diagnostics = {}
        for name in names:
            given = [np.atleast_1d(np.asarray(cmd.diagnostics[name], dtype=float)) for cmd in cmds
                     if name in cmd.diagnostics]
            width = given[0].shape
            diagnostics[name] = _stacked([cmd.diagnostics.get(name, np.full(width, np.nan)) for cmd in cmds],
                                         f"diagnostic '{name}'", self.label, width)
        return Command(**{field: torque}, diagnostics=diagnostics)
