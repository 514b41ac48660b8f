"""The low-grade table of docs/navigation.md: `scenario1_1khz_lowgrade.yaml` (a leader at rest, coarse star
tracker, low-cost MEMS gyro, K_p = 1e-5) run for its 20 s at each rho_inf of RHO_INF and each of SEEDS (150
runs, about ten minutes on 2 shared cores): how many held the envelope on the truth, and, from the runs at the
largest rho_inf (all held), 3 x RMS of the estimation part of e over the run's second half beside the in-run
floor `validate` prints, with the filters' NEES. Then the date and machine.

    python docs/figures/navigation_lowgrade.py
"""

from __future__ import annotations

import datetime
import os
import platform
import sys

import numpy as np
from _common import SIMULATION, scenario, table

import ppc_mj
from ppc_mj.scenario.analysis import noise_floor

MEASURES = (*SIMULATION, "scenarios/navigation")
CHEAP = False  # 150 runs of 20 s: the page names this command, the date and the machine
PATH = "navigation/scenario1_1khz_lowgrade.yaml"
SEEDS = range(1, 31)
RHO_INF = (1.5e-3, 2e-3, 2.5e-3, 3e-3, 4e-3)


def verdict(m: dict) -> str:
    """held, or where the truth first left the envelope (or the controller's own xi ended the run)."""
    if m["status"] == "completed" and not m["envelope_violated"]:
        return "held"
    return "left" if m["envelope_violated"] else m["status"]


def main() -> None:
    rows, est, nees = [], [], []
    for rho_inf in RHO_INF:
        scn = ppc_mj.load_scenario(scenario(PATH), [f"controller.performance.rho_inf={rho_inf}"])
        nf = noise_floor(scn)
        verdicts, first, xi = [], [], []
        for seed in SEEDS:
            r = ppc_mj.simulate(ppc_mj.load_scenario(scenario(PATH), [f"controller.performance.rho_inf={rho_inf}",
                                                                        f"seed={seed}"]))
            m = r.metrics
            verdicts.append(verdict(m))
            xi.append(m["max_abs_xi"])
            if m["first_violation_time"] is not None:
                first.append(m["first_violation_time"])
            if rho_inf == RHO_INF[-1]:
                est.append(r.series["reported_e"] - r.series["e"])
                nees.append(r.series["nav_nees"])
                t = r.series["t"]
            print(f"  rho_inf {rho_inf:g} seed {seed}: {verdicts[-1]}", file=sys.stderr, flush=True)
        below = "no" if nf.holds else f"yes, from t = {nf.below[0]:.3g} s"
        rows.append([f"{rho_inf:g}", below, f"{verdicts.count('held')} of {len(SEEDS)}",
                     "-" if not first else f"{min(first):.1f} … {max(first):.1f} s", f"{np.median(xi):.2f}"])
    print(table(["rho_inf", "`validate` warns (rho(t) under the in-run floor)", "held the envelope (truth)",
                 "first left it", "median max \\|ξ\\|"], rows))
    est = np.stack(est)
    late = t >= 0.5 * scn.duration
    measured = 3.0 * np.sqrt(np.mean(est[:, late] ** 2, axis=(0, 1)))  # (N, 3), pooled over the seeds
    i, c = np.unravel_index(np.argmax(nf.late_by_agent), measured.shape)
    pooled = float(np.sqrt(np.mean((measured / nf.late_by_agent) ** 2)))
    print()
    print(table(["in-run floor, second half (`validate`)", "steady state (`validate`)",
                 f"3 x RMS of e's estimation part there ({len(SEEDS)} seeds at rho_inf = {RHO_INF[-1]:g})",
                 "measured / floor - 1", "over all agents and axes", "NEES mean (9 states)"],
                [[f"{nf.late:.3g}", f"{nf.steady:.3g}", f"{measured[i, c]:.3g} (agent {i + 1}, {'xyz'[c]})",
                  f"{measured[i, c] / nf.late - 1:+.0%}", f"{pooled - 1:+.0%}", f"{np.mean(nees):.2f}"]]))
    print(f"\n(`python docs/figures/navigation_lowgrade.py`, {datetime.date.today().isoformat()}, "
          f"{platform.machine()} {platform.system()}, {os.cpu_count()} cores, Python {platform.python_version()})")


if __name__ == "__main__":
    main()
