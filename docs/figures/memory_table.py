"""The memory table of docs/errors.md: benchmarks/bench_memory.py's peak resident memory of a fresh
`ppc-mj run scenarios/scenario1_1khz.yaml` (recording on) for 60 s, 1,200 s and 3,600 s simulated (about
6 min of runs on 2 cores, longer under load).

    python docs/figures/memory_table.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _bench import benchmark
from _common import COMMAND_LINE, SIMULATION, scenario, table

CHEAP = False  # an hour of simulated time: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *COMMAND_LINE, "benchmarks/bench_memory.py", "scenarios/scenario1_1khz.yaml")
DURATIONS = (60.0, 1200.0, 3600.0)


def main() -> None:
    bench = benchmark("bench_memory")
    rows, base = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for duration in DURATIONS:
            f = bench.peak_rss(Path(scenario("scenario1_1khz.yaml")), duration, Path(tmp) / f"run{duration:g}")
            mb = f["maxrss_kb"] / 1024
            base = base or mb
            files = {name: size / 2**20 for name, size in f["files"].items()}
            h5 = f"{files.get('timeseries.h5', 0):.1f} MB"
            if "timeseries.npz" in files:
                h5 += f" (and a {files['timeseries.npz']:.1f} MB npz)"
            rows.append([f"{duration:,.0f} s", f"{mb:.1f} MB", f"{mb / base:.2f}×", f"{f['wall_time_s']:.1f} s", h5,
                         f"{files.get('recording.rrd', 0):.1f} MB"])
    print(table(["duration", "peak RSS", "ratio", "loop", "timeseries.h5", "recording.rrd"], rows))


if __name__ == "__main__":
    main()
