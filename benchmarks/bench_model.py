"""Cost of one batched model evaluation beside one physics step of the same N-spacecraft plant.

Times AttitudeModel.regressor(q, q_dot, v, v_dot) and AttitudeModel.mass_matrix(q) for N agents, and a
bare mujoco.mj_step (no control callback) of Plant.build(N, ...) with RK4 and with Euler, for N = 6 and
N = 600. All cases run in one process; the repeats of the cases are interleaved (so that a slow spell
of the machine hits every case alike) and each figure is the minimum over repeats of the mean time of
one call within a repeat.

Run: python benchmarks/bench_model.py [--repeats R]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin

from ppc_mj.maths.model import AttitudeModel
from ppc_mj.physics.plant import Plant

THETA = np.array([4.0, 3.5, 4.5, 0.5, 0.25, 0.35])  # the paper's inertia, THETA_NAMES order
SIZES = (6, 600)
TARGET_S = 0.02  # wall time of one repeat of one case


def machine_line() -> str:
    return (f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} CPUs, python {platform.python_version()}, mujoco {mujoco.__version__}, "
            f"pin {pin.__version__}, numpy {np.__version__}")


def cases(rng: np.random.Generator) -> dict[str, Callable[[], object]]:
    model = AttitudeModel(THETA)
    out: dict[str, Callable[[], object]] = {}
    for n in SIZES:
        axis = rng.normal(size=(n, 3))
        q = axis / np.linalg.norm(axis, axis=-1, keepdims=True) * rng.uniform(0.05, 2.0, size=(n, 1))
        qd, v, vd = rng.normal(size=(3, n, 3))
        out[f"regressor N={n}"] = lambda q=q, qd=qd, v=v, vd=vd: model.regressor(q, qd, v, vd)
        out[f"mass_matrix N={n}"] = lambda q=q: model.mass_matrix(q)
        for integrator in ("RK4", "Euler"):
            plant = Plant.build(n, THETA, integrator=integrator)
            plant.set_attitude(q, rng.normal(size=(n, 3)))
            plant.torque[:] = rng.normal(size=(n, 3)) * 0.1
            out[f"mj_step {integrator} N={n}"] = (
                lambda m=plant.model, d=plant.data: mujoco.mj_step(m, d)
            )
    return out


def calibrate(fn: Callable[[], object]) -> int:
    """Calls per repeat so that one repeat takes about TARGET_S."""
    fn()
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    return max(1, int(TARGET_S / one))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    mujoco.set_mjcb_control(None)  # a bare mj_step
    bench = cases(np.random.default_rng(0))
    calls = {name: calibrate(fn) for name, fn in bench.items()}
    best = dict.fromkeys(bench, np.inf)
    for _ in range(args.repeats):
        for name, fn in bench.items():  # interleaved: every case once per repeat
            k = calls[name]
            t0 = time.perf_counter()
            for _ in range(k):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / k)

    us = {name: 1e6 * t for name, t in best.items()}
    print(machine_line())
    print(f"repeats {args.repeats} (interleaved), figure = min over repeats of the mean per call")
    width = max(map(len, us))
    for name, value in us.items():
        n = int(name.rsplit("=", 1)[1])
        print(f"  {name:<{width}} {value:11.2f} us   ({value / n:8.3f} us per spacecraft)")
    print("ratios (model evaluation / one physics step of the same N):")
    for n in SIZES:
        for fn_name in ("regressor", "mass_matrix"):
            for integrator in ("RK4", "Euler"):
                ratio = us[f"{fn_name} N={n}"] / us[f"mj_step {integrator} N={n}"]
                print(f"  N={n:<4} {fn_name:<11} / mj_step {integrator:<5} {ratio:9.3f}")
    for name in ("regressor", "mass_matrix", "mj_step RK4", "mj_step Euler"):
        scale = us[f"{name} N={SIZES[1]}"] / us[f"{name} N={SIZES[0]}"]
        print(f"  {name:<13} N={SIZES[1]} / N={SIZES[0]}: {scale:8.1f} (agents x{SIZES[1] // SIZES[0]})")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
