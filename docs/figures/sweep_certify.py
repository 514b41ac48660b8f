"""The backend table of docs/sweeps.md: `ppc-mj sweep scenarios/sweeps/certify_scenario2.yaml` (200 samples
of scenario 2 at 1 kHz, 20 s each) on the local pool with 2 workers and on a local Ray with 2 CPUs (about
7 min for both on 2 cores; Ray needs `pip install -e ".[ray]"`).

    python docs/figures/sweep_certify.py
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from _common import ROOT, SIMULATION, STUDIES, table

from ppc_mj.studies.sweep import load_sweep, read_results, run_sweep

CHEAP = False  # 400 runs: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *STUDIES, "scenarios/sweeps/certify_scenario2.yaml", "scenarios/scenario2_1khz.yaml")
SWEEP = ROOT / "scenarios" / "sweeps" / "certify_scenario2.yaml"
BACKENDS = [("local, 2 workers", "local"), ("ray (local, 2 CPUs)", "ray")]


def rows(overrides: tuple[str, ...] = (), samples: int | None = None) -> list[list[str]]:
    """One row per backend (``overrides`` and ``samples`` shorten the sweep, to try the script)."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, backend in BACKENDS:
            sweep = load_sweep(SWEEP, overrides)
            sweep = sweep if samples is None else dataclasses.replace(sweep, samples=samples)
            folder = Path(tmp) / backend
            report = run_sweep(sweep, folder, backend=backend, workers=2, quiet=True)
            cpu = [c for c in read_results(folder)["cpu_time_s"] if c is not None]
            wall = report.wall_time_s
            out.append([label, f"{report.ran}", f"{wall:.1f} s", f"{report.ran / wall:.2f}",
                        f"≈ {sum(cpu) / len(cpu):.1f} s"])
    return out


def main() -> None:
    print(table(["backend", "runs", "wall", "runs/s", "CPU per run"], rows()))

if __name__ == "__main__":
    main()
