"""The table of docs/falsification.md: ``ppc-mj falsify`` with cmaes and random at the same budget, five
repeats each, on PPC within the control-rate rule, PPC at 1 kHz with rho_inf below the rule's bound, and the
two baselines, all over the same box (initial attitudes, the leader's frequency and cone, the inertia within
+-10 %, the initial estimates' error and the start of a link-loss window). To fit a shared machine the
horizon is short (DURATION) and the envelope decays ten times faster than the paper's (DECAY), so that
the rule's predicted instability below its bound falls inside the horizon. About 30 min on 2 loaded cores.

    python docs/figures/falsify_table.py
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

from _common import SIMULATION, STUDIES, scenario, table

from ppc_mj.api import load_scenario, scenario_from_dict
from ppc_mj.scenario.analysis import feasibility
from ppc_mj.studies.backends import open_backend
from ppc_mj.studies.falsify import _trial_folders, falsify, make_search, report

MEASURES = (*SIMULATION, *STUDIES, "scenarios/scenario2_1khz.yaml", "scenarios/baselines")
CHEAP = False  # about 30 min: the page names this command, the date and the machine
BUDGET, REPEAT, WORKERS = 20, 5, 2
DURATION, DECAY = 4.0, 1.6  # [s], [1/s]: the paper's decay is 0.16
BOX = [
    "spacecraft.initial_attitude.random.max_angle_deg=uniform(5, 60)",  # |xi(0)| < 1 by the rho0 rule
    "leader.frequency=uniform(0.5, 1.5)",
    "leader.aperture=uniform(0.35, 0.7)",
    "spacecraft.inertia.xx=uniform(3.6, 4.4)",
    "spacecraft.inertia.yy=uniform(3.15, 3.85)",
    "spacecraft.inertia.zz=uniform(4.05, 4.95)",
    "controller.initial_estimate.relative_error=uniform(0.0, 0.5)",
    "faults.link_loss.0.start=uniform(0.2, 3.0)",
]
WINDOW = 'faults.link_loss=[{start: 1.0, end: 4.0, links: ["2,1"]}]'  # its end is the horizon's
COMMON = [f"duration={DURATION}", f"controller.performance.decay={DECAY}", WINDOW]
CASES = [  # label, base scenario, overrides
    ("PPC, 1 kHz, rho_inf 0.2 (within the rule)", "scenario2_1khz.yaml", []),
    ("PPC, 1 kHz, rho_inf 0.01 (below the rule)", "scenario2_1khz.yaml", ["controller.performance.rho_inf=0.01"]),
    ("chung2009, rho_inf 0.2", "baselines/scenario2_1khz_chung2009.yaml", []),
    ("smc, rho_inf 0.2", "baselines/scenario2_1khz_smc.yaml", []),
]


def cell(m: dict) -> tuple[str, str]:
    s = m["simulations_to_falsify"]
    rate = f"{m['falsified']}/{m['trials']}"
    sims = f"{s['q50']:.0f} ({s['q25']:.0f}–{s['q75']:.0f})" if "q50" in s else "–"
    return rate, sims


def main() -> None:
    rows, notes = [], []
    with tempfile.TemporaryDirectory() as tmp, open_backend("local", WORKERS) as backend:
        for case, (label, base, sets) in enumerate(CASES):
            raw = load_scenario(scenario(base), [*COMMON, *sets]).raw
            search = make_search(raw, BOX, BUDGET, 0, "cmaes", source=base)
            trials: dict[str, list[dict]] = {}
            start = time.perf_counter()
            for trial, folder in _trial_folders(search, Path(tmp) / str(case), REPEAT):
                trials.setdefault(trial.method, []).append(falsify(trial, folder, backend, quiet=True).record)
            rep = report(trials, BUDGET)
            (c_rate, c_sims), (r_rate, r_sims) = (cell(rep["methods"][m]) for m in ("cmaes", "random"))
            runs = [r for recs in trials.values() for rec in recs for r in rec["runs"]]
            times = sorted(r["first_violation_time"] for r in runs if r.get("first_violation_time") is not None)
            least = min((r["robustness"] for r in runs if r["robustness"] is not None), default=None)
            predicted = feasibility(scenario_from_dict(raw)).predicted_failure_time
            rows.append([label, c_rate, c_sims, r_rate, r_sims, f"{least:.3f}" if least is not None else "–",
                         f"{times[0]:.2f}–{times[-1]:.2f} (median {times[len(times) // 2]:.2f})" if times else "–",
                         f"{predicted:.1f}" if predicted is not None else "none"])
            notes.append(f"{label}: {len(runs)} simulations in {time.perf_counter() - start:.0f} s; "
                         f"statuses {sorted({r['status'] for r in runs})}")
    print(f"<!-- measured {time.strftime('%Y-%m-%d')} on {platform.node()} ({platform.machine()}, {WORKERS} "
          f"workers), budget {BUDGET}, {REPEAT} repeats per method, {DURATION:g} s horizon, decay {DECAY:g} 1/s -->")
    print(table(["case", "cmaes falsified", "cmaes sims to falsify, median (quartiles)", "random falsified",
                 "random sims to falsify", "least robustness", "first violation times [s]",
                 "rule's predicted instability [s]"], rows))
    for line in notes:
        print(line, file=sys.stderr)


if __name__ == "__main__":
    main()
