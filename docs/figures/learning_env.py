"""The environment's speed on docs/learning.md: benchmarks/bench_env.py's episodes (1 s of scenario 1 at 1 kHz,
without sensors and with the star tracker, gyro and MEKF) for one FormationAttitudeEnv and VectorFormationEnv
with 8 and 32 copies, beside the bare physics of the same copies. A benchmark: the figures depend on the
machine and its load, the ratios less.

    python docs/figures/learning_env.py
"""

from __future__ import annotations

from _bench import benchmark

CHEAP = False  # a benchmark: the page names the date and the machine


def _n(v: float) -> str:
    return f"{v:,.0f}".replace(",", " ")


def main() -> None:
    bench = benchmark("bench_env")
    print("| | environment | copy-steps/s | bare physics | env / bare | (CPU time) |\n|---|---|---:|---:|---:|---:|")
    for label, path in (("no sensors", bench.DEFAULT), ("sensors + MEKF", bench.SENSORS)):
        bench.bench_parallel(path, 0.01)  # compile and cache outside the timing
        rows = [("`FormationAttitudeEnv`", 1, bench.bench_parallel(path, 1.0, 3))]
        rows += [(f"`VectorFormationEnv` B = {b}", b, bench.bench_vector(path, 1.0, b, 3)) for b in (8, 32)]
        for name, b, r in rows:
            print(f"| {label} | {name} | {_n(r.rate)} | {_n(r.bare_rate(b))} | {r.ratio:.2f} | {r.cpu_ratio:.2f} |")


if __name__ == "__main__":
    main()
