"""The compiled law of eqs. (3), (7a)-(7d) on chains of joints over full horizons, in the minimal closed loop of
``tests/chain_loop.py`` (MuJoCo, the law, the referee; no scenario file): six planar two-link arms on the
paper's scenario 1 graph, and six spatial three-joint arms on its scenario 2 ring with a faster leader.

For each it prints the control-rate rule's verdict (``maths.feasibility`` with kappa sampled over the arm's
configurations) at the rate used, the referee's max |xi| and first instant outside the envelope, |xi| at the
end, and the wall time per simulated second; then a run of the planar arms at a rate the rule rejects (when it
predicted the loss and when the envelope was breached); and two runs with the true parameters and no adaptation,
compared bit for bit.

Run: python benchmarks/chain_loop.py [--duration 8]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_model import machine_line
from chain_loop import ARM3_LEADER, SCENARIO2_GRAPH, ChainLoop, ChainRun, exact, run


def report(name: str, cfg: ChainLoop, r: ChainRun) -> None:
    f = r.feasibility
    outside = r.figures["first_outside"]
    print(f"{name}: {cfg.model}, {cfg.n} agents, {cfg.duration:g} s at {cfg.control_rate:g} Hz, rho_inf "
          f"{cfg.rho_inf:g}, l {cfg.decay:g}/s, theta_hat(0) within {100 * cfg.spread:.0f} %, Gamma {cfg.Gamma:g}")
    print(f"  rule: {'holds' if f.feasible else 'fails'}; needs {f.required_control_rate_hz:.3g} Hz "
          f"(kappa {f.kappa:.3f}); predicted loss at "
          f"{'-' if f.predicted_failure_time is None else f'{f.predicted_failure_time:.3f} s'}")
    end = f"|xi| at the end {np.abs(r.xi[-1]).max():.4f}" if r.breach is None else str(r.breach)
    print(f"  referee: max |xi| {r.figures['max_abs_xi']:.4f}, first outside "
          f"{'never' if outside is None else f'{outside:.3f} s'}; {end}")
    simulated = cfg.duration if r.breach is None else r.breach.t
    print(f"  wall {r.wall_time:.1f} s, {r.wall_time / simulated:.2f} s per simulated second")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0)
    args = parser.parse_args()
    print(f"{time.strftime('%Y-%m-%d %H:%M')}; {machine_line()}")
    arm2 = ChainLoop(duration=args.duration, control_rate=5000.0)
    arm3 = replace(arm2, model="arm3.xml", neighbors=dict(SCENARIO2_GRAPH), leader=ARM3_LEADER)
    for name, cfg in (("arm2, scenario 1 graph", arm2), ("arm3, scenario 2 ring", arm3),
                      ("arm2 at a rejected rate", replace(arm2, control_rate=500.0))):
        report(name, cfg, run(cfg))
    cfg = exact(arm2)
    first, second = run(cfg), run(cfg)
    report("arm2, theta_hat = theta, Gamma = 0", cfg, first)
    same = all(a.tobytes() == b.tobytes() for a, b in zip(first.series(), second.series(), strict=True))
    print(f"  two runs bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
