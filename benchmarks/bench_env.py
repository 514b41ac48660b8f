"""Environment steps per second beside the bare physics of the same copies, without and with sensors.

    python benchmarks/bench_env.py [--seconds 1] [--copies 1,8,32] [--repeat 3]
                                   [--scenario scenarios/scenario1_1khz.yaml]
                                   [--sensors scenarios/navigation/scenario1_1khz_mekf.yaml]

For each scenario (the ideal attitude and rate, then the star tracker, gyro and MEKF of the navigation
scenario; or a chain scenario's robot arms, ``--scenario scenarios/arms/arm2_scenario1.yaml --sensors none``),
episodes of ``--seconds`` per environment: one ``FormationAttitudeEnv`` (a PettingZoo step:
dictionaries in and out) and ``VectorFormationEnv`` with B copies in one model. One env step is one control
period (1 ms on the default scenarios: RK4, six spacecraft a copy; 0.2 ms on the arms'), with a rate-damping
action. A chain's copy has a MuJoCo model of its own (``envs.chains``): its bare physics is ``mj_step`` of each
copy's model. Printed:
copy-steps/s (env steps x copies; agent-steps are six times more), the bare physics of the same copies (MuJoCo's
``mj_step`` alone for a control period, on a copy of the environment's model and first state, timed
in bursts of as many control periods between bursts of env steps, so that both see the same load) and the
ratio of the two step times, in wall clock and in this process's CPU time; of ``--repeat`` episodes, the
one of the median ratio. The machine is shared: compare the ratios, which one run measures under one load.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ppc_mj import load_scenario
from ppc_mj.envs import FormationAttitudeEnv, VectorFormationEnv

ROOT = Path(__file__).parents[1]
DEFAULT = ROOT / "scenarios" / "scenario1_1khz.yaml"
SENSORS = ROOT / "scenarios" / "navigation" / "scenario1_1khz_mekf.yaml"
BURST = 100  # env steps between two bursts of bare physics (as many control periods), so both see one load


@dataclass
class Timing:
    """One environment's episodes: copy-steps, and the time per env step and per control period of bare
    physics, in wall-clock and in this process's CPU time (which other work on the machine inflates less)."""

    copy_steps: int = 0
    wall: float = 0.0  # [s] of all env steps
    cpu: float = 0.0
    bare_wall: float = 0.0  # [s] of all bare bursts
    bare_cpu: float = 0.0
    steps: int = 0  # env steps (= bare control periods)

    @property
    def rate(self) -> float:
        """Copy-steps per second of wall clock."""
        return self.copy_steps / self.wall

    def bare_rate(self, copies: int) -> float:
        """Copy-steps per second of bare physics (wall clock)."""
        return copies * self.steps / self.bare_wall

    @property
    def ratio(self) -> float:
        """Env step over bare step, wall clock."""
        return self.wall / self.bare_wall

    @property
    def cpu_ratio(self) -> float:
        """Env step over bare step, CPU time."""
        return self.cpu / self.bare_cpu


def timed(env_steps: Callable[[int], int], copies: int, plants: list[Any], spc: int) -> Timing:
    """An episode of ``env_steps(BURST)`` bursts (each returns how many env steps it took, 0 when the
    episode is over), each followed by as many control periods of bare physics on a copy of the models (the
    environment's ``plants``: one for every copy, or one per copy)."""
    bare = []
    for plant in plants:
        d = mujoco.MjData(plant.model)
        d.qpos[:], d.qvel[:], d.ctrl[:] = plant.data.qpos, plant.data.qvel, plant.data.ctrl
        bare.append((plant.model, d))
    out = Timing()
    while True:
        w, c = time.perf_counter(), time.process_time()
        steps = env_steps(BURST)
        out.wall += time.perf_counter() - w
        out.cpu += time.process_time() - c
        if not steps:
            return out
        out.steps += steps
        out.copy_steps += copies * steps
        w, c = time.perf_counter(), time.process_time()
        for model, d in bare:
            mujoco.mj_step(model, d, nstep=spc * steps)
        out.bare_wall += time.perf_counter() - w
        out.bare_cpu += time.process_time() - c


def median(runs: list[Timing]) -> Timing:
    """The run of the median ratio of env to bare step time."""
    return sorted(runs, key=lambda r: r.ratio)[len(runs) // 2]


def episodes(env: Any, copies: int, act: Callable[[Any], Any], over: Callable[[], bool], repeat: int) -> Timing:
    """``repeat`` episodes of ``env`` with the action ``act(obs)`` until ``over()``: the median."""
    runs = []
    for _ in range(repeat):
        obs = env.reset()[0]

        def steps(burst: int) -> int:
            nonlocal obs
            for k in range(burst):
                if over():
                    return k
                obs = env.step(act(obs))[0]
            return burst

        engine = env.engine
        runs.append(timed(steps, copies, getattr(engine, "plants", [engine.plant]), engine.spc))
    return median(runs)


def damping(env: Any) -> tuple[slice, float]:
    """Where the rates sit in an observation row and the damping gain: a spacecraft's gyro rate, 0.5 N m s, or a
    chain's joint rates, 5 N m s."""
    p = env.scenario.p
    return (slice(p, 2 * p), 5.0) if env.scenario.is_chain else (slice(6, 9), 0.5)


def bench_parallel(scenario: Path, seconds: float, repeat: int = 1) -> Timing:
    """PettingZoo episodes of ``seconds``: of ``repeat``, the median."""
    env = FormationAttitudeEnv(scenario, overrides=[f"duration={seconds}"])
    rates, gain = damping(env)
    return episodes(env, 1, lambda obs: {a: -gain * o[rates] for a, o in obs.items()}, lambda: not env.agents,
                    repeat)


def bench_vector(scenario: Path, seconds: float, copies: int, repeat: int = 1) -> Timing:
    """Batched episodes of ``seconds`` (until every copy has ended one): of ``repeat``, the median."""
    env = VectorFormationEnv(scenario, copies, overrides=[f"duration={seconds}"])
    rates, gain = damping(env)
    return episodes(env, copies, lambda obs: -gain * obs[:, :, rates], lambda: env.done, repeat)


def machine() -> str:
    """What the figures were measured on."""
    return f"{platform.machine()} {platform.system()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, default=DEFAULT, help="without sensors")
    p.add_argument("--sensors", default=str(SENSORS), help="with spacecraft.sensors and the MEKF ('none': skip)")
    p.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per episode")
    p.add_argument("--copies", default="1,8,32", help="comma-separated batch sizes of the vector env")
    p.add_argument("--repeat", type=int, default=3, help="episodes per environment (the median is printed)")
    args = p.parse_args()
    copies = [int(c) for c in args.copies.split(",")]
    print(f"{date.today()}, {machine()}, load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'scenario':<18}{'env':<26}{'copy-steps/s':>13}{'bare':>9}{'env/bare':>10}{'(CPU)':>7}{'wall [s]':>10}")
    first = "chains" if load_scenario(args.scenario).is_chain else "no sensors"
    cases = [(first, args.scenario)] + ([] if args.sensors == "none" else [("sensors + MEKF", Path(args.sensors))])
    for label, path in cases:
        bench_parallel(path, 0.01)  # compile and cache outside the timing
        rows = [("FormationAttitudeEnv", 1, bench_parallel(path, args.seconds, args.repeat))]
        rows += [(f"VectorFormationEnv B={b}", b, bench_vector(path, args.seconds, b, args.repeat)) for b in copies]
        for name, b, r in rows:
            print(f"{label:<18}{name:<26}{r.rate:>13.0f}{r.bare_rate(b):>9.0f}{r.ratio:>10.2f}{r.cpu_ratio:>7.2f}"
                  f"{r.wall:>10.2f}")
    print(f"load average at the end: {' '.join(f'{v:.1f}' for v in np.round(os.getloadavg(), 1))}")


if __name__ == "__main__":
    main()
