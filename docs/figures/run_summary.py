"""The summary docs/getting-started.md shows: what `ppc-mj run scenarios/scenario1_1khz.yaml` prints at the
end of its full 60 s (about 10 s; the wall time and real-time factor depend on the machine).

    python docs/figures/run_summary.py
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

from _common import COMMAND_LINE, SIMULATION, scenario

from ppc_mj.cli import main as ppc_mj

CHEAP = False  # a full 60 s run with its wall time: the page names this command, the date and the machine
MEASURES = (*SIMULATION, *COMMAND_LINE, "scenarios/scenario1_1khz.yaml")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "scenario1_1khz"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert ppc_mj(["run", scenario("scenario1_1khz.yaml"), "--out", str(out), "--quiet"]) == 0
    print("```text\n" + buf.getvalue().replace(str(out), "runs/scenario1_1khz").rstrip("\n") + "\n```")


if __name__ == "__main__":
    main()
