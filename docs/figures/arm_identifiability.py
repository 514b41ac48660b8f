"""The shipped arms: their width P, their parameters Q and how many of them the regressor can tell apart (its
rank over random arguments, ``ChainModel.identifiability``). Prints the table of docs/reference/agents.md.

    python docs/figures/arm_identifiability.py
"""

from __future__ import annotations

import numpy as np
from _common import table

from ppc_mj.agents.chain import ChainKind

CHEAP = True  # tests/test_docs.py runs it and checks the page's numbers
ARMS = ("arm2.xml", "arm3.xml")


def main() -> None:
    rows = []
    for arm in ARMS:
        kind = ChainKind(arm)
        ident = kind.model().identifiability(np.random.default_rng(0))
        rows.append([f"`models/{arm}`", str(kind.P), ", ".join(kind.joint_names), str(len(kind.theta_names)),
                     str(ident.rank), ", ".join(f"`{name}`" for name in ident.unused) or "–"])
    print(table(["model", "P", "joints", "Q", "rank", "parameters that never act"], rows))


if __name__ == "__main__":
    main()
