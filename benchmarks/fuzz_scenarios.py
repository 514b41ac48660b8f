"""Fuzz scenario files, sweep files and --set overrides far beyond what the test suite runs.

    python benchmarks/fuzz_scenarios.py [--examples 2000] [--seed 0]

Each example mutates a shipped scenario or sweep (or overrides one with --set) and checks the property of
``tests/fuzzing.py``: a ScenarioError naming a key path, or a scenario whose feasibility estimate and first
control period run cleanly. Prints how many examples ran, how they ended, and every distinct failure
(exception type and where it was raised) with its first input.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fuzzing import cases, drive, run_case


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    t0 = time.perf_counter()
    outcomes, failures, _ = drive(cases(), run_case, args.examples, args.seed)
    print(f"{sum(outcomes.values())} examples in {time.perf_counter() - t0:.0f} s: " +
          ", ".join(f"{k} {v}" for k, v in outcomes.items()))
    for key, (message, case) in failures.items():
        kind, path, data = case
        print(f"\nFAILED {key}\n  {message}\n  {kind} of {path.name}: {str(data)[:600]}")
    print(f"\n{len(failures)} distinct failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
