"""The closed loop: MuJoCo steps the agents (spacecraft, or kinematic chains) while the controller runs in its
control callback.

Per control period the blocks run in order: sensors -> (broadcast -> network) per exchange round ->
controller -> actuators -> effort figures (and the log row at log instants). A controller that offers
compiled kernels runs inside one compiled period (``loop.compiled``); any other runs through the
Python path below; both call the same block functions. MuJoCo is stepped in chunks of whole log periods
(both paths write the log rows at the log instants inside a chunk), as many as the log buffer has room for
and about CHUNK_WALL of wall time takes; after a chunk the log buffer is drained into the run's store and
sinks when it cannot take another row (or, when a file or viewer follows the run, FLUSH_PERIOD of wall
time has passed), so memory does not grow with the duration. The drains count in the loop's wall time. A run
that goes wrong ends with a status, never an exception.

A user's controller runs in its own process (``loop.sandbox``) unless the scenario says
``controller.isolation: none``; the package's own controllers run in this one. Every Python period times
the controller (``timing.ComputeTime``) and holds it to ``controller.deadline``; the compiled one times its
kernels.

The plant is the kind's (``physics.plant`` for spacecraft, ``physics.chains`` for chains); the blocks are the
same, in P: a chain's sensors are its joint encoders and rate sensors (``sensors.JointSensors``), the referee
judges its true joint state (``referee.judge_state``), its actuators are its joint motors. Chains run on the
Python path (the compiled period is a spacecraft's).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..controllers import (
    check_rounds,
    controller_class,
    controller_reference,
    controller_setup,
    declared,
    declared_rounds,
    granted_rounds,
    is_builtin,
    leader_sees,
    ran_with,
    reproducibility,
)
from ..controllers.agent import AgentController
from ..controllers.base import Controller, ControllerSetup, Declared, Inbox, LeaderView, Measurement, read_only
from ..errors import ControllerError, Diverged, EnvelopeBreach, interrupt_message
from ..maths.attitude import Array
from ..maths.envelope import Envelope
from ..maths.model import THETA_NAMES, inertia_from_theta
from ..physics.chains import ChainPlant
from ..physics.hardware import MU_EARTH, R_EARTH
from ..physics.plant import Plant, captured_warnings, control_callback
from ..scenario.build import Scenario, initial_envelope
from ..scenario.faults import Impairments
from ..scenario.sensors import SensorTables
from . import interrupts
from .actuators import HardwareBlocks, actuate_into, actuate_wheels_into, disturb_into
from .compiled import CompiledPeriod
from .layout import (
    BREACH,
    LOG_FULL,
    NONFINITE,
    RAISED,
    UNSCHEDULED,
    WARNED,
    clock,
    next_instant,
)
from .log import (
    EFFORT,
    Log,
    MemoryStore,
    SeriesStore,
    accumulate_into,
    reported_xi,
    scenario_layout,
    write_hardware_row_into,
    write_row_into,
)
from .navigation import Navigator
from .network import Network
from .probe import (
    LocalityProbe,
    build,
    command_torque,
    guarded,
    leader_view,
    no_leader_note,
    probe_instants,
    undeclared_message,
)
from .progress import Progress
from .referee import Referee, compare_reported, judge, judge_state, truth_row_into
from .sandbox import Isolated
from .sensors import JointSensors, Sensors
from .timing import ComputeTime

BUFFER_ROWS = 1024  # log rows held in memory between two drains (10 s of series at 100 Hz)
ROWS_PER_CHUNK = 1  # the fewest log rows a chunk holds (whole log periods: each starts at a log instant)
CHUNK_WALL = 0.05  # [s] of wall time a chunk aims at, so progress, Ctrl-C and followers' flushes stay prompt
FLUSH_PERIOD = 0.5  # [s] of wall time between two drains at most, so files and viewers follow the run


class SeriesSink(Protocol):
    """Anything that takes the drained blocks of series as the run goes (a recording, a live viewer)."""

    def append(self, block: dict[str, Array]) -> None: ...


@dataclass
class LoopState:
    """What the control callback reports back to the stepping loop."""

    halted: bool = False
    status: str = "completed"
    message: str = ""
    end_time: float | None = None


@dataclass
class RunResult:
    """A finished (or stopped) run: its status, series, loop figures and (from ``metrics``) its metrics."""

    status: str
    message: str
    series: Mapping[str, Array]  # arrays, or (a run streamed to a file) a mapping that reads them on access
    loop: dict[str, Any]  # running figures at the control rate, faults, warnings, steps, wall time
    metrics: dict[str, Any] = field(default_factory=dict)
    out_dir: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def hardware_blocks(plant: Plant | ChainPlant, scn: Scenario) -> HardwareBlocks:
    """The wheel and gravity-gradient blocks of a scenario's plant (the same for both loop paths; a chain has
    neither)."""
    if scn.is_chain:
        return HardwareBlocks.none(scn.n)
    return HardwareBlocks.of(plant, inertia_from_theta(scn.theta), scn.hardware.gravity_gradient)


class PythonPeriod:
    """One control period in Python around any ``Controller``, with the shared compiled blocks; ``name``
    is the controller as the user wrote it (controller.type, or the instance's module:Class). The exchange
    rounds and the leader mask are the loop's, fixed here from the class's declaration and the scenario."""

    def __init__(self, controller: Controller, scn: Scenario, referee: Referee, sees: Array, imp: Impairments,
                 plant: Plant, log: Log, name: str, tables: SensorTables | None = None,
                 probe: LocalityProbe | None = None) -> None:
        """``tables``: the sensors' tables of a scenario with navigation (None: the sensor block); ``probe``:
        the in-run locality probe of a vectorised user controller (an isolated controller's, in its process)."""
        self.c, self.scn, self.imp, self.plant, self.log, self.name = controller, scn, imp, plant, log, name
        self.cls, self.probe = declared_class(controller), probe
        self.clock = ComputeTime(scn.controller.deadline, name)
        self.rounds = declared_rounds(self.cls, name)
        n, p = scn.n, scn.p
        self.chain = scn.is_chain
        self.sensors = JointSensors(n) if self.chain else Sensors(scn.x_init)
        self.nav = None if tables is None else Navigator(tables, scn.x_init)
        self.network = Network(scn.graph, imp.delay_controls, name)
        self.referee = referee
        self.sees = np.array(sees, dtype=bool)
        self.sees_out = read_only(self.sees)  # what the controller is handed; the loop reads its own
        self.access = scn.controller.leader_access
        self.acc, self.u_prev = np.zeros(len(EFFORT)), np.zeros((n, p))
        self.diag = np.full((n, sum(log.diagnostics.values())), np.nan)
        self.xi_columns = reported_xi(log.diagnostics)
        self.truth = np.zeros((n, 3 * p))
        self.count = 0
        self.k0, self.lead, self.row = 0, np.zeros((0, 3 * p)), np.zeros(3 * p)
        self.ones = np.ones(n)
        self.hw = hardware_blocks(plant, scn)

    def load_chunk(self, k0: int, leader: Array) -> None:
        """The chunk's leader table (C, 3 P): x0, x0_dot, x0_ddot at its control instants k0..k0+C-1."""
        self.k0, self.lead = k0, leader

    def step(self, k: int, t: float, log_now: bool) -> None:
        """One period; raises EnvelopeBreach, Diverged or ControllerError for the loop to end the run."""
        snap = None if self.probe is None else self.probe.snapshot(self.c, k)  # the state before this period
        meas, inbox, leader = self.sense(k, t)
        u_B = self._checked(self.call("command", self.c.command, t, t, meas, inbox, leader), t)
        self.clock.close(t, counted=snap is None)  # a probe's instant is left out of the compute-time figures
        self.actuate(k, t, u_B, log_now)
        if snap is not None:
            self.probe.check(snap, meas, leader, t)

    def call(self, phase: str, method: Callable[..., Any], t: float, *args: Any) -> Any:
        """``method(*args)`` of the controller, guarded, its time added to the period's (the controller's own,
        measured in its process, for an isolated one)."""
        start = time.perf_counter()
        out = guarded(phase, self.cls, method, *args, name=self.name, t=t)
        self.clock.spent += self.c.spent if isinstance(self.c, Isolated) else time.perf_counter() - start
        return out

    def sense(self, k: int, t: float) -> tuple[Measurement, Inbox, LeaderView]:
        """The first half of a period: the disturbance block, the sensors, the referee's judgement of the
        instant before the controller acts, and every exchange round through the network; returns what the
        controller's ``command`` receives."""
        imp, plant, hw = self.imp, self.plant, self.hw
        active, j = imp.active, k - self.k0
        row = self.row = self.lead[j]
        if hw.gravity:
            disturb_into(plant.quat, hw.J, t, hw.altitude_km, MU_EARTH, R_EARTH, hw.bus_ids, hw.tau_B, hw.tau_W,
                         plant.data.xfrc_applied)
        if self.chain:
            meas = self.sensors.read(plant.x, plant.x_dot, *((imp.att_noise[j], imp.rate_noise[j]) if active else ()))
            judge_state(self.referee.R, plant.x, plant.x_dot, row, t)  # the truth, before the controller acts
        else:
            if self.nav is not None:
                meas = self.nav.read(k, j, plant.quat, plant.omega)
            elif active:
                meas = self.sensors.read(plant.quat, plant.omega, imp.att_noise[j], imp.rate_noise[j])
            else:
                meas = self.sensors.read(plant.quat, plant.omega)
            # The referee sees the instant before the controller acts.
            judge(self.referee.R, plant.quat, plant.omega, self.sensors.x, self.sensors.x_dot, row, t)
        leader = leader_view(self.sees, row, self.sees_out)
        weight = imp.edge_weight[j] if active else None
        inbox = Inbox(read_only(self.network.ones if weight is None else weight))
        for r in range(self.rounds):
            sent = self.call(f"broadcast round {r}", self.c.broadcast, t, r, t, meas, inbox, leader)
            inbox = self.network.exchange(r, sent, weight, inbox)
        return meas, inbox, leader

    def actuate(self, k: int, t: float, u_B: Array, log_now: bool) -> None:
        """The second half of a period: the command u_B (N, P: a spacecraft's body torques, a chain's joint
        torques) through the actuator blocks, the effort figures and (``log_now``) the log row; raises Diverged
        for a torque that is not finite."""
        imp, plant, hw = self.imp, self.plant, self.hw
        active, j = imp.active, k - self.k0
        self.u_B = u_B
        compare_reported(self.referee.R, self.diag[:, self.xi_columns])
        alive = imp.alive[j] if active else self.ones
        if hw.wheels:
            ok = actuate_wheels_into(u_B, alive, active, plant.wheel_speed, hw.table, hw.limits, hw.body,
                                     plant.wheel_torque, hw.saturated_torque, hw.saturated_speed, hw.lost,
                                     hw.saturated_periods)
        else:
            ok = actuate_into(u_B, alive, active, plant.torque)
        if not ok:
            raise Diverged(nonfinite_message(u_B, t, self.name, self.sees, self.access,
                                             self.network.nonfinite_senders(),
                                             self.scn.kind.coordinate_names if self.chain else None))
        accumulate_into(self.acc, u_B, self.u_prev, self.scn.control_period, self.count == 0)
        self.count += 1
        if log_now:
            if self.log.rows >= self.log.capacity:
                raise IndexError(f"log buffer full at t = {t:.6f} s (it is drained before every chunk)")
            truth_row_into(self.referee.R, self.truth)
            p = self.scn.p
            position, rate = (plant.x, plant.x_dot) if self.chain else (plant.quat, plant.omega)
            write_row_into(self.log.rows, t, self.row[0:p], position, rate, self.truth, self.diag, u_B,
                           *self.log.arrays())
            if self.log.has_hardware:
                write_hardware_row_into(self.log.rows, plant.wheel_speed, plant.wheel_torque, plant.panel_deflection,
                                        plant.angular_momentum, *self.log.hardware_arrays())
            if self.nav is not None:
                self.log.navigation[self.log.rows] = self.nav.row
            self.log.rows += 1

    def _checked(self, cmd: Any, t: float) -> Array:
        """The command as (N, P) floats (a spacecraft's body torque, a chain's joint torques) and its diagnostics
        into the log row; a controller that returns anything else ends the run with a message naming the
        controller."""
        n, name, layout = self.scn.n, self.name, self.log.diagnostics
        u_B = command_torque(cmd, n, name, self.scn.kind.name, self.scn.p, self.scn.kind.coordinate_names)
        undeclared = sorted(set(cmd.diagnostics) - set(layout))
        if undeclared:
            raise ControllerError(undeclared_message(name, undeclared))
        col = 0
        for key, width in layout.items():
            value = cmd.diagnostics.get(key)
            if value is None:
                self.diag[:, col:col + width] = np.nan
            else:
                value = np.asarray(value, dtype=float)
                if value.size != n * width:
                    raise ControllerError(f"controller.type '{name}': diagnostic '{key}' has shape "
                                          f"{list(value.shape)}, expected [{n}, {width}] ({width} per agent)")
                self.diag[:, col:col + width] = value.reshape(n, width)
            col += width
        return u_B


def nonfinite_message(u_B: Array, t: float, name: str, sees: Array | None = None, access: str = "graph",
                      senders: Sequence[tuple[int, str]] = (), coordinates: Sequence[str] | None = None) -> str:
    """Which agent and axis (a chain's joint, named by ``coordinates``) of a commanded torque are not finite, and
    where that came from: the agents whose broadcast this period was not finite (``senders``: agent, what), or,
    for agents without leader access (``sees``), that their leader rows are NaN."""
    bad = np.argwhere(~np.isfinite(u_B))
    i, c = (int(v) for v in bad[0]) if len(bad) else (0, 0)
    where = coordinates[c] if coordinates else f"axis {'xyz'[c]}"
    text = (f"non-finite torque at t = {t:.6f} s: agent {i + 1} {where} is {u_B[i, c]} "
            f"(controller.type '{name}')")
    if senders:
        who = ", ".join(str(a + 1) for a, _ in senders)
        return (f"{text}; the period's first non-finite values were broadcast by agent(s) {who} (agent "
                f"{senders[0][0] + 1}'s {senders[0][1]})")
    if sees is not None and len(bad):
        return text + no_leader_note(sees, np.unique(bad[:, 0]), access)
    return text


def loop_parts(scn: Scenario, hardware: bool = True) -> tuple[Plant | ChainPlant, Envelope, Array]:
    """The plant on the scenario's initial state (``hardware``: with its wheels, panels and torque limit,
    else the rigid body; a chain's with its motors' torque limit, else without), the initial envelope and who
    the scenario grants the leader: the testbed's own, built before any user code runs."""
    if scn.is_chain:
        kind = scn.kind
        theta = None if np.array_equal(scn.theta, kind.theta_true) else scn.theta  # the MJCF's own, as it is
        plant = ChainPlant.build(kind, scn.n, timestep=scn.timestep, integrator=scn.integrator, spacing=kind.spacing,
                                 theta=theta, torque_limit=scn.faults.torque_limit if hardware else None)
        plant.set_state(scn.x_init, scn.x_dot_init)
        return plant, initial_envelope(scn), leader_sees(scn)
    parts = dict(torque_limit=scn.faults.torque_limit, wheels=scn.hardware.wheels, panels=scn.hardware.panels,
                 momentum=scn.hardware.momentum_width > 0) if hardware else {}
    plant = Plant.build(scn.n, scn.theta, scn.mass, timestep=scn.timestep, integrator=scn.integrator, **parts)
    plant.set_attitude(scn.x_init, scn.omega_init)
    return plant, initial_envelope(scn), leader_sees(scn)


def controller_for(scn: Scenario, controller: Controller | None, envelope: Envelope, name: str,
                   probe: LocalityProbe | None = None) -> Controller:
    """The object the loop talks to, built (unless given, then reset) where it runs: a user's in its own
    process, behind an ``Isolated`` to close after the run (unless controller.isolation: none; ``probe``, the
    locality probe of a vectorised one, then runs there too), a built-in here. An exception from its
    constructor or reset() is a ControllerError naming the user's file and line."""
    cls, setup = controller_of(scn, controller, envelope)
    if isolated(scn, cls):
        return Isolated(cls, setup, scn.graph, name, controller, scn.controller.deadline, probe, scn.kind.name, scn.p)
    if controller is None:
        return build(cls, setup, name)
    guarded("reset()", cls, controller.reset, name=name)  # an instance runs from the state it was built with
    return controller


def controller_of(scn: Scenario, controller: Controller | None,
                  envelope: Envelope | None = None) -> tuple[type[Declared], ControllerSetup]:
    """The class and the setup of a run's controller: the scenario's (built from its own copy of the setup),
    or the instance's own."""
    if controller is None:
        return controller_class(scn.controller), controller_setup(scn, envelope)
    return declared(controller), controller.setup


def isolated(scn: Scenario, cls: type[Declared]) -> bool:
    """Whether the controller runs in its own process: a user's, unless controller.isolation: none."""
    return scn.controller.isolation == "process" and not is_builtin(cls)


def declared_class(controller: Controller) -> type[Declared]:
    """The class whose declarations the loop reads for ``controller`` (``controllers.declared``; behind an
    ``Isolated``, the class it runs)."""
    return controller.cls if isinstance(controller, Isolated) else declared(controller)


def closing(controller: Controller) -> Any:
    """A context that ends an isolated controller's process however the block ends."""
    return contextlib.closing(controller) if isinstance(controller, Isolated) else contextlib.nullcontext()


def first_period(scn: Scenario) -> Array:
    """The command (N, P) of the scenario's controller's first control period, at t = 0 on the initial state,
    through the Python loop path with a fresh rigid plant (nothing stepped; the hardware does not change
    what the controller measures at t = 0). Raises what the run would end with (ControllerError naming
    the user's file and line, EnvelopeBreach, Diverged)."""
    plant, envelope, sees = loop_parts(scn, hardware=False)
    imp = Impairments(scn.faults, scn.graph, scn.n, scn.control_period, scn.seed, p=scn.p)
    imp.chunk(np.zeros(1))
    tables = sensor_tables(scn)
    if tables is not None:
        tables.chunk(np.zeros(1))
    cls = controller_class(scn.controller)
    log = Log.allocate(1, scn.n, diagnostics=scenario_layout(scn, cls), navigation=tables is not None, p=scn.p,
                       chain=scn.is_chain)
    referee = Referee(scn.graph, envelope, scn.x_init, imp.measured or tables is not None)
    with interrupts.watched():
        ctrl = controller_for(scn, None, envelope, scn.controller.type)  # user code runs from here on
        with closing(ctrl):
            path = PythonPeriod(ctrl, scn, referee, sees, imp, plant, log, scn.controller.type, tables)
            path.load_chunk(0, leader_table(scn, np.zeros(1)))
            path.step(0, 0.0, False)
            return path.u_B


def runs_compiled(scn: Scenario, cls: type[Declared]) -> bool:
    """Whether the controller runs in the native control period: a vectorised class that offers compiled
    kernels (``kernels()``), in the testbed's process (in its own, a controller runs its Python methods), for
    spacecraft (the compiled period is theirs: on chains such a class runs its Python methods)."""
    return (hasattr(cls, "kernels") and not issubclass(cls, AgentController) and not isolated(scn, cls)
            and not scn.is_chain)


def sensor_tables(scn: Scenario, block: int | None = None) -> SensorTables | None:
    """The sensors' random tables of a scenario with navigation (None without), drawn ``block`` control
    instants at a time."""
    return None if scn.navigation is None else SensorTables(scn.navigation, scn.n, scn.seed, block)


def locality_record(cls: type, compiled: bool) -> dict[str, Any] | None:
    """How a run's controller is known to be local, for metrics.json (None: a vectorised user controller,
    which the loop probes during the run)."""
    if is_builtin(cls):
        return {"assured_by": "built-in", "how": "tested: tests/test_contract.py runs the contract checks, "
                "locality included, on every registered controller type"}
    if isinstance(cls, type) and issubclass(cls, AgentController):
        return {"assured_by": "construction", "how": "ppc_mj.AgentController: each agent's law is called with "
                "that agent's own measurement, inbox rows and leader view only"}
    if compiled:
        return {"assured_by": "not probed", "how": "a user class with compiled kernels runs in the native "
                "control period, which the probe does not reach; run ppc-mj check-controller on it"}
    return None


def decision_period(scn: Scenario, controller: Controller, name: str) -> float:
    """How long ``controller`` holds a command [s]: a learned policy's hold (its ``decision_period``, as
    ``envs.PolicyController`` declares it), else one control period. A ControllerError when the scenario's
    controller.decision_period says otherwise."""
    held = float(getattr(controller, "decision_period", scn.control_period))
    wanted = scn.controller.decision_period
    if wanted is not None and abs(wanted - held) > 1e-9 * held:
        does = (f"holds each torque {held:g} s" if hasattr(controller, "decision_period") else
                f"acts every control period ({held:g} s); the key sets a learned policy's hold")
        raise ControllerError(f"controller.decision_period: {wanted:g} s, but controller.type '{name}' {does}: "
                              f"set controller.decision_period: {held:g} or remove it")
    return held


def run_name(scn: Scenario, controller: Controller | None) -> str:
    """The controller of a run as the user named it: controller.type, or an instance's reference."""
    return scn.controller.type if controller is None else controller_reference(declared(controller))[0]


def leader_table(scn: Scenario, tk: Array) -> Array:
    """The leader's x0, x0_dot, x0_ddot at the control instants ``tk`` as rows of 3 P."""
    return np.concatenate(scn.leader.evaluate(tk), axis=1)


def log_rows(scn: Scenario) -> int:
    """The rows a whole run logs: the first instant and every log period after it."""
    return (scn.steps - 1) // scn.steps_per_log + 1


def run(scn: Scenario, controller: Controller | None = None, quiet: bool = True,
        on_sample: Callable[[Log, int], None] | None = None, store: SeriesStore | None = None,
        sinks: Sequence[SeriesSink] = (), buffer_rows: int = BUFFER_ROWS,
        flush_period: float = FLUSH_PERIOD) -> RunResult:
    """Run a scenario's closed loop with its controller (or the instance given); never raises for a run
    that goes wrong (the status says so). The series go, block by block, to ``store`` (default: memory)
    and to each of ``sinks``; ``on_sample(log, rows)`` sees the buffer after every log period (chunks are then
one log period each), before a drain.
    A store or sink that fails ends the run with status "error", the rows it took before kept. A user's
    controller runs in its own process (an instance given is copied there, reset: the one given is not
    advanced); its failures there, an exit or a crash, end the run with status "error"."""
    if buffer_rows < ROWS_PER_CHUNK:
        raise ValueError(f"buffer_rows must be at least {ROWS_PER_CHUNK} (one chunk's log rows), not {buffer_rows}")
    name = run_name(scn, controller)
    cls = controller_class(scn.controller) if controller is None else declared(controller)
    rounds = check_rounds(cls, dataclasses.replace(scn.controller, type=name))  # refused before anything runs
    record = reproducibility(cls, controller)
    if controller is None:  # the scenario's own name for it
        record["reference"] = name
    with interrupts.watched(), contextlib.ExitStack() as owned:
        return _loop(scn, controller, quiet, on_sample, store, sinks, buffer_rows, flush_period, name, cls, rounds,
                     record, owned)


def _loop(scn: Scenario, controller: Controller | None, quiet: bool, on_sample: Callable[[Log, int], None] | None,
          store: SeriesStore | None, sinks: Sequence[SeriesSink], buffer_rows: int, flush_period: float, name: str,
          cls: type[Declared], rounds: int, record: dict[str, Any], owned: contextlib.ExitStack) -> RunResult:
    """The stepping loop of ``run``, its checks passed: ``record`` is the controller's reproducibility
    (``controllers.reproducibility``), and ``owned`` ends the controller's process with the run."""
    # The truth, the referee's yardstick, the faults and the records: the testbed's own, before any user code.
    plant, envelope, sees = loop_parts(scn)
    layout = scenario_layout(scn, cls, f"controller.type '{name}'")
    spc, spl = scn.steps_per_control, scn.steps_per_log
    control_per_log = spl // spc
    steps = scn.steps
    tables = sensor_tables(scn, block=control_per_log)
    log = Log.allocate(min(log_rows(scn), buffer_rows), scn.n, plant.n_wheels, plant.n_panels, layout,
                       plant.angular_momentum.shape[1], navigation=tables is not None, p=scn.p, chain=scn.is_chain)
    follow = store is not None or bool(sinks)  # a file or a viewer follows the run: drain on wall time too
    store = MemoryStore() if store is None else store
    state = LoopState()
    dt_c = scn.control_period
    imp = Impairments(scn.faults, scn.graph, scn.n, dt_c, scn.seed, block=control_per_log, p=scn.p)
    referee = Referee(scn.graph, envelope, scn.x_init, sense=imp.measured or tables is not None)
    schedule = clock(dt_c, scn.timestep)
    compiled = runs_compiled(scn, cls)
    probe, locality = None, locality_record(cls, compiled)
    if locality is None:  # a vectorised user controller: probed during the run (in its process, if it has one)
        probe = LocalityProbe(scn.graph, cls, rounds, dt_c, probe_instants(-(-steps // spc), scn.seed), name, scn.seed)
    controller = controller_for(scn, controller, envelope, name, probe)  # user code runs from here on
    owned.enter_context(closing(controller))
    apart = isinstance(controller, Isolated)
    if apart:
        probe = controller.probe  # the probe's verdicts, from the controller's process
    decision = decision_period(scn, controller, name)

    def callback(_m: Any, d: Any) -> None:
        k = -1 if state.halted else next_instant(schedule, d.time)
        if k < 0:
            return  # a RK4 trial stage or a held sample: the torque stays as it is
        t = k * dt_c
        try:
            path.step(k, t, k % control_per_log == 0)
        except EnvelopeBreach as exc:
            _halt(state, "breach", str(exc), exc.t)
        except Diverged as exc:
            _halt(state, "diverged", str(exc), t)
        except ControllerError as exc:
            _halt(state, "error", str(exc), t)
        except KeyboardInterrupt as exc:
            _halt(state, "interrupted", interrupt_message(exc), t)
        except Exception as exc:
            _halt(state, "error", f"{type(exc).__name__}: {exc}", t)
        if state.halted:
            plant.data.ctrl[:] = 0.0  # bus motors or wheel motors

    if compiled:  # the native callback, no Python per call
        path: Any = CompiledPeriod(controller, plant, scn.graph, scn.x_init, sees, dt_c, imp, log, control_per_log,
                                   referee, hardware_blocks(plant, scn), tables)
        installed = path.installed()
    else:
        path = PythonPeriod(controller, scn, referee, sees, imp, plant, log, name, tables, probe)
        installed = control_callback(callback)
    progress = Progress(scn.duration, quiet)
    targets: list[Any] = [store, *sinks]

    def drain() -> None:
        """The buffered rows to the store and sinks; the buffer is then empty for both paths."""
        block = log.drain(scn.x_init)
        t_end = block["t"][-1] if len(block["t"]) else done * scn.timestep
        for target in list(targets):
            for _ in range(2):  # Ctrl-C while writing: the block is written again (the file's rows are rewritten)
                try:
                    target.append(block)
                    break
                except KeyboardInterrupt as exc:
                    _halt(state, "interrupted", interrupt_message(exc), t_end)
                except Exception as exc:  # a full disk, a lost file: end the run, keep what was written
                    targets.remove(target)
                    _halt(state, "error", f"{type(target).__name__}: writing the series failed "
                          f"({type(exc).__name__}: {exc})", t_end)
                    break
        if isinstance(path, CompiledPeriod):
            path.drained()

    wall0 = last_drain = time.perf_counter()
    done, rows = 0, ROWS_PER_CHUNK
    def warned(text: str) -> None:
        """MuJoCo warns from inside mj_step (a bad control, an acceleration it then resets the state for):
        the run ends at that instant, before the callback logs another row."""
        _halt(state, "diverged", f"MuJoCo: {text}", float(plant.data.time))
        if isinstance(path, CompiledPeriod):
            path.halt(WARNED, float(plant.data.time))

    with installed, captured_warnings(warned) as mujoco_warnings:
        try:
            while done < steps and not state.halted:
                # Whole log periods, as many as the buffer has room for and CHUNK_WALL allows (one when
                # on_sample inspects every row): Python runs once a chunk, not once a log period.
                rows = ROWS_PER_CHUNK if on_sample is not None else max(ROWS_PER_CHUNK, min(rows,
                                                                                        log.capacity - log.rows))
                chunk = min(rows * spl, steps - done)
                chunk_start = time.perf_counter()
                k0 = done // spc
                tk = (k0 + np.arange((chunk + spc - 1) // spc)) * dt_c
                imp.chunk(tk)  # before load_chunk: the compiled path copies these tables
                if tables is not None:
                    tables.chunk(tk)
                path.load_chunk(k0, leader_table(scn, tk))
                plant.step(chunk)
                done += chunk
                if isinstance(path, CompiledPeriod):
                    _native_halt(state, controller, path, name, scn.controller.leader_access, *path.sync())
                if not state.halted and not np.all(np.isfinite(plant.data.qvel)):
                    _halt(state, "diverged", "non-finite state", done * scn.timestep)
                if on_sample is not None:
                    on_sample(log, log.rows)
                now = time.perf_counter()
                rows = max(ROWS_PER_CHUNK, min(2 * rows, int(rows * CHUNK_WALL / max(now - chunk_start, 1e-9))))
                full = log.rows + ROWS_PER_CHUNK > log.capacity
                if full or (follow and log.rows and now - last_drain >= flush_period):
                    drain()
                    last_drain = now
                progress(done * scn.timestep)
        except KeyboardInterrupt as exc:
            _halt(state, "interrupted", interrupt_message(exc), done * scn.timestep)
        finally:
            if isinstance(path, CompiledPeriod):
                path.sync()
            drain()  # the last rows, also after a halt or an unexpected exception
    wall = time.perf_counter() - wall0
    progress(done * scn.timestep, final=True)
    if state.end_time is None:
        state.end_time = done * scn.timestep
    if isinstance(path, CompiledPeriod):
        figures, saturated, compute = path.effort(), path.saturated_periods(), path.compute_time()
    else:
        figures, saturated = dict(zip(EFFORT, (float(v) for v in path.acc), strict=True)), path.hw.saturated_periods
        compute = path.clock.figures()
    judged = referee.figures()
    figures.update(max_abs_xi=judged["max_abs_xi"], max_xi_disagreement=judged["max_xi_disagreement"])
    # c_i of eq. (5): agent i's target attitude is x0 - c_i.
    series = store.finish(run_constants(scn))
    loop = {"figures": figures, "first_outside": judged["first_outside"], "steps": done, "wall_time_s": wall,
            "end_time": state.end_time, "controller": record["reference"], "reproducible": record["reproducible"],
            "reproducible_reason": record["reason"], "controller_source": record["source"],
            "ran_with": ran_with(cls, controller.setup), "controller_time": compute,
            "isolation": "process" if apart else "none", "worker_start_s": controller.start_s if apart else None,
            "deadline": scn.controller.deadline,
            "backend": cls.backend, "leader_access": scn.controller.leader_access,
            "leader_agents": [int(i) + 1 for i in np.flatnonzero(sees)], "exchange_rounds": rounds,
            "exchange_rounds_granted": granted_rounds(scn.controller, cls),
            "locality": locality if probe is None else probe.record(),
            "decision_period": decision,
            "faults": imp.report(), "mujoco_warnings": mujoco_warnings[:10]}
    if plant.wheels is not None:  # control periods in which a wheel was at a limit / the torque off its command
        loop["wheel_saturation_s"] = {"torque": float(saturated[0]) * dt_c, "speed": float(saturated[1]) * dt_c,
                                      "direction": float(saturated[2]) * dt_c}
    # After a halt the rest of the chunk is stepped unpowered; warnings from it are kept, not shown.
    return RunResult(state.status, state.message, series, loop)


def run_constants(scn: Scenario) -> dict[str, Array]:
    """The series of a run without a row axis: the true parameters and their names, the formation offsets c_i of
    eq. (5) (agent i's target is x0 - c_i) and, for a chain, the names of its coordinates (its joints)."""
    out = {"theta": scn.theta.copy(), "theta_names": np.array(scn.kind.theta_names if scn.is_chain else THETA_NAMES),
           "formation": scn.graph.formation_offsets()}
    if scn.is_chain:
        out["coordinate_names"] = np.array(scn.kind.joint_names)
    return out


def _native_halt(state: LoopState, controller: Any, path: CompiledPeriod, name: str, access: str, code: int,
                 t: float) -> None:
    """The status of a halt the native callback recorded (code OK: none); ``access`` is the scenario's
    controller.leader_access."""
    if code == BREACH:
        exc = controller.breach(t)
        _halt(state, "breach", str(exc), exc.t)
    elif code == NONFINITE:
        _halt(state, "diverged", nonfinite_message(path.commanded(), t, name, path.sees(), access,
                                                   path.nonfinite_senders()), t)
    elif code == LOG_FULL:
        _halt(state, "error", f"log buffer full at t = {t:.6f} s (it is drained before every chunk)", t)
    elif code == UNSCHEDULED:
        _halt(state, "error", f"control instant t = {t:.6f} s fell outside the chunk it was scheduled in", t)
    elif code == RAISED:
        _halt(state, "error", f"controller.type '{name}': the compiled control period raised an exception at "
              f"t = {t:.6f} s (numba printed it above); run the controller's Python path to see it in full", t)


def _halt(state: LoopState, status: str, message: str, t: float) -> None:
    if not state.halted:
        state.halted, state.status, state.message, state.end_time = True, status, message, t
