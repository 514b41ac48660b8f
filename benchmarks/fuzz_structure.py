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
import collections
import sys
import time
import traceback
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's package, not an installed one
from fuzzing_structure import cases, run_case  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    outcomes: collections.Counter[str] = collections.Counter()
    failures: dict[str, tuple[str, object]] = {}
    slowest: tuple[float, str] = (0.0, "")
    t0 = time.perf_counter()

    @seed(args.seed)
    @settings(max_examples=args.examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(cases())
    def fuzz(case) -> None:
        nonlocal slowest
        start = time.perf_counter()
        try:
            outcome, _ = run_case(case)
            outcomes[f"{case[0]} {outcome}"] += 1
        except Exception as exc:  # every failure is collected; the fuzzer goes on
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            key = f"{type(exc).__name__} at {Path(frame.filename).name}:{frame.lineno}"
            outcomes["FAILED"] += 1
            failures.setdefault(key, (f"{type(exc).__name__}: {str(exc)[:300]}", case))
        elapsed = time.perf_counter() - start
        if elapsed > slowest[0]:
            slowest = (elapsed, f"{case[0]} of {len(case[1])} bytes, starting {case[1][:60]!r}")

    fuzz()
    total = sum(outcomes.values())
    print(f"{total} examples in {time.perf_counter() - t0:.0f} s: " +
          ", ".join(f"{k} {v}" for k, v in outcomes.most_common()))
    for key, (message, (kind, data)) in failures.items():
        print(f"\nFAILED {key}\n  {message}\n  {kind} of {len(data)} bytes: {data[:600]!r}")
    print(f"\n{len(failures)} distinct failure(s)")
    print(f"slowest example: {slowest[0]:.2f} s ({slowest[1]})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
