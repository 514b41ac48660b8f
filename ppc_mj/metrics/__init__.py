"""Every figure a run reports, defined once: name, unit, the rate it is computed at, and the function.
``metrics.json``, ``compare``, ``sweep`` and the recording's metrics table read this registry; a new
figure is one decorated function here."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..loop.runner import RunResult
from ..maths.attitude import Array
from ..maths.feasibility import Feasibility
from ..physics.hardware import total_momentum_body
from ..provenance import provenance
from ..registry import Registry
from ..scenario.build import Scenario

TRANSIENT = 25.0  # [s] "the errors should approach a small neighbourhood of the origin within 25 s"
ESTIMATE_TOL = 0.05  # estimate convergence: within 5 % of the true value
BLOCK_ROWS = 1 << 13  # rows of a series read at a time: a series streamed to a file is never read whole


def row_blocks(series: Mapping[str, Array], key: str) -> Iterator[Array]:
    """Series ``key`` in blocks of BLOCK_ROWS rows (read from the file one at a time when it offers
    ``rows(key, a, b)``, as a streamed run's series does)."""
    read = getattr(series, "rows", None)
    for a in range(0, series_rows(series), BLOCK_ROWS):
        yield read(key, a, a + BLOCK_ROWS) if read is not None else series[key][a:a + BLOCK_ROWS]


def series_rows(series: Mapping[str, Array]) -> int:
    """How many rows a run's series hold (a streamed run's file says so without reading ``t``)."""
    length = getattr(series, "length", None)
    return len(series["t"]) if length is None else length


def last_row(series: Mapping[str, Array], key: str, row: int) -> Array:
    """Row ``row`` of series ``key`` (read alone from a streamed run's file)."""
    read = getattr(series, "rows", None)
    return read(key, row, row + 1)[0] if read is not None else series[key][row]


@dataclass(frozen=True)
class Run:
    """What a figure is computed from."""

    scn: Scenario
    result: RunResult
    feasibility: Feasibility

    @property
    def s(self) -> dict[str, Array]:
        return self.result.series

    @property
    def rows(self) -> int:
        return series_rows(self.result.series)


@dataclass(frozen=True)
class Metric:
    """One reported figure."""

    name: str
    unit: str
    rate: str  # "control" (every control instant), "log" (logged samples) or "run"
    definition: str
    fn: Callable[[Run], Any]


METRICS: Registry[Metric] = Registry("metric")


def metric(name: str, unit: str, rate: str, definition: str) -> Callable[[Callable[[Run], Any]], Callable[[Run], Any]]:
    """Declare the decorated function as the figure ``name``."""
    def wrap(fn: Callable[[Run], Any]) -> Callable[[Run], Any]:
        METRICS.add(name, Metric(name, unit, rate, definition, fn))
        return fn
    return wrap


def settle_time(t: Array, inside: Array) -> float | None:
    """First sample time from which ``inside`` holds at every later sample (None if not at the end)."""
    if not len(t) or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(t[outside[-1] + 1]) if len(outside) else float(t[0])


def estimate_convergence_time(t: Array, theta_hat: Array, theta: Array, tol: float = ESTIMATE_TOL,
                              elementwise: bool = False) -> float | None:
    """First time after which every agent's estimate stays within ``tol`` of the true value:
    ||theta_hat_i - theta|| <= tol ||theta|| (or, elementwise, |theta_hat_ij - theta_j| <= tol |theta_j|)."""
    return settle_time(t, _estimate_inside(theta_hat, theta, tol, elementwise))


def _estimate_inside(theta_hat: Array, theta: Array, tol: float, elementwise: bool) -> Array:
    """Per row of theta_hat (rows, N, 6): whether every agent's estimate is within ``tol`` of theta."""
    if elementwise:
        return np.all(np.abs(theta_hat - theta) <= tol * np.abs(theta), axis=(1, 2))
    return np.all(np.linalg.norm(theta_hat - theta, axis=-1) <= tol * np.linalg.norm(theta), axis=1)


def _per_row(r: Run, key: str, fn: Callable[[Array], Array]) -> Array:
    """fn of every block of rows of series ``key``, joined: one value per row."""
    parts = [fn(block) for block in row_blocks(r.s, key)]
    return np.concatenate(parts) if parts else np.zeros(0)


def _max_per_row(r: Run, key: str, fn: Callable[[Array], Array]) -> float | None:
    """The largest of ``fn`` per row of series ``key`` (None for a run with no rows)."""
    return float(np.max(_per_row(r, key, fn))) if r.rows else None


def _fig(r: Run, key: str) -> float:
    return r.result.loop["figures"][key]


def _last_estimate(r: Run) -> Array | None:
    """The last logged estimates (None for a controller that reports none)."""
    last = last_row(r.s, "theta_hat", r.rows - 1) if r.rows else r.scn.controller.theta_hat0
    return None if np.all(np.isnan(last)) else last


# --- the run and its set-up ---------------------------------------------------------------------------
for _name, _fn in (("scenario", lambda r: r.scn.name), ("controller", lambda r: r.result.loop["controller"]),
                   ("reproducible", lambda r: r.result.loop["reproducible"]),
                   ("reproducible_reason", lambda r: r.result.loop["reproducible_reason"]),
                   ("backend", lambda r: r.result.loop["backend"]), ("n_agents", lambda r: r.scn.n),
                   ("leader_access", lambda r: r.result.loop["leader_access"]),
                   ("leader_agents", lambda r: r.result.loop["leader_agents"]),
                   ("exchange_rounds", lambda r: r.result.loop["exchange_rounds"]),
                   ("exchange_rounds_granted", lambda r: r.result.loop["exchange_rounds_granted"]),
                   ("duration", lambda r: r.scn.duration), ("steps", lambda r: r.result.loop["steps"]),
                   ("wall_time_s", lambda r: r.result.loop["wall_time_s"])):
    METRICS.add(_name, Metric(_name, "", "run", _name.replace("_", " "), _fn))


@metric("locality", "", "run", "how the controller's locality was assured: 'built-in' (a registered type, tested), "
        "'construction' (a ppc_mj.AgentController), 'probed' (a vectorised user controller, at the instants "
        "listed) or 'not probed' (with why)")
def _locality(r: Run) -> dict:
    return r.result.loop["locality"]


@metric("decision_period", "s", "run", "how long the controller holds each command: a learned policy's "
        "controller.decision_period, else the control period")
def _decision_period(r: Run) -> float:
    return r.result.loop["decision_period"]


@metric("isolation", "", "run", "where the controller ran: 'process', its own (a user's, by default), or 'none', the "
        "testbed's (a built-in, or controller.isolation: none)")
def _isolation(r: Run) -> str:
    return r.result.loop["isolation"]


@metric("worker_start_s", "s", "run", "wall time from starting the controller's process to its controller built "
        "(None in the testbed's process)")
def _worker_start(r: Run) -> float | None:
    return r.result.loop["worker_start_s"]


@metric("deadline", "s", "run", "controller.deadline: the wall time a control period's controller calls may take")
def _deadline(r: Run) -> float | None:
    return r.result.loop["deadline"]


@metric("controller_time", "s", "control", "the controller's compute time per control period: mean_s, p99_s and "
        "max_s over the periods after the first, periods, and first_s, the first period's (where it warms up); its "
        "broadcasts and command, wall time in its own process, or on the compiled path its two kernels, in cycles "
        "of the processor's time-stamp counter at the rate measured over the run")
def _controller_time(r: Run) -> dict | None:
    return r.result.loop["controller_time"]


@metric("real_time_factor", "", "run", "simulated time / wall time of the stepping loop")
def _rtf(r: Run) -> float | None:
    wall = r.result.loop["wall_time_s"]
    return r.result.loop["steps"] * r.scn.timestep / wall if wall > 0 else None


@metric("status", "", "run", "completed, breach (the controller's own barrier became undefined: PPC), diverged, "
        "error or interrupted")
def _status(r: Run) -> str:
    return r.result.status


@metric("message", "", "run", "why a run ended early")
def _message(r: Run) -> str:
    return r.result.message


@metric("end_time", "s", "run", "simulated time at which the run ended")
def _end(r: Run) -> float | None:
    return r.result.loop["end_time"]


# --- the envelope, judged by the referee on the true state (loop.referee) ----------------------------
@metric("envelope_violated", "", "control", "some true |e_ij| >= rho_ij at a control instant")
def _violated(r: Run) -> bool:
    return r.result.loop["first_outside"] is not None


@metric("first_violation_time", "s", "control", "first control instant with some true |e_ij| >= rho_ij")
def _first(r: Run) -> float | None:
    return r.result.loop["first_outside"]


@metric("max_abs_xi", "", "control", "max over the run, agents and axes of the true |e_ij| / rho_ij")
def _max_xi(r: Run) -> float:
    return _fig(r, "max_abs_xi")


@metric("max_xi_disagreement", "", "control",
        "max over the run, agents and axes of |reported xi_ij - true xi_ij| (None: the controller reports no xi)")
def _disagreement(r: Run) -> float | None:
    return _fig(r, "max_xi_disagreement")


@metric("final_max_abs_error", "", "log", "max_ij |e_ij| at the last logged sample")
def _final_e(r: Run) -> float | None:
    return float(np.max(np.abs(last_row(r.s, "e", r.rows - 1)))) if r.rows else None


@metric("settling_time", "s", "log",
        "first logged time after which max_ij |e_ij| <= rho_inf for the rest of the run")
def _settle(r: Run) -> float | None:
    if r.result.status != "completed" or not r.rows:
        return None
    worst = _per_row(r, "e", lambda e: np.max(np.abs(e), axis=(1, 2)))
    return settle_time(r.s["t"], worst <= r.scn.controller.performance.rho_inf)


def rms_after(series: Mapping[str, Array], transient: float) -> float | None:
    """RMS of e_ij over all agents and axes for logged t >= transient (summed block by block)."""
    after = series["t"] >= transient
    if not np.any(after):
        return None
    total, count = 0.0, 0
    for a, e in zip(range(0, len(after), BLOCK_ROWS), row_blocks(series, "e"), strict=True):
        chosen = e[after[a:a + len(e)]]
        total, count = total + np.sum(chosen ** 2), count + chosen.size
    return float(np.sqrt(total / count))


@metric("rms_error_after_transient", "", "log", f"RMS of e_ij over all agents and axes for t >= {TRANSIENT:g} s")
def _rms(r: Run) -> float | None:
    return rms_after(r.s, TRANSIENT)


# --- control effort -----------------------------------------------------------------------------------
@metric("max_abs_u_B", "N m", "control", "max over the run, agents and axes of |u_B| (commanded body torque)")
def _max_u(r: Run) -> float:
    return _fig(r, "max_abs_u_B")


@metric("max_norm_u_B", "N m", "control", "max over the run and agents of |u_B,i|")
def _max_norm(r: Run) -> float:
    return _fig(r, "max_norm_u_B")


# A chain's command is its joint torques tau: its runs report the torque's figures under tau's names.
@metric("max_abs_tau", "N m", "control", "a chain's max over the run, agents and joints of |tau| (commanded joint "
        "torque; a slide joint's force [N])")
def _max_tau(r: Run) -> float:
    return _fig(r, "max_abs_u_B")


@metric("max_norm_tau", "N m", "control", "a chain's max over the run and agents of |tau_i|")
def _max_norm_tau(r: Run) -> float:
    return _fig(r, "max_norm_u_B")


TAU_NAMES = {"max_abs_u_B": "max_abs_tau", "max_norm_u_B": "max_norm_tau"}  # a spacecraft's name -> a chain's


def named_for(names: tuple[str, ...] | list[str], chain: bool) -> tuple[str, ...]:
    """Figure ``names`` as the runs of a scenario name them: a chain's torque figures are tau's (TAU_NAMES)."""
    return tuple(TAU_NAMES.get(k, k) for k in names) if chain else tuple(names)


def chain_raw(raw: Mapping[str, Any]) -> bool:
    """Whether a scenario mapping's agents are chains (``agents.kind: chain``), read without building it."""
    agents = raw.get("agents")
    return isinstance(agents, Mapping) and agents.get("kind") == "chain"


def torque_figure(metrics: Mapping[str, Any], name: str = "max_abs_u_B") -> Any:
    """A run's torque figure ``name`` (a spacecraft's) from its metrics, under a chain's name where the run is a
    chain's: for readers that show either kind's in one column."""
    return metrics[name] if name in metrics else metrics.get(TAU_NAMES[name])


@metric("control_effort", "N^2 m^2 s", "control", "integral of sum_i |u_B,i|^2 dt")
def _effort(r: Run) -> float:
    return _fig(r, "control_effort")


@metric("torque_total_variation", "N m", "control",
        "sum over control periods k and agents i of |u_B,i,k - u_B,i,k-1|: chattering")
def _tv(r: Run) -> float:
    return _fig(r, "torque_total_variation")


# --- estimates ----------------------------------------------------------------------------------------
@metric("consensus_spread", "", "log", "final max_il ||theta_hat_i - theta_hat_l||")
def _spread(r: Run) -> float | None:
    last = _last_estimate(r)
    if last is None:
        return None
    return float(np.max(np.linalg.norm(last[:, None, :] - last[None, :, :], axis=-1)))


@metric("parameter_error", "", "log", "final max_i ||theta_hat_i - theta|| / ||theta||")
def _perr(r: Run) -> float | None:
    last = _last_estimate(r)
    if last is None:
        return None
    return float(np.max(np.linalg.norm(last - r.scn.theta, axis=-1)) / np.linalg.norm(r.scn.theta))


@metric("estimate_convergence_time", "s", "log", "every ||theta_hat_i - theta|| / ||theta|| <= 5 % from then on")
def _conv(r: Run) -> float | None:
    inside = _per_row(r, "theta_hat", lambda th: _estimate_inside(th, r.scn.theta, ESTIMATE_TOL, False))
    return settle_time(r.s["t"], inside)


@metric("estimate_convergence_time_elementwise", "s", "log",
        "every |theta_hat_ik - theta_k| <= 5 % |theta_k| from then on")
def _conv_each(r: Run) -> float | None:
    inside = _per_row(r, "theta_hat", lambda th: _estimate_inside(th, r.scn.theta, ESTIMATE_TOL, True))
    return settle_time(r.s["t"], inside)


# --- the graph and the sampled loop -------------------------------------------------------------------
@metric("sigma_min", "", "run", "sigma_min(L + A0) of the graph")
def _sigma(r: Run) -> float:
    return r.scn.graph.sigma_min


@metric("sigma_min_lower_bound", "", "run", "the topology-free lower bound of sigma_min (Section 3)")
def _sigma_bound(r: Run) -> float:
    return r.scn.graph.sigma_min_lower_bound


@metric("required_control_rate_hz", "Hz", "run", "control rate the feasibility estimate needs over the run")
def _required(r: Run) -> float:
    return r.feasibility.required_control_rate_hz


@metric("control_rate_hz", "Hz", "run", "the control rate")
def _rate(r: Run) -> float:
    return 1.0 / r.scn.control_period


@metric("feasibility", "", "run", "the feasibility estimate (see maths.feasibility)")
def _feas(r: Run) -> dict:
    return r.feasibility.to_dict()


@metric("faults", "", "run", "the faults of the run and whether Assumption A held in each link-loss window")
def _faults(r: Run) -> dict:
    return r.result.loop["faults"]


@metric("mujoco_warnings", "", "run", "MuJoCo's warnings (at most 10)")
def _warnings(r: Run) -> list:
    return r.result.loop["mujoco_warnings"]


@metric("provenance", "", "run", "what produced the run: versions, git commit and whether the tree was dirty, and "
        "controller_source: the file a user's controller was read from with its sha256 (None for a built-in)")
def _provenance(r: Run) -> dict:
    return {**provenance(), "controller_source": r.result.loop["controller_source"]}


# --- hardware the controller does not know (in metrics.json only when the scenario has it) ---------------
@metric("max_wheel_speed", "rad/s", "log", "max over logged samples, agents and wheels of |wheel speed|")
def _max_wheel_speed(r: Run) -> float | None:
    return _max_per_row(r, "wheel_speed", lambda w: np.max(np.abs(w), axis=(1, 2)))


@metric("max_wheel_speed_rpm", "rpm", "log", "max_wheel_speed in revolutions per minute")
def _max_wheel_rpm(r: Run) -> float | None:
    top = _max_wheel_speed(r)
    return None if top is None else top * 60.0 / (2.0 * np.pi)


@metric("torque_saturation_time", "s", "control",
        "control periods x period in which some wheel's torque met spacecraft.actuators.max_torque (allocation "
        "direction: the whole command scaled down; clip: that wheel clipped)")
def _torque_saturated(r: Run) -> float:
    return r.result.loop["wheel_saturation_s"]["torque"]


@metric("speed_saturation_time", "s", "control",
        "control periods x period in which the allocation held some wheel (zero torque) at "
        "spacecraft.actuators.max_speed because its torque would have spun it further up")
def _speed_saturated(r: Run) -> float:
    return r.result.loop["wheel_saturation_s"]["speed"]


@metric("torque_direction_lost_time", "s", "control",
        "control periods x period in which some agent's delivered wheel torque was not along its command "
        "(direction: the wheels not held did not span three axes; clip: some wheel clipped or zeroed)")
def _direction_lost(r: Run) -> float:
    return r.result.loop["wheel_saturation_s"]["direction"]


@metric("time_at_speed_limit", "s", "log",
        "logged samples x log period with some wheel at |speed| >= spacecraft.actuators.max_speed")
def _at_speed_limit(r: Run) -> float:
    limit = r.scn.hardware.wheels.max_speed
    at_limit = _per_row(r, "wheel_speed", lambda w: np.any(np.abs(w) >= limit, axis=(1, 2)))
    return float(np.count_nonzero(at_limit)) / r.scn.log_rate


@metric("peak_total_angular_momentum", "N m s", "log",
        "max over logged samples and agents of |H|, the whole spacecraft's angular momentum (bus, wheels and "
        "panels) about its centre of mass, as MuJoCo computes it (series angular_momentum, world frame)")
def _peak_momentum(r: Run) -> float | None:
    return _max_per_row(r, "angular_momentum", lambda h: np.max(np.linalg.norm(h, axis=-1), axis=1))


@metric("peak_wheel_momentum", "N m s", "log",
        "max over logged samples and agents of |h_w| = |I_s A (A^T omega + wheel speed)|: what the wheels store")
def _peak_wheel_momentum(r: Run) -> float | None:
    return _max_momentum(r, np.zeros((3, 3)), r.scn.hardware.wheels)


@metric("max_panel_deflection", "rad", "log", "max over logged samples, agents and panels of |hinge angle|")
def _max_deflection(r: Run) -> float | None:
    return _max_per_row(r, "panel_deflection", lambda d: np.max(np.abs(d), axis=(1, 2)))


def _max_momentum(r: Run, J: Array, wheels: Any) -> float | None:
    """Max over logged samples and agents of |J omega + h_wheels| (panels at rest), read block by block."""
    if not r.rows:
        return None
    speeds = row_blocks(r.s, "wheel_speed") if "wheel_speed" in r.s else None
    tops = []  # per block; np.max keeps a NaN of a diverged run, as over the whole series
    for omega in row_blocks(r.s, "omega"):
        speed = next(speeds) if speeds is not None else np.zeros(omega.shape[:2] + (0,))
        tops.append(np.max(np.linalg.norm(total_momentum_body(J, omega, speed, wheels), axis=-1)))
    return float(np.max(tops))


HARDWARE_METRICS: dict[str, Callable[[Scenario], bool]] = {
    "max_wheel_speed": lambda scn: scn.hardware.wheels is not None,
    "max_wheel_speed_rpm": lambda scn: scn.hardware.wheels is not None,
    "torque_saturation_time": lambda scn: scn.hardware.wheels is not None,
    "speed_saturation_time": lambda scn: scn.hardware.wheels is not None,
    "torque_direction_lost_time": lambda scn: scn.hardware.wheels is not None,
    "time_at_speed_limit": lambda scn: scn.hardware.wheels is not None,
    "peak_wheel_momentum": lambda scn: scn.hardware.wheels is not None,
    "peak_total_angular_momentum": lambda scn: scn.hardware.active,
    "max_panel_deflection": lambda scn: scn.hardware.panels is not None,
}

# Figures of the comparison table and the sweep outcomes (not repeated in metrics.json order above).
IN_METRICS_JSON = [name for name in METRICS.names() if name not in ("settling_time", "rms_error_after_transient",
                                                                    *HARDWARE_METRICS, *TAU_NAMES.values())]


def evaluate(scn: Scenario, result: RunResult, feas: Feasibility, names: list[str] | None = None) -> dict[str, Any]:
    """The named figures of a run (default: those of metrics.json, in their documented order, with the
    hardware figures of the hardware the scenario has)."""
    run = Run(scn, result, feas)
    names = names or list(named_for(IN_METRICS_JSON, scn.is_chain)) + [name for name, has in HARDWARE_METRICS.items()
                                                                      if has(scn)]
    return {name: METRICS.get(name, "metric").fn(run) for name in names}
