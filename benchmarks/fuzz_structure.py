"""Fuzz the reading path with file bytes and structure (encodings, invalid UTF-8, control characters, nesting,
anchors and aliases, duplicate keys, sizes up to a few MB) and --set texts.

    python benchmarks/fuzz_structure.py [--examples 300] [--seed 0]

Each example feeds a scenario file, a sweep file or a --set text to the loader and checks the property of
``tests/fuzzing_structure.py``: a valid scenario or a ScenarioError starting with the file, --set or a key
path, within 5 s. Prints the examples run, how they ended, every distinct failure (exception type and where
it was raised) with its first input, and the slowest example.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's package, not an installed one
from fuzzing import drive  # noqa: E402
from fuzzing_structure import cases, run_case  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=300, help="examples to run (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="Hypothesis seed (default 0)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    outcomes, failures, (slow_s, slow) = drive(cases(), lambda c: f"{c[0]} {run_case(c)[0]}", args.examples,
                                                args.seed)
    total = sum(outcomes.values())
    print(f"{total} examples in {time.perf_counter() - t0:.0f} s: "
          + ", ".join(f"{k} {v}" for k, v in outcomes.items()))
    for key, (message, (kind, data)) in failures.items():
        print(f"\nFAILED {key}\n  {message}\n  {kind} of {len(data)} bytes: {data[:600]!r}")
    print(f"\nexamples run: {total}")
    print(f"distinct failures: {len(failures)}")
    if slow is not None:
        print(f"slowest example: {slow_s:.2f} s ({slow[0]} of {len(slow[1])} bytes, starting {slow[1][:60]!r})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
