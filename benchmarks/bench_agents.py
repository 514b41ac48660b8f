"""Cost per control period of one law written three ways: per agent (``ppc_mj.AgentController``, local by
construction: ``examples/pd_agent.py``), vectorised (``ppc_mj.Controller``: ``examples/pd_consensus.py``), which
the loop probes for locality during the run, and the same vectorised law with the probe switched off; the
built-in fast PPC beside them.

    python benchmarks/bench_agents.py [--seconds 1] [--sizes 6 60] [--rounds 3]

Scenario 1 at 1 kHz (RK4, 1 ms) with N spacecraft on a ring (the leader seen by agent 1). Each figure is the
runner's own wall time of its stepping loop (``metrics.wall_time_s``) per control period, the minimum over
the rounds (cases alternate within a round; the machine is shared). The per-agent and the vectorised runs
give the same torques to the bit (checked here). The probe runs PROBE_INSTANTS x (min(N, PROBE_MOVERS) + 2)
copies x PROBE_PERIODS extra controller periods per run, whatever its length.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import os
import time
from pathlib import Path
from unittest import mock

import numpy as np
import yaml
from bench_model import machine_line

from ppc_mj.api import scenario_from_dict, simulate
from ppc_mj.loop import runner
from ppc_mj.loop.probe import PROBE_INSTANTS, PROBE_MOVERS, PROBE_PERIODS
from ppc_mj.maths.graph import ring

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "scenario1_1khz.yaml"
LAWS = {"per agent": f"{ROOT}/examples/pd_agent.py:PDAgent",
        "vectorised, probed": f"{ROOT}/examples/pd_consensus.py:PDConsensus",
        "vectorised, no probe": f"{ROOT}/examples/pd_consensus.py:PDConsensus",
        "built-in fast PPC": "ppc"}


def scenario(n: int, seconds: float, law: str) -> object:
    """Scenario 1 at 1 kHz with n spacecraft on a ring, run by ``law`` at its default gains."""
    raw = copy.deepcopy(yaml.safe_load(SCENARIO.read_text()))
    raw["duration"] = seconds
    raw["spacecraft"]["count"] = n
    raw["graph"] = {"neighbors": ring(n), "offsets": {}}
    if law != "ppc":
        raw["controller"] = {"type": law, "performance": raw["controller"]["performance"]}
    return scenario_from_dict(raw, SCENARIO.parent)


def timed(scn: object, probe: bool) -> tuple[float, np.ndarray]:
    """(loop wall time per control period [us], the torques) of one run."""
    off = mock.patch.object(runner, "probe_instants", lambda *a, **k: [])
    with contextlib.nullcontext() if probe else off:
        result = simulate(scn)
    assert result.status == "completed", result.message
    periods = scn.steps // scn.steps_per_control
    return 1e6 * result.loop["wall_time_s"] / periods, result.series["u"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per run")
    p.add_argument("--sizes", type=int, nargs="+", default=[6, 60])
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    print(f"{'N':>4}  {'law':<22}{'us/period':>11}{'x vectorised, no probe':>24}")
    for n in args.sizes:
        cases = {name: scenario(n, args.seconds, law) for name, law in LAWS.items()}
        for name in cases:  # compile and cache outside the timing
            timed(scenario(n, 0.01, LAWS[name]), name != "vectorised, no probe")
        best: dict[str, float] = {name: np.inf for name in cases}
        torques: dict[str, np.ndarray] = {}
        for _ in range(args.rounds):
            for name, scn in cases.items():
                us, torques[name] = timed(scn, name != "vectorised, no probe")
                best[name] = min(best[name], us)
        assert np.array_equal(torques["per agent"], torques["vectorised, probed"]), "the two forms differ"
        ref = best["vectorised, no probe"]
        for name, us in best.items():
            print(f"{n:>4}  {name:<22}{us:>11.0f}{us / ref:>24.2f}")
        extra = PROBE_INSTANTS * (min(n, PROBE_MOVERS) + 2) * PROBE_PERIODS
        periods = int(round(args.seconds * 1000))
        print(f"      probe: {extra} extra controller periods per run ({100 * extra / periods:.1f} % of this "
              f"run's {periods})")
    print(machine_line())
    print(f"{time.strftime('%Y-%m-%d')}, load {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
