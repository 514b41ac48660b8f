"""Cost of the closed loop per physics step beside the bare MuJoCo step of the same model.

For N = 6, 60 and 600 spacecraft (ring graphs, the leader seen by agent 1, scenario 1's data otherwise),
in one process, with every case run once per round and each figure the minimum over the rounds:

- bare ``mj_step`` of the plant the runner builds, without a control callback, stepped like the runner
  does (``nstep`` = one log period): Euler at 5 us (scenario 1's faithful set-up) and RK4 at 1 ms, with
  every motor holding a small torque so that the bodies turn as in a run (``bare``, the reference of every
  ratio), and at rest without torque (``rest``, which MuJoCo steps about a tenth faster: see
  ``bare_runner``);
- the closed loop through ``ppc_mj.api.simulate`` with the fast and the reference backend, Euler at 5 us with
  the controller every step, and RK4 at 1 ms with the controller at 1 kHz; the figure is the runner's own
  wall time of its stepping loop (``metrics.wall_time_s``) per physics step;
- the Rerun recording (``ppc_mj.recording.write_recording``, when that module exists): its wall time for
  a run's series, per saved row, and what it adds to a full 60 s run at 100 Hz of that loop;
- SciPy ``solve_ivp`` (LSODA, rtol 1e-8, atol 1e-10) of the same loop in continuous time (the fast
  backend's control law on the MRP kinematics and Euler's equation, the estimator as an ODE): 60 s for
  N = 6, 5 s for N = 60 (LSODA's dense finite-difference Jacobian needs 6N right-hand sides each; N = 600
  would need 3600 and a 3600^2 matrix, so it is left out);

and prints us per step, the ratio to the bare step, the real-time factor, peak memory (Python heap peak
of the case by tracemalloc in a separate untimed run, and the process's resident high-water mark), and
a machine line. ``--faithful`` also runs scenarios/scenario1.yaml as shipped (60 s at 5 us, 12 million
steps, a couple of minutes) end to end, with and without its recording, against the bare MuJoCo steps it
takes. ``--json PATH`` writes the same figures.

Two set-up costs that do not enter the figures are avoided for the timed runs and said so in the output:
the feasibility estimate (scenario.analysis.feasibility, dense eigenvalues of N x N matrices at 4000 instants) is
computed once for N = 6 and reused, and each size's compiled MuJoCo model is built once and given a
fresh MjData per run (building the N = 600 model takes ~10 s).

``--scenario2`` runs scenarios/scenario2_1khz.yaml as shipped (60 s, RK4 1 ms, control at 1 kHz) five times,
alternating with its bare RK4 steps, and compares the fastest run's own loop wall time with the fastest bare
steps; it also prints each run against the bare steps on either side of it (this machine's speed drifts by
tens of percent between rounds).

Run: python benchmarks/bench_loop.py [--rounds R] [--sizes 6 60 600] [--json PATH] [--faithful] [--scenario2]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import mujoco
import numba
import numpy as np
import scipy
import yaml
from bench_model import machine_line
from scipy.integrate import solve_ivp

from ppc_mj import api
from ppc_mj.api import load_scenario, scenario_from_dict
from ppc_mj.controllers import build_controller
from ppc_mj.controllers.base import Inbox, LeaderView, Measurement
from ppc_mj.errors import EnvelopeBreach
from ppc_mj.maths.attitude import omega_to_qdot
from ppc_mj.maths.graph import ring
from ppc_mj.maths.model import inertia_from_theta
from ppc_mj.physics.plant import Plant
from ppc_mj.scenario.analysis import feasibility
from ppc_mj.scenario.build import Scenario, initial_envelope

ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "scenario1.yaml"
SCENARIO2 = ROOT / "scenarios" / "scenario2_1khz.yaml"
SCENARIO2_TARGET = 1.3  # a whole 1 kHz run of scenario 2 against its bare RK4 steps
SCENARIO2_RUNS = 5  # runs of it, alternating with its bare steps
SETUPS = {"Euler 5us": {"timestep": 5e-6, "integrator": "Euler", "control_rate": 2e5},
          "RK4 1ms": {"timestep": 1e-3, "integrator": "RK4", "control_rate": 1e3}}
BACKENDS = ("fast", "reference")
CASE_SECONDS = 0.15  # wall time of one timed run of one case (after calibration)
BARE_TORQUE = 1e-3  # [N m] held on every motor of a bare plant: the bodies turn, as in a run
SCIPY_HORIZON = {6: 60.0, 60: 5.0}
FULL_RUN = 60.0  # [s] of a full scenario-1 run, for the recording's share
TARGETS = (("fast", 6, 1.3), ("fast", 600, 1.15), ("reference", 6, 6.0))
FAITHFUL_TARGET = 1.4


def scenario(n: int, setup: str, backend: str = "fast", steps: int = 2000, log_rate: float = 100.0) -> Scenario:
    """Scenario 1's data on a ring of n (leader seen by agent 1) with the given integrator set-up."""
    raw = yaml.safe_load(SCENARIO1.read_text())
    raw.update(SETUPS[setup], name=f"bench_n{n}", log_rate=log_rate)
    raw["spacecraft"]["count"] = n
    raw["graph"] = {"neighbors": ring(n), "offsets": {}}
    raw["controller"]["backend"] = backend
    raw["duration"] = steps * SETUPS[setup]["timestep"]
    return scenario_from_dict(raw)


@contextlib.contextmanager
def light_setup() -> Iterator[None]:
    """api.simulate with the feasibility estimate of N = 6 and one compiled model per plant set-up
    (neither enters the loop's wall time; both cost seconds at N = 600)."""
    feas6 = feasibility(scenario(6, "RK4 1ms"))
    models: dict[tuple, mujoco.MjModel] = {}
    build = Plant.build

    def cached(n: int, theta: Any, mass: float = 10.0, **kw: Any) -> Plant:
        key = (n, tuple(np.asarray(theta).tolist()), mass, tuple(sorted(kw.items())))
        if key not in models:
            models[key] = build(n, theta, mass, **kw).model
        return Plant(models[key], mujoco.MjData(models[key]), n, kw.get("integrator", "RK4"))

    with mock.patch.object(api, "feasibility", lambda scn: feas6), mock.patch.object(Plant, "build", cached):
        yield


def bare_runner(scn: Scenario, torque: float = BARE_TORQUE) -> Callable[[], tuple[float, float]]:
    """(CPU, wall) us per step of mj_step without a control callback, in log-period chunks like the runner,
    with every motor holding ``torque`` [N m] so that MuJoCo integrates turning, torqued bodies as in a run:
    at rest with no torque it skips the quaternion integration's sine and cosine (``mju_axisAngle2Quat`` at
    a zero angle) and the rotation of zero forces (``mju_rotVecQuat``), and a step costs about a tenth less.
    ``torque=0`` measures that step (the ``rest`` rows)."""
    plant = Plant.build(scn.n, scn.theta, scn.mass, timestep=scn.timestep, integrator=scn.integrator)
    plant.set_attitude(scn.x_init, scn.omega_init)
    plant.data.ctrl[:] = torque
    chunk = min(scn.steps_per_log, scn.steps)

    def run() -> tuple[float, float]:
        mujoco.set_mjcb_control(None)
        done, c0, t0 = 0, time.thread_time(), time.perf_counter()
        while done < scn.steps:
            mujoco.mj_step(plant.model, plant.data, nstep=min(chunk, scn.steps - done))
            done += chunk
        return 1e6 * (time.thread_time() - c0) / scn.steps, 1e6 * (time.perf_counter() - t0) / scn.steps

    return run


def loop_runner(scn: Scenario) -> Callable[[], tuple[float, float]]:
    """(CPU, wall) us per step of the runner's stepping loop for this scenario: CPU time of this thread
    from the first Plant.step to the end of the last chunk (MuJoCo and the control callback run in it),
    and the runner's own wall time of its loop."""
    step = Plant.step

    def run() -> tuple[float, float]:
        marks: list[float] = []

        def timed_step(plant: Plant, nstep: int = 1) -> None:
            if not marks:
                marks.append(time.thread_time())
            step(plant, nstep)
            marks.append(time.thread_time())

        with mock.patch.object(Plant, "step", timed_step):
            result = api.simulate(scn)
        if result.status != "completed":
            raise SystemExit(f"{scn.name} {scn.controller.backend}: {result.status} ({result.message})")
        steps = result.metrics["steps"]
        return 1e6 * (marks[-1] - marks[0]) / steps, 1e6 * result.metrics["wall_time_s"] / steps

    return run


def steps_for(us_per_step: float) -> int:
    """Steps that take about CASE_SECONDS (at least 20)."""
    return max(20, 10 * round(CASE_SECONDS / (1e-5 * us_per_step)))


def python_peak(run: Callable[[], Any]) -> float:
    """Peak of Python's traced heap [MB] during one run."""
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def build_cases(sizes: list[int]) -> dict[str, dict[str, Any]]:
    """Calibrated cases: name -> {n, setup, kind, scenario, run}."""
    cases: dict[str, dict[str, Any]] = {}
    for n in sizes:
        for setup in SETUPS:
            trial = scenario(n, setup, steps=scenario(n, setup).steps_per_log)
            bare = bare_runner(trial)
            bare()
            b = bare()[1]
            scn = scenario(n, setup, steps=steps_for(b))
            cases[f"N={n} bare {setup}"] = {"n": n, "setup": setup, "kind": "bare", "scenario": scn,
                                           "run": bare_runner(scn)}
            cases[f"N={n} rest {setup}"] = {"n": n, "setup": setup, "kind": "rest", "scenario": scn,
                                           "run": bare_runner(scn, torque=0.0)}
            for backend in BACKENDS:
                probe = scenario(n, setup, backend, steps=min(trial.steps, 200 if backend == "reference" else 2000))
                loop_runner(probe)()  # compiles or loads the kernels
                us = loop_runner(probe)()[1]
                scn = scenario(n, setup, backend, steps=steps_for(us))
                cases[f"N={n} {backend} {setup}"] = {"n": n, "setup": setup, "kind": backend, "scenario": scn,
                                                     "run": loop_runner(scn)}
    return cases


def continuous_loop(scn: Scenario) -> tuple[Callable[[float, np.ndarray], np.ndarray], np.ndarray]:
    """The loop in continuous time: x_dot = Z(x) omega (eq. 19), J omega_dot = u - omega x J omega with u
    from the fast backend's control law at (t, x, x_dot), and theta_hat_dot of eq. (7d). Returns
    (rhs, y0) with y = [x, omega, theta_hat]."""
    n = scn.n
    fast = build_controller(scn, initial_envelope(scn))
    src, ones, sees = scn.graph.src, np.ones(len(scn.graph.src)), scn.graph.a0[:, None]
    J = inertia_from_theta(scn.theta)
    J_inv = np.linalg.inv(J)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        x, omega = y[:3 * n].reshape(n, 3), y[3 * n:6 * n].reshape(n, 3)
        theta_hat = y[6 * n:].reshape(n, -1)
        x_dot = omega_to_qdot(x, omega)
        fast.theta_hat[:] = theta_hat
        x0, x0_dot, x0_ddot = scn.leader.evaluate(t)
        inbox = Inbox(ones, {"x": x[src], "x_dot": x_dot[src], "theta_hat": theta_hat[src]})
        leader = LeaderView(x0 * sees, x0_dot * sees, x0_ddot * sees, sees[:, 0] > 0)
        u = fast.command(t, Measurement(x, x_dot, omega), inbox, leader).u_B
        omega_dot = (u - np.cross(omega, omega @ J.T)) @ J_inv.T
        return np.concatenate([x_dot.ravel(), omega_dot.ravel(), fast.theta_dot.ravel()])

    return rhs, np.concatenate([scn.x_init.ravel(), scn.omega_init.ravel(), scn.controller.theta_hat0.ravel()])


def scipy_case(n: int) -> dict[str, Any]:
    """LSODA over SCIPY_HORIZON[n]: wall time, right-hand sides, whether it held the envelope."""
    horizon = SCIPY_HORIZON[n]
    rhs, y0 = continuous_loop(scenario(n, "Euler 5us"))
    t0 = time.perf_counter()
    try:
        sol = solve_ivp(rhs, (0.0, horizon), y0, method="LSODA", rtol=1e-8, atol=1e-10)
        status = "completed" if sol.success and np.all(np.isfinite(sol.y)) else f"failed: {sol.message}"
        nfev = int(sol.nfev)
    except EnvelopeBreach as exc:
        status, nfev = f"breach: {exc}", -1
    return {"n": n, "horizon_s": horizon, "wall_s": time.perf_counter() - t0, "nfev": nfev, "status": status}



def recording_case(n: int) -> dict[str, Any] | None:
    """Wall time of write_recording for series of 100 and 1000 rows: its fixed part and its cost per row."""
    try:
        from ppc_mj.outputs.recording import write_recording
    except ImportError:
        return None
    cost = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rows in (100, 100, 1000):  # the first one warms the SDK up
            scn = scenario(n, "RK4 1ms", steps=rows, log_rate=1000.0)  # a row every step
            result = api.simulate(scn)
            t0 = time.perf_counter()
            write_recording(result, scn, Path(tmp) / "recording.rrd")
            cost[rows] = time.perf_counter() - t0
    per_row = max(0.0, (cost[1000] - cost[100]) / 900)
    return {"n": n, "fixed_s": cost[100] - 100 * per_row, "per_row_s": per_row}


def faithful_case(bare_run: Callable[[], tuple[float, float]], path: Path = SCENARIO1, runs: int = 1) -> dict[str, Any]:
    """A shipped scenario (scenarios/scenario1.yaml by default) end to end (load, simulate, save), then its
    recording; against the bare steps of the same plant (min of 3 each) measured right before and after it.
    ``loop_ratio_to_bare`` is the runner's own wall time of its stepping loop (what ``ppc-mj run`` reports as
    wall) over the bare steps' wall time. With ``runs`` > 1 the runs and the bare steps alternate and each
    figure is the fastest run's (a shared machine only ever slows code down, so the fastest is the nearest
    to its cost); ``round_ratios`` are each run's loop over the bare steps on either side of it, to show
    how much the machine drifted. ``stepping_s`` is the loop's time inside ``Plant.step`` (MuJoCo and the
    control callback), ``between_chunks_s`` the rest of it: the Python between chunks (tables, drains)."""
    from ppc_mj.outputs.files import save

    step = Plant.step

    def bare_wall() -> tuple[float, float]:
        both = [bare_run() for _ in range(3)]
        return min(b[0] for b in both), min(b[1] for b in both)

    bare, best, round_ratios = [bare_wall()], {}, []
    for _ in range(runs):
        stepping = [0.0, 0]

        def timed_step(plant: Plant, nstep: int = 1, stepping: list = stepping) -> None:
            t = time.perf_counter()
            step(plant, nstep)
            stepping[0] += time.perf_counter() - t
            stepping[1] += 1

        with tempfile.TemporaryDirectory() as tmp, mock.patch.object(Plant, "step", timed_step):
            c0, t0 = time.process_time(), time.perf_counter()
            scn = load_scenario(path)
            result = api.simulate(scn)
            save(result, scn, Path(tmp))
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
            rec = None
            with contextlib.suppress(ImportError):
                from ppc_mj.outputs.recording import write_recording

                t1 = time.perf_counter()
                write_recording(result, scn, Path(tmp) / "recording.rrd")
                rec = time.perf_counter() - t1
        bare.append(bare_wall())
        m = result.metrics
        round_ratios.append(m["wall_time_s"] / (1e-6 * m["steps"] * min(bare[-2][1], bare[-1][1])))
        if not best or m["wall_time_s"] < best["loop_s"]:
            best = {"status": m["status"], "steps": m["steps"], "max_abs_xi": m["max_abs_xi"], "end_to_end_s": wall,
                    "end_to_end_cpu_s": cpu, "loop_s": m["wall_time_s"], "stepping_s": stepping[0],
                    "between_chunks_s": m["wall_time_s"] - stepping[0], "chunks": stepping[1], "recording_s": rec}
    bare_cpu, bare_wall_s = (1e-6 * best["steps"] * min(b[i] for b in bare) for i in (0, 1))
    rec = best["recording_s"]
    return {**best, "bare_steps_s": bare_wall_s, "bare_steps_cpu_s": bare_cpu,
            "ratio_to_bare": best["end_to_end_cpu_s"] / bare_cpu,
            "wall_ratio_to_bare": best["end_to_end_s"] / bare_wall_s,
            "loop_ratio_to_bare": best["loop_s"] / bare_wall_s,
            "round_ratios": round_ratios,
            "recording_ratio": None if rec is None else (best["end_to_end_s"] + rec) / best["end_to_end_s"]}


def print_split(f: dict[str, Any]) -> None:
    """A ``faithful_case``'s loop per physics step: in Plant.step, and the Python between its chunks."""
    per_step = 1e6 / f["steps"]
    print(f"  the fastest loop per physics step: {per_step * f['stepping_s']:.2f} us in Plant.step (MuJoCo and the "
          f"control callback; bare {per_step * f['bare_steps_s']:.2f} us), "
          f"{per_step * f['between_chunks_s']:.3f} us of Python between its {f['chunks']} chunks", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 60, 600])
    ap.add_argument("--json", type=Path, help="write the figures to this file")
    ap.add_argument("--faithful", action="store_true", help="also run scenario1.yaml as shipped (~2 min)")
    ap.add_argument("--no-scipy", action="store_true", help="leave out the SciPy integrations")
    ap.add_argument("--scenario2", action="store_true",
                    help="also run scenario2_1khz.yaml as shipped (60 s, RK4 1 ms, fast backend) 5 times (~30 s)")
    args = ap.parse_args()
    machine = (f"{machine_line()}, numba {numba.__version__}, scipy {scipy.__version__}, "
               f"cpu '{_cpu_model()}', load average {os.getloadavg()[0]:.2f}")
    print(machine, flush=True)
    print("set-up outside the figures: feasibility estimate of N = 6 reused, one compiled MuJoCo model per size "
          "and integrator", flush=True)
    report: dict[str, Any] = {"machine": machine, "rounds": args.rounds, "cases": {}, "notes": []}
    with light_setup():
        cases = build_cases(args.sizes)
        cpu, wall = dict.fromkeys(cases, np.inf), dict.fromkeys(cases, np.inf)
        for r in range(args.rounds):
            for name, case in cases.items():  # interleaved: every case once per round
                c, w = case["run"]()
                cpu[name], wall[name] = min(cpu[name], c), min(wall[name], w)
            print(f"  round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)
        peaks = {name: python_peak(case["run"]) for name, case in cases.items()}
        recording = {n: recording_case(n) for n in args.sizes}
    print(f"\nus per physics step, min over {args.rounds} interleaved rounds: CPU time of the stepping thread (the "
          "machine is shared: CPU time leaves out the time other processes hold the cores) and wall time; x bare = "
          "ratio to the bare step of the same N and set-up; RTF = real-time factor (CPU); heap = Python heap peak")
    print(f"  {'case':<30}{'steps':>7}{'CPU us':>10}{'x bare':>8}{'wall us':>10}{'x bare':>8}{'RTF':>10}{'heap MB':>9}")
    for name, case in cases.items():
        scn = case["scenario"]
        bare = f"N={case['n']} bare {case['setup']}"
        row = {"n": case["n"], "setup": case["setup"], "kind": case["kind"], "steps": scn.steps,
               "cpu_us_per_step": cpu[name], "ratio_to_bare": cpu[name] / cpu[bare], "wall_us_per_step": wall[name],
               "wall_ratio_to_bare": wall[name] / wall[bare], "real_time_factor": scn.timestep / (1e-6 * cpu[name]),
               "python_heap_peak_mb": peaks[name]}
        report["cases"][name] = row
        print(f"  {name:<30}{scn.steps:>7}{row['cpu_us_per_step']:>10.2f}{row['ratio_to_bare']:>8.2f}"
              f"{row['wall_us_per_step']:>10.2f}{row['wall_ratio_to_bare']:>8.2f}{row['real_time_factor']:>10.3g}"
              f"{row['python_heap_peak_mb']:>9.1f}")
    report["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  process resident high-water mark: {report['max_rss_mb']:.0f} MB")

    print("\nrecording (write_recording of a run's series at 100 Hz), added to a full 60 s run of that loop:")
    report["recording"] = {}
    if all(v is None for v in recording.values()):
        print("  ppc_mj.recording does not exist here: skipped")
        report["notes"].append("recording skipped: no ppc_mj.recording")
    for n, rec in recording.items():
        if rec is None:
            continue
        rows = int(FULL_RUN * 100)
        cost = rec["fixed_s"] + rows * rec["per_row_s"]
        for setup in SETUPS:
            loop = 1e-6 * wall[f"N={n} fast {setup}"] * FULL_RUN / SETUPS[setup]["timestep"]
            rec[f"ratio_fast_{setup}"] = (loop + cost) / loop
        report["recording"][n] = rec
        print(f"  N={n:<4} {rec['fixed_s']:.3f} s + {1e6 * rec['per_row_s']:.0f} us per row = {cost:.2f} s for "
              f"{rows} rows; recording on / off: fast Euler 5us {rec['ratio_fast_Euler 5us']:.3f}x, "
              f"fast RK4 1ms {rec['ratio_fast_RK4 1ms']:.3f}x")

    report["scipy"] = {}
    if not args.no_scipy:
        print("\nSciPy solve_ivp (LSODA, rtol 1e-8, atol 1e-10) of the continuous-time loop (not a sampled-data "
              "simulation):")
        for n in (s for s in args.sizes if s in SCIPY_HORIZON):
            sc = scipy_case(n)
            sampled = 1e-6 * wall[f"N={n} fast Euler 5us"] * sc["horizon_s"] / SETUPS["Euler 5us"]["timestep"]
            sc["fast_euler_5us_same_horizon_s"] = sampled
            sc["ratio_fast_to_scipy"] = sampled / sc["wall_s"]
            report["scipy"][n] = sc
            print(f"  N={n:<4} {sc['horizon_s']:g} s: {sc['wall_s']:.2f} s wall, {sc['nfev']} right-hand sides, "
                  f"{sc['status']}; the sampled loop (fast, Euler 5 us) takes {sampled:.1f} s for the same horizon "
                  f"= {sc['ratio_fast_to_scipy']:.1f}x SciPy")
        left = [n for n in args.sizes if n not in SCIPY_HORIZON]
        if left:
            print(f"  N={left}: left out (LSODA's dense finite-difference Jacobian: 12N^2 entries, 6N right-hand "
                  "sides each)")

    if args.faithful:
        bare_run = bare_runner(scenario(6, "Euler 5us", steps=100000))
        print("\nfaithful scenario 1 (scenarios/scenario1.yaml: 60 s, Euler 5 us, fast backend), end to end:",
              flush=True)
        f = faithful_case(bare_run)
        report["faithful"] = f
        print(f"  {f['status']}, max |xi| {f['max_abs_xi']:.4f}, {f['steps']} steps: end to end "
              f"{f['end_to_end_s']:.1f} s wall, {f['end_to_end_cpu_s']:.1f} s CPU (loop {f['loop_s']:.1f} s wall); "
              f"its bare MuJoCo steps take {f['bare_steps_s']:.1f} s wall, {f['bare_steps_cpu_s']:.1f} s CPU -> "
              f"{f['ratio_to_bare']:.2f}x CPU, {f['wall_ratio_to_bare']:.2f}x wall")
        print_split(f)
        if f["recording_s"] is not None:
            print(f"  recording {f['recording_s']:.2f} s more -> recording on / off {f['recording_ratio']:.3f}x")

    if args.scenario2:
        bare_run = bare_runner(scenario(6, "RK4 1ms", steps=20000))
        f = faithful_case(bare_run, SCENARIO2, runs=SCENARIO2_RUNS)
        report["scenario2"] = f
        print(f"\nscenario2_1khz.yaml as shipped (60 s, RK4 1 ms, control 1 kHz, fast backend), {SCENARIO2_RUNS} runs "
              f"alternating with its bare MuJoCo steps: {f['status']}; the run's own loop wall time over the bare "
              f"steps on either side, per run: {', '.join(f'{r:.3f}x' for r in f['round_ratios'])}; fastest loop "
              f"{f['loop_s']:.3f} s against the fastest bare "
              f"{f['bare_steps_s']:.3f} s -> {f['loop_ratio_to_bare']:.3f}x; end to end {f['end_to_end_s']:.2f} s "
              f"({f['wall_ratio_to_bare']:.2f}x)", flush=True)
        print_split(f)

    print("\ntargets (ratios in this run):")
    report["targets"] = []
    if "faithful" in report:
        ratio = report["faithful"]["ratio_to_bare"]
        report["targets"].append({"case": "faithful scenario 1 end to end", "limit": FAITHFUL_TARGET,
                                  "ratio": ratio, "met": ratio <= FAITHFUL_TARGET})
        print(f"  {'faithful scenario 1 end to end':<30} {ratio:6.2f}x CPU  (<= {FAITHFUL_TARGET}x: "
              f"{'met' if ratio <= FAITHFUL_TARGET else 'MISSED'})")
    if "scenario2" in report:
        ratio = report["scenario2"]["loop_ratio_to_bare"]
        report["targets"].append({"case": "scenario2_1khz run's loop", "limit": SCENARIO2_TARGET, "ratio": ratio,
                                  "met": ratio <= SCENARIO2_TARGET})
        print(f"  {'scenario2_1khz run (wall)':<30} {ratio:6.2f}x wall (<= {SCENARIO2_TARGET}x: "
              f"{'met' if ratio <= SCENARIO2_TARGET else 'MISSED'})")
    for backend, n, limit in TARGETS:
        for setup in SETUPS:
            name = f"N={n} {backend} {setup}"
            if name in report["cases"]:
                ratio = report["cases"][name]["ratio_to_bare"]
                ok = ratio <= limit
                report["targets"].append({"case": name, "limit": limit, "ratio": ratio, "met": ok})
                print(f"  {name:<30} {ratio:6.2f}x CPU  (<= {limit}x: {'met' if ok else 'MISSED'})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(_plain(report), indent=2))
        print(f"\nfigures written to {args.json}")


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def _plain(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


if __name__ == "__main__":
    main()
