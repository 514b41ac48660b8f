"""Control periods of a controller without the physics: the loop's own sensor and network blocks
(noiseless, lossless, no delay) and the leader view, with NaN in the rows of agents without leader access.
``ppc-mj check-controller`` (``studies.contract``) probes controllers with it, and the loop probes a
vectorised user controller's locality during a run with it (``LocalityProbe``).

The locality probe moves one agent's measurement and runs copies of the controller, in the state it had,
for a few periods: agent i's command may change at the p-th period only if the moved agent can reach i
within p times the controller's exchange rounds (a law that keeps a global mean in its state at one period
and uses it at the next is caught at the second).

Whatever the controller raises comes back as a ``ControllerRaised`` naming the phase (constructor,
broadcast round r, command, reset), the agent (of a per-agent law) and the line of the controller's own
code it came from: an exception, ``sys.exit`` (SystemExit), a KeyboardInterrupt it raised itself, and, from a
controller that is not built into the package, the testbed's own errors (EnvelopeBreach, Diverged,
ScenarioError): a user's code gives no verdict. A command or broadcast of the wrong form is a
``ControllerError`` saying what was expected.
"""

from __future__ import annotations

import copy
import inspect
import sys
import sysconfig
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..controllers import ControllerSetup, declared, instantiate, is_builtin
from ..controllers.agent import AGENT_ATTRIBUTE
from ..controllers.base import (
    DIAGNOSTICS,
    Command,
    Controller,
    Declared,
    Inbox,
    LeaderView,
    Measurement,
    command_field,
    command_hint,
    read_only,
)
from ..errors import ControllerError, ControllerFailed, PPCError
from ..maths.attitude import Array
from ..maths.graph import Graph
from ..scenario.build import Scenario
from .interrupts import is_real
from .network import Network
from .sensors import Sensors

T = TypeVar("T")
PACKAGE = Path(__file__).resolve().parents[1]
# Frames in these folders are the libraries a controller calls, not its own code.
LIBRARIES = tuple(Path(p).resolve() for p in {sysconfig.get_paths()[k] for k in ("stdlib", "purelib", "platlib")})


class ControllerRaised(ControllerFailed):
    """The controller's own code raised during ``phase`` (at time ``t``); ``where`` is its file and line;
    ``name`` is the controller as the user wrote it."""

    def __init__(self, phase: str, exc: BaseException, where: str, name: str | None = None,
                 t: float | None = None) -> None:
        self.phase, self.exc, self.where = phase, exc, where
        head = "" if name is None else f"controller.type '{name}': "
        when = "" if t is None else f" at t = {t:.6f} s"
        what = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        super().__init__(f"{head}{phase}{when} raised {what} ({where})")


@dataclass(frozen=True)
class Period:
    """What one probed period gave: the measurement, each round's broadcasts and the command."""

    meas: Measurement
    broadcasts: list[dict[str, Array]]  # per exchange round: name -> (N, k)
    command: Command
    u_B: Array  # (N, P) floats: the command (a spacecraft's body torques, a chain's joint torques)


def user_line(exc: BaseException, cls: type) -> str:
    """``file:line`` of the frame that raised, as the controller's author knows it (``user_frame``)."""
    return user_frame([(f.filename, f.lineno) for f in traceback.extract_tb(exc.__traceback__)], cls)


def user_frame(frames: list[tuple[str, int | None]], cls: type) -> str:
    """``file:line`` of the frame a controller's author knows, of ``frames`` (file, line; innermost last): the
    last in the class's own file, else the last outside this package and the installed libraries, else the
    last."""
    if not frames:
        return "no traceback"
    try:
        own = Path(inspect.getsourcefile(cls) or "").resolve()
    except TypeError:
        own = None

    def path(f: tuple[str, int | None]) -> Path:
        return Path(f[0]).resolve()

    mine = [f for f in frames if path(f) == own]
    outside = [f for f in frames if not path(f).is_relative_to(PACKAGE)
               and not any(path(f).is_relative_to(lib) for lib in LIBRARIES)]
    frame = (mine or outside or frames)[-1]
    return f"{frame[0]}:{frame[1]}"


def guarded(phase: str, cls: type, call: Callable[..., T], *args: Any, name: str | None = None,
            t: float | None = None) -> T:
    """``call(*args)``; what it raises becomes a ControllerRaised naming ``phase`` (and the controller
    ``name``, the time ``t``) and the line: an exception, SystemExit, or a KeyboardInterrupt that no signal
    to the testbed caused. A real interrupt passes, and so do the package's own errors from a built-in
    controller (a law's envelope breach) and a ControllerFailed (already the controller's, described)."""
    try:
        return call(*args)
    except ControllerFailed:
        raise
    except PPCError as exc:
        if is_builtin(cls) or checked_by_package(exc):
            raise
        raise ControllerRaised(agent_phase(phase, exc), exc, user_line(exc, cls), name, t) from exc
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        if isinstance(exc, KeyboardInterrupt) and is_real(exc):
            raise
        raise ControllerRaised(agent_phase(phase, exc), exc, user_line(exc, cls), name, t) from exc


def agent_phase(phase: str, exc: BaseException) -> str:
    """``phase``, with the agent whose code raised ``exc`` where a per-agent law's was."""
    agent = getattr(exc, AGENT_ATTRIBUTE, None)
    return phase if agent is None else f"{phase} of agent {agent + 1}"


def checked_by_package(exc: PPCError) -> bool:
    """Whether ``exc`` is the package's own check of what a controller returned (a ControllerError raised in
    the package's code, such as a per-agent law's stacked output of the wrong shape), not a user's raise."""
    frames = traceback.extract_tb(exc.__traceback__)
    return isinstance(exc, ControllerError) and getattr(exc, AGENT_ATTRIBUTE, None) is None and bool(frames) \
        and Path(frames[-1].filename).resolve().is_relative_to(PACKAGE)


def build(cls: type[Declared], setup: ControllerSetup, name: str | None = None) -> Controller:
    """The object the loop talks to for ``cls`` (``controllers.instantiate``), with an exception from the
    constructor named as such."""
    return guarded("the constructor", cls, instantiate, cls, setup, name=name)


def undeclared_message(name: str, undeclared: list[str]) -> str:
    """Why a command whose diagnostics the class does not declare is refused (the loop and check-controller
    say the same)."""
    return (f"controller.type '{name}': Command.diagnostics has {undeclared}, which the controller does not "
            f"declare (standard: {list(DIAGNOSTICS)}); declare its own as a class attribute, "
            f"diagnostics = {{{undeclared[0]!r}: values per agent}}")


def command_torque(cmd: Any, n: int, name: str, kind: str = "spacecraft", p: int = 3,
                   coordinates: Sequence[str] = ()) -> Array:
    """The command as (N, P) floats: a spacecraft's body torque ``u_B`` (N, 3), a chain's joint torques ``tau``
    (``command_field``); anything else is a ControllerError naming ``name`` (the controller.type) and, for a
    chain, its ``coordinates`` (the joints: "joint shoulder", ...)."""
    if not isinstance(cmd, Command):
        raise ControllerError(f"controller.type '{name}': command() returned {type(cmd).__name__}, not a "
                              "ppc_mj.Command")
    key = command_field(kind)
    value = getattr(cmd, key)
    if value is None:
        raise ControllerError(f"controller.type '{name}': command() returned a Command without {key}; "
                              f"{command_hint(kind, p)}")
    u = np.asarray(value, dtype=float)
    if u.shape != (n, p):
        joints = f": {', '.join(coordinates)}" if coordinates else ""
        what = "one body torque per agent" if key == "u_B" else f"one torque per joint, P = {p} per agent{joints}"
        raise ControllerError(f"controller.type '{name}': Command.{key} has shape {list(u.shape)}, expected "
                              f"[{n}, {p}] ({what})")
    return np.ascontiguousarray(u)


def leader_view(sees: Array, row: Array, handed: Array | None = None) -> LeaderView:
    """The leader's x0, x0_dot, x0_ddot (``row``, 3 P numbers) in the rows of agents that see it (``sees``,
    (N,) bool, the loop's own), NaN in the others, as the controller's own read-only arrays; its ``sees`` is
    ``handed``, a read-only copy made once for the run (default: a new one), which the loop never reads."""
    mask, p = sees[:, None], len(row) // 3
    return LeaderView(read_only(np.where(mask, row[0:p], np.nan)), read_only(np.where(mask, row[p:2 * p], np.nan)),
                      read_only(np.where(mask, row[2 * p:3 * p], np.nan)),
                      read_only(sees) if handed is None else handed)


def no_leader_note(sees: Array, agents: Array, access: str) -> str:
    """Why ``agents`` may have read NaN: those without leader access see NaN leader rows ('' if all see it)."""
    blind = [int(a) for a in agents if not sees[a]]
    if not blind:
        return ""
    given = [int(a) + 1 for a in np.flatnonzero(sees)]
    return (f"; agent(s) {', '.join(str(a + 1) for a in blind)} have no leader access, so their leader rows are "
            f"NaN (controller.leader_access: {access} grants the leader to agents {given}): a law that reads "
            "leader.x0 there gets NaN; read it only where leader.sees, or grant every agent the leader with "
            "controller.leader_access: all")


def probe_period(controller: Controller, scn: Scenario, quat: Array, omega: Array, t: float = 0.0) -> Period:
    """One control period of ``controller`` at time ``t`` on attitudes ``quat`` (N, 4, wxyz) and body rates
    ``omega`` (N, 3): sensors (MRP branch nearest scn.x_init), every exchange round through the network,
    then the command. The controller's state advances as in the loop; the physics is not stepped."""
    cls = declared(controller)
    meas = Sensors(scn.x_init).read(np.ascontiguousarray(quat, dtype=float), np.ascontiguousarray(omega, dtype=float))
    leader = leader_view(np.array(controller.setup.leader_access, dtype=bool),
                         np.concatenate(scn.leader.evaluate(t)))
    return period_of(controller, cls, scn.graph, cls.rounds, meas, leader, t, scn.controller.type)


def period_of(controller: Controller, cls: type[Declared], graph: Graph, rounds: int, meas: Measurement,
              leader: LeaderView, t: float, name: str, network: Network | None = None) -> Period:
    """One period of ``controller`` on ``meas`` and ``leader`` at time ``t``: every exchange round through
    ``network`` (default: a new lossless one without delay), then the command."""
    network = Network(graph, name=name) if network is None else network
    inbox = Inbox(read_only(network.ones))
    broadcasts = []
    for r in range(rounds):
        sent = guarded(f"broadcast round {r}", cls, controller.broadcast, r, t, meas, inbox, leader)
        broadcasts.append(network.rows(r, sent))
        inbox = network.exchange(r, broadcasts[-1], None, inbox)
    cmd = guarded("command", cls, controller.command, t, meas, inbox, leader)
    joints = getattr(getattr(getattr(controller, "setup", None), "model", None), "coordinate_names", ())
    return Period(meas, broadcasts, cmd, command_torque(cmd, graph.n, name, _kind(controller), meas.x.shape[1], joints))


def _kind(controller: Controller) -> str:
    """The kind of agent a controller was built for (its setup's; a spacecraft where it keeps none)."""
    return getattr(getattr(controller, "setup", None), "kind", "spacecraft")


# --- locality ---------------------------------------------------------------------------------------
PROBE_PERIODS = 3  # periods each copy runs after the move: state carried from one period to the next counts
PROBE_INSTANTS = 8  # instants of a run at which the loop probes a vectorised user controller
PROBE_NUDGE = 1e-3  # added to the moved agent's MRP, MRP rate and body rate in the loop's probe
PROBE_MOVERS = 8  # agents the loop's probe moves at one instant (in turn over the instants, on larger formations)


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


def moved(meas: Measurement, m: int, nudge: float) -> Measurement:
    """``meas`` with agent m's MRP, MRP rate and body rate nudged (the other rows bit-identical)."""
    parts = []
    for a in (meas.x, meas.x_dot, meas.omega_B):
        b = np.array(a, dtype=float)
        b[m] += nudge
        parts.append(read_only(b))
    return Measurement(*parts)


@dataclass(frozen=True)
class Locality:
    """What one locality probe found: ``leaks`` (i, m, p), agent i's command changed at period p (0-based)
    after agent m moved though m cannot reach i within (p + 1) rounds; ``pairs`` such (i, m, p) looked at;
    ``felt`` (N,) whether moving one of agent i's in-neighbours changed its first command; ``skipped`` why
    the probe could not judge (then nothing else is set)."""

    leaks: list[tuple[int, int, int]] = field(default_factory=list)
    pairs: int = 0
    felt: Array | None = None
    skipped: str | None = None


def locality(copies: Callable[[], Controller], cls: type[Declared], graph: Graph, rounds: int, meas: Measurement,
             leader: LeaderView, t: float, dt: float, name: str, nudge: float, periods: int = PROBE_PERIODS,
             shared: SharedState | None = None, movers: Sequence[int] | None = None) -> Locality:
    """Probe the locality of the controller ``copies()`` returns a fresh copy of (in the state to probe):
    each copy runs ``periods`` periods from time ``t`` on ``meas`` held fixed, one with nobody moved (twice:
    copies that disagree cannot be judged) and one per agent m of ``movers`` (default: every agent) with m's
    measurement moved by ``nudge``; ``shared``, the state the copies share, is put back after each.
    Exceptions from the controller propagate (as ``guarded`` names them)."""
    def run(m: Measurement) -> Array:
        network, controller = Network(graph, name=name), copies()
        try:
            return np.stack([period_of(controller, cls, graph, rounds, m, leader, t + p * dt, name, network).u_B
                             for p in range(periods)])
        finally:
            if shared is not None:
                shared.restore()

    base = run(meas)
    if not all(same_bits(a, b).all() for a, b in zip(base, run(meas), strict=True)):
        return Locality(skipped="two copies in the same state, given the same inputs, gave different commands (the "
                                "controller is not deterministic)")
    reach = [reachable(graph, (p + 1) * rounds) for p in range(periods)]
    hears = np.zeros((graph.n, graph.n), dtype=bool)
    hears[graph.dst, graph.src] = True
    leaks, felt, pairs = [], np.zeros(graph.n, dtype=bool), 0
    for m in range(graph.n) if movers is None else movers:
        got = run(moved(meas, m, nudge))
        for p in range(periods):
            changed = ~same_bits(got[p], base[p])
            far = ~reach[p][:, m]
            pairs += int(far.sum())
            leaks += [(int(i), m, p) for i in np.flatnonzero(changed & far)]
            if p == 0:
                felt |= changed & hears[:, m]
    return Locality(sorted(leaks, key=lambda k: (k[2], k[0], k[1])), pairs, felt)


def leak_text(found: Locality, rounds: int) -> str:
    """The first leak of a probe, in words, with how many more there were."""
    i, m, p = found.leaks[0]
    more = f" (and {len(found.leaks) - 1} more such case(s))" if len(found.leaks) > 1 else ""
    if p == 0:
        return (f"agent {i + 1}'s command changed when agent {m + 1} moved, though agent {m + 1} cannot reach agent "
                f"{i + 1} within {rounds} exchange round(s){more}")
    return (f"agent {i + 1}'s command changed {p} period(s) after agent {m + 1} moved, though agent {m + 1} cannot "
            f"reach agent {i + 1} within {(p + 1) * rounds} exchange rounds ({rounds} per period){more}")


def probe_instants(controls: int, seed: int, count: int = PROBE_INSTANTS) -> list[int]:
    """The control instants at which the loop probes a run of ``controls`` instants: the first, then one in
    each further 1/count of the run at a seeded random place (so that a law cannot time a change between
    evenly spaced probes)."""
    rng = np.random.default_rng([seed, 0x10CA1])
    ks = {0} | {int((j + rng.uniform()) * controls / count) for j in range(1, count)}
    return sorted(k for k in ks if 0 <= k < controls)


_DATA = (bool, int, float, complex, str, bytes, tuple, list, dict, set, np.ndarray, np.generic)
SHARED_MAX_BYTES = 16 * 2**20  # a larger module array (a policy's weights) is read, not written, by a law


class SharedState:
    """The data a controller's copies share with it: the attributes of its own classes (those outside this
    package) and the data of their modules (numbers, text, lists, dicts, sets, arrays), saved so that what
    the copies change there can be put back (in place for containers and arrays, so references to them stay
    good)."""

    def __init__(self, owners: list[Any]) -> None:
        self.saved: list[tuple[Any, set[str], dict[str, tuple[Any, Any]]]] = []
        for owner in owners:
            values = {}
            for k, v in vars(owner).items():
                if k.startswith("__") or not isinstance(v, _DATA) or getattr(v, "nbytes", 0) > SHARED_MAX_BYTES:
                    continue
                try:
                    values[k] = (v, copy.deepcopy(v))
                except Exception:
                    continue  # what cannot be copied cannot be put back: it is left as it is
            self.saved.append((owner, set(vars(owner)), values))

    @classmethod
    def of(cls, controller_class: type) -> SharedState:
        """The classes of ``controller_class``'s MRO defined outside this package, and their modules."""
        mine = [k for k in controller_class.__mro__ if k.__module__.split(".")[0] not in ("ppc_mj", "builtins", "abc")]
        modules = {k.__module__: sys.modules.get(k.__module__) for k in mine}
        return cls(mine + [m for m in modules.values() if m is not None])

    def restore(self) -> None:
        """Put back every saved value (and remove attributes added since)."""
        for owner, names, values in self.saved:
            for k in set(vars(owner)) - names:
                delattr(owner, k)
            for k, (original, saved) in values.items():
                if vars(owner).get(k) is not original:
                    setattr(owner, k, original)
                if isinstance(original, list):
                    original[:] = saved
                elif isinstance(original, dict | set):
                    original.clear()
                    original.update(saved)
                elif isinstance(original, np.ndarray) and original.flags.writeable and original.shape == saved.shape:
                    original[...] = saved


class LocalityProbe:
    """The loop's in-run locality probe of a vectorised user controller: at each of ``instants`` a copy of the
    controller is taken before the period (``snapshot``) and probed after it (``check``), never disturbing
    the run; a leak ends the run (ControllerError naming the agent pair)."""

    def __init__(self, graph: Graph, cls: type[Declared], rounds: int, dt: float, instants: list[int],
                 name: str, seed: int = 0) -> None:
        self.graph, self.cls, self.rounds, self.dt, self.name = graph, cls, rounds, dt, name
        self.instants = set(instants)
        # The agents moved at each instant: all of a small formation, else PROBE_MOVERS at a time in a seeded
        # order, so that the instants of a run move each agent in turn.
        self.order = np.random.default_rng([seed, 0x10CA2]).permutation(graph.n)
        self.times: list[float] = []
        self.not_probed: list[str] = []

    def snapshot(self, controller: Controller, k: int) -> Controller | None:
        """A copy of ``controller`` before period k when k is a probe instant (else None)."""
        if k not in self.instants:
            return None
        try:
            return copy.deepcopy(controller)
        except Exception as exc:
            self.instants = set()
            self.not_probed.append(f"the controller cannot be copied ({type(exc).__name__}: {exc})")
            return None

    def check(self, snap: Controller, meas: Measurement, leader: LeaderView, t: float) -> None:
        """Probe the copy taken before this period; raises ControllerError on a leak. What the copies write into
        their class's attributes and their module's data is put back afterwards, so the run goes on as if
        unprobed."""
        try:
            found = locality(lambda: copy.deepcopy(snap), self.cls, self.graph, self.rounds, meas, leader, t, self.dt,
                             self.name, PROBE_NUDGE, shared=SharedState.of(self.cls), movers=self.movers())
        except PPCError as exc:
            self.not_probed.append(f"t = {t:.6f} s: {exc}")
            return
        if found.skipped:
            self.not_probed.append(f"t = {t:.6f} s: {found.skipped}")
            return
        if found.leaks:
            raise ControllerError(f"controller.type '{self.name}': locality probe at t = {t:.6f} s: "
                                  f"{leak_text(found, self.rounds)}; a vectorised controller must compute agent i's "
                                  "command from agent i's own measurement and the inbox rows of the edges into i "
                                  "only (write the law as a ppc_mj.AgentController to have that by construction)")
        self.times.append(round(t, 9))

    def movers(self) -> list[int] | None:
        """The agents the next probe moves (None: every agent)."""
        n = self.graph.n
        if n <= PROBE_MOVERS:
            return None
        start = (len(self.times) + len(self.not_probed)) * PROBE_MOVERS
        return [int(self.order[(start + j) % n]) for j in range(PROBE_MOVERS)]

    def record(self) -> dict[str, Any]:
        """How locality was assured, for metrics.json."""
        out: dict[str, Any] = {"assured_by": "probed", "instants": len(self.times), "times_s": self.times,
                               "periods_per_probe": PROBE_PERIODS,
                               "agents_moved_per_probe": min(self.graph.n, PROBE_MOVERS)}
        if self.not_probed:
            out["not_probed"] = self.not_probed[:10]
        return out
