"""The table of docs/faults.md: each scenario of scenarios/faults/ (scenario 1 at 1 kHz, ρ_∞ = 0.2, one
fault each) run for its full 60 s, beside the same scenario without faults (about half a minute).

    python docs/figures/faults_table.py
"""

from __future__ import annotations

from _common import ROOT, SIMULATION, scenario, table

import ppc_mj

CHEAP = False  # six full runs: the page names this command, the date and the machine
MEASURES = (*SIMULATION, "scenarios/scenario1_1khz.yaml", "scenarios/faults")
CASES = ["torque_limit", "sensor_noise", "link_loss", "delay", "agent_failure"]


def row(label: str, path: str) -> list[str]:
    m = ppc_mj.simulate(ppc_mj.load_scenario(path)).metrics
    status = m["status"] if m["status"] == "completed" else f"{m['status']} at {m['end_time']:.1f} s"
    return [label, status, f"{m['max_abs_xi']:.3f}", f"{m['final_max_abs_error']:.2g}", f"{m['max_abs_u_B']:.3g}"]


def main() -> None:
    rows = [row("none (`scenario1_1khz.yaml`)", scenario("scenario1_1khz.yaml"))]
    rows += [row(f"`{name}`", str(ROOT / "scenarios" / "faults" / f"{name}.yaml")) for name in CASES]
    print(table(["fault", "status", "max \\|ξ\\|", "final max \\|e\\|", "max \\|u_B\\| [N m] (commanded)"], rows))


if __name__ == "__main__":
    main()
