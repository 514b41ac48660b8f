"""Where a native control period's time goes, per block, beside the bare MuJoCo step.

For scenario 1 (Euler 5 us, the controller at every step, fast backend) with N = 6, 60 and 600 spacecraft
(ring graphs, as ``bench_loop.py`` builds them), in one process, each figure the minimum over the rounds
of CPU time per call:

- ``bare``: ``mj_step`` of the run's own plant without a control callback, as the run left it (turning,
  its motors holding the last command: the physics a run asks for);
- ``entry``: what the installed native callback adds to a step that is not a control instant (the
  address table, the clock, the schedule's early return: what every RK4 trial stage costs);
- ``period``: ``loop.native.period`` alone, called from compiled code on the run's own buffers;
- its blocks, each called the same way: the sensors (``sense_into``), the referee (``judge``), the
  controller's ``broadcast`` and ``law`` kernels; ``rest`` is the period minus those (network, leader
  rows, actuators, effort, the reported-xi comparison, views); ``no law x`` is the step and the period
  without the law against the bare step, what the testbed's own blocks cost.

The figures are the cost of one call on state that does not move (the plant is not stepped between
calls), so they isolate the code from the dynamics; ``bench_loop.py`` measures whole runs.

Run: python benchmarks/bench_period.py [--sizes 6 60 600] [--rounds R]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numba
import numpy as np
from bench_loop import light_setup, scenario
from bench_model import machine_line

from ppc_mj import api
from ppc_mj.loop import compiled, native
from ppc_mj.loop.layout import C_NEXT, CLOCK, LOOP, Loop
from ppc_mj.loop.referee import judge
from ppc_mj.loop.sensors import sense_into
from ppc_mj.maths.kernels import flat, grid


@numba.njit
def _periods(F: Any, L: Any, R: Any, quat: Any, omega: Any, speed: Any, ctrl: Any, xfrc: Any, reps: int) -> None:
    for _ in range(reps):
        native.period(F, L, R, quat, omega, speed, ctrl, xfrc, 0, 1e-3)


@numba.njit
def _sensors(F: Any, L: Any, R: Any, quat: Any, omega: Any, speed: Any, ctrl: Any, xfrc: Any, reps: int) -> None:
    n = L.view(np.int64)[Loop.n]
    for _ in range(reps):
        x = grid(L, Loop.x, n, 3)
        sense_into(quat, omega, x, x, False, x, grid(L, Loop.x_dot, n, 3), grid(L, Loop.omega_B, n, 3))


@numba.njit
def _referee(F: Any, L: Any, R: Any, quat: Any, omega: Any, speed: Any, ctrl: Any, xfrc: Any, reps: int) -> None:
    n = L.view(np.int64)[Loop.n]
    for _ in range(reps):
        judge(R, quat, omega, grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), flat(L, Loop.leader, 9), 1e-3)


@numba.njit
def _broadcast(F: Any, L: Any, R: Any, quat: Any, omega: Any, speed: Any, ctrl: Any, xfrc: Any, reps: int) -> None:
    h = L.view(np.int64)
    n, bw = h[Loop.n], h[Loop.bw]
    for _ in range(reps):
        native.broadcast(F, grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), grid(L, Loop.send, n, bw))


@numba.njit
def _law(F: Any, L: Any, R: Any, quat: Any, omega: Any, speed: Any, ctrl: Any, xfrc: Any, reps: int) -> None:
    h = L.view(np.int64)
    n, ne, bw = h[Loop.n], h[Loop.ne], h[Loop.bw]
    for _ in range(reps):
        native.law(F, grid(L, Loop.x, n, 3), grid(L, Loop.x_dot, n, 3), grid(L, Loop.inbox, ne, bw),
                   flat(L, Loop.ones, ne), grid(L, Loop.leader_x, n, 3), grid(L, Loop.leader_x_dot, n, 3), 1e-3,
                   grid(L, Loop.u_B, n, 3), grid(L, Loop.diag, n, h[Loop.dw]))


BLOCKS: dict[str, Callable[..., None]] = {"sensors": _sensors, "referee": _referee, "broadcast": _broadcast,
                                          "law": _law}


def captured_period(n: int) -> compiled.CompiledPeriod:
    """The compiled period of a short scenario-1 run of N agents, its buffers as the run left them."""
    seen: dict[str, compiled.CompiledPeriod] = {}
    installed = compiled.CompiledPeriod.installed

    def spy(self: compiled.CompiledPeriod) -> Any:
        seen["period"] = self
        return installed(self)

    compiled.CompiledPeriod.installed = spy
    try:
        api.simulate(scenario(n, "Euler 5us", steps=20))
    finally:
        compiled.CompiledPeriod.installed = installed
    return seen["period"]


def per_call(run: Callable[[int], None], reps: int) -> float:
    """CPU us per call of ``run(reps)`` (after a warm-up call)."""
    run(2)
    c0 = time.thread_time()
    run(reps)
    return 1e6 * (time.thread_time() - c0) / reps


def measure(cp: compiled.CompiledPeriod, reps: int) -> dict[str, float]:
    """One round of every figure for the captured period ``cp``."""
    plant, n = cp.plant, cp.plant.n
    m, d = plant.model, plant.data
    quat = np.ascontiguousarray(d.qpos.reshape(n, -1)[:, 3:7])
    omega = np.ascontiguousarray(d.qvel.reshape(n, -1)[:, 3:6])
    args = (cp.F, cp.L, cp.referee.R, quat, omega, np.zeros((n, 0)), d.ctrl.reshape(n, -1), d.xfrc_applied)
    h = cp.L.view(np.int64)
    h[Loop.chunk0], h[Loop.chunk_len], h[Loop.halt] = 0, 1, 0
    out: dict[str, float] = {}
    mujoco.set_mjcb_control(None)
    out["bare"] = per_call(lambda k: mujoco.mj_step(m, d, nstep=k), reps)
    with cp.installed():
        LOOP.view(cp.L, "clock", CLOCK)[C_NEXT] = 1e15  # no instant is due: every call returns early
        out["stepped"] = per_call(lambda k: mujoco.mj_step(m, d, nstep=k), reps)
    out["period"] = per_call(lambda k: _periods(*args, k), reps)
    for name, block in BLOCKS.items():
        out[name] = per_call(lambda k, block=block: block(*args, k), reps)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 60, 600])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    print(f"{machine_line()}, numba {numba.__version__}, load average {os.getloadavg()[0]:.2f}")
    print("CPU us per call, min over rounds; x bare = ratio to the bare Euler 5 us step of the same N")
    names = ["bare", "entry", "period", *BLOCKS, "rest"]
    print(f"  {'N':>5}" + "".join(f"{k:>11}" for k in names) + f"{'step+cb x':>11}{'no law x':>11}")
    with light_setup():
        for n in args.sizes:
            cp = captured_period(n)
            reps = max(20, 20_000 // n)
            best: dict[str, float] = {}
            for r in range(args.rounds):
                for k, v in measure(cp, reps).items():
                    best[k] = min(best.get(k, np.inf), v)
                print(f"  N={n} round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)
            best["entry"] = best.pop("stepped") - best["bare"]
            best["rest"] = best["period"] - sum(best[name] for name in BLOCKS)
            ratio = (best["bare"] + best["entry"] + best["period"]) / best["bare"]
            free = ratio - best["law"] / best["bare"]
            print(f"  {n:>5}" + "".join(f"{best[k]:>11.3f}" for k in names) + f"{ratio:>11.2f}{free:>11.2f}")
    print("step+cb x: (bare + entry + period) / bare, the control instant's cost when every step is one; no law x: "
          "the same less the law, what the testbed's own blocks cost with a controller that took no time")


if __name__ == "__main__":
    main()
