"""The cost table of docs/recordings.md: benchmarks/bench_recording.py's fresh `ppc-mj run` processes of
scenario 1 for 60 s at 1 kHz on the reference backend, without a recording, with the file, and with the
file and a live stream, the minimum of two interleaved repeats each (a few minutes). A benchmark: the
times depend on the machine and its load.

    python docs/figures/recording_cost.py
"""

from __future__ import annotations

from _bench import benchmark
from _common import COMMAND_LINE, SIMULATION, table

CHEAP = False  # six 60 s runs, timed: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *COMMAND_LINE, "benchmarks/bench_recording.py", "scenarios/scenario1.yaml")


def main() -> None:
    _, best, size = benchmark("bench_recording").measure(repeats=2)
    ref = best["no recording"][0]
    rows = [[name, f"{wall:.1f} s", "" if name == "no recording" else f"+{100 * (wall / ref - 1):.1f} %"]
            for name, (wall, _) in best.items()]
    for row in rows:
        row.append(f"{size / 2**20:.0f} MB" if row[0] == "file" else "")
    print(table(["recording", "the command's wall time", "against none", "recording.rrd"], rows))

if __name__ == "__main__":
    main()
