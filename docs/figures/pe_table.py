"""The persistence-of-excitation table of docs/headline.md: `pe_independent.yaml` (γ = 0) and
`pe_distributed.yaml` (γ = 1), 600 s at 1 kHz each, with the paper's C and with the Christoffel C
(four runs, a few minutes).

    python docs/figures/pe_table.py
"""

from __future__ import annotations

from _common import SIMULATION, scenario, table

import ppc_mj

CHEAP = False  # four 600 s runs: the page names this command, the date and the machine
MEASURES = (*SIMULATION, "scenarios/pe_independent.yaml", "scenarios/pe_distributed.yaml")
CASES = [  # (label, scenario, coriolis)
    ("`pe_independent.yaml`, γ = 0", "pe_independent.yaml", "paper"),
    ("`pe_distributed.yaml`, γ = 1", "pe_distributed.yaml", "paper"),
    ("`pe_independent.yaml`, γ = 0", "pe_independent.yaml", "christoffel"),
    ("`pe_distributed.yaml`, γ = 1", "pe_distributed.yaml", "christoffel"),
]


def sci(v: float) -> str:
    """1.0·10⁻⁴ style below 0.01, else two digits."""
    if v >= 0.01:
        return f"{v:.2g}"
    mantissa, exponent = f"{v:.1e}".split("e")
    sup = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
    return f"{mantissa}·10{str(int(exponent)).translate(sup)}"


def main() -> None:
    rows = []
    for label, name, coriolis in CASES:
        m = ppc_mj.simulate(ppc_mj.load_scenario(scenario(name), [f"controller.coriolis={coriolis}"])).metrics
        t5 = m["estimate_convergence_time"]
        rows.append([label, f"`{coriolis}`", m["status"], "not within 600 s" if t5 is None else f"{t5:.0f} s",
                     f"{100 * m['parameter_error']:.1f} %", sci(m["consensus_spread"])])
    print(table(["scenario", "C", "status", "every ‖θ̂_i − θ‖/‖θ‖ within 5 % after", "final worst ‖θ̂_i − θ‖/‖θ‖",
                 "consensus spread"], rows))


if __name__ == "__main__":
    main()
