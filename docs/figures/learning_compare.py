"""The comparison table of docs/learning.md: `ppc-mj compare` of PPC, the PD consensus example and the
learned linear policy (examples/linear_policy.npz) on scenario 1 at 1 kHz with its sensors (star tracker,
gyro, MEKF: scenarios/navigation/scenario1_1khz_mekf.yaml), 60 s (a minute or two).

    python docs/figures/learning_compare.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _common import ROOT, scenario, table

from ppc_mj.studies.compare import compare

CHEAP = False  # three 60 s runs, two of them Python controllers: the page names the date and the machine
CONTROLLERS = ["ppc", f"{ROOT}/examples/pd_consensus.py:PDConsensus", f"{ROOT}/examples/linear_policy.py:LearnedLinear"]


def _f(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(scenario("navigation/scenario1_1khz_mekf.yaml"))
        rows = compare([path], CONTROLLERS, Path(tmp) / "compare")["rows"]
    out = [[r["controller"].rpartition(":")[2], "yes" if r["envelope_respected"] else "no",
            _f(r["first_violation_time"], ".2f"), _f(r["max_abs_xi"], ".3f"), _f(r["settling_time"], ".2f"),
            _f(r["rms_error_after_transient"], ".3g"), _f(r["max_norm_u_B"], ".3g"), _f(r["control_effort"], ".3g"),
            _f(r["torque_total_variation"], ".3g")] for r in rows]
    text = table(["controller", "inside", "1st viol [s]", "max\\|e\\|/rho", "in rho_inf [s]", "RMS e", "max\\|u\\|",
                  "int\\|u\\|^2 dt", "TV(u)"], out)
    lines = text.split("\n")
    lines[1] = "|---|---|" + "---:|" * 7
    print("\n".join(lines))


if __name__ == "__main__":
    main()
