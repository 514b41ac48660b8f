"""The declared schema of scenario and sweep files (scenario/schema.py), checked from outside: every
shipped file names the shipped JSON Schema in its editor line and is valid under it for the
``jsonschema`` package (what yaml-language-server applies as you type); structurally broken files are
rejected by it; and the models accept exactly what the files hold."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from functools import cache
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
from fuzzing import mutated
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ppc_mj.api import load_scenario
from ppc_mj.controllers import check_controller
from ppc_mj.controllers.sections import SCHEMA_FILES
from ppc_mj.errors import ControllerError, ScenarioError
from ppc_mj.scenario import schema
from ppc_mj.scenario.build import scenario_from_dict
from ppc_mj.scenario.fields import validate

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "scenarios").rglob("*.yaml"))
SCENARIOS = [p for p in FILES if "sweeps" not in p.parts]
SWEEPS = [p for p in FILES if "sweeps" in p.parts]
SCHEMA_LINE = "# yaml-language-server: $schema="  # the editor line (yaml-language-server's modeline)


@cache
def _validator(sweep: bool) -> jsonschema.Draft202012Validator:
    document = json.loads(SCHEMA_FILES[sweep].read_text())
    jsonschema.Draft202012Validator.check_schema(document)
    return jsonschema.Draft202012Validator(document)


def _as_editor_sees(path: Path) -> object:
    """The file as JSON data: YAML's integer keys (graph.neighbors) become text, as in an editor."""
    return json.loads(json.dumps(yaml.safe_load(path.read_text())))


def _problems(data: object, sweep: bool = False) -> list[str]:
    """Every message, with those of the alternatives of an anyOf (an editor shows the nearest)."""
    def messages(errors) -> list[str]:
        return [m for e in errors for m in [e.message, *messages(e.context)]]

    return messages(_validator(sweep).iter_errors(data))


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_every_shipped_file_names_the_shipped_schema_and_is_valid_under_it(path: Path):
    sweep = path in SWEEPS
    first = path.read_text().splitlines()[0]
    assert first.startswith(SCHEMA_LINE)
    target = (path.parent / first.removeprefix(SCHEMA_LINE)).resolve()
    assert target == SCHEMA_FILES[sweep].resolve(), f"{path}: the editor line points to {target}"
    assert _problems(_as_editor_sees(path), sweep) == []


def test_the_shipped_schema_files_are_relative_to_the_scenarios_folder():
    """An editor opening scenarios/ resolves the line without the package installed."""
    assert os.path.relpath(SCHEMA_FILES[False], ROOT / "scenarios") == "../ppc_mj/schemas/scenario.schema.json"


BASE = ROOT / "scenarios" / "scenario1_1khz.yaml"


def _broken(change) -> object:
    data = copy.deepcopy(_as_editor_sees(BASE))
    change(data)
    return data


def _case(change, expected: str, name: str):
    return pytest.param(change, expected, id=name)


@pytest.mark.parametrize(("change", "expected"), [
    _case(lambda d: d.update(durration=5.0), "Additional properties are not allowed ('durration' was unexpected)",
          "unknown-top"),
    _case(lambda d: d["controller"]["performance"].update(rho_inff=0.1), "'rho_inff' was unexpected", "unknown-nested"),
    _case(lambda d: d["controller"]["gains"].update(kpp=1.0), "'kpp' was unexpected", "unknown-gain"),
    _case(lambda d: d["controller"].update(coriolis="exact"), "'exact' is not one of ['paper', 'christoffel']",
          "bad-option"),
    _case(lambda d: d.update(duration="sixty"), "'sixty' is not of type 'number'", "text-number"),
    _case(lambda d: d.update(duration=-5.0), "-5.0 is less than or equal to the minimum of 0", "negative-duration"),
    _case(lambda d: d["spacecraft"].update(count=6.5), "6.5 is not of type 'integer'", "fractional-count"),
    _case(lambda d: d.update(integrator="rk4"), "'rk4' is not one of ['RK4', 'Euler', 'implicitfast']", "bad-choice"),
    _case(lambda d: d.update(leader="cone"), "'cone' is not of type 'object'", "section-not-mapping"),
    _case(lambda d: d["leader"].update(type="spiral"), "is not valid under any of the given schemas",
          "unknown-leader-type"),
    _case(lambda d: d["graph"]["neighbors"].update(x=[1]), "'x' does not match any of the regexes", "agent-key-text"),
    _case(lambda d: d.pop("spacecraft"), "'spacecraft' is a required property", "missing-section"),
    _case(lambda d: d.update(faults={"link_loss": [{"start": 1.0, "end": 2.0, "links": ["1-2"]}]}),
          "'1-2' does not match", "link-format"),
])
def test_structurally_broken_files_are_rejected_by_the_json_schema(change, expected: str):
    problems = _problems(_broken(change))
    assert any(expected in p for p in problems), problems


@pytest.mark.parametrize("empty", [None, {}, []])
def test_an_empty_file_is_rejected_by_the_json_schema(empty):
    assert _problems(empty)


def test_a_broken_sweep_file_is_rejected_by_the_json_schema():
    data = _as_editor_sees(SWEEPS[0])
    assert _problems({**data, "samples": 0}, sweep=True)
    assert _problems({**data, "sampels": 3}, sweep=True)
    assert _problems({**data, "scenario": {"name": "inline"}}, sweep=True)  # an inline scenario is checked too


def test_the_models_accept_every_shipped_scenario_and_name_every_problem_at_once():
    for path in SCENARIOS:
        validate(schema.Scenario, yaml.safe_load(path.read_text()))
    data = yaml.safe_load(BASE.read_text())
    data.update(durration=5.0, timestep=0.0)
    data["spacecraft"]["count"] = 0
    with pytest.raises(ScenarioError) as info:
        validate(schema.Scenario, data)
    assert str(info.value).splitlines() == [
        "timestep: must be at least 1e-09, got 0 (allowed: [1e-09, 1])",
        "spacecraft.count: must be at least 1, got 0",
        "durration: unknown key; did you mean 'duration'?",
    ]


def test_every_default_of_a_section_is_its_model_default():
    """What an absent section means is the model's default instance, nothing else."""
    minimal = {"name": "m", "duration": 1.0, "spacecraft": {"count": 1, "inertia": dict.fromkeys(
        schema.INERTIA_KEYS, 0.0) | {"xx": 1.0, "yy": 1.0, "zz": 1.0}}, "leader": {"type": "constant"},
        "graph": {"neighbors": {1: [0]}}, "controller": {"type": "ppc"}}
    doc = validate(schema.Scenario, minimal)
    assert doc.faults == schema.Faults() and doc.controller.performance == schema.Performance()
    assert doc.spacecraft.initial_attitude.random == schema.RandomAttitude()
    assert doc.spacecraft.mass == schema.Spacecraft.model_fields["mass"].default


@pytest.mark.parametrize("key", ["faults", "faults.sensor_noise", "faults.link_loss", "faults.agent_failure",
                                 "faults.torque_limit", "controller.gains", "controller.performance",
                                 "controller.initial_estimate", "graph.offsets", "control_rate", "environment"])
def test_a_key_with_nothing_under_it_is_its_default_for_the_loader_and_the_editor(key: str):
    """``faults:`` with every entry commented out is YAML null: the loader reads the default (no faults,
    the default envelope, ...) and the editor does not flag it."""
    raw, absent = yaml.safe_load(BASE.read_text()), yaml.safe_load(BASE.read_text())
    *parents, last = key.split(".")
    node, other = raw, absent
    for k in parents:
        node, other = node.setdefault(k, {}), other.setdefault(k, {})
    node[last] = None
    other.pop(last, None)
    scn = scenario_from_dict(raw, BASE.parent)
    check_controller(scn.controller)
    np.testing.assert_equal(_built(scn), _built(scenario_from_dict(absent, BASE.parent)))
    assert _problems(json.loads(json.dumps(raw))) == []


def _built(scn) -> dict:
    """What a run uses of a scenario (not the mapping it was read from)."""
    out = {f.name: getattr(scn, f.name) for f in dataclasses.fields(scn) if f.name not in ("raw", "source_dir")}
    return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in out.items()}


def _finite(v: object) -> bool:
    """Whether a YAML tree holds only what JSON can: no NaN or infinity."""
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite(x) for x in v.values())
    if isinstance(v, list):
        return all(_finite(x) for x in v)
    return True


@settings(max_examples=150, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.sampled_from(SCENARIOS).flatmap(lambda p: mutated(yaml.safe_load(p.read_text()))))
def test_the_editor_never_flags_a_file_the_loader_accepts(raw: dict):
    """Mutated shipped scenarios: whatever ppc-mj loads (controller section included) is valid under the
    JSON Schema an editor applies, so the editor's marks are never false alarms. (The converse does not
    hold by design: what needs the count or the graph is checked by ``ppc-mj validate`` only.)"""
    try:
        check_controller(scenario_from_dict(raw, ROOT / "scenarios").controller)
    except (ScenarioError, ControllerError):
        return
    if _finite(raw):  # JSON has no NaN: a YAML .nan is for the loader to refuse
        assert _problems(json.loads(json.dumps(raw))) == []


@pytest.mark.parametrize("value", [["0", 0.15], [True, 0.15]])
def test_a_vector_of_strings_or_booleans_is_refused_as_the_schema_refuses_it(value):
    """NumPy reads '0' and True as numbers; the loader refuses them in a list of numbers, as the JSON Schema
    an editor applies does, naming the key."""
    with pytest.raises(ScenarioError, match=r"leader\.terms\.1\.amplitude: expected numbers of shape \[2\]"):
        load_scenario(ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml",
                             [f"leader.terms.1.amplitude={json.dumps(value)}"])
    raw = yaml.safe_load((ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml").read_text())
    raw["leader"]["terms"][1]["amplitude"] = value
    assert _problems(json.loads(json.dumps(raw)))
    # A spacecraft's formation offset, read by its own branch of the loader.
    with pytest.raises(ScenarioError, match=r"graph\.formation\.1: "):
        load_scenario(ROOT / "scenarios" / "formation.yaml", [f"graph.formation.1={json.dumps([*value, 0.0])}"])
    raw = yaml.safe_load((ROOT / "scenarios" / "formation.yaml").read_text())
    raw["graph"]["formation"][1] = [*value, 0.0]
    assert _problems(json.loads(json.dumps(raw)))
