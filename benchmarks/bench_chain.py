"""The chain agents' model (``agents.chain.ChainModel``) on the control path, batched against per agent.

``ChainModel`` evaluates a batch of agents on one Pinocchio model of ``copies`` chains side by side, one call per
quantity for that many agents; ``per agent`` is the evaluation it replaces, kept here only as the reference: one
call on the single chain per agent (``PerAgent``: the same arithmetic, so both give the same bits). In one
process, with interleaved rounds (each figure the minimum over them), it prints

- µs per control period of the PPC reference backend (``PPCController.command``: eqs. 3, 7a-7d with the
  regressor from Pinocchio) on the shipped arm scenarios' data with N = 6 and N = 60 agents (a ring for 60,
  the leader seen by agent 1), and of the regressor alone, per agent and batched, with their ratio;
- at N = 60, µs per regressor call against the number of copies per call (the chunk the model picks marked):
  Pinocchio fills and returns the whole dense regressor of the copies, (k P) x (k 10 bodies), so one model of
  every agent costs N^2 and a chunk of them least;
- the loop's wall time, its real-time factor (simulated / wall seconds) and the process's CPU time of whole
  runs of both shipped arm scenarios (8 s at 5 kHz), per agent and batched, taking turns.

Run: python benchmarks/bench_chain.py [--rounds R] [--sizes 6 60] [--no-runs] [--run-rounds R]
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import yaml
from bench_model import machine_line

from ppc_mj.agents.chain import ChainModel
from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.controllers import build_controller
from ppc_mj.controllers.base import Inbox, LeaderView, Measurement
from ppc_mj.maths.graph import ring
from ppc_mj.scenario.build import Scenario

MEASURES = ("ppc_mj", "models", "scenarios/arms")
ROOT = Path(__file__).resolve().parents[1]
ARMS = {"arm2": ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml",
        "arm3": ROOT / "scenarios" / "arms" / "arm3_scenario2.yaml"}
CALL_SECONDS = 0.2  # wall time of one timed round of one case
EVALUATIONS = {"per agent": True, "batched": False}  # label -> under ``per_agent``
SWEEP = (1, 2, 4, 6, 9, 12, 17, 24, 36, 60)  # copies per call at N = 60


def _per_agent(self: ChainModel, f: Callable[..., Any], *args: np.ndarray) -> np.ndarray:
    """``ChainModel._each_agent`` as one Pinocchio call per agent on the single chain."""
    m, d = self.pin_model, self.pin_data
    return np.stack([f(m, d, *rows) for rows in zip(*args, strict=True)])


@contextlib.contextmanager
def per_agent() -> Iterator[None]:
    """Every ChainModel evaluates its agents one Pinocchio call each (the reference)."""
    with mock.patch.object(ChainModel, "_each_agent", _per_agent):
        yield


def arm_scenario(name: str, n: int) -> Scenario:
    """The shipped scenario of ``name``, with n agents on a ring (agent 1 sees the leader) unless n = 6, each
    formation offset c_i = 0.15 cos(2 pi (i - 1) / n + j) rad for joint j."""
    if n == 6:
        return load_scenario(ARMS[name])
    raw = yaml.safe_load(ARMS[name].read_text())
    P = len(raw["leader"]["offset"])
    raw["agents"]["count"] = n
    c = 0.15 * np.cos(2 * np.pi * np.arange(n)[:, None] / n + np.arange(P)[None, :])
    raw["graph"] = {"neighbors": ring(n), "formation": {i + 1: c[i].round(3).tolist() for i in range(n)}}
    return scenario_from_dict(raw, ARMS[name].parent)


def period_case(scn: Scenario) -> Callable[[], object]:
    """One control period of the scenario's controller at t = 0 on its initial state (theta_hat moves a period
    per call, far too little to change the cost)."""
    ctrl = build_controller(scn)
    x, x_dot = np.array(scn.x_init), np.array(scn.x_dot_init)
    src = ctrl.setup.graph.src
    meas = Measurement(x, x_dot, np.zeros((scn.n, 0)))
    x0, x0_dot, x0_ddot = scn.leader.evaluate(0.0)
    sees = np.asarray(ctrl.setup.leader_access, dtype=bool)
    rows = [np.where(sees[:, None], v, np.nan) for v in (x0, x0_dot, x0_ddot)]
    leader = LeaderView(*np.broadcast_arrays(*rows), sees)
    theta_hat = np.asarray(scn.controller.theta_hat0, dtype=float).reshape(scn.n, -1)

    def call() -> object:
        inbox = Inbox(np.ones(len(src)), {"x": x[src], "x_dot": x_dot[src], "theta_hat": theta_hat[src]})
        return ctrl.command(0.0, meas, inbox, leader)
    return call


def regressor_case(scn: Scenario, copies: int | None = None) -> Callable[[], object]:
    """The controller's regressor Y(x, x_dot, v_d, v_d_dot) at random arguments, ``copies`` per call."""
    model = scn.kind.structure()
    if copies is not None:
        model.copies = copies
    rng = np.random.default_rng(0)
    a, b, c, d = rng.normal(size=(4, scn.n, model.P))
    return lambda: model.regressor(a, b, c, d)


def per_call(fn: Callable[[], object]) -> float:
    """CPU µs per call of ``fn`` over about CALL_SECONDS (calibrated on one call): the process's own time, which
    other work on the shared cores disturbs less than the wall clock."""
    start = time.process_time()
    fn()
    reps = max(3, int(CALL_SECONDS / max(time.process_time() - start, 1e-6)))
    start = time.process_time()
    for _ in range(reps):
        fn()
    return 1e6 * (time.process_time() - start) / reps


def timed(cases: dict[str, tuple[Callable[[], object], bool]], rounds: int) -> dict[str, float]:
    """min over interleaved rounds of CPU µs per call of each case (``True``: under ``per_agent``)."""
    best = {k: np.inf for k in cases}
    for _ in range(rounds):
        for name, (fn, reference) in cases.items():
            with per_agent() if reference else contextlib.nullcontext():
                best[name] = min(best[name], per_call(fn))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="*", default=[6, 60])
    parser.add_argument("--no-runs", action="store_true", help="skip the whole scenario runs")
    parser.add_argument("--run-rounds", type=int, default=2, help="whole runs of each scenario per evaluation")
    args = parser.parse_args()
    print(f"{time.strftime('%Y-%m-%d %H:%M')}; {machine_line()}")

    print("\nCPU µs per call (min of interleaved rounds); ratio = per agent / batched")
    print("| arm | N | copies per call | period, per agent | period, batched | ratio | regressor, per agent "
          "| regressor, batched | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ARMS:
        for n in args.sizes:
            scn = arm_scenario(name, n)
            period, reg = period_case(scn), regressor_case(scn)
            t = timed({"pa": (period, True), "b": (period, False), "rpa": (reg, True), "rb": (reg, False)},
                      args.rounds)
            with per_agent():
                ref = regressor_case(scn)()
            bits = "same bits" if np.array_equal(ref, reg()) else "BITS DIFFER"
            print(f"| {name} | {n} | {scn.kind.structure().copies} | {t['pa']:.0f} | {t['b']:.0f} | "
                  f"{t['pa'] / t['b']:.2f}x | {t['rpa']:.0f} | {t['rb']:.0f} | {t['rpa'] / t['rb']:.2f}x ({bits}) |")

    print("\nregressor at N = 60: CPU µs per call against copies per call (* the model's choice)")
    for name in ARMS:
        scn = arm_scenario(name, 60)
        chosen = scn.kind.structure().copies
        sweep = timed({str(k): (regressor_case(scn, k), False) for k in sorted({*SWEEP, chosen})}, args.rounds)
        print(f"  {name}: " + ", ".join(f"{k}{'*' * (int(k) == chosen)}: {v:.0f}" for k, v in sweep.items()))

    if args.no_runs:
        return
    print(f"\nwhole runs of the shipped scenarios, {args.run_rounds} per evaluation taking turns, the fastest of "
          "each: the loop's wall s and the process's CPU s, real-time factor = simulated s / loop wall s")
    for path in ARMS.values():
        scn = load_scenario(path)
        wall, cpu = {k: np.inf for k in EVALUATIONS}, {k: np.inf for k in EVALUATIONS}
        for _ in range(args.run_rounds):
            for label, reference in EVALUATIONS.items():
                with per_agent() if reference else contextlib.nullcontext():
                    start = time.process_time()
                    result = simulate(scn)
                    cpu[label] = min(cpu[label], time.process_time() - start)
                wall[label] = min(wall[label], result.loop["wall_time_s"])
                assert result.status == "completed", result.message
        for label in EVALUATIONS:
            print(f"  {path.name} ({scn.duration:g} s) {label}: loop {wall[label]:.2f} s wall, real-time factor "
                  f"{scn.duration / wall[label]:.2f}; simulate() {cpu[label]:.2f} s CPU")
        print(f"  {path.name}: per agent / batched: wall {wall['per agent'] / wall['batched']:.2f}x, CPU "
              f"{cpu['per agent'] / cpu['batched']:.2f}x")


if __name__ == "__main__":
    main()
