"""The picture of the README and the site's home page: `ppc-mj plot`'s errors figure of scenario 1 at
1 kHz, 60 s (about half a minute), copied to docs/figures/errors.png.

    python docs/figures/front_figure.py
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from _common import COMMAND_LINE, ROOT, SIMULATION, scenario

from ppc_mj.cli import main as ppc_mj

CHEAP = False
MEASURES = (*SIMULATION, *COMMAND_LINE, "scenarios/scenario1_1khz.yaml")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        assert ppc_mj(["run", scenario("scenario1_1khz.yaml"), "--out", str(run), "--no-recording", "--quiet"]) == 0
        assert ppc_mj(["plot", str(run)]) == 0
        shutil.copy(run / "figures" / "errors.png", ROOT / "docs" / "figures" / "errors.png")
    print("wrote docs/figures/errors.png")


if __name__ == "__main__":
    main()
