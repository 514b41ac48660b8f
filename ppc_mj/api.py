"""The Python API: load a scenario, simulate it (with its own controller or an instance you built), read
a saved run back. The command line is a thin layer over these.

    import ppc_mj
    scn = ppc_mj.load_scenario("scenarios/scenario1_1khz.yaml", overrides=["duration=5"])
    result = ppc_mj.simulate(scn)
    print(result.status, result.metrics["max_abs_xi"])
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .controllers import check_controller
from .controllers.base import Controller
from .loop.log import Log
from .loop.runner import RunResult, run
from .metrics import evaluate
from .outputs.files import load_run
from .scenario.analysis import feasibility
from .scenario.schema import Scenario
from .scenario.schema import load_scenario as _load
from .scenario.schema import scenario_from_dict as _from_dict


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read and validate a scenario file (its controller section included), ``key.path=value`` overrides first."""
    scn = _load(path, overrides)
    check_controller(scn.controller)
    return scn


def scenario_from_dict(raw: dict[str, Any], source_dir: Path | None = None) -> Scenario:
    """Validate a raw scenario mapping (its controller section included)."""
    scn = _from_dict(raw, source_dir)
    check_controller(scn.controller)
    return scn


def simulate(scenario: Scenario, controller: Controller | None = None, quiet: bool = True,
             on_sample: Callable[[Log, int], None] | None = None) -> RunResult:
    """Run the closed loop and compute its metrics; a run that goes wrong returns with its status."""
    result = run(scenario, controller, quiet, on_sample)
    feas = feasibility(scenario)
    result.metrics = evaluate(scenario, result, feas)
    result.extra["feasibility"] = feas
    return result


__all__ = ["RunResult", "load_run", "load_scenario", "scenario_from_dict", "simulate"]
