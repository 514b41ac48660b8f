"""The control-rate rule on the shipped arm scenarios: what `ppc-mj validate` predicts for each, from the scenario
alone (kappa sampled over fixed configurations; no simulation, seconds). Prints the table of
docs/reference/agents.md.

    python docs/figures/arm_rate_rule.py
"""

from __future__ import annotations

from _common import scenario, table

import ppc_mj
from ppc_mj.scenario.analysis import feasibility

CHEAP = True  # tests/test_docs.py runs it and checks the page's numbers
SCENARIOS = ("arms/arm2_scenario1.yaml", "arms/arm3_scenario2.yaml", "arms/arm2_scenario1_exact.yaml")


def main() -> None:
    rows = []
    for name in SCENARIOS:
        scn = ppc_mj.load_scenario(scenario(name))
        f = feasibility(scn)
        rows.append([f"`{name}`", f"{scn.control_rate / 1000:g} kHz", f"{scn.controller.performance.rho_inf:g}",
                     f"{f.kappa:.3f}", f"{f.required_control_rate_hz:.3g} Hz", "yes" if f.feasible else "no"])
    print(table(["scenario", "control rate", "ρ_∞", "κ", "required control rate", "holds"], rows))


if __name__ == "__main__":
    main()
