"""The chain environment's speed on docs/learning.md: benchmarks/bench_env.py's episodes on the planar arms
(0.2 s of scenarios/arms/arm2_scenario1.yaml at 5 kHz, a decision every control period) for one
FormationAttitudeEnv and VectorFormationEnv with 8 and 32 copies, beside the bare physics of the same copies
(each copy's own model). A benchmark: the figures depend on the machine and its load, the ratios less.

    python docs/figures/learning_env_chains.py
"""

from __future__ import annotations

from _bench import benchmark

CHEAP = False  # a benchmark: the page names the date and the machine
SECONDS = 0.2  # simulated seconds per episode (1 000 control periods)


def _n(v: float) -> str:
    return f"{v:,.0f}".replace(",", " ")


def main() -> None:
    bench = benchmark("bench_env")
    path = bench.ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml"
    print("| environment | copy-steps/s | bare physics | env / bare | (CPU time) |\n|---|---:|---:|---:|---:|")
    bench.bench_parallel(path, 0.01)  # compile and cache outside the timing
    rows = [("`FormationAttitudeEnv`", 1, bench.bench_parallel(path, SECONDS))]
    rows += [(f"`VectorFormationEnv` B = {b}", b, bench.bench_vector(path, SECONDS, b)) for b in (8, 32)]
    for name, b, r in rows:
        print(f"| {name} | {_n(r.rate)} | {_n(r.bare_rate(b))} | {r.ratio:.2f} | {r.cpu_ratio:.2f} |")


if __name__ == "__main__":
    main()
