"""The measured table of docs/headline.md: each shipped scenario run to its end, and scenarios 1 and 2 at
1 kHz with the paper's rho_inf = 0.01 until they breach. Full horizons, including the faithful scenario 1
(12 million steps): minutes. Wall time and real-time factor depend on the machine.

    python docs/figures/headline_table.py
"""

from __future__ import annotations

from _common import SIMULATION, scenario, table

import ppc_mj

CHEAP = False  # full horizons: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *(f"scenarios/{name}" for name in ("scenario1.yaml", "scenario2.yaml", "scenario1_1khz.yaml",
                                                           "scenario2_1khz.yaml")))
ONE_KHZ = ["timestep=0.001", "control_rate=1000", "integrator=RK4"]
CASES = [  # (label, control, scenario, overrides)
    ("`scenario1.yaml`", "200 kHz (5 µs, Euler)", "scenario1.yaml", []),
    ("`scenario2.yaml`", "100 kHz (10 µs, Euler)", "scenario2.yaml", []),
    ("`scenario1_1khz.yaml`", "1 kHz (RK4 1 ms)", "scenario1_1khz.yaml", []),
    ("`scenario2_1khz.yaml`", "1 kHz (RK4 1 ms)", "scenario2_1khz.yaml", []),
    ("scenario 1, 1 kHz, ρ_∞ = 0.01", "1 kHz (RK4 1 ms)", "scenario1.yaml", ONE_KHZ),
    ("scenario 2, 1 kHz, ρ_∞ = 0.01", "1 kHz (RK4 1 ms)", "scenario2.yaml", ONE_KHZ),
]


def sci(v: float) -> str:
    """1.2·10⁻⁶ style."""
    mantissa, exponent = f"{v:.1e}".split("e")
    sup = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
    return f"{mantissa}·10{str(int(exponent)).translate(sup)}"


def main() -> None:
    rows = []
    for label, control, name, overrides in CASES:
        scn = ppc_mj.load_scenario(scenario(name), overrides)
        r = ppc_mj.simulate(scn)
        m, f = r.metrics, r.extra["feasibility"]
        if m["status"] == "completed":
            rows.append([label, control, f"{scn.controller.performance.rho_inf:g}", "completed",
                         f"{m['max_abs_xi']:.3f}", sci(m["final_max_abs_error"]), f"{m['max_abs_u_B']:.1f}",
                         f"{m['wall_time_s']:.2g} s" if m["wall_time_s"] < 10 else f"{m['wall_time_s']:.0f} s",
                         f"{m['real_time_factor']:.2g}"])
        else:
            rows.append([label, control, f"{scn.controller.performance.rho_inf:g}",
                         f"{m['status']} at {m['end_time']:.1f} s (predicted {f.predicted_failure_time:.1f} s)",
                         "—", "—", f"{m['max_abs_u_B']:.0e} before it stopped", "", ""])
    print(table(["scenario", "control", "ρ_∞", "status", "max \\|ξ\\|", "final max \\|e\\|", "max \\|u\\| [N m]",
                 "wall", "real-time factor"], rows))


if __name__ == "__main__":
    main()
