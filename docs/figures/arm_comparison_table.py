"""The arm table of docs/comparison.md: `ppc-mj compare` of PPC, `chung2009` and `smc` on the two shipped arm
scenarios, 8 s each at 5 kHz (the baselines with their tuned gains from scenarios/arms/baselines/; a few minutes),
with the RMS error over the last half of the runs, t >= 4 s (the envelope is then within 2 % of rho_inf).

    python docs/figures/arm_comparison_table.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _common import SIMULATION, STUDIES, scenario

from ppc_mj.studies.compare import compare, format_table

TRANSIENT = 4.0  # [s] start of the RMS window: compare's --transient
CHEAP = False  # six 8 s runs at 5 kHz: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *STUDIES, "ppc_mj/agents", "scenarios/arms/arm2_scenario1.yaml",
            "scenarios/arms/arm3_scenario2.yaml", "scenarios/arms/baselines")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        report = compare([Path(scenario("arms/arm2_scenario1.yaml")), Path(scenario("arms/arm3_scenario2.yaml"))],
                         ["ppc", "chung2009", "smc"], Path(tmp) / "compare", transient=TRANSIENT)
    print("```\n" + format_table(report["rows"]) + "\n```")


if __name__ == "__main__":
    main()
