"""The controller contract as a command: ``ppc-mj check-controller TYPE [--scenario FILE]`` runs, on any
controller a scenario can name, the checks the package applies to its own controllers, one control period
at a time through ``loop.probe`` (the loop's sensors and network, no physics, no noise, delay or link loss):

shapes       command() returns a Command with u_B (N, 3); every broadcast value is (N, k); each declared
             diagnostic (``controllers.base.DIAGNOSTICS`` and the class's ``diagnostics``) reshapes to (N, width)
finite       u_B and every broadcast are finite
determinism  two fresh instances given the same inputs give bit-identical u_B and broadcasts
locality     perturbing an agent that cannot reach agent i within the controller's exchange rounds (not an
             in-neighbour, for one round) leaves u_B,i bit-identical; whether perturbing an in-neighbour
             changes it is reported, as information
reset        after one period and reset(), the same period gives a bit-identical command

The state is the scenario's initial state plus a seeded random perturbation (so that no check runs at a
degenerate zero state), the leader at t = 0 in the rows of the agents that see it and NaN in the others.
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
from ..controllers.base import DIAGNOSTICS, Controller, ControllerSetup
from ..errors import EXIT_CHECK_FAILED, EXIT_OK, ControllerError
from ..loop.probe import Period, build, guarded, probe_period
from ..loop.sandbox import reported
from ..maths.attitude import Array, mrp_to_quat
from ..maths.graph import Graph
from ..scenario.build import Scenario, is_file_reference, resolve_file
from .compare import controller_variant

SEED = 0
SPREAD = {"attitude": 0.05, "rate": 0.05}  # std of the perturbation of each MRP and body rate [rad/s]
NUDGE = 0.05  # added to each MRP component and body rate of the agent that moves in the locality check
T_PROBE = 0.0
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
    """The result of one check; ``details`` holds its figures for programs (tests) to read."""

    name: str
    passed: bool
    message: str
    details: Mapping[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'} {self.name}: {self.message}"


# --- the task -------------------------------------------------------------------------------------
def contract_scenario(type_name: str, raw: Mapping[str, Any] | None = None,
                      source_dir: Path | None = None) -> Scenario:
    """The scenario ``raw`` (default DEFAULT_SCENARIO) run by controller ``type_name`` (a file path relative
    to the working directory): its gains and options where it names that type, else the type's defaults."""
    if is_file_reference(type_name):
        type_name = resolve_file(type_name, None)
    return scenario_from_dict(controller_variant(copy.deepcopy(dict(raw or DEFAULT_SCENARIO)), type_name), source_dir)


def perturbed(scn: Scenario, seed: int = SEED) -> Scenario:
    """``scn`` with its initial attitudes and rates moved by a seeded normal perturbation (SPREAD)."""
    rng = np.random.default_rng(seed)
    x = scn.x_init + SPREAD["attitude"] * rng.normal(size=scn.x_init.shape)
    omega = scn.omega_init + SPREAD["rate"] * rng.normal(size=scn.omega_init.shape)
    return dataclasses.replace(scn, x_init=x, omega_init=omega)


def reachable(graph: Graph, rounds: int) -> Array:
    """(N, N) bool: [i, m] where agent m's broadcasts can reach agent i within ``rounds`` exchange rounds
    (m = i included)."""
    step = np.eye(graph.n, dtype=int)
    step[graph.dst, graph.src] = 1
    reach = np.eye(graph.n, dtype=int)
    for _ in range(rounds):
        reach = np.minimum(reach @ step, 1)
    return reach > 0


def same_bits(a: Array, b: Array) -> Array:
    """Per row (agent), whether two float arrays are bit-identical (NaN included; no row is if the shapes
    differ)."""
    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    if a.shape != b.shape:
        return np.zeros(len(a), dtype=bool)
    return np.all((a.view(np.int64) == b.view(np.int64)).reshape(len(a), -1), axis=1)


def agents(rows: Array) -> str:
    """Agent numbers (1-based) of the True rows, comma-separated."""
    return ", ".join(str(i + 1) for i in np.flatnonzero(rows))


class Probe:
    """Fresh instances of one controller probed on one state, the first period kept."""

    def __init__(self, scn: Scenario, cls: type[Controller], setup: ControllerSetup) -> None:
        self.scn, self.cls, self.setup = scn, cls, setup
        self.quat, self.omega = mrp_to_quat(scn.x_init), np.array(scn.omega_init, dtype=float)

    def fresh(self, quat: Array | None = None, omega: Array | None = None) -> Period:
        """One period of a new instance on the state (or on ``quat``/``omega``)."""
        return self.period(build(self.cls, self.setup), quat, omega)

    def period(self, controller: Controller, quat: Array | None = None, omega: Array | None = None) -> Period:
        return probe_period(controller, self.scn, self.quat if quat is None else quat,
                            self.omega if omega is None else omega, T_PROBE)

    @cached_property
    def first(self) -> Period:
        return self.fresh()

    @cached_property
    def second(self) -> Period:
        return self.fresh()

    def moved(self, m: int) -> tuple[Array, Array]:
        """The state with agent m's MRP and body rate nudged (the other rows bit-identical)."""
        quat, omega = self.quat.copy(), self.omega.copy()
        quat[m] = mrp_to_quat(self.scn.x_init[m] + NUDGE)
        omega[m] += NUDGE
        return quat, omega


# --- the checks -----------------------------------------------------------------------------------
def _outputs(period: Period) -> list[tuple[str, Array]]:
    return [("u_B", period.u_B)] + [(f"broadcast round {r} '{k}'", v) for r, sent in enumerate(period.broadcasts)
                                    for k, v in sent.items()]


def check_shapes(p: Probe) -> Check:
    period, n = p.first, p.scn.n
    sent = "; ".join(f"round {r}: " + (", ".join(f"{k} {tuple(v.shape)}" for k, v in s.items()) or "nothing")
                     for r, s in enumerate(period.broadcasts)) or "none"
    diag = period.command.diagnostics
    if not isinstance(diag, Mapping):
        return Check("shapes", False, f"Command.diagnostics is {type(diag).__name__}, not a mapping of name -> array")
    widths = {**DIAGNOSTICS, **getattr(p.cls, "diagnostics", {})}
    bad, ok = [], []
    for key in (k for k in widths if k in diag):
        try:
            np.asarray(diag[key], dtype=float).reshape(n, widths[key])
            ok.append(f"{key} ({n}, {widths[key]})")
        except (TypeError, ValueError):
            bad.append(f"diagnostic '{key}' has shape {list(np.shape(diag[key]))}, expected [{n}, {widths[key]}]")
    if bad:
        return Check("shapes", False, "; ".join(bad))
    extra = [k for k in diag if k not in widths]
    note = f"; not declared, so not logged: {', '.join(extra)}" if extra else ""
    return Check("shapes", True, f"Command with u_B ({n}, 3); broadcasts {sent}; diagnostics "
                 f"{', '.join(ok) or 'none'}{note}")


def check_finite(p: Probe) -> Check:
    bad = [f"{name} of agent(s) {agents(~np.isfinite(v).reshape(len(v), -1).all(axis=1))}"
           for name, v in _outputs(p.first) if not np.isfinite(v).all()]
    if bad:
        return Check("finite", False, "not finite: " + "; ".join(bad))
    return Check("finite", True, f"u_B and every broadcast finite at t = {T_PROBE:g} s")


def check_determinism(p: Probe) -> Check:
    first, second = dict(_outputs(p.first)), dict(_outputs(p.second))
    if list(first) != list(second):
        return Check("determinism", False, f"two fresh instances given the same inputs broadcast different fields: "
                     f"{list(first)[1:]} and {list(second)[1:]}")
    differ = [f"{name} of agent(s) {agents(~same_bits(a, second[name]))}" for name, a in first.items()
              if not same_bits(a, second[name]).all()]
    if differ:
        return Check("determinism", False, "two fresh instances given the same inputs differ: " + "; ".join(differ))
    return Check("determinism", True, "two fresh instances given the same inputs give bit-identical u_B and "
                 "broadcasts")


def check_locality(p: Probe) -> Check:
    graph, n, rounds = p.scn.graph, p.scn.n, p.cls.rounds
    reach = reachable(graph, rounds)
    span = "an in-neighbour of" if rounds == 1 else f"within {rounds} exchange rounds of"
    if reach.all():
        return Check("locality", False, f"not checked: on this graph ({n} agents) every agent reaches every other "
                     f"within {rounds} exchange round(s); give a sparser --scenario (the default, a directed ring, "
                     "has far agents)")
    if not same_bits(p.first.u_B, p.second.u_B).all():
        return Check("locality", False, "not checked: two fresh instances disagree on the same state (see "
                     "determinism)")
    hears = np.zeros((n, n), dtype=bool)
    hears[graph.dst, graph.src] = True
    changed = np.stack([~same_bits(p.fresh(*p.moved(m)).u_B, p.first.u_B) for m in range(n)], axis=1)  # [i, m]
    leaks = changed & ~reach
    listens = hears.any(axis=1)
    felt = (changed & hears).any(axis=1)
    details = {"pairs": int((~reach).sum()), "leaks": int(leaks.sum()), "in_neighbour_felt": int(felt.sum()),
               "agents_with_in_neighbours": int(listens.sum())}
    info = (f"perturbing an in-neighbour changed the command of {details['in_neighbour_felt']} of the "
            f"{details['agents_with_in_neighbours']} agents that have one (information)")
    if leaks.any():
        i, m = np.argwhere(leaks)[0]
        more = f" (and {details['leaks'] - 1} more such pair(s))" if details["leaks"] > 1 else ""
        return Check("locality", False, f"agent {i + 1}'s command changed when agent {m + 1} (not {span} agent "
                     f"{i + 1}) moved{more}; {info}", details)
    return Check("locality", True, f"u_B,i bit-identical whenever an agent not {span} agent i moves "
                 f"({details['pairs']} pairs on {n} agents); {info}", details)


def check_reset(p: Probe) -> Check:
    controller = build(p.cls, p.setup)
    first = p.period(controller)
    if not callable(getattr(controller, "reset", None)):
        return Check("reset", False, "no reset(): the controller cannot be restored to the state it was built with")
    guarded("reset", p.cls, controller.reset)
    again = p.period(controller)
    if not same_bits(first.u_B, again.u_B).all():
        return Check("reset", False, "after one period and reset(), the same period's u_B differs for agent(s) "
                     f"{agents(~same_bits(first.u_B, again.u_B))}")
    return Check("reset", True, "after one period and reset(), the same period gives a bit-identical command")


CHECKS: dict[str, Callable[[Probe], Check]] = {"shapes": check_shapes, "finite": check_finite,
                                                "determinism": check_determinism, "locality": check_locality,
                                                "reset": check_reset}


def check_contract(scn: Scenario, seed: int = SEED, report: Callable[[Check], None] | None = None) -> list[Check]:
    """Every check of CHECKS on ``scn``'s controller at its initial state perturbed by ``seed``, each passed to
    ``report`` as it is done. An exception in the controller fails the check it happened in, naming the
    phase and the controller's own line; a scenario or controller section that cannot be used raises (bad
    input)."""
    state = perturbed(scn, seed)
    cls, setup = controller_class(state.controller), controller_setup(state)
    probe = Probe(state, cls, setup)
    results = []
    for name, check in CHECKS.items():
        try:
            results.append(check(probe))
        except ControllerError as exc:
            results.append(Check(name, False, str(exc)))
        if report is not None:
            report(results[-1])
    return results


def state_line(scn: Scenario, seed: int) -> str:
    """What the checks run on, for the report's head."""
    return (f"state: {scn.name}'s initial state ({scn.n} agents) plus a seeded perturbation (seed {seed}, std "
            f"{SPREAD['attitude']:g} per MRP component, {SPREAD['rate']:g} rad/s per body rate); leader at "
            f"t = {T_PROBE:g} s, NaN in the rows of agents without access; no noise, delay or link loss")


# --- command line ---------------------------------------------------------------------------------
def cmd_check_controller(args: argparse.Namespace) -> int:
    if args.scenario is None:
        scn = contract_scenario(args.type)
    else:
        scn = contract_scenario(args.type, load_scenario(args.scenario).raw, args.scenario.resolve().parent)
    cls = controller_class(scn.controller)
    rounds = f"{cls.rounds} exchange round{'s' if cls.rounds != 1 else ''}"
    print(f"checking {args.type} (class {cls.__qualname__}, backend {cls.backend}, {rounds}) on {scn.name}")
    print(state_line(scn, args.seed))
    # The controller runs in a process of its own: one that exits or crashes fails the check it was in.
    items, ended = reported(lambda report: check_contract(scn, args.seed, lambda c: report(dataclasses.asdict(c))),
                            cls)
    results = [Check(**item) for item in items]
    for result in results:
        print(result.line())
    if ended is not None:
        left = [name for name in CHECKS if name not in {r.name for r in results}]
        print(f"FAIL {left[0] if left else 'contract'}: the controller's process {ended} during this check; "
              f"not run: {', '.join(left[1:]) or 'none'}")
        return EXIT_CHECK_FAILED
    return EXIT_OK if all(r.passed for r in results) else EXIT_CHECK_FAILED


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``ppc-mj check-controller``."""
    p = sub.add_parser("check-controller", help="check a controller's contract: locality, shapes, finite output, "
                       "determinism and reset() (exit 1 if a check fails)")
    p.add_argument("type", metavar="TYPE", help="a registered type (ppc, chung2009, smc), path/to/file.py:Class, "
                   "package.module:Class or an entry-point name")
    p.add_argument("--scenario", type=Path, help="scenario YAML file whose task (graph, spacecraft, leader) the "
                   "checks use (default: the paper's scenario 2, a directed ring of six)")
    p.add_argument("--seed", type=int, default=SEED, help=f"seed of the state's perturbation (default {SEED})")
    p.set_defaults(func=cmd_check_controller)
