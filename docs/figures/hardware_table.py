"""The measured table of docs/hardware.md: the shipped scenarios of scenarios/hardware/ and the variants
the page discusses, full 60 s runs one after the other (about 15 min on 2 shared cores). The cases and
figures are those of benchmarks/hardware_figures.py, which also prints the date and machine.

    python docs/figures/hardware_table.py
"""

from __future__ import annotations

from _bench import benchmark
from _common import SIMULATION

CHEAP = False  # eleven full runs: the page names this command, the date and the machine
MEASURES = (*SIMULATION, "benchmarks/hardware_figures.py", "scenarios/scenario1_1khz.yaml", "scenarios/hardware")


def main() -> None:
    hw = benchmark("hardware_figures")
    print(hw.table([hw.run_case(case, []) for case in hw.CASES]))


if __name__ == "__main__":
    main()
