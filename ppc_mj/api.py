"""The Python API: load a scenario, simulate it (with its own controller or an instance you built), read
a saved run back. The command line is a thin layer over these.

    import ppc_mj
    scn = ppc_mj.load_scenario("scenarios/scenario1_1khz.yaml", overrides=["duration=5"])
    result = ppc_mj.simulate(scn)
    print(result.status, result.metrics["max_abs_xi"])

Without ``out`` the series are held in memory (about 1.8 kB a logged row for six spacecraft); with
``out=DIR`` they stream to DIR/timeseries.h5 as the run goes, memory stays flat whatever the duration,
``result.series`` reads each series from that file when asked, and the run folder is written there.

Your own controller as an instance:

    ctrl = MyController(ppc_mj.controller_setup(scn))
    result = ppc_mj.simulate(scn, controller=ctrl)   # ctrl.reset() first: every run starts afresh

The run folder then records the instance's class and gains; one that cannot be found again by name (a
class of ``__main__`` or defined in a function) is marked ``reproducible: false`` in metrics.json.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .controllers import check_controller, controller_class, controller_setup, declared
from .controllers.base import Controller
from .loop.log import Log, scenario_layout
from .loop.runner import BUFFER_ROWS, RunResult, SeriesSink, log_rows, run, run_name
from .maths.feasibility import Feasibility
from .metrics import evaluate
from .outputs.files import SERIES_FILE, SeriesFile, load_run, save
from .scenario.analysis import feasibility
from .scenario.build import Scenario
from .scenario.build import load_scenario as _load
from .scenario.build import scenario_from_dict as _from_dict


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
             on_sample: Callable[[Log, int], None] | None = None, out: str | Path | None = None,
             sinks: Sequence[SeriesSink] = (), buffer_rows: int = BUFFER_ROWS,
             feas: Feasibility | None = None) -> RunResult:
    """Run the closed loop and compute its metrics; a run that goes wrong returns with its status. With
    ``out`` the series stream to out/timeseries.h5 and the run folder is saved there; ``sinks`` (e.g. a
    recording) take every block of rows as the run goes; ``buffer_rows`` is the log buffer's size;
    ``feas`` is the scenario's feasibility estimate where the caller already has it."""
    rows = max(1, min(buffer_rows, log_rows(scenario)))
    cls = controller_class(scenario.controller) if controller is None else declared(controller)
    layout = scenario_layout(scenario, cls, f"controller.type '{run_name(scenario, controller)}'")
    store = None if out is None else SeriesFile(Path(out) / SERIES_FILE, scenario, rows, layout)
    try:
        result = run(scenario, controller, quiet, on_sample, store, sinks, buffer_rows)
    finally:
        if store is not None:
            store.close()
    feas = feasibility(scenario) if feas is None else feas
    result.metrics = evaluate(scenario, result, feas)
    result.extra["feasibility"] = feas
    if out is not None:
        save(result, as_run(scenario, result), Path(out))
    return result


def as_run(scenario: Scenario, result: RunResult) -> Scenario:
    """The scenario as it ran: controller.type names the class that ran (an instance's: 'module:Class', or
    'file.py:Class' for one loaded from a file), with the gains resolved, the options it declares and the
    backend that ran, and controller.decision_period the hold of an instance that holds each torque longer
    than a control period, so that the saved scenario.yaml reruns the same run."""
    raw = copy.deepcopy(dict(scenario.raw))
    ran = result.loop["ran_with"]
    section = dict(raw.get("controller") or {})
    if result.loop["controller"] != scenario.controller.type:  # an instance: the scenario's options are not its own
        section = {k: v for k, v in section.items() if k not in scenario.controller.options}
    raw["controller"] = {**section, "type": result.loop["controller"], "backend": ran["backend"],
                         "gains": ran["gains"], **ran["options"]}
    if result.loop["decision_period"] != scenario.control_period:  # a policy's hold, so the file runs it again
        raw["controller"]["decision_period"] = result.loop["decision_period"]
    return dataclasses.replace(scenario, raw=raw)


__all__ = ["RunResult", "controller_setup", "load_run", "load_scenario", "scenario_from_dict", "simulate"]
