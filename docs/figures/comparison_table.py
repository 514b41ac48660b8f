"""The result table of docs/comparison.md: `ppc-mj compare` of PPC, `chung2009` and `smc` on scenarios 1
and 2 at 1 kHz, 60 s each (the baselines on the reference backend; a few minutes).

    python docs/figures/comparison_table.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _common import SIMULATION, STUDIES, scenario

from ppc_mj.studies.compare import compare, format_table

CHEAP = False  # six 60 s runs: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *STUDIES, "scenarios/scenario1_1khz.yaml", "scenarios/scenario2_1khz.yaml",
            "scenarios/baselines")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        report = compare([Path(scenario("scenario1_1khz.yaml")), Path(scenario("scenario2_1khz.yaml"))],
                         ["ppc", "chung2009", "smc"], Path(tmp) / "compare")
    print("```\n" + format_table(report["rows"]) + "\n```")


if __name__ == "__main__":
    main()
