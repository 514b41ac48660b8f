"""The closed loop: MuJoCo steps the spacecraft while the controller runs in its control callback.

The runner wires a scenario's plant, sensors, network and controller together, steps MuJoCo in chunks
of one log period, shows progress, and saves results atomically however the run ends.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .attitude import Array, quat_multiply, quat_to_mrp, small_rotation
from .controllers import build_controller
from .envelope import Envelope, initial_rho
from .errors import Diverged, EnvelopeBreach
from .faults import Impairments
from .feasibility import Feasibility, assess, kappa
from .model import THETA_NAMES
from .network import Network
from .plant import Plant, captured_warnings, control_callback
from .scenario import Scenario

SERIES = ("quat", "omega", "e", "rho", "u", "tau", "theta_hat", "xi")


@dataclass
class Log:
    """Preallocated series at the log rate; grows with duration * log_rate, never with steps."""

    t: Array
    q_leader: Array
    arrays: dict[str, Array]
    rows: int = 0

    @classmethod
    def allocate(cls, rows: int, n: int, q: int) -> Log:
        shapes = {"theta_hat": (rows, n, q), "quat": (rows, n, 4)}
        arrays = {k: np.full(shapes.get(k, (rows, n, 3)), np.nan) for k in SERIES}
        return cls(np.full(rows, np.nan), np.full((rows, 3), np.nan), arrays)

    def trimmed(self, x_init: Array) -> dict[str, Array]:
        """The filled rows, with the true attitude as a continuous MRP series."""
        out = {k: v[: self.rows] for k, v in self.arrays.items()}
        quat = out.pop("quat")
        q = np.empty(quat.shape[:-1] + (3,))
        ref = x_init
        for r in range(len(quat)):
            q[r] = ref = quat_to_mrp(quat[r], reference=ref)
        out["q"] = q
        out["t"] = self.t[: self.rows]
        out["q_leader"] = self.q_leader[: self.rows]
        return out


@dataclass
class LoopState:
    """What the control callback reports back to the stepping loop."""

    calls: int = 0
    halted: bool = False
    status: str = "completed"
    message: str = ""
    end_time: float | None = None
    max_abs_xi: float = 0.0
    max_abs_torque: float = 0.0
    first_violation_time: float | None = None
    # Control effort at the control rate (None where a backend does not accumulate it).
    max_torque_norm: float | None = None
    effort: float | None = None  # integral of sum_i |u_i|^2 dt
    torque_variation: float | None = None  # total variation sum_k sum_i |u_i,k - u_i,k-1|


@dataclass
class RunResult:
    """A finished (or stopped) run: its status, metrics and series."""

    status: str
    message: str
    metrics: dict[str, Any]
    series: dict[str, Array]
    feasibility: Feasibility
    out_dir: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def initial_envelope(scn: Scenario) -> Envelope:
    """rho_ij(0) from each agent's own e_i(0) (default rule or the scenario's explicit values)."""
    from .controllers.ppc import neighbourhood_error

    net = Network(scn.graph)
    zero = np.zeros((scn.n, scn.controller.theta_hat0.shape[1]))
    rec = net.exchange(0.0, scn.x_init, np.zeros_like(scn.x_init), zero)
    x0 = scn.leader.evaluate(0.0)[0]
    e0 = neighbourhood_error(scn.x_init, rec, scn.graph, x0, scn.graph.a0)
    perf = scn.controller.performance
    rho0 = initial_rho(e0, perf.rho_inf, perf.rho0, perf.rho0_factor, perf.rho0_floor)
    return Envelope(rho0, perf.rho_inf, perf.decay)


def feasibility(scn: Scenario) -> Feasibility:
    """Predict from the scenario alone whether its control rate keeps the sampled loop stable."""
    kp = float(scn.controller.gains.get("kp", 1.0))
    kap = kappa(scn.theta, scn.controller.theta_hat0)
    return assess(scn.graph, initial_envelope(scn), kp, kap, scn.control_period, scn.duration)


def atomic_write_bytes(path: Path, write: Callable[[Any], None], suffix: str = "") -> None:
    """Write through a temporary file in the same folder and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; results are as readable as any other file
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: dict) -> None:
    """Atomic JSON write."""
    text = json.dumps(data, indent=2, sort_keys=False, default=_json_default).encode()
    atomic_write_bytes(path, lambda fh: fh.write(text))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o))


class Progress:
    """A progress line on stderr at most every ``every`` seconds of wall time."""

    def __init__(self, duration: float, quiet: bool, every: float = 2.0) -> None:
        self.duration, self.quiet, self.every = duration, quiet, every
        self.start = self.last = time.perf_counter()

    def __call__(self, t: float, final: bool = False) -> None:
        now = time.perf_counter()
        if self.quiet or (not final and now - self.last < self.every):
            return
        self.last = now
        wall = now - self.start
        rtf = t / wall if wall > 0 else math.inf
        eta = max(self.duration - t, 0.0) / rtf if rtf > 0 else math.inf
        end = "\n" if final or not sys.stderr.isatty() else "\r"
        sys.stderr.write(f"  t = {t:8.2f} / {self.duration:g} s ({100 * t / self.duration:5.1f} %), "
                         f"{rtf:6.3f}x real time, ETA {eta:6.0f} s{end}")
        sys.stderr.flush()


def simulate(scn: Scenario, quiet: bool = True, on_sample: Callable[[Log, int], None] | None = None) -> RunResult:
    """Run a scenario's closed loop; never raises for a run that goes wrong (the status says so)."""
    plant = Plant.build(scn.n, scn.theta, scn.mass, timestep=scn.timestep, integrator=scn.integrator,
                        torque_limit=scn.faults.torque_limit)
    plant.set_attitude(scn.x_init, scn.omega_init)
    envelope = initial_envelope(scn)
    feas = feasibility(scn)
    spc, spl = scn.steps_per_control, scn.steps_per_log
    control_per_log = spl // spc
    steps = scn.steps
    rows = (steps - 1) // spl + 1
    log = Log.allocate(rows, scn.n, scn.controller.theta_hat0.shape[1])
    controller = build_controller(scn, envelope)
    state = LoopState()
    dt_c = scn.control_period
    leader_chunk: dict[str, Array] = {}
    chunk_first = [0]  # control index of the chunk's first control instant
    calls_per_control = plant.calls_per_step * spc
    imp = Impairments(scn.faults, scn.graph, scn.n, dt_c, scn.seed)
    if scn.controller.backend == "fast":
        step_fn = controller.fused_step(plant.quat, plant.omega, plant.torque, leader_chunk, log, state, imp)
    else:
        step_fn = reference_step(scn, controller, plant, leader_chunk, log, state, imp)

    def callback(_m: Any, _d: Any) -> None:
        c = state.calls
        state.calls = c + 1
        if state.halted or c % calls_per_control:
            return  # a RK4 trial stage or a held sample: the torque stays as it is
        k = c // calls_per_control
        try:
            step_fn(k, k - chunk_first[0], k * dt_c, k % control_per_log == 0)
        except EnvelopeBreach as exc:
            _halt(state, "breach", str(exc), exc.t)
            state.first_violation_time = exc.t
            state.max_abs_xi = max(state.max_abs_xi, abs(exc.xi))
        except Diverged as exc:
            _halt(state, "diverged", str(exc), k * dt_c)
        except KeyboardInterrupt:
            _halt(state, "interrupted", "interrupted by the user (Ctrl-C)", k * dt_c)
        except Exception as exc:
            _halt(state, "error", f"{type(exc).__name__}: {exc}", k * dt_c)
        if state.halted:
            plant.torque[:] = 0.0

    progress = Progress(scn.duration, quiet)
    wall0 = time.perf_counter()
    done = 0
    with control_callback(callback), captured_warnings() as mujoco_warnings:
        try:
            while done < steps and not state.halted:
                chunk = min(spl, steps - done)
                k0 = done // spc
                tk = (k0 + np.arange((chunk + spc - 1) // spc)) * dt_c
                x0, x0d, x0dd = scn.leader.evaluate(tk)
                leader_chunk.update(x0=x0, x0_dot=x0d, x0_ddot=x0dd)
                imp.chunk(tk)
                chunk_first[0] = k0
                plant.step(chunk)
                done += chunk
                if mujoco_warnings and not state.halted:
                    _halt(state, "diverged", f"MuJoCo: {mujoco_warnings[0]}", done * scn.timestep)
                if not state.halted and not np.all(np.isfinite(plant.data.qvel)):
                    _halt(state, "diverged", "non-finite state", done * scn.timestep)
                if on_sample is not None:
                    on_sample(log, log.rows)
                progress(done * scn.timestep)
        except KeyboardInterrupt:
            _halt(state, "interrupted", "interrupted by the user (Ctrl-C)", done * scn.timestep)
    wall = time.perf_counter() - wall0
    if hasattr(step_fn, "flush"):
        step_fn.flush()  # the compiled step keeps its running maxima in its own state between log instants
    progress(done * scn.timestep, final=True)
    if state.end_time is None:
        state.end_time = done * scn.timestep
    series = log.trimmed(scn.x_init)
    series["theta"] = scn.theta.copy()
    series["theta_names"] = np.array(THETA_NAMES)
    metrics = compute_metrics(scn, series, state, feas, done, wall)
    metrics["faults"] = imp.report()
    # After a halt the rest of the chunk is stepped unpowered; warnings from it are kept, not shown.
    metrics["mujoco_warnings"] = mujoco_warnings[:10]
    return RunResult(state.status, state.message, metrics, series, feas)


def _halt(state: LoopState, status: str, message: str, t: float) -> None:
    if not state.halted:
        state.halted, state.status, state.message, state.end_time = True, status, message, t


def reference_step(scn: Scenario, controller: Any, plant: Plant, leader: dict[str, Array], log: Log,
                   state: LoopState, imp: Impairments) -> Callable[[int, int, float, bool], None]:
    """One control period in Python: sensors, exchange with neighbours, control law, actuators, log."""
    network = Network(scn.graph, imp.delay_controls)
    quat, omega, torque = plant.quat, plant.omega, plant.torque
    velocity_error = getattr(controller, "velocity_error", None)  # controllers that exchange s_j
    u_prev = np.zeros((scn.n, 3))
    state.max_torque_norm = state.effort = state.torque_variation = 0.0

    def step(k: int, j: int, t: float, log_now: bool) -> None:
        if imp.active:
            quat_meas = quat_multiply(quat, small_rotation(imp.att_noise[j]))
            x, x_dot = controller.measure(quat_meas, omega + imp.rate_noise[j])
            weight = imp.edge_weight[j]
        else:
            x, x_dot = controller.measure(quat, omega)
            weight = None
        rec = network.exchange(t, x, x_dot, controller.theta_hat, weight)
        lead = leader["x0"][j], leader["x0_dot"][j], leader["x0_ddot"][j]
        if velocity_error is not None:
            # Second round of the same period: s_i from the agent's own neighbourhood error, broadcast.
            rec.s = network.exchange_s(velocity_error(t, x, x_dot, rec, *lead))
        u = controller.update(t, x, x_dot, rec, *lead)
        if not np.all(np.isfinite(u)):
            raise Diverged(f"non-finite torque at t = {t:.6f} s")
        torque[:] = u * imp.alive[j][:, None] if imp.active else u
        xi_max = float(np.max(np.abs(controller.xi)))
        state.max_abs_xi = max(state.max_abs_xi, xi_max)
        state.max_abs_torque = max(state.max_abs_torque, float(np.max(np.abs(u))))
        if state.first_violation_time is None and not xi_max < 1.0:
            state.first_violation_time = t  # only controllers without a barrier get here: a result
        norm = np.sqrt(np.sum(u * u, axis=1))
        state.max_torque_norm = max(state.max_torque_norm, float(norm.max()))
        state.effort += float(np.sum(norm * norm)) * scn.control_period
        state.torque_variation += float(np.sum(np.sqrt(np.sum((u - u_prev) ** 2, axis=1)))) if k else 0.0
        u_prev[:] = u
        if log_now:
            r = log.rows
            log.t[r] = t
            log.q_leader[r] = leader["x0"][j]
            a = log.arrays
            a["quat"][r], a["omega"][r] = quat, omega
            a["e"][r], a["rho"][r], a["xi"][r] = controller.e, controller.rho, controller.xi
            a["u"][r], a["tau"][r], a["theta_hat"][r] = u, controller.tau, controller.theta_hat
            log.rows = r + 1

    return step


def estimate_convergence_time(t: Array, theta_hat: Array, theta: Array, tol: float = 0.05,
                              elementwise: bool = False) -> float | None:
    """First time after which every agent's estimate stays within ``tol`` of the true value:
    ||theta_hat_i - theta|| <= tol ||theta|| (or, elementwise, |theta_hat_ij - theta_j| <= tol |theta_j|
    for every parameter). None if that does not hold at the end of the run."""
    if not len(t):
        return None
    if elementwise:
        inside = np.all(np.abs(theta_hat - theta) <= tol * np.abs(theta), axis=(1, 2))
    else:
        inside = np.all(np.linalg.norm(theta_hat - theta, axis=-1) <= tol * np.linalg.norm(theta), axis=1)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(t[outside[-1] + 1]) if len(outside) else float(t[0])


def compute_metrics(scn: Scenario, s: dict[str, Array], st: LoopState, feas: Feasibility, steps: int,
                    wall: float) -> dict[str, Any]:
    """metrics.json contract (README)."""
    rows = len(s["t"])
    xi = np.abs(s["xi"]) if rows else np.zeros((0,))
    violated = bool(st.status == "breach" or st.first_violation_time is not None
                    or (rows and np.nanmax(xi) >= 1.0))
    first = st.first_violation_time
    if first is None and rows and np.nanmax(xi) >= 1.0:
        first = float(s["t"][np.argmax(np.nanmax(xi, axis=(1, 2)) >= 1.0)])
    th = s["theta_hat"]
    last = th[rows - 1] if rows else scn.controller.theta_hat0
    spread = float(np.max(np.linalg.norm(last[:, None, :] - last[None, :, :], axis=-1)))
    perr = float(np.max(np.linalg.norm(last - scn.theta, axis=-1)) / np.linalg.norm(scn.theta))
    sim_time = steps * scn.timestep
    conv = estimate_convergence_time(s["t"], th[:rows], scn.theta)
    conv_each = estimate_convergence_time(s["t"], th[:rows], scn.theta, elementwise=True)
    return {
        "scenario": scn.name,
        "controller": scn.controller.type,
        "backend": scn.controller.backend,
        "n_agents": scn.n,
        "duration": scn.duration,
        "steps": steps,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "status": st.status,
        "message": st.message,
        "end_time": st.end_time,
        "envelope_violated": violated,
        "first_violation_time": first,
        "max_abs_xi": float(st.max_abs_xi),
        "final_max_abs_error": float(np.max(np.abs(s["e"][rows - 1]))) if rows else None,
        "max_abs_torque": float(st.max_abs_torque),
        "max_torque_norm": st.max_torque_norm,
        "control_effort": st.effort,
        "torque_total_variation": st.torque_variation,
        "consensus_spread": spread,
        "parameter_error": perr,
        "estimate_convergence_time": conv,
        "estimate_convergence_time_elementwise": conv_each,
        "sigma_min": scn.graph.sigma_min,
        "sigma_min_lower_bound": scn.graph.sigma_min_lower_bound,
        "required_control_rate_hz": feas.required_control_rate_hz,
        "control_rate_hz": 1.0 / scn.control_period,
        "feasibility": feas.to_dict(),
    }


def save(result: RunResult, scn: Scenario, out_dir: Path) -> None:
    """Write metrics.json, timeseries.npz and the resolved scenario.yaml, each atomically."""
    import yaml

    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in result.series.items() if not k.startswith("_")}
    atomic_write_bytes(out_dir / "timeseries.npz", lambda fh: np.savez(fh, **arrays), ".npz")
    text = yaml.safe_dump(_plain(scn.raw), sort_keys=False).encode()
    atomic_write_bytes(out_dir / "scenario.yaml", lambda fh: fh.write(text))
    write_json(out_dir / "metrics.json", result.metrics)
    result.out_dir = out_dir


def _plain(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, np.generic):
        return o.item()
    return o
