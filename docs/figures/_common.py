"""What the figure scripts share: the repository's root on sys.path and its scenario files."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # this checkout's package, whatever the working directory
    sys.path.insert(0, str(ROOT))


# What a figure measures (its MEASURES, which `python docs/stale_figures.py` compares against the commit it was
# measured at): the paths of the repository whose change can change what it prints.
SIMULATION = ("ppc_mj/api.py", "ppc_mj/controllers", "ppc_mj/errors.py", "ppc_mj/loop", "ppc_mj/maths",
              "ppc_mj/metrics", "ppc_mj/physics", "ppc_mj/registry.py", "ppc_mj/scenario", "models")  # any run
COMMAND_LINE = ("ppc_mj/cli.py", "ppc_mj/outputs")  # a `ppc-mj run`: its files, recording, summary, figures
STUDIES = ("ppc_mj/studies",)  # compare, tune, sweep


def scenario(name: str) -> str:
    """The path of a shipped scenario."""
    return str(ROOT / "scenarios" / name)


def table(header: list[str], rows: list[list[str]]) -> str:
    """A Markdown table, as the pages hold it."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join([*lines, *("| " + " | ".join(r) + " |" for r in rows)])
