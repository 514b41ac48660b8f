"""The controller contract as a command: ``ppc-mj check-controller TYPE [--scenario FILE]`` runs, on any
controller a scenario can name, the checks the package applies to its own controllers, control period by
control period through ``loop.probe`` (the loop's sensors and network, no physics, no noise, delay or link
loss), at several instants and states:

shapes       command() returns a Command with the kind's command, a spacecraft's u_B (N, 3) or a chain's joint
             torques tau (N, P); every broadcast value is (N, k); each diagnostic is declared
             (``controllers.base.DIAGNOSTICS`` or the class's ``diagnostics``, as ``run`` requires) and reshapes
             to (N, width)
finite       the command and every broadcast are finite
determinism  two fresh instances given the same inputs give a bit-identical command and broadcasts
locality     perturbing an agent that cannot reach agent i within p times the controller's exchange rounds
             (not an in-neighbour, for one round and one period) leaves agent i's command bit-identical for p = 1, 2, 3
             periods after the move, so that state carried from one period to the next is probed too;
             whether perturbing an in-neighbour changes it is reported, as information
reset        after one period and reset(), the same period gives a bit-identical command

The instants are t = 0, on the scenario's initial state plus a seeded random perturbation (so that no check
runs at a degenerate zero state), and the middle and the end of the scenario's duration, on the formation's
place x0(t) - c_i plus a perturbation within the envelope, after warm-up periods that carry the controller's
state into the check. The leader is in the rows of the agents that see it and NaN in the others.

The states are the agents' own. A spacecraft's: MRPs and body rates (SPREAD at t = 0, NUDGE in the locality
check). A chain's (``agents.kind: chain``): joint angles [rad] and joint rates [rad/s], read by its joint
encoders and rate sensors, perturbed at every instant by LATE_SPREAD of the envelope there, min rho(t) (at
t = 0 the scenario's initial envelope), and moved in the locality check by that same std at each instant: the
chain's scale, from the scenario, whatever its joints' units.

Each check is printed once: PASS, FAIL, or NOT RUN where an earlier failure kept it from running (the
failure itself is printed where it happened); the command exits 1 unless every check passed.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..api import load_scenario, scenario_from_dict
from ..controllers import controller_class, controller_setup
from ..controllers.agent import AgentController
from ..controllers.base import Controller, ControllerSetup, Declared, LeaderView, Measurement, command_field
from ..errors import EXIT_CHECK_FAILED, EXIT_OK, ControllerError
from ..loop.log import scenario_layout
from ..loop.probe import (
    PROBE_PERIODS,
    Period,
    build,
    guarded,
    leader_view,
    leak_text,
    locality,
    no_leader_note,
    period_of,
    reachable,
    same_bits,
    undeclared_message,
)
from ..loop.sandbox import reported
from ..loop.sensors import JointSensors, Sensors
from ..maths.attitude import Array, Z_inv, mrp_to_quat
from ..scenario.build import Scenario, initial_envelope, is_file_reference, resolve_file
from .compare import controller_variant

SEED = 0
SPREAD = {"attitude": 0.05, "rate": 0.05}  # std of the perturbation of each MRP and body rate at t = 0 [rad/s]
LATE_SPREAD = 0.05  # std of the perturbation at later instants, as a fraction of min rho(t)
NUDGE = 0.05  # added to each MRP component and body rate of the agent that moves in the locality check
WARMUP = 5  # control periods a controller runs on a later instant's state before it is checked there
STATUS = ("PASS", "FAIL", "NOT RUN")
# The default task: the paper's scenario 2 (scenarios/scenario2_1khz.yaml), whose directed ring leaves every
# agent with agents it cannot hear from within two exchange rounds.
DEFAULT_SCENARIO: dict[str, Any] = {
    "name": "scenario2_1khz",
    "duration": 1.0,
    "timestep": 0.001,
    "integrator": "RK4",
    "control_rate": 1000,
    "seed": 1,
    "spacecraft": {"count": 6, "inertia": {"xx": 4.0, "yy": 3.5, "zz": 4.5, "xy": 0.5, "xz": 0.25, "yz": 0.35},
                   "mass": 10.0, "initial_attitude": {"random": {"around": "leader", "max_angle_deg": 40}},
                   "initial_rate": {"zeros": True}},
    "leader": {"type": "cone", "aperture": 0.5235987755982988, "frequency": 1.0, "scale": 1.0},
    "graph": {"neighbors": {1: [0, 6], 2: [1], 3: [2], 4: [3], 5: [4], 6: [5]}, "offsets": {}},
    "controller": {"type": "ppc", "gains": {"kp": 1.0, "kv": 4.0, "Gamma": 0.06, "gamma": 1.0},
                   "performance": {"decay": 0.16, "rho_inf": 0.2, "rho0": "auto"},
                   "initial_estimate": {"relative_error": 0.5}},
}


@dataclass(frozen=True)
class Check:
    """The result of one check (``status``: PASS, FAIL or NOT RUN); ``details`` holds its figures for
    programs (tests) to read."""

    name: str
    status: str
    message: str
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.status == "PASS"

    def line(self) -> str:
        return f"{self.status} {self.name}: {self.message}"


class NotRun(Exception):
    """A check that cannot run, and why (not a failure of the controller)."""


# --- the task -------------------------------------------------------------------------------------
def contract_scenario(type_name: str, raw: Mapping[str, Any] | None = None,
                      source_dir: Path | None = None) -> Scenario:
    """The scenario ``raw`` (default DEFAULT_SCENARIO) run by controller ``type_name`` (a file path relative
    to the working directory): its gains and options where it names that type, else the type's defaults
    (the rule of ``--set controller.type``, compare and sweep --controllers)."""
    if is_file_reference(type_name):
        type_name = resolve_file(type_name, None)
    return scenario_from_dict(controller_variant(copy.deepcopy(dict(raw or DEFAULT_SCENARIO)), type_name), source_dir)


def chain_spread(scn: Scenario) -> float:
    """A chain's perturbation at t = 0 and its locality nudge [rad, rad/s]: LATE_SPREAD of the scenario's
    initial envelope, min rho(0)."""
    return LATE_SPREAD * float(np.min(initial_envelope(scn).rho(0.0)))


def perturbed(scn: Scenario, seed: int = SEED) -> Scenario:
    """``scn`` with its initial state moved by a seeded normal perturbation: a spacecraft's attitudes and rates
    by SPREAD, a chain's joint angles and rates by ``chain_spread``."""
    rng = np.random.default_rng(seed)
    if scn.is_chain:
        spread = chain_spread(scn)
        x = scn.x_init + spread * rng.normal(size=scn.x_init.shape)
        x_dot = scn.x_dot_init + spread * rng.normal(size=scn.x_init.shape)
        return dataclasses.replace(scn, x_init=x, x_dot_init=x_dot)
    x = scn.x_init + SPREAD["attitude"] * rng.normal(size=scn.x_init.shape)
    omega = scn.omega_init + SPREAD["rate"] * rng.normal(size=scn.omega_init.shape)
    return dataclasses.replace(scn, x_init=x, omega_init=omega)


def agents(rows: Array) -> str:
    """Agent numbers (1-based) of the True rows, comma-separated."""
    return ", ".join(str(i + 1) for i in np.flatnonzero(rows))


@dataclass(frozen=True)
class Point:
    """One probed instant: time, the measurement every period there receives, and the warm-up periods a
    controller runs on it first."""

    t: float
    meas: Measurement
    warmup: int
    spread: float  # LATE_SPREAD min rho(t): a chain's perturbation std there, and its locality nudge


def probe_times(scn: Scenario) -> tuple[float, ...]:
    """The instants probed: t = 0, the middle and the end of the duration (whole control periods)."""
    dt = scn.control_period
    return tuple(dict.fromkeys(round(f * scn.duration / dt) * dt for f in (0.0, 0.5, 1.0)))


def probe_points(scn: Scenario, seed: int = SEED) -> list[Point]:
    """The instants and states the checks run on: ``scn``'s (perturbed) initial state at t = 0, then at
    each later instant the formation's place x0(t) - c_i moving with the leader, perturbed by LATE_SPREAD of
    the envelope there."""
    rng = np.random.default_rng([seed, 1])
    env, c = initial_envelope(scn), scn.graph.formation_offsets()
    points = []
    for t in probe_times(scn):
        spread = LATE_SPREAD * float(np.min(env.rho(t)))
        if t == 0.0:
            x, x_dot, omega = scn.x_init, scn.x_dot_init, scn.omega_init
        else:
            x0, x0_dot, _ = scn.leader.evaluate(t)
            x = x0[None, :] - c + spread * rng.normal(size=c.shape)
            x_dot = np.broadcast_to(x0_dot, c.shape) + spread * rng.normal(size=c.shape)
            omega = None if scn.is_chain else np.einsum("nij,nj->ni", Z_inv(x), x_dot)
        if scn.is_chain:  # joint encoders and rate sensors read x and x_dot as they are
            meas = JointSensors(scn.n).read(np.array(x, dtype=float), np.array(x_dot, dtype=float))
        else:
            meas = Sensors(x).read(mrp_to_quat(x), np.ascontiguousarray(omega, dtype=float))
        points.append(Point(float(t), meas, 0 if t == 0.0 else WARMUP, spread))
    return points


class Probe:
    """Fresh instances of one controller probed at each point, their periods kept."""

    def __init__(self, scn: Scenario, cls: type[Declared], setup: ControllerSetup, seed: int = SEED) -> None:
        self.scn, self.cls, self.setup = scn, cls, setup
        self.points = probe_points(scn, seed)
        self.sees = np.array(setup.leader_access, dtype=bool)
        self.field = command_field(scn.kind.name)  # the command's name: u_B (spacecraft) or tau (chain)

    def nudge(self, point: Point) -> float:
        """What the locality check adds to the moved agent's state at ``point``: NUDGE to a spacecraft's MRP and
        rates; the point's spread to a chain's joint angles and rates (a move within its envelope there)."""
        return point.spread if self.scn.is_chain else NUDGE

    def leader(self, t: float) -> LeaderView:
        return leader_view(self.sees, np.concatenate(self.scn.leader.evaluate(t)))

    def period(self, controller: Controller, point: Point, meas: Measurement | None = None,
               t: float | None = None) -> Period:
        t = point.t if t is None else t
        return period_of(controller, self.cls, self.scn.graph, self.cls.rounds, point.meas if meas is None else meas,
                         self.leader(t), t, self.scn.controller.type)

    def warmed(self, point: Point) -> Controller:
        """A new instance that has run the point's warm-up periods (its state carried into the point)."""
        controller = build(self.cls, self.setup)
        dt = self.scn.control_period
        for w in range(point.warmup, 0, -1):
            self.period(controller, point, t=point.t - w * dt)
        return controller

    def fresh(self, point: Point) -> Period:
        """The point's period of a new, warmed-up instance."""
        return self.period(self.warmed(point), point)

    @cached_property
    def first(self) -> list[Period]:
        return [self.fresh(p) for p in self.points]

    @cached_property
    def second(self) -> list[Period]:
        return [self.fresh(p) for p in self.points]

    def at(self, k: int) -> str:
        return f"at t = {self.points[k].t:g} s: "

    @property
    def times(self) -> str:
        return ", ".join(f"{p.t:g}" for p in self.points) + " s"


# --- the checks -----------------------------------------------------------------------------------
def _outputs(period: Period, command: str) -> list[tuple[str, Array]]:
    return [(command, period.u_B)] + [(f"broadcast round {r} '{k}'", v) for r, sent in enumerate(period.broadcasts)
                                    for k, v in sent.items()]


def check_shapes(p: Probe) -> Check:
    n, widths = p.scn.n, scenario_layout(p.scn, p.cls)  # declared widths "P" and "Q" in the agents' widths
    for k, period in enumerate(p.first):
        diag = period.command.diagnostics
        if not isinstance(diag, Mapping):
            return Check("shapes", "FAIL", f"{p.at(k)}Command.diagnostics is {type(diag).__name__}, not a mapping "
                         "of name -> array")
        undeclared = sorted(set(diag) - set(widths))
        if undeclared:  # run refuses it: so does the check
            return Check("shapes", "FAIL", p.at(k) + undeclared_message(p.scn.controller.type, undeclared))
        bad = [f"diagnostic '{key}' has shape {list(np.shape(diag[key]))}, expected [{n}, {widths[key]}]"
               for key in diag if np.size(diag[key]) != n * widths[key]]
        if bad:
            return Check("shapes", "FAIL", p.at(k) + "; ".join(bad))
    first = p.first[0]
    sent = "; ".join(f"round {r}: " + (", ".join(f"{k} {tuple(v.shape)}" for k, v in s.items()) or "nothing")
                     for r, s in enumerate(first.broadcasts)) or "none"
    given = [f"{key} ({n}, {widths[key]})" for key in widths if key in first.command.diagnostics]
    return Check("shapes", "PASS", f"Command with {p.field} ({n}, {p.scn.p}); broadcasts {sent}; diagnostics "
                 f"{', '.join(given) or 'none'}; at t = {p.times}")


def check_finite(p: Probe) -> Check:
    for k, period in enumerate(p.first):
        bad = [(name, ~np.isfinite(v).reshape(len(v), -1).all(axis=1)) for name, v in _outputs(period, p.field)
               if not np.isfinite(v).all()]
        if bad:
            text = "; ".join(f"{name} of agent(s) {agents(rows)}" for name, rows in bad)
            rows = np.flatnonzero(np.any([r for _, r in bad], axis=0))
            note = no_leader_note(p.sees, rows, p.scn.controller.leader_access)
            return Check("finite", "FAIL", f"{p.at(k)}not finite: {text}{note}")
    return Check("finite", "PASS", f"{p.field} and every broadcast finite at t = {p.times}")


def check_determinism(p: Probe) -> Check:
    for k, (a, b) in enumerate(zip(p.first, p.second, strict=True)):
        first, second = dict(_outputs(a, p.field)), dict(_outputs(b, p.field))
        if list(first) != list(second):
            return Check("determinism", "FAIL", f"{p.at(k)}two fresh instances given the same inputs broadcast "
                         f"different fields: {list(first)[1:]} and {list(second)[1:]}")
        differ = [f"{name} of agent(s) {agents(~same_bits(v, second[name]))}" for name, v in first.items()
                  if not same_bits(v, second[name]).all()]
        if differ:
            return Check("determinism", "FAIL", f"{p.at(k)}two fresh instances given the same inputs differ: "
                         + "; ".join(differ))
    return Check("determinism", "PASS", f"two fresh instances given the same inputs give bit-identical {p.field} "
                 f"and broadcasts at t = {p.times}")


def check_locality(p: Probe) -> Check:
    graph, n, rounds = p.scn.graph, p.scn.n, p.cls.rounds
    span = "an in-neighbour of" if rounds == 1 else f"within {rounds} exchange rounds of"
    if reachable(graph, rounds).all():
        raise NotRun(f"on this graph ({n} agents) every agent reaches every other within {rounds} exchange "
                     "round(s); give a sparser --scenario (the default, a directed ring, has far agents)")
    if not all(same_bits(a.u_B, b.u_B).all() for a, b in zip(p.first, p.second, strict=True)):
        raise NotRun("two fresh instances disagree on the same state (see determinism)")
    hears = np.zeros((n, n), dtype=bool)
    hears[graph.dst, graph.src] = True
    listens = hears.any(axis=1)
    pairs, felt = 0, None
    for k, point in enumerate(p.points):
        found = locality(lambda point=point: p.warmed(point), p.cls, graph, rounds, point.meas,
                         p.leader(point.t), point.t, p.scn.control_period, p.scn.controller.type, p.nudge(point))
        if found.skipped:
            raise NotRun(f"{p.at(k)}{found.skipped}")
        felt = found.felt if felt is None else felt
        details = {"pairs": pairs + found.pairs, "leaks": len(found.leaks), "in_neighbour_felt": int(felt.sum()),
                   "agents_with_in_neighbours": int(listens.sum())}
        if found.leaks:
            return Check("locality", "FAIL", f"{p.at(k)}{leak_text(found, rounds)}", details)
        pairs += found.pairs
    info = (f"perturbing an in-neighbour changed the command of {details['in_neighbour_felt']} of the "
            f"{details['agents_with_in_neighbours']} agents that have one (information)")
    how = " (a per-agent law: local by construction, and probed)" if issubclass(p.cls, AgentController) else ""
    return Check("locality", "PASS", f"{p.field},i bit-identical whenever an agent moved that cannot reach agent i in "
                 f"the time since (not {span} agent i, then {rounds} more exchange round(s) a period, for "
                 f"{PROBE_PERIODS} periods) at t = {p.times}: {pairs} cases on {n} agents{how}; {info}", details)


def check_reset(p: Probe) -> Check:
    controller = build(p.cls, p.setup)
    point = p.points[0]
    first = p.period(controller, point)
    if not callable(getattr(controller, "reset", None)):
        return Check("reset", "FAIL", "no reset(): the controller cannot be restored to the state it was built with")
    guarded("reset", p.cls, controller.reset)
    again = p.period(controller, point)
    if not same_bits(first.u_B, again.u_B).all():
        return Check("reset", "FAIL", f"after one period and reset(), the same period's {p.field} differs for agent(s) "
                     f"{agents(~same_bits(first.u_B, again.u_B))}")
    return Check("reset", "PASS", "after one period and reset(), the same period gives a bit-identical command")


CHECKS: dict[str, Callable[[Probe], Check]] = {"shapes": check_shapes, "finite": check_finite,
                                                "determinism": check_determinism, "locality": check_locality,
                                                "reset": check_reset}


def check_contract(scn: Scenario, seed: int = SEED, report: Callable[[Check], None] | None = None) -> list[Check]:
    """Every check of CHECKS on ``scn``'s controller at the probe points of its initial state perturbed by
    ``seed``, each passed to ``report`` as it is done. An exception in the controller fails the check it first
    happened in, naming the phase and the controller's own line; a later check stopped by the same failure is
    NOT RUN; a scenario or controller section that cannot be used raises (bad input)."""
    state = perturbed(scn, seed)
    cls, setup = controller_class(state.controller), controller_setup(state)
    probe = Probe(state, cls, setup, seed)
    results: list[Check] = []
    failed: dict[str, str] = {}  # a failure's text -> the check it was printed under
    for name, check in CHECKS.items():
        try:
            results.append(check(probe))
        except NotRun as why:
            results.append(Check(name, "NOT RUN", str(why)))
        except ControllerError as exc:
            text = str(exc)
            if text in failed:
                results.append(Check(name, "NOT RUN", f"stopped by the failure under {failed[text]}"))
            else:
                failed[text] = name
                results.append(Check(name, "FAIL", text))
        if report is not None:
            report(results[-1])
    return results


def state_line(scn: Scenario, seed: int) -> str:
    """What the checks run on, for the report's head."""
    later = [f"{t:g}" for t in probe_times(scn)[1:]]
    then = (f"; at t = {', '.join(later)} s: the formation's place x0(t) - c_i plus a perturbation of std "
            f"{LATE_SPREAD:g} rho(t), after {WARMUP} periods there carrying the controller's state") if later else ""
    if scn.is_chain:
        spread = chain_spread(scn)
        std = (f"std {spread:g} rad per joint angle and {spread:g} rad/s per joint rate, {LATE_SPREAD:g} min rho(0); "
               f"the locality check moves an agent's joint angles and rates by that std of each instant")
    else:
        std = f"std {SPREAD['attitude']:g} per MRP component, {SPREAD['rate']:g} rad/s per body rate"
    who = scn.agents_text if scn.is_chain else f"{scn.n} agents"
    return (f"states: at t = 0 s: {scn.name}'s initial state ({who}) plus a seeded perturbation (seed "
            f"{seed}, {std}){then}; leader NaN in the rows of agents without access; no noise, delay or link loss")


# --- command line ---------------------------------------------------------------------------------
def cmd_check_controller(args: argparse.Namespace) -> int:
    if args.scenario is None:
        scn = contract_scenario(args.type)
    else:
        scn = contract_scenario(args.type, load_scenario(args.scenario).raw, args.scenario.resolve().parent)
    cls = controller_class(scn.controller)
    rounds = f"{cls.rounds} exchange round{'s' if cls.rounds != 1 else ''}"
    kind = "per-agent" if issubclass(cls, AgentController) else "vectorised"
    print(f"checking {args.type} (class {cls.__qualname__}, {kind}, backend {cls.backend}, {rounds}) on {scn.name}")
    print(state_line(scn, args.seed))
    # The controller runs in a process of its own: one that exits or crashes fails the check it was in.
    items, ended = reported(lambda report: check_contract(scn, args.seed, lambda c: report(dataclasses.asdict(c))),
                            cls)
    results = [Check(**item) for item in items]
    for result in results:
        print(result.line())
    if ended is not None:
        left = [name for name in CHECKS if name not in {r.name for r in results}] or ["contract"]
        print(f"FAIL {left[0]}: the controller's process {ended} during this check")
        for name in left[1:]:
            print(f"NOT RUN {name}: stopped by the failure under {left[0]}")
        return EXIT_CHECK_FAILED
    return EXIT_OK if all(r.passed for r in results) else EXIT_CHECK_FAILED


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``ppc-mj check-controller``."""
    p = sub.add_parser("check-controller", help="check a controller's contract at several instants and states: "
                       "locality, shapes, finite output, determinism and reset() (exit 1 unless every check passes)")
    p.add_argument("type", metavar="TYPE", help="a registered type (ppc, chung2009, smc), path/to/file.py:Class, "
                   "package.module:Class or an entry-point name")
    p.add_argument("--scenario", type=Path, help="scenario YAML file whose task (graph, agents: spacecraft or "
                   "chains, leader) the checks use (default: the paper's scenario 2, a directed ring of six)")
    p.add_argument("--seed", type=int, default=SEED, help=f"seed of the states' perturbations (default {SEED})")
    p.set_defaults(func=cmd_check_controller)
